//! When to fly (docs/model.md, "Policies"): the four policies and the when-to-map
//! policy's dynamic programme over (sol, battery).
//!
//! The when-to-map policy plans the sorties of every remaining sol at once. A table of
//! options (the [`OracleTable`]) gives, for each sol `s` from today, each take-off site (the
//! first sortie takes off at the copter's start, every later one at its landing site) and
//! each sortie budget `T_k`, what the one-sortie planner can buy: the reduction `R` of the
//! planning variance of the path still to drive on the morning of sol `s`, and the
//! sortie's energy. [`WhenToMapDp`] then maximises the total `R` over fly/skip schedules
//! that never spend below the reserve:
//!
//! `V(s, b, f) = max( V(s + 1, b', f),  max_k R(s, f, k) + V(s + 1, b'_k, 1) )`
//!
//! with `b' = min(cap, b + recharge)`, `b'_k = min(cap, b - E(s, f, k) + recharge)`, only
//! the `k` with `b >= E + reserve`, and `V = 0` after the last sol. The charge is a whole
//! number of 10 mWh quanta ([`crate::energy`]), so the table is exact over every charge.
//! Today's best action is flown; tomorrow the table is built again on the belief the
//! sortie made (receding horizon).
//!
//! Maximising the total `R` is maximising the decrease of `J` of the rest of today's path,
//! `z_p (sqrt V - sqrt(V - R))`, which is increasing in `R`. What it approximates: the
//! sorties' reductions add (two sorties that image the same cells are both counted); each
//! future sortie is valued on today's belief and today's path (the rover's morning positions
//! predicted by driving today's plan); the values are the predictive ones (the most likely
//! readings); and `V_plan` stands for the exact `V`.

use serde::{Deserialize, Serialize};

use crate::energy::{Energy, EnergyModel};

/// When the copter flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    /// Never.
    Never,
    /// One sortie on sol 1 with all the energy it allows (the paper's single planning shot).
    OneShot,
    /// Every sol the battery allows a sortie, with the longest budget the charge allows.
    Greedy,
    /// The sorties of the remaining sols planned together over the battery ([`WhenToMapDp`]).
    WhenToMap,
}

impl Policy {
    /// Every policy, in the order reports list them.
    pub const ALL: [Policy; 4] = [Policy::Never, Policy::OneShot, Policy::Greedy, Policy::WhenToMap];

    /// The policy's name, as the command line and the JSON spell it.
    pub fn name(self) -> &'static str {
        match self {
            Policy::Never => "never",
            Policy::OneShot => "one-shot",
            Policy::Greedy => "greedy",
            Policy::WhenToMap => "when-to-map",
        }
    }

    /// The policy called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// One option of the [`OracleTable`]: what a sortie buys and what it costs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SortieOption {
    /// `R`, the reduction of the planning variance of the path still to drive that
    /// morning, under the predictive update, times the sol's weight.
    pub reduction: f64,
    /// The sortie's energy.
    pub energy: Energy,
}

/// The when-to-map policy's options: per sol from today, take-off site and budget level.
#[derive(Debug, Clone, PartialEq)]
pub struct OracleTable {
    sols: usize,
    levels: usize,
    options: Vec<Option<SortieOption>>,
}

impl OracleTable {
    /// An empty table with room for `max_sols` sols of `levels` budget levels.
    pub fn new(max_sols: usize, levels: usize) -> Self {
        Self { sols: 0, levels, options: Vec::with_capacity(max_sols * 2 * levels) }
    }

    /// Clears the table to `sols` sols without options (no allocation within the capacity).
    pub fn reset(&mut self, sols: usize) {
        self.sols = sols;
        self.options.clear();
        self.options.resize(sols * 2 * self.levels, None);
    }

    /// Sols in the table.
    pub fn sols(&self) -> usize {
        self.sols
    }

    /// Budget levels per sol and site.
    pub fn levels(&self) -> usize {
        self.levels
    }

    fn slot(&self, sol: usize, flown: bool, level: usize) -> usize {
        (sol * 2 + flown as usize) * self.levels + level
    }

    /// Sets the option of sol `sol` (0 = today), take-off site `flown` (false: the copter's
    /// start, true: its landing site) and `level` (0-based); `None` for no feasible sortie.
    pub fn set(&mut self, sol: usize, flown: bool, level: usize, option: Option<SortieOption>) {
        let i = self.slot(sol, flown, level);
        if let Some(o) = self.options.get_mut(i) {
            *o = option;
        }
    }

    /// The option at (`sol`, `flown`, `level`).
    pub fn get(&self, sol: usize, flown: bool, level: usize) -> Option<SortieOption> {
        self.options.get(self.slot(sol, flown, level)).copied().flatten()
    }
}

/// Today's choice of the when-to-map policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DpChoice {
    /// The budget level to fly today (0-based), or `None` to stay on the ground.
    pub level: Option<usize>,
    /// The total `R` of the best schedule from today.
    pub value: f64,
}

/// Values within this relative margin are ties; a tie goes to flying now, with the lower
/// budget, so the choice is deterministic.
const TIE: f64 = 1e-12;

/// The when-to-map dynamic programme over (sol, charge, whether the copter has flown): see
/// the module docs. Its table is allocated once for the campaign's sols and capacity.
#[derive(Debug, Clone)]
pub struct WhenToMapDp {
    capacity: Energy,
    /// `V` of the next sol, per (charge, flown).
    next: Vec<f64>,
    /// `V` of the sol being filled.
    cur: Vec<f64>,
}

impl WhenToMapDp {
    /// A programme for charges up to `capacity`.
    pub fn new(capacity: Energy) -> Self {
        let n = 2 * (capacity.0 as usize + 1);
        Self { capacity, next: vec![0.0; n], cur: vec![0.0; n] }
    }

    fn at(v: &[f64], b: Energy, flown: bool) -> f64 {
        v[2 * b.0 as usize + flown as usize]
    }

    /// The best schedule from today, with charge `battery` and `flown` as it is, over the
    /// sols of `oracle`: its value and today's action. Allocates nothing.
    pub fn solve(
        &mut self,
        oracle: &OracleTable,
        energy: &EnergyModel,
        battery: Energy,
        flown: bool,
    ) -> DpChoice {
        let cap = self.capacity.0.min(energy.capacity.0);
        let battery = Energy(battery.0.min(cap));
        self.next.fill(0.0);
        let mut today = DpChoice { level: None, value: 0.0 };
        for s in (0..oracle.sols()).rev() {
            // Today only the actual state matters; later sols need every charge.
            let (lo, hi) = if s == 0 { (battery.0, battery.0) } else { (0, cap) };
            for b in lo..=hi {
                for f in [false, true] {
                    let (value, level) = self.best(oracle, energy, s, Energy(b), f);
                    self.cur[2 * b as usize + f as usize] = value;
                    if s == 0 && f == flown {
                        today = DpChoice { level, value };
                    }
                }
            }
            std::mem::swap(&mut self.next, &mut self.cur);
        }
        today
    }

    /// The best action at (`s`, `b`, `f`) given `V` of sol `s + 1` in `self.next`.
    fn best(
        &self,
        oracle: &OracleTable,
        energy: &EnergyModel,
        s: usize,
        b: Energy,
        f: bool,
    ) -> (f64, Option<usize>) {
        // Flights first, lowest budget first, then the skip: a later action must beat the
        // best so far by more than the tie margin, so ties go to flying now (information
        // sooner) and to the cheaper budget.
        let mut best: Option<(f64, Option<usize>)> = None;
        let better = |v: f64, best: &Option<(f64, Option<usize>)>| match best {
            None => true,
            Some((w, _)) => v > w + TIE * w.abs().max(f64::MIN_POSITIVE),
        };
        for k in 0..oracle.levels() {
            let Some(o) = oracle.get(s, f, k) else { continue };
            if !energy.can_fly(b, o.energy) {
                continue;
            }
            let v = o.reduction + Self::at(&self.next, energy.overnight(Energy(b.0 - o.energy.0)), true);
            if better(v, &best) {
                best = Some((v, Some(k)));
            }
        }
        let skip = Self::at(&self.next, energy.overnight(b), f);
        if better(skip, &best) {
            best = Some((skip, None));
        }
        best.unwrap_or((skip, None))
    }
}
