//! The copter's energy ledger (docs/model.md, "Copter energy").
//!
//! Charge is counted in whole quanta of [`ENERGY_QUANTUM_WH`] (10 mWh), so the ledger is
//! exact integer arithmetic: the campaign, the when-to-map policy's table and its brute-force
//! check all see the same numbers, and a sortie never spends what the battery does not hold.
//! A sortie of `T` seconds costs `takeoff_wh + flight_w T / 3600`, rounded up to a quantum;
//! the charge and the net recharge are rounded down, the reserve up (the ledger errs on the
//! safe side).

use serde::{Deserialize, Serialize};
use wtm_planner::copter::CopterPlan;
use wtm_scenario::{CampaignConfig, CopterConfig};

/// One quantum of the energy ledger, Wh.
pub const ENERGY_QUANTUM_WH: f64 = 0.01;

/// Slack of the rounding up of a sortie's energy, in quanta: an energy within a
/// millionth of a quantum above a whole number of quanta counts as that number (so a budget
/// derived from a charge costs exactly that charge, not one quantum more by rounding).
const ROUNDING_SLACK: f64 = 1e-6;

/// An amount of energy, in whole quanta of [`ENERGY_QUANTUM_WH`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Energy(pub u64);

impl Energy {
    /// The energy in Wh.
    pub fn wh(self) -> f64 {
        self.0 as f64 * ENERGY_QUANTUM_WH
    }

    /// The largest whole number of quanta not above `wh` (0 for negative or NaN input).
    pub fn floor_wh(wh: f64) -> Self {
        Self((wh / ENERGY_QUANTUM_WH + ROUNDING_SLACK).floor().max(0.0) as u64)
    }

    /// The least whole number of quanta not below `wh`, up to [`ROUNDING_SLACK`].
    pub fn ceil_wh(wh: f64) -> Self {
        Self((wh / ENERGY_QUANTUM_WH - ROUNDING_SLACK).ceil().max(0.0) as u64)
    }

    /// `self - other`, or 0 when `other` is larger.
    pub fn saturating_sub(self, other: Energy) -> Energy {
        Energy(self.0.saturating_sub(other.0))
    }
}

/// The battery and the energy of sorties, from `[campaign]` and `[copter]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnergyModel {
    /// Capacity.
    pub capacity: Energy,
    /// Charge on the morning of sol 1.
    pub initial: Energy,
    /// Charge a sortie must leave.
    pub reserve: Energy,
    /// Net charge gained overnight (solar less survival heating).
    pub recharge: Energy,
    /// Energy of a take-off and landing beyond the flight power, Wh.
    pub takeoff_wh: f64,
    /// Power in flight, W.
    pub flight_w: f64,
    /// Longest sortie, s.
    pub max_flight_s: f64,
    /// Cruise speed, m/s.
    pub speed_mps: f64,
    /// Hover time per image, s.
    pub hover_s_per_image: f64,
    /// Images per sortie.
    pub images: usize,
    /// Sortie budgets of the when-to-map policy: `max_flight_s k / levels`.
    pub budget_levels: u32,
}

impl EnergyModel {
    /// The model of a validated scenario's `[campaign]` and `[copter]`.
    pub fn new(c: &CampaignConfig, copter: &CopterConfig) -> Self {
        Self {
            capacity: Energy::floor_wh(c.battery_wh),
            initial: Energy::floor_wh(c.battery_initial_wh),
            reserve: Energy::ceil_wh(c.reserve_wh),
            recharge: Energy::floor_wh(c.recharge_wh_per_sol),
            takeoff_wh: c.takeoff_wh,
            flight_w: c.flight_w,
            max_flight_s: c.max_flight_s,
            speed_mps: copter.speed_mps,
            hover_s_per_image: copter.hover_s_per_image,
            images: c.images_per_sortie,
            budget_levels: c.budget_levels,
        }
    }

    /// Flight time of a plan: its path at cruise speed plus the hover time of its images
    /// (0 for a plan without images: the copter stays on the ground).
    pub fn duration_s(&self, plan: &CopterPlan) -> f64 {
        let n = plan.observations().len();
        if n == 0 {
            return 0.0;
        }
        plan.flight_length_m / self.speed_mps + self.hover_s_per_image * n as f64
    }

    /// Energy of a sortie of `duration_s` seconds: `takeoff_wh + flight_w T / 3600`,
    /// rounded up to a quantum.
    pub fn sortie_energy(&self, duration_s: f64) -> Energy {
        Energy::ceil_wh(self.takeoff_wh + self.flight_w * duration_s / 3600.0)
    }

    /// Whether a sortie of `energy` may fly on `battery`: the battery holds it plus the
    /// reserve.
    pub fn can_fly(&self, battery: Energy, energy: Energy) -> bool {
        battery.0 >= energy.0.saturating_add(self.reserve.0)
    }

    /// The longest flight `battery` allows, capped at `max_flight_s`; `None` if it leaves no
    /// time beyond the hover of the sortie's images.
    pub fn budget_s(&self, battery: Energy) -> Option<f64> {
        let available = battery.saturating_sub(self.reserve).wh();
        let t = ((available - self.takeoff_wh) * 3600.0 / self.flight_w).min(self.max_flight_s);
        (t > self.hover_s_per_image * self.images as f64 && self.can_fly(battery, self.sortie_energy(t)))
            .then_some(t)
    }

    /// Budget level `k` (1-based) of the when-to-map policy, s.
    pub fn level_s(&self, k: u32) -> f64 {
        self.max_flight_s * k as f64 / self.budget_levels as f64
    }

    /// The charge after the night: `min(capacity, battery + recharge)`.
    pub fn overnight(&self, battery: Energy) -> Energy {
        Energy(battery.0.saturating_add(self.recharge.0).min(self.capacity.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> EnergyModel {
        EnergyModel {
            capacity: Energy::floor_wh(36.0),
            initial: Energy::floor_wh(36.0),
            reserve: Energy::ceil_wh(14.0),
            recharge: Energy::floor_wh(4.5),
            takeoff_wh: 1.5,
            flight_w: 360.0,
            max_flight_s: 170.0,
            speed_mps: 3.0,
            hover_s_per_image: 5.0,
            images: 3,
            budget_levels: 4,
        }
    }

    #[test]
    fn quanta_round_on_the_safe_side() {
        assert_eq!(Energy::floor_wh(36.0), Energy(3600));
        assert_eq!(Energy::floor_wh(0.019), Energy(1));
        assert_eq!(Energy::ceil_wh(0.011), Energy(2));
        assert_eq!(Energy::ceil_wh(18.5), Energy(1850));
        assert_eq!(Energy::floor_wh(-1.0), Energy(0));
        assert_eq!(Energy(1850).wh(), 18.5);
    }

    /// The budget a charge allows costs that charge less the reserve at most, and a full
    /// sortie 18.5 Wh; a charge at the reserve allows no sortie.
    #[test]
    fn budgets_follow_from_the_charge() {
        let m = model();
        assert_eq!(m.sortie_energy(170.0), Energy(1850));
        assert_eq!(m.budget_s(Energy(3600)), Some(170.0));
        // 5 Wh above the reserve: (5 - 1.5) Wh at 360 W = 35 s.
        let t = m.budget_s(Energy(1900)).expect("a sortie fits");
        assert!((t - 35.0).abs() < 1e-9, "{t}");
        assert_eq!(m.sortie_energy(t), Energy(500));
        assert!(m.can_fly(Energy(1900), m.sortie_energy(t)));
        assert!(!m.can_fly(Energy(1899), m.sortie_energy(t)));
        // Below the reserve plus the take-off and the images' hover: nothing.
        assert_eq!(m.budget_s(Energy(1400)), None);
        assert_eq!(m.budget_s(Energy(1500)), None); // 1 Wh: not even the take-off
        assert_eq!(m.budget_s(Energy(1651)), None); // 1.51 Wh: 0.1 s of flight, under 15 s of hover
        assert_eq!(m.overnight(Energy(3500)), Energy(3600));
        assert_eq!(m.overnight(Energy(1000)), Energy(1450));
        assert_eq!(m.level_s(2), 85.0);
    }
}
