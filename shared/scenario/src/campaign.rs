//! `[campaign]`: the multi-sol campaign's numbers (docs/campaign.md): how far the rover
//! drives per sol, what it learns of the ground it drives, and the copter's energy.

use serde::{Deserialize, Serialize};

use crate::ScenarioError;
use crate::schema::Scenario;

/// The most sols a campaign may run (`campaign.max_sols`): the when-to-map policy's table
/// has one row per sol.
pub const MAX_CAMPAIGN_SOLS: u32 = 1000;

/// The most sortie budgets the when-to-map policy may choose among
/// (`campaign.budget_levels`): each is one copter plan per remaining sol.
pub const MAX_BUDGET_LEVELS: u32 = 16;

/// `[campaign]`: optional; `wheretomap campaign` needs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignConfig {
    /// Most metres the rover drives along its path per sol before it stops for the night.
    pub drive_per_sol_m: f64,
    /// Variance (dimensionless^2) of the rover's own reading of a driven cell's
    /// localizability index, from its odometry.
    pub rover_noise_var: f64,
    /// Whether the rover's readings of the cells it drove are fused into the belief.
    #[serde(default = "default_true")]
    pub rover_readings: bool,
    /// Images per sortie: the `n` of every sortie's plan.
    pub images_per_sortie: usize,
    /// Battery capacity, Wh.
    pub battery_wh: f64,
    /// Charge on the morning of sol 1, Wh.
    pub battery_initial_wh: f64,
    /// Charge a sortie must leave in the battery, Wh (survival heating, margin).
    pub reserve_wh: f64,
    /// Net charge gained per sol, Wh: solar charging less the night's survival heating.
    pub recharge_wh_per_sol: f64,
    /// Energy of spin-up, take-off and landing beyond the flight power, Wh per sortie.
    pub takeoff_wh: f64,
    /// Mean electrical power in flight, cruise and hover alike, W.
    pub flight_w: f64,
    /// Longest sortie, s (motor and thermal limits), whatever the charge.
    pub max_flight_s: f64,
    /// Sortie budgets the when-to-map policy chooses among: `max_flight_s k / levels` for
    /// `k = 1..=levels`.
    pub budget_levels: u32,
    /// Most sols a campaign runs (it ends earlier at the goal).
    pub max_sols: u32,
    /// The when-to-map policy's weight, per sol of delay, of a later sortie's variance
    /// reduction (dimensionless, in (0, 1]): information sooner leaves the rover more of
    /// its traverse to re-route with it.
    pub later_sortie_weight: f64,
}

fn default_true() -> bool {
    true
}

fn finite_in(key: &str, v: f64, ok: bool, what: &str) -> Result<(), ScenarioError> {
    if !v.is_finite() {
        return Err(ScenarioError::NotFinite { key: key.into(), value: v });
    }
    if !ok {
        return Err(ScenarioError::range(key, v, what));
    }
    Ok(())
}

impl CampaignConfig {
    /// Checks every value and its relations to the copter's constraints; the first problem
    /// found names its key.
    pub fn validate(&self, scenario: &Scenario) -> Result<(), ScenarioError> {
        let c = self;
        let diagonal = scenario.site.resolution_m * std::f64::consts::SQRT_2;
        finite_in(
            "campaign.drive_per_sol_m",
            c.drive_per_sol_m,
            c.drive_per_sol_m >= diagonal,
            &format!("must be at least one diagonal move (site.resolution_m x sqrt 2 = {diagonal} m)"),
        )?;
        let v = c.rover_noise_var;
        finite_in(
            "campaign.rover_noise_var",
            v,
            (v as f32).is_normal() && v > 0.0 && v <= f32::MAX as f64,
            "must be a positive, normal f32 variance",
        )?;
        let cap = scenario.capacities.max_images;
        if c.images_per_sortie == 0 || c.images_per_sortie > cap {
            return Err(ScenarioError::range(
                "campaign.images_per_sortie",
                c.images_per_sortie,
                &format!("must be within [1, capacities.max_images = {cap}]"),
            ));
        }
        finite_in("campaign.battery_wh", c.battery_wh, c.battery_wh > 0.0, "must be > 0")?;
        let b = c.battery_wh;
        finite_in(
            "campaign.battery_initial_wh",
            c.battery_initial_wh,
            (0.0..=b).contains(&c.battery_initial_wh),
            &format!("must be within [0, campaign.battery_wh = {b}]"),
        )?;
        finite_in(
            "campaign.reserve_wh",
            c.reserve_wh,
            (0.0..b).contains(&c.reserve_wh),
            &format!("must be within [0, campaign.battery_wh = {b})"),
        )?;
        finite_in(
            "campaign.recharge_wh_per_sol",
            c.recharge_wh_per_sol,
            c.recharge_wh_per_sol >= 0.0,
            "must be >= 0",
        )?;
        finite_in("campaign.takeoff_wh", c.takeoff_wh, c.takeoff_wh >= 0.0, "must be >= 0")?;
        finite_in("campaign.flight_w", c.flight_w, c.flight_w > 0.0, "must be > 0")?;
        let hover = scenario.copter.hover_s_per_image * c.images_per_sortie as f64;
        finite_in(
            "campaign.max_flight_s",
            c.max_flight_s,
            c.max_flight_s > hover,
            &format!(
                "must exceed the hover time of campaign.images_per_sortie = {} images ({hover} s)",
                c.images_per_sortie
            ),
        )?;
        // The largest numbers must stay exact in the energy ledger's whole 10 mWh quanta.
        for (key, v) in [
            ("campaign.battery_wh", c.battery_wh),
            ("campaign.recharge_wh_per_sol", c.recharge_wh_per_sol),
            ("campaign.takeoff_wh", c.takeoff_wh),
        ] {
            if v > 1e6 {
                return Err(ScenarioError::range(key, v, "must be at most 1e6 Wh"));
            }
        }
        let flight_wh = c.flight_w * c.max_flight_s / 3600.0;
        if flight_wh > 1e6 {
            return Err(ScenarioError::range(
                "campaign.flight_w",
                c.flight_w,
                &format!(
                    "x campaign.max_flight_s = {} s is {flight_wh} Wh, more than 1e6 Wh",
                    c.max_flight_s
                ),
            ));
        }
        if c.budget_levels == 0 || c.budget_levels > MAX_BUDGET_LEVELS {
            return Err(ScenarioError::range(
                "campaign.budget_levels",
                c.budget_levels,
                &format!("must be within [1, {MAX_BUDGET_LEVELS}]"),
            ));
        }
        let w = c.later_sortie_weight;
        finite_in("campaign.later_sortie_weight", w, w > 0.0 && w <= 1.0, "must be within (0, 1]")?;
        if c.max_sols == 0 || c.max_sols > MAX_CAMPAIGN_SOLS {
            return Err(ScenarioError::range(
                "campaign.max_sols",
                c.max_sols,
                &format!("must be within [1, {MAX_CAMPAIGN_SOLS}]"),
            ));
        }
        Ok(())
    }
}
