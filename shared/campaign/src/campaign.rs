//! The campaign, sol by sol (docs/campaign.md, "A sol").
//!
//! Each sol, in order:
//! 1. **Morning plan.** If the belief changed since the rover's plan was made (or there is
//!    none), the rover plans again from its current cell, on the current belief, with the
//!    cost model continued from the covariance so far ([`plan_rover`]).
//! 2. **Decision.** The policy decides whether the copter flies and with what budget
//!    ([`Campaign::decide`]); a sortie is planned by the rover-copter iteration from the
//!    rover's current cell ([`Campaign::plan_sortie`]), and flies only if the battery holds
//!    its energy plus the reserve.
//! 3. **Sortie.** Its images read the hidden truth and are fused, one measurement each, in
//!    flight order; the battery pays the sortie's energy; the rover plans again on the
//!    fused belief.
//! 4. **Drive.** The rover drives its plan for at most `drive_per_sol_m`; its covariance
//!    grows with the true indices of the cells it enters; its own readings of them are fused
//!    (one measurement) when `rover_readings` is on.
//! 5. **Night.** The battery gains the net recharge, up to its capacity.
//!
//! The campaign ends at the goal or after `max_sols` sols. Every step is a call on
//! [`Campaign`] with the [`CampaignState`], so the onboard processes make the same calls
//! in the same order and get the same bytes.

use serde::{Deserialize, Serialize};
use wtm_belief::{BeliefCell, BeliefError, CameraError, CellReading, Grid, fuse_readings};
use wtm_geometry::Mat6;
use wtm_mission::MissionSetup;
use wtm_planner::copter::{
    CopterError, CopterPlan, CopterPlanner, CopterProblem, FlightConstraints, Observation, PlanStatus,
    predict_belief,
};
use wtm_planner::iteration::{IterationError, IterationRule, IterationStep, NextPlan, landing_keep_out};
use wtm_planner::rover::{RoverError, RoverPlanner, RoverSolution};
use wtm_planner::{CostModel, CostModelError, PathCost};
use wtm_scenario::{CampaignConfig, TruthSampler};

use crate::drive::{DriveError, RoverTrack, morning_positions};
use crate::energy::{Energy, EnergyModel};
use crate::policy::{DpChoice, OracleTable, Policy, SortieOption, WhenToMapDp};
use crate::readings::{Source, image_readings, reading_rng, rover_readings};

/// Why a campaign step failed.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// The scenario has no `[campaign]` table.
    #[error("the scenario has no [campaign] table (config/jezero.toml has one to start from)")]
    NoCampaignTable,
    /// The rover planner refused a plan.
    #[error("sol {sol}: rover planner: {source}")]
    Rover {
        /// The sol.
        sol: u32,
        /// The planner's error.
        source: RoverError,
    },
    /// The copter planner refused a plan.
    #[error("sol {sol}: copter planner: {source}")]
    Copter {
        /// The sol.
        sol: u32,
        /// The planner's error.
        source: CopterError,
    },
    /// The rover-copter iteration refused a sortie.
    #[error("sol {sol}: sortie iteration: {source}")]
    Iteration {
        /// The sol.
        sol: u32,
        /// The iteration's error.
        source: IterationError,
    },
    /// The continued cost model was refused.
    #[error("sol {sol}: cost model: {source}")]
    Cost {
        /// The sol.
        sol: u32,
        /// The model's error.
        source: CostModelError,
    },
    /// A measurement could not be fused.
    #[error("sol {sol}: fusing a {source_kind:?} measurement: {source}")]
    Fusion {
        /// The sol.
        sol: u32,
        /// Who measured.
        source_kind: Source,
        /// The belief's error.
        source: BeliefError,
    },
    /// An image's footprint could not be computed.
    #[error("sol {sol}: camera: {source}")]
    Camera {
        /// The sol.
        sol: u32,
        /// The camera's error.
        source: CameraError,
    },
    /// The rover could not drive its plan.
    #[error("sol {sol}: drive: {source}")]
    Drive {
        /// The sol.
        sol: u32,
        /// The drive's error.
        source: DriveError,
    },
    /// A raster does not have one value per cell.
    #[error("{what} has {got} cells, the grid has {expected}")]
    SizeMismatch {
        /// Which raster.
        what: &'static str,
        /// Cells of the grid.
        expected: usize,
        /// Cells given.
        got: usize,
    },
    /// The campaign's settings are invalid.
    #[error("{0}")]
    Scenario(wtm_scenario::ScenarioError),
    /// A sol cap of 0.
    #[error("a campaign needs at least one sol (the cap is 0)")]
    NoSols,
}

/// A campaign's fixed settings: `[campaign]`, the energy model and the copter's sites.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSettings {
    /// `[campaign]` as loaded.
    pub config: CampaignConfig,
    /// The energy ledger's model.
    pub energy: EnergyModel,
    /// Sols at most: `campaign.max_sols`, or a lower cap (`--sols`).
    pub max_sols: u32,
    /// Where the first sortie takes off (`copter.start_m`).
    pub first_takeoff: [f64; 3],
    /// The copter's landing site, where every sortie lands and every later one takes off
    /// (`copter.goal_m`).
    pub home: [f64; 3],
}

impl CampaignSettings {
    /// The settings of a mission's scenario; `sols` caps `campaign.max_sols` and `images`
    /// replaces `campaign.images_per_sortie` (`--images`).
    pub fn new(
        setup: &MissionSetup,
        sols: Option<u32>,
        images: Option<usize>,
    ) -> Result<Self, CampaignError> {
        let Some(mut config) = setup.scenario.campaign.clone() else {
            return Err(CampaignError::NoCampaignTable);
        };
        if let Some(n) = images {
            config.images_per_sortie = n;
            config.validate(&setup.scenario).map_err(CampaignError::Scenario)?;
        }
        let max_sols = sols.map_or(config.max_sols, |s| s.min(config.max_sols));
        if max_sols == 0 {
            return Err(CampaignError::NoSols);
        }
        let energy = EnergyModel::new(&config, &setup.scenario.copter);
        Ok(Self {
            config,
            energy,
            max_sols,
            first_takeoff: setup.scenario.copter.start_m,
            home: setup.scenario.copter.goal_m,
        })
    }
}

/// What a sortie did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SortieRecord {
    /// The flight budget it was planned with, s.
    pub budget_s: f64,
    /// Its flight time, s (path at cruise speed plus hover).
    pub duration_s: f64,
    /// Its energy, Wh.
    pub energy_wh: f64,
    /// The predicted decrease of the rest of the path's `J` (the plan's value).
    pub value: f64,
    /// The images, in flight order.
    pub observations: Vec<Observation>,
    /// Take-off, images, landing, metres.
    pub flight_path: Vec<[f64; 3]>,
    /// Length of the flight path, metres.
    pub flight_length_m: f64,
}

/// One sol of a campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolRecord {
    /// The sol, from 1.
    pub sol: u32,
    /// The rover's cell on the morning.
    pub start_cell: u32,
    /// The rover's cell at the end of the sol's drive.
    pub rover_cell: u32,
    /// Metres driven this sol.
    pub driven_m: f64,
    /// Cells entered this sol (the last that many of the driven path's cells).
    pub cells_entered: u32,
    /// Charge on the morning, Wh.
    pub battery_wh: f64,
    /// Charge the next morning (after the sortie and the night's recharge), Wh.
    pub battery_end_wh: f64,
    /// Whether the copter flew.
    pub flew: bool,
    /// The sortie, when it flew.
    pub sortie: Option<SortieRecord>,
    /// The when-to-map policy's best total `R` from this sol (its programme's value).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schedule_value: Option<f64>,
    /// Rover plans made this sol (0 when the belief did not change).
    pub rover_plans: u32,
    /// `J` of the rest of the path the rover drives this sol, from its morning cell, with
    /// the covariance so far: the p-quantile of the traverse's final `Omega` as planned.
    pub j_planned: f64,
    /// `tr(W P)` at the end of the sol's drive: the realized cost so far.
    pub omega_true_so_far: f64,
}

/// Everything a campaign carries from one step to the next (the belief aside).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignState {
    /// The policy.
    pub policy: Policy,
    /// The truth draw (0: the scenario's own hidden truth); names the readings' streams.
    pub draw: u64,
    /// The current sol, from 1.
    pub sol: u32,
    /// The rover: cells driven and covariance.
    pub track: RoverTrack,
    /// The charge.
    pub battery: Energy,
    /// Whether the copter has flown (later sorties take off at its landing site).
    pub flown: bool,
    /// The rover's plan from its current cell to the goal.
    pub plan: Vec<u32>,
    /// The belief version the plan was made on.
    pub plan_version: u64,
    /// Measurements fused so far: the belief's version.
    pub belief_version: u64,
    /// `J` of the first plan, on the prior, from the start (`None` until it is made).
    pub j_initial: Option<f64>,
    /// Sorties flown.
    pub flights: u32,
    /// Energy of every sortie, Wh.
    pub energy_wh: f64,
    /// The sols done.
    pub records: Vec<SolRecord>,
    /// Whether the campaign is over (goal reached or sols exhausted).
    pub done: bool,
}

impl CampaignState {
    /// The state before sol 1.
    pub fn new(setup: &MissionSetup, settings: &CampaignSettings, policy: Policy, draw: u64) -> Self {
        let cap = setup.capacities.max_path_cells;
        Self {
            policy,
            draw,
            sol: 1,
            track: RoverTrack::new(setup.rover_start, setup.cost.p0(), cap),
            battery: settings.energy.initial,
            flown: false,
            plan: Vec::with_capacity(cap),
            plan_version: 0,
            belief_version: 0,
            j_initial: None,
            flights: 0,
            energy_wh: 0.0,
            records: Vec::with_capacity(settings.max_sols as usize),
            done: false,
        }
    }

    /// Whether the rover is at its goal.
    pub fn at_goal(&self, setup: &MissionSetup) -> bool {
        self.track.cell() == setup.rover_goal
    }

    /// Whether the rover must plan again: no plan yet, or the belief changed since.
    pub fn needs_plan(&self) -> bool {
        self.plan.is_empty() || self.plan_version != self.belief_version
    }
}

/// A planned sortie, ready to fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SortiePlan {
    /// The copter plan (images in flight order).
    pub plan: CopterPlan,
    /// The budget it was planned with, s.
    pub budget_s: f64,
    /// Its flight time, s.
    pub duration_s: f64,
    /// Its energy.
    pub energy: Energy,
}

impl SortiePlan {
    /// The sortie's record, as flown.
    pub fn record(&self) -> SortieRecord {
        SortieRecord {
            budget_s: self.budget_s,
            duration_s: self.duration_s,
            energy_wh: self.energy.wh(),
            value: self.plan.value,
            observations: self.plan.observations().to_vec(),
            flight_path: self.plan.flight_path().to_vec(),
            flight_length_m: self.plan.flight_length_m,
        }
    }
}

/// The policy's decision for a sol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The sortie to fly, if any.
    pub sortie: Option<SortiePlan>,
    /// The when-to-map programme's choice, for that policy.
    pub dp: Option<DpChoice>,
}

/// The cost model of a plan from the rover's current cell: the scenario's, continued from
/// the covariance so far in the original start's frame.
pub fn continued_model(
    setup: &MissionSetup,
    track: &RoverTrack,
    sol: u32,
) -> Result<CostModel, CampaignError> {
    setup
        .cost
        .continued_from(track.offset_m(setup.grid()), track.covariance())
        .map_err(|source| CampaignError::Cost { sol, source })
}

/// The rover's position in metres for the copter's safety distance: the scenario's start
/// point until it moves, then its cell's centre.
pub fn rover_position_m(setup: &MissionSetup, track: &RoverTrack) -> [f64; 2] {
    if track.driven.len() == 1 {
        setup.scenario.rover.start_m
    } else {
        let (x, y) = setup.grid().centre_of(track.cell());
        [x, y]
    }
}

/// The rover mask of the whole campaign: the orbital passability with the disk of the
/// safety distance around the copter's landing site (where it rests between sorties)
/// keep-out, as for a single plan.
pub fn campaign_mask(setup: &MissionSetup) -> Result<Vec<u8>, IterationError> {
    let mut mask = vec![0u8; setup.grid().cells()];
    landing_keep_out(setup.grid(), &setup.site.passable, &setup.constraints, &mut mask)?;
    Ok(mask)
}

/// The rover plan from the rover's cell to the goal on `belief` (step 1): the call the
/// rover-nav process makes.
pub fn plan_rover<'p>(
    planner: &'p mut RoverPlanner,
    setup: &MissionSetup,
    mask: &[u8],
    belief: &[BeliefCell],
    track: &RoverTrack,
    sol: u32,
) -> Result<RoverSolution<'p>, CampaignError> {
    let model = continued_model(setup, track, sol)?;
    planner
        .plan(&model, belief, mask, track.cell(), setup.rover_goal, setup.settings.objective)
        .map_err(|source| CampaignError::Rover { sol, source })
}

/// `J` (and the rest of the cost) of the rover's plan from its cell, on `belief`.
pub fn plan_cost(
    setup: &MissionSetup,
    state: &CampaignState,
    belief: &[BeliefCell],
) -> Result<PathCost, CampaignError> {
    let model = continued_model(setup, &state.track, state.sol)?;
    model.evaluate_path(setup.grid(), belief, &state.plan).map_err(|position| CampaignError::Drive {
        sol: state.sol,
        source: DriveError::NotConnected { position },
    })
}

/// The planners and buffers of campaigns on one grid, allocated once and reused by every
/// campaign (a Monte Carlo runs many on the same site).
pub struct Campaign {
    grid: Grid,
    mask: Vec<u8>,
    rover: RoverPlanner,
    copter: CopterPlanner,
    predicted: Vec<BeliefCell>,
    path: Vec<u32>,
    /// Sorties planned for the state and belief at hand, by budget (the bits of its f64):
    /// policies that share a sol ask for the same sortie once. Cleared whenever the state
    /// or the belief may have changed.
    sorties: Vec<(u64, Option<SortiePlan>)>,
    dp: WhenToMapDp,
    oracle: OracleTable,
    positions: Vec<usize>,
    readings: Vec<CellReading>,
}

impl Campaign {
    /// Allocates the planners for `setup`'s grid and the DP's table for `settings`.
    pub fn new(setup: &MissionSetup, settings: &CampaignSettings) -> Result<Self, CampaignError> {
        let grid = *setup.grid();
        let sol = 0;
        let mask = campaign_mask(setup).map_err(|source| CampaignError::Iteration { sol, source })?;
        let copter = CopterPlanner::new(grid, setup.capacities.copter)
            .map_err(|source| CampaignError::Copter { sol, source })?;
        let levels = settings.energy.budget_levels as usize;
        Ok(Self {
            grid,
            mask,
            rover: RoverPlanner::new(grid, setup.capacities.max_path_cells),
            copter,
            predicted: vec![BeliefCell::default(); grid.cells()],
            path: Vec::with_capacity(setup.capacities.max_path_cells),
            sorties: Vec::with_capacity(2 * settings.energy.budget_levels as usize + 2),
            dp: WhenToMapDp::new(settings.energy.capacity),
            oracle: OracleTable::new(settings.max_sols as usize, levels),
            positions: Vec::with_capacity(settings.max_sols as usize),
            readings: Vec::with_capacity(grid.cells().min(1 << 20)),
        })
    }

    /// The campaign's rover mask.
    pub fn mask(&self) -> &[u8] {
        &self.mask
    }

    /// Forgets the sorties planned so far: they hold for one state on one belief only. A
    /// [`Campaign::sol`] does this itself after its morning plan; a caller that decides for
    /// states of its own ([`Campaign::decide`] on a state it received) does it first.
    pub fn forget_sorties(&mut self) {
        self.sorties.clear();
    }

    /// The when-to-map options of the last [`fill_oracle`](Self::fill_oracle).
    pub fn oracle(&self) -> &OracleTable {
        &self.oracle
    }

    /// Step 1: plans again if the belief changed; returns whether it did.
    pub fn morning_plan(
        &mut self,
        setup: &MissionSetup,
        state: &mut CampaignState,
        belief: &[BeliefCell],
    ) -> Result<bool, CampaignError> {
        if !state.needs_plan() {
            return Ok(false);
        }
        let sol = plan_rover(&mut self.rover, setup, &self.mask, belief, &state.track, state.sol)?;
        adopt_plan(state, sol.path, sol.cost.j);
        Ok(true)
    }

    /// The flight constraints of a sortie with budget `budget_s` from the rover's cell.
    fn constraints(
        setup: &MissionSetup,
        settings: &CampaignSettings,
        flown: bool,
        budget_s: f64,
        rover_m: [f64; 2],
    ) -> FlightConstraints {
        FlightConstraints {
            max_images: settings.config.images_per_sortie,
            flight_budget_s: budget_s,
            start: if flown { settings.home } else { settings.first_takeoff },
            goal: settings.home,
            rover_start: rover_m,
            ..setup.constraints.clone()
        }
    }

    /// Step 2, the sortie: the rover-copter iteration from the rover's cell with a flight
    /// budget of `budget_s`; `None` when no sortie fits (too short a budget, no image worth
    /// taking, or more energy than the battery holds above the reserve).
    pub fn plan_sortie(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &CampaignState,
        belief: &[BeliefCell],
        budget_s: f64,
    ) -> Result<Option<SortiePlan>, CampaignError> {
        if let Some((_, s)) = self.sorties.iter().find(|(b, _)| *b == budget_s.to_bits()) {
            return Ok(*s);
        }
        let s = self.iterate_sortie(setup, settings, state, belief, budget_s)?;
        self.sorties.push((budget_s.to_bits(), s));
        Ok(s)
    }

    /// [`plan_sortie`](Self::plan_sortie) without the cache.
    fn iterate_sortie(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &CampaignState,
        belief: &[BeliefCell],
        budget_s: f64,
    ) -> Result<Option<SortiePlan>, CampaignError> {
        let sol = state.sol;
        let model = continued_model(setup, &state.track, sol)?;
        let constraints =
            Self::constraints(setup, settings, state.flown, budget_s, rover_position_m(setup, &state.track));
        // The paper's Algorithm 2 from the rover's current plan (made on this belief): a
        // copter plan for the path, the predicted belief, the rover path on it, until the
        // copter plan stops changing or the cap (`IterationRule`); the calls of `Mission::run` after its first
        // rover plan, in its order.
        self.path.clear();
        self.path.extend_from_slice(&state.plan);
        let mut rule = IterationRule::new(setup.settings.iteration_cap);
        while rule.next_step() == NextPlan::Plan {
            let problem = CopterProblem {
                grid: setup.grid(),
                belief,
                texture: Some(&setup.site.texture),
                rover_path: &self.path,
                cost: &model,
                camera: &setup.camera,
                constraints: &constraints,
                lattice: &setup.lattice,
                options: setup.options,
            };
            let plan = match self.copter.plan(&problem, setup.settings.solver, setup.settings.seed) {
                Ok(p) => *p,
                Err(CopterError::BudgetTooShort { .. }) => return Ok(None),
                Err(source) => return Err(CampaignError::Copter { sol, source }),
            };
            if rule.record(plan) == IterationStep::Converged {
                break;
            }
            predict_belief(
                belief,
                Some(&setup.site.texture),
                setup.grid(),
                &setup.camera,
                plan.observations(),
                &mut self.predicted,
            )
            .map_err(|source| CampaignError::Copter { sol, source })?;
            let next = self
                .rover
                .plan(
                    &model,
                    &self.predicted,
                    &self.mask,
                    state.track.cell(),
                    setup.rover_goal,
                    setup.settings.objective,
                )
                .map_err(|source| CampaignError::Rover { sol, source })?;
            self.path.clear();
            self.path.extend_from_slice(next.path);
        }
        let Some(&plan) = rule.last() else { return Ok(None) };
        if plan.status != PlanStatus::Planned || plan.observations().is_empty() {
            return Ok(None);
        }
        let duration_s = settings.energy.duration_s(&plan);
        let energy = settings.energy.sortie_energy(duration_s);
        if !settings.energy.can_fly(state.battery, energy) {
            return Ok(None);
        }
        Ok(Some(SortiePlan { plan, budget_s, duration_s, energy }))
    }

    /// Step 2, the decision: the policy's sortie for today, planned.
    pub fn decide(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &CampaignState,
        belief: &[BeliefCell],
    ) -> Result<Decision, CampaignError> {
        let energy = &settings.energy;
        let afford = energy.budget_s(state.battery);
        let none = Decision { sortie: None, dp: None };
        match state.policy {
            Policy::Never => Ok(none),
            Policy::OneShot if state.sol != 1 || state.flown => Ok(none),
            Policy::OneShot | Policy::Greedy => {
                let Some(budget) = afford else { return Ok(none) };
                Ok(Decision { sortie: self.plan_sortie(setup, settings, state, belief, budget)?, dp: None })
            }
            Policy::WhenToMap => {
                if afford.is_none() {
                    return Ok(none);
                }
                self.fill_oracle(setup, settings, state, belief)?;
                let choice = self.dp.solve(&self.oracle, energy, state.battery, state.flown);
                let Some(level) = choice.level else {
                    return Ok(Decision { sortie: None, dp: Some(choice) });
                };
                let budget = energy.level_s(level as u32 + 1);
                let mut sortie = self.plan_sortie(setup, settings, state, belief, budget)?;
                // Today's iteration may move the images (its rover path is planned anew);
                // if that sortie no longer fits the battery, fly the longest one it allows.
                if sortie.is_none()
                    && let Some(b) = afford.filter(|&b| b < budget)
                {
                    sortie = self.plan_sortie(setup, settings, state, belief, b)?;
                }
                Ok(Decision { sortie, dp: Some(choice) })
            }
        }
    }

    /// The when-to-map options: one copter plan per remaining sol, take-off site and budget
    /// level, on the rest of today's plan from that sol's predicted morning position.
    pub fn fill_oracle(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &CampaignState,
        belief: &[BeliefCell],
    ) -> Result<(), CampaignError> {
        let grid = self.grid;
        let left = settings.max_sols.saturating_sub(state.sol) as usize + 1;
        morning_positions(&grid, &state.plan, settings.config.drive_per_sol_m, left, &mut self.positions);
        self.oracle.reset(self.positions.len());
        let levels = settings.energy.budget_levels;
        let (ox, oy) = grid.centre_of(state.track.origin);
        let p_now = state.track.covariance();
        let mut weight = 1.0;
        for (s, &pos) in self.positions.iter().enumerate() {
            if s > 0 {
                weight *= settings.config.later_sortie_weight;
            }
            let rest = &state.plan[pos..];
            // The rover's predicted position that morning. The covariance it will have
            // then does not change a sortie's variance reduction, only the cost's constant
            // term, so today's stands in for it.
            let (x, y) = grid.centre_of(rest[0]);
            let model = setup
                .cost
                .continued_from((x - ox, y - oy), p_now)
                .map_err(|source| CampaignError::Cost { sol: state.sol, source })?;
            let rover_m = if pos == 0 { rover_position_m(setup, &state.track) } else { [x, y] };
            for flown in [false, true] {
                if state.flown && !flown {
                    continue;
                }
                for k in 0..levels {
                    let c =
                        Self::constraints(setup, settings, flown, settings.energy.level_s(k + 1), rover_m);
                    let problem = CopterProblem {
                        grid: &grid,
                        belief,
                        texture: Some(&setup.site.texture),
                        rover_path: rest,
                        cost: &model,
                        camera: &setup.camera,
                        constraints: &c,
                        lattice: &setup.lattice,
                        options: setup.options,
                    };
                    let option = match self.copter.plan(&problem, setup.settings.solver, setup.settings.seed)
                    {
                        Ok(p) if p.status == PlanStatus::Planned && !p.observations().is_empty() => {
                            Some(SortieOption {
                                reduction: p.variance_reduction * weight,
                                energy: settings.energy.sortie_energy(settings.energy.duration_s(p)),
                            })
                        }
                        Ok(_) | Err(CopterError::BudgetTooShort { .. }) => None,
                        Err(source) => return Err(CampaignError::Copter { sol: state.sol, source }),
                    };
                    self.oracle.set(s, flown, k as usize, option);
                }
            }
        }
        Ok(())
    }

    /// Step 3: flies `sortie`: its images read `truth` and are fused into `belief` in
    /// flight order, one measurement each ([`image_readings_of`]); the battery pays
    /// ([`sortie_flown`]). Returns the sortie's record.
    pub fn fly(
        &mut self,
        setup: &MissionSetup,
        state: &mut CampaignState,
        belief: &mut [BeliefCell],
        truth: &[f32],
        sortie: &SortiePlan,
    ) -> Result<SortieRecord, CampaignError> {
        let record = sortie.record();
        for k in 0..record.observations.len() {
            image_readings_of(setup, state, truth, &record.observations, k, &mut self.readings)?;
            fuse_readings(belief, &self.readings).map_err(|source| CampaignError::Fusion {
                sol: state.sol,
                source_kind: Source::Image,
                source,
            })?;
        }
        sortie_flown(state, &record, sortie.energy);
        Ok(record)
    }

    /// Step 4: drives the plan for at most `drive_per_sol_m` ([`drive_plan`]); fuses the
    /// rover's readings of the cells it entered when they are on ([`rover_readings_of`]).
    /// Returns the metres driven and the cells entered.
    pub fn drive(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &mut CampaignState,
        belief: &mut [BeliefCell],
        truth: &[f32],
    ) -> Result<(f64, usize), CampaignError> {
        let (metres, entered) = drive_plan(setup, settings, state, truth)?;
        if rover_readings_of(setup, settings, state, truth, entered, &mut self.readings) {
            fuse_readings(belief, &self.readings).map_err(|source| CampaignError::Fusion {
                sol: state.sol,
                source_kind: Source::Rover,
                source,
            })?;
            state.belief_version += 1;
        }
        Ok((metres, entered))
    }

    /// One whole sol (steps 1 to 5), recorded at the end of `state.records`. `decided` is a decision made beforehand for this very
    /// state (a Monte Carlo's sol 1, the same for every truth draw), used instead of
    /// deciding again.
    #[allow(clippy::too_many_arguments)]
    pub fn sol(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &mut CampaignState,
        belief: &mut [BeliefCell],
        truth: &[f32],
        decided: Option<&Decision>,
    ) -> Result<(), CampaignError> {
        let cells = self.grid.cells();
        for (what, got) in [("belief", belief.len()), ("truth", truth.len())] {
            if got != cells {
                return Err(CampaignError::SizeMismatch { what, expected: cells, got });
            }
        }
        let start_cell = state.track.cell();
        let battery_wh = state.battery.wh();
        let rover_plans = u32::from(self.morning_plan(setup, state, belief)?);
        self.sorties.clear();
        let decision = match decided {
            Some(d) => *d,
            None => self.decide(setup, settings, state, belief)?,
        };
        self.finish_sol(
            setup,
            settings,
            state,
            belief,
            truth,
            &decision,
            (start_cell, battery_wh, rover_plans),
        )
    }

    /// Steps 3 to 5 of a sol whose morning plan is made and whose decision is `decision`;
    /// `morning` is the rover's cell and charge on the morning and the plans made so far.
    #[allow(clippy::too_many_arguments)]
    fn finish_sol(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &mut CampaignState,
        belief: &mut [BeliefCell],
        truth: &[f32],
        decision: &Decision,
        morning: (u32, f64, u32),
    ) -> Result<(), CampaignError> {
        let (start_cell, battery_wh, mut rover_plans) = morning;
        let sortie = match &decision.sortie {
            Some(s) => {
                let record = self.fly(setup, state, belief, truth, s)?;
                rover_plans += u32::from(self.morning_plan(setup, state, belief)?);
                Some(record)
            }
            None => None,
        };
        let j_planned = plan_cost(setup, state, belief)?.j;
        let (driven_m, entered) = self.drive(setup, settings, state, belief, truth)?;
        let day =
            SolDay { start_cell, battery_wh, rover_plans, schedule_value: decision.dp.map(|c| c.value) };
        end_sol(setup, settings, state, &day, sortie, j_planned, driven_m, entered);
        Ok(())
    }

    /// The first sol's morning plan and decision, which depend on no truth draw: a Monte
    /// Carlo makes them once per policy and hands them to every run ([`Campaign::sol`]).
    pub fn first_decision(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &mut CampaignState,
        prior: &[BeliefCell],
    ) -> Result<Decision, CampaignError> {
        self.morning_plan(setup, state, prior)?;
        self.decide(setup, settings, state, prior)
    }

    /// A whole campaign from `state` (usually [`CampaignState::new`]) on `belief` (the
    /// prior, or the belief so far), calling `each_sol` after every sol.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        state: &mut CampaignState,
        belief: &mut [BeliefCell],
        truth: &[f32],
        mut first: Option<&Decision>,
        mut each_sol: impl FnMut(&SolRecord, &CampaignState),
    ) -> Result<(), CampaignError> {
        while !state.done {
            self.sol(setup, settings, state, belief, truth, first.take())?;
            if let Some(r) = state.records.last() {
                each_sol(r, state);
            }
        }
        Ok(())
    }
}

impl Campaign {
    /// Several policies' campaigns on one truth draw, run together sol by sol: as long as
    /// two of them have decided alike they are in the same state on the same belief, so
    /// each step (the morning plan, a sortie asked for with the same budget, the flight, the
    /// drive) is computed once for all of them. Every call is the one the policy's own run
    /// makes, on the same inputs, so the states are those of [`Campaign::run`], bit for bit.
    ///
    /// `starts` are the policies' states after their first morning with their sol-1
    /// decisions ([`Campaign::first_decision`]), the truth draw already set in each state.
    pub fn run_shared(
        &mut self,
        setup: &MissionSetup,
        settings: &CampaignSettings,
        starts: &[(CampaignState, Decision)],
        prior: &[BeliefCell],
        truth: &[f32],
    ) -> Result<Vec<CampaignState>, CampaignError> {
        let mut states: Vec<CampaignState> = starts.iter().map(|(s, _)| s.clone()).collect();
        // Groups of policies in one state: (members, their shared belief).
        let mut groups: Vec<(Vec<usize>, Vec<BeliefCell>)> = Vec::new();
        for i in 0..states.len() {
            match groups.iter_mut().find(|(m, _)| same_course(&states[m[0]], &states[i])) {
                Some((m, _)) => m.push(i),
                None => groups.push((vec![i], prior.to_vec())),
            }
        }
        let mut first = true;
        while !groups.is_empty() {
            let mut next = Vec::with_capacity(groups.len() + 2);
            for (members, mut belief) in groups {
                let lead = members[0];
                let start_cell = states[lead].track.cell();
                let battery_wh = states[lead].battery.wh();
                let plans = u32::from(self.morning_plan(setup, &mut states[lead], &belief)?);
                let shared = states[lead].clone();
                self.sorties.clear();
                let mut decided: Vec<(usize, Decision)> = Vec::with_capacity(members.len());
                for &m in &members {
                    if m != lead {
                        copy_course(&shared, &mut states[m]);
                    }
                    let d =
                        if first { starts[m].1 } else { self.decide(setup, settings, &states[m], &belief)? };
                    decided.push((m, d));
                }
                // Split by the sortie flown; the last part takes the group's belief.
                let mut parts: Vec<Vec<(usize, Decision)>> = Vec::new();
                for (m, d) in decided {
                    match parts.iter_mut().find(|p| p[0].1.sortie == d.sortie) {
                        Some(p) => p.push((m, d)),
                        None => parts.push(vec![(m, d)]),
                    }
                }
                let n_parts = parts.len();
                for (k, part) in parts.into_iter().enumerate() {
                    let mut b = if k + 1 == n_parts { std::mem::take(&mut belief) } else { belief.clone() };
                    let (lead, d) = part[0];
                    let morning = (start_cell, battery_wh, plans);
                    self.finish_sol(setup, settings, &mut states[lead], &mut b, truth, &d, morning)?;
                    let done = states[lead].clone();
                    for &(m, d) in &part[1..] {
                        copy_course(&done, &mut states[m]);
                        // Its own programme's value, not the lead's.
                        if let Some(r) = states[m].records.last_mut() {
                            r.schedule_value = d.dp.map(|c| c.value);
                        }
                    }
                    if !states[lead].done {
                        next.push((part.into_iter().map(|(m, _)| m).collect(), b));
                    }
                }
            }
            groups = next;
            first = false;
        }
        Ok(states)
    }
}

/// Whether two states are on the same course: everything equal but the policy and the
/// programme values in the records.
fn same_course(a: &CampaignState, b: &CampaignState) -> bool {
    let strip = |s: &CampaignState| {
        let mut s = s.clone();
        s.policy = Policy::Never;
        s.records.iter_mut().for_each(|r| r.schedule_value = None);
        s
    };
    strip(a) == strip(b)
}

/// Copies `from`'s course into `to`, keeping `to`'s policy and the programme values of
/// its records.
fn copy_course(from: &CampaignState, to: &mut CampaignState) {
    let policy = to.policy;
    let own: Vec<Option<f64>> = to.records.iter().map(|r| r.schedule_value).collect();
    to.clone_from(from);
    to.policy = policy;
    for (r, v) in to.records.iter_mut().zip(own) {
        r.schedule_value = v;
    }
}

/// What a sol's record takes from its morning and its decision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolDay {
    /// The rover's cell on the morning.
    pub start_cell: u32,
    /// The charge on the morning, Wh.
    pub battery_wh: f64,
    /// Rover plans made so far this sol.
    pub rover_plans: u32,
    /// The when-to-map programme's value, for that policy.
    pub schedule_value: Option<f64>,
}

/// Makes `path` (from the rover's cell, on the current belief, of cost `j`) the rover's plan
/// (step 1's bookkeeping); on the morning of sol 1 its `J` is the campaign's `j_initial`.
pub fn adopt_plan(state: &mut CampaignState, path: &[u32], j: f64) {
    state.plan.clear();
    state.plan.extend_from_slice(path);
    state.plan_version = state.belief_version;
    if state.sol == 1
        && state.records.is_empty()
        && state.track.driven.len() == 1
        && state.j_initial.is_none()
    {
        state.j_initial = Some(j);
    }
}

/// Step 3: the readings of image `k` of a sortie's `observations` into `out`, from its own
/// noise stream.
pub fn image_readings_of(
    setup: &MissionSetup,
    state: &CampaignState,
    truth: &[f32],
    observations: &[Observation],
    k: usize,
    out: &mut Vec<CellReading>,
) -> Result<(), CampaignError> {
    let sol = state.sol;
    let Some(o) = observations.get(k) else {
        out.clear();
        return Ok(());
    };
    let mut rng = reading_rng(setup.scenario.site.seed, state.draw, sol, Source::Image, k as u32);
    image_readings(setup.grid(), &setup.camera, &setup.site.texture, truth, o, &mut rng, out)
        .map_err(|source| CampaignError::Camera { sol, source })
}

/// Step 3's bookkeeping once every image of the sortie is fused: the belief's version, the
/// battery, the flights.
pub fn sortie_flown(state: &mut CampaignState, record: &SortieRecord, energy: Energy) {
    state.belief_version += record.observations.len() as u64;
    state.battery = state.battery.saturating_sub(energy);
    state.flown = true;
    state.flights += 1;
    state.energy_wh += energy.wh();
}

/// Step 4: drives the plan for at most `drive_per_sol_m`, the covariance growing with the
/// truth; returns the metres driven and the cells entered (the plan loses them).
pub fn drive_plan(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    state: &mut CampaignState,
    truth: &[f32],
) -> Result<(f64, usize), CampaignError> {
    let before = state.track.driven_m;
    let entered = state
        .track
        .drive(setup.grid(), &state.plan, settings.config.drive_per_sol_m, truth, setup.cost.sigma_unit())
        .map_err(|source| CampaignError::Drive { sol: state.sol, source })?;
    state.plan.drain(..entered);
    Ok((state.track.driven_m - before, entered))
}

/// Whether the sol's drive of `entered` cells makes a measurement of the rover's own
/// readings: they are on and it moved.
pub fn has_rover_readings(settings: &CampaignSettings, state: &CampaignState, entered: usize) -> bool {
    settings.config.rover_readings && entered > 0 && entered < state.track.driven.len()
}

/// Step 4: the rover's readings of the `entered` cells it just drove into `out`; false
/// (and `out` empty) when its readings are off or it did not move. Once they are fused the
/// belief's version is one more.
pub fn rover_readings_of(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    state: &CampaignState,
    truth: &[f32],
    entered: usize,
    out: &mut Vec<CellReading>,
) -> bool {
    out.clear();
    if !has_rover_readings(settings, state, entered) {
        return false;
    }
    let driven = &state.track.driven;
    let mut rng = reading_rng(setup.scenario.site.seed, state.draw, state.sol, Source::Rover, 0);
    rover_readings(
        &driven[driven.len() - entered..],
        truth,
        settings.config.rover_noise_var as f32,
        &mut rng,
        out,
    );
    true
}

/// Step 5, and the sol's record: the night's recharge; the campaign ends at the goal or
/// after the last sol.
#[allow(clippy::too_many_arguments)]
pub fn end_sol(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    state: &mut CampaignState,
    day: &SolDay,
    sortie: Option<SortieRecord>,
    j_planned: f64,
    driven_m: f64,
    entered: usize,
) {
    state.battery = settings.energy.overnight(state.battery);
    state.done = state.at_goal(setup) || state.sol >= settings.max_sols;
    state.records.push(SolRecord {
        sol: state.sol,
        start_cell: day.start_cell,
        rover_cell: state.track.cell(),
        driven_m,
        cells_entered: entered as u32,
        battery_wh: day.battery_wh,
        battery_end_wh: state.battery.wh(),
        flew: sortie.is_some(),
        sortie,
        schedule_value: day.schedule_value,
        rover_plans: day.rover_plans,
        j_planned,
        omega_true_so_far: state.track.omega(setup.cost.weight()),
    });
    state.sol += 1;
}

/// Truth draw `draw` of the setup's site into `out`: draw 0 is the site's own hidden truth
/// (also one read from `truth_npy`); the others come from the model's truth sampler (made on
/// first use and kept in `sampler`), as the calibration draws them.
pub fn truth_for(
    setup: &MissionSetup,
    sampler: &mut Option<TruthSampler>,
    draw: u64,
    out: &mut [f32],
) -> Result<(), CampaignError> {
    let cells = setup.grid().cells();
    if out.len() != cells {
        return Err(CampaignError::SizeMismatch { what: "truth", expected: cells, got: out.len() });
    }
    if draw == 0 {
        out.copy_from_slice(&setup.site.truth);
        return Ok(());
    }
    if sampler.is_none() {
        *sampler = Some(
            TruthSampler::new(setup.grid(), setup.scenario.truth_correlation_m(), setup.scenario.site.seed)
                .map_err(CampaignError::Scenario)?,
        );
    }
    if let Some(s) = sampler.as_mut() {
        s.draw(setup.site.prior.cells(), draw, out);
    }
    Ok(())
}

/// The pose covariance after driving `path` (start first) on the true indices `truth`
/// from `p0`, summed move by move from the definition: the check of the campaign's own
/// accumulation.
pub fn covariance_along(
    grid: &Grid,
    path: &[u32],
    truth: &[f32],
    sigma_unit: &Mat6,
    p0: &Mat6,
) -> Option<Mat6> {
    let origin = *path.first()?;
    let mut p = *p0;
    for w in path.windows(2) {
        crate::drive::add_move(
            &mut p,
            grid,
            origin,
            w[0],
            w[1],
            *truth.get(w[1] as usize)? as f64,
            sigma_unit,
        )?;
    }
    Some(p)
}
