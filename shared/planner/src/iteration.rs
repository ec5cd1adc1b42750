//! The rover-copter iteration (the paper's Algorithm 2, docs/model.md, "The iteration").
//!
//! 1. Rover path on the prior. 2. Copter plan for that path, on the prior. 3. Predicted
//!    belief from the prior and that plan. 4. Rover path on the predicted belief. Steps 2-4
//!    repeat until the copter plan stops changing, or the iteration cap. The reduction rate
//!    is reported in the calibrated `J` and in the paper's `J_paper`.
//!
//! The same three steps are what the onboard processes run (rover-nav, copter-sched and
//! map-fusion): [`landing_keep_out`], [`RoverPlanner::plan`], [`CopterPlanner::plan`] and
//! [`predict_belief`] are called with the same inputs in the same order, so the process set
//! and `wheretomap plan` give the same bytes.

use std::time::Instant;

use wtm_belief::{BeliefCell, CameraModel, Grid};

use crate::copter::{
    CandidateLattice, CopterCapacities, CopterError, CopterPlan, CopterPlanner, CopterProblem,
    CopterSolverKind, FlightConstraints, SolverOptions, predict_belief,
};
use crate::cost::{CostModel, PathCost};
use crate::rover::{RoverError, RoverObjective, RoverPlanner};

/// Most iterations the trace can hold; [`IterationSettings::iteration_cap`] may not exceed it.
pub const MAX_ITERATIONS: usize = 32;

/// How the iteration runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct IterationSettings {
    /// The rover planner's objective.
    pub objective: RoverObjective,
    /// The copter solver.
    pub solver: CopterSolverKind,
    /// Seed of the randomised copter solvers; the same seed is used in every iteration, so
    /// an unchanged rover path gives an unchanged plan.
    pub seed: u64,
    /// At most this many copter plans (steps 2-4) are made.
    pub iteration_cap: usize,
}

/// Everything the iteration reads. Borrowed, so the prior can live in shared memory.
#[derive(Debug, Clone, Copy)]
pub struct MissionInputs<'a> {
    /// The grid.
    pub grid: &'a Grid,
    /// The belief the iteration starts from (the satellite prior, or a fused belief).
    pub prior: &'a [BeliefCell],
    /// Optional per-cell texture factors of the image noise.
    pub texture: Option<&'a [f32]>,
    /// Passability from orbit: 0 = hazard, 1 = passable.
    pub passable: &'a [u8],
    /// The hyper-belief cost model.
    pub cost: &'a CostModel,
    /// The copter's camera.
    pub camera: &'a CameraModel,
    /// The copter's flight constraints (`max_images` is n).
    pub constraints: &'a FlightConstraints,
    /// The candidate lattice.
    pub lattice: &'a CandidateLattice,
    /// Copter solver tuning.
    pub options: SolverOptions,
    /// Rover start cell index.
    pub rover_start: u32,
    /// Rover goal cell index.
    pub rover_goal: u32,
}

/// Why the iteration could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IterationError {
    /// The rover planner refused the problem.
    #[error("rover planner: {0}")]
    Rover(#[from] RoverError),
    /// The copter planner refused the problem.
    #[error("copter planner: {0}")]
    Copter(#[from] CopterError),
    /// The cap is 0 or above [`MAX_ITERATIONS`].
    #[error("iteration cap {0} must be between 1 and {MAX_ITERATIONS}")]
    BadIterationCap(usize),
    /// The rover's start or goal lies within the safety distance of the copter's landing
    /// site, which is rover keep-out during the flight.
    #[error(
        "rover {which} ({x:.2} m, {y:.2} m) is within the safety distance {delta} m of the copter's landing site ({lx:.2} m, {ly:.2} m)"
    )]
    InLandingKeepOut {
        /// `start` or `goal`.
        which: &'static str,
        /// Position, metres.
        x: f64,
        /// Position, metres.
        y: f64,
        /// Safety distance, metres.
        delta: f64,
        /// Landing site, metres.
        lx: f64,
        /// Landing site, metres.
        ly: f64,
    },
    /// The masks or beliefs do not match the grid.
    #[error("{what} has {got} cells, the grid has {expected}")]
    SizeMismatch {
        /// Which array.
        what: &'static str,
        /// Cells of the grid.
        expected: usize,
        /// Cells given.
        got: usize,
    },
}

/// Writes the rover mask used during planning: the orbital passability with the disk of
/// radius `safety_distance_m` around the copter's landing site made keep-out (docs/model.md: the
/// landing site stays more than Delta from every cell of the rover path). Allocation-free.
pub fn landing_keep_out(
    grid: &Grid,
    passable: &[u8],
    constraints: &FlightConstraints,
    out: &mut [u8],
) -> Result<(), IterationError> {
    for (what, got) in [("passability mask", passable.len()), ("rover mask", out.len())] {
        if got != grid.cells() {
            return Err(IterationError::SizeMismatch { what, expected: grid.cells(), got });
        }
    }
    out.copy_from_slice(passable);
    let delta = constraints.safety_distance_m;
    let (lx, ly) = (constraints.goal[0], constraints.goal[1]);
    let r = grid.resolution_m;
    // Only the cells in the disk's bounding box can be inside it.
    let clamp = |v: f64, n: u32| v.max(0.0).min(n as f64 - 1.0) as u32;
    let (ix0, ix1) =
        (clamp(((lx - delta) / r).floor(), grid.width), clamp(((lx + delta) / r).ceil(), grid.width));
    let (iy0, iy1) =
        (clamp(((ly - delta) / r).floor(), grid.height), clamp(((ly + delta) / r).ceil(), grid.height));
    for iy in iy0..=iy1 {
        for ix in ix0..=ix1 {
            let (cx, cy) = grid.centre(ix, iy);
            // "More than Delta" away is allowed, so a cell exactly at Delta is keep-out.
            if (cx - lx).hypot(cy - ly) <= delta {
                out[grid.index(ix, iy) as usize] = 0;
            }
        }
    }
    Ok(())
}

/// One pass of steps 2-4 (a plan that changed the images; the converging plan makes none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationRecord {
    /// The copter plan made for the previous rover path, on the prior.
    pub plan: CopterPlan,
    /// Cost of the new rover path on the predicted belief.
    pub rover_cost: PathCost,
    /// Cells of the new rover path.
    pub rover_path_cells: usize,
}

/// Wall-clock time spent in each stage over the whole iteration, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct StageTimes {
    /// Rover planning (every rover solve).
    pub rover_ns: u64,
    /// Copter planning.
    pub copter_ns: u64,
    /// Predictive updates of the belief.
    pub predict_ns: u64,
    /// Everything.
    pub total_ns: u64,
}

/// The result of [`Mission::run`], borrowed from the mission's buffers.
#[derive(Debug)]
pub struct IterationOutcome<'a> {
    /// The first rover path, on the prior.
    pub initial_path: &'a [u32],
    /// Its cost on the prior.
    pub initial_cost: PathCost,
    /// The surrogate (paper's) path's cost on the prior, when the objective is the quantile.
    pub initial_surrogate_cost: Option<PathCost>,
    /// The last rover path, on the final predicted belief.
    pub final_path: &'a [u32],
    /// Its cost on the final predicted belief.
    pub final_cost: PathCost,
    /// The surrogate path's cost on the final predicted belief (quantile objective only).
    pub final_surrogate_cost: Option<PathCost>,
    /// The final copter plan.
    pub plan: &'a CopterPlan,
    /// The final predicted belief (prior with the final plan's predictive update).
    pub predicted: &'a [BeliefCell],
    /// The rover mask planned on: passability with the landing keep-out.
    pub rover_mask: &'a [u8],
    /// Each pass of steps 2-4, in order.
    pub trace: &'a [IterationRecord],
    /// Whether the plan stopped changing before the cap.
    pub converged: bool,
    /// `100 (J_initial - J_final) / J_initial`, in the calibrated `J`.
    pub reduction_rate_pct: f64,
    /// The same reduction in the paper's measure `J_paper` (the paper's Tables I-II), on the
    /// same two paths.
    pub paper_reduction_rate_pct: f64,
    /// Time per stage.
    pub times: StageTimes,
}

/// Capacities of a [`Mission`], fixed when it is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissionCapacities {
    /// Cells of a rover path.
    pub max_path_cells: usize,
    /// The copter planner's capacities.
    pub copter: CopterCapacities,
}

impl Default for MissionCapacities {
    fn default() -> Self {
        let copter = CopterCapacities::default();
        Self { max_path_cells: copter.max_path_cells, copter }
    }
}

/// The planners and every buffer the iteration needs, allocated once for a grid.
pub struct Mission {
    grid: Grid,
    rover: RoverPlanner,
    copter: CopterPlanner,
    mask: Vec<u8>,
    predicted: Vec<BeliefCell>,
    initial_path: Vec<u32>,
    path: Vec<u32>,
    plan: CopterPlan,
    trace: heapless::Vec<IterationRecord, MAX_ITERATIONS>,
}

/// Whether two copter plans take the same images (the same status and the same image
/// positions in the same order): the iteration's convergence test.
pub fn same_images(a: &CopterPlan, b: &CopterPlan) -> bool {
    a.status == b.status
        && a.observations().len() == b.observations().len()
        && a.observations().iter().zip(b.observations()).all(|(x, y)| (x.x, x.y, x.z) == (y.x, y.y, y.z))
}

/// Where the iteration stands after a copter plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum IterationStep {
    /// A new plan: predict the belief with it and replan the rover path (steps 3-4).
    Continue,
    /// The plan is the previous one: the rover path was planned for it, the iteration is over.
    Converged,
    /// The cap of plans was reached: the last plan stands, the iteration is over.
    CapReached,
}

/// The iteration's rule (steps 2-4 and when they stop), written once for [`Mission::run`]
/// and for a process that receives rover paths one by one (copter-sched).
///
/// Each rover path of an iteration asks [`IterationRule::next_step`] what to do: while fewer
/// than `cap` plans were made, plan the copter for it and [`record`](Self::record) the plan
/// (a plan equal to the previous one converges); at the cap, the last plan stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationRule {
    cap: usize,
    plans: usize,
    last: Option<CopterPlan>,
    over: bool,
}

/// What to do with the next rover path of an iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NextPlan {
    /// Plan the copter's images for it, then [`IterationRule::record`] the plan.
    Plan,
    /// The cap is reached: the last plan ([`IterationRule::last`]) is final.
    CapReached,
    /// The iteration is over; nothing more to plan.
    Over,
}

impl IterationRule {
    /// A new iteration of at most `cap` copter plans.
    pub fn new(cap: usize) -> Self {
        Self { cap, plans: 0, last: None, over: false }
    }

    /// Plans made so far.
    pub fn plans(&self) -> usize {
        self.plans
    }

    /// The latest plan.
    pub fn last(&self) -> Option<&CopterPlan> {
        self.last.as_ref()
    }

    /// Whether the iteration has ended (converged or capped).
    pub fn is_over(&self) -> bool {
        self.over
    }

    /// What to do with the next rover path.
    pub fn next_step(&mut self) -> NextPlan {
        match (self.over, self.last.is_some()) {
            (true, _) => NextPlan::Over,
            (false, true) if self.plans >= self.cap => {
                self.over = true;
                NextPlan::CapReached
            }
            _ => NextPlan::Plan,
        }
    }

    /// Records the plan made for the latest rover path and says how the iteration goes on.
    pub fn record(&mut self, plan: CopterPlan) -> IterationStep {
        let unchanged = self.last.as_ref().is_some_and(|prev| same_images(prev, &plan));
        self.last = Some(plan);
        if unchanged {
            self.over = true;
            return IterationStep::Converged;
        }
        self.plans += 1;
        IterationStep::Continue
    }
}

impl Mission {
    /// Allocates the planners and buffers for `grid`.
    pub fn new(grid: Grid, caps: MissionCapacities) -> Result<Self, IterationError> {
        let copter = CopterPlanner::new(grid, caps.copter)?;
        let plan = *copter.last_plan();
        Ok(Self {
            grid,
            rover: RoverPlanner::new(grid, caps.max_path_cells),
            copter,
            mask: vec![0; grid.cells()],
            predicted: vec![BeliefCell::default(); grid.cells()],
            initial_path: Vec::with_capacity(caps.max_path_cells),
            path: Vec::with_capacity(caps.max_path_cells),
            plan,
            trace: heapless::Vec::new(),
        })
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The rover mask of the last run (passability with the landing keep-out).
    pub fn rover_mask(&self) -> &[u8] {
        &self.mask
    }

    /// Runs the iteration. Allocates nothing.
    // Out of line so `wheretomap bench flight` can attribute its instructions.
    #[inline(never)]
    pub fn run(
        &mut self,
        inputs: &MissionInputs<'_>,
        settings: &IterationSettings,
    ) -> Result<IterationOutcome<'_>, IterationError> {
        let started = Instant::now();
        if settings.iteration_cap == 0 || settings.iteration_cap > MAX_ITERATIONS {
            return Err(IterationError::BadIterationCap(settings.iteration_cap));
        }
        let grid = *inputs.grid;
        if inputs.prior.len() != grid.cells() {
            return Err(IterationError::SizeMismatch {
                what: "prior belief",
                expected: grid.cells(),
                got: inputs.prior.len(),
            });
        }
        landing_keep_out(&grid, inputs.passable, inputs.constraints, &mut self.mask)?;
        for (which, cell) in [("start", inputs.rover_start), ("goal", inputs.rover_goal)] {
            let (x, y) = if (cell as usize) < grid.cells() { grid.centre_of(cell) } else { continue };
            if inputs.passable.get(cell as usize) == Some(&1) && self.mask[cell as usize] == 0 {
                let c = inputs.constraints;
                return Err(IterationError::InLandingKeepOut {
                    which,
                    x,
                    y,
                    delta: c.safety_distance_m,
                    lx: c.goal[0],
                    ly: c.goal[1],
                });
            }
        }
        let mut times = StageTimes::default();
        self.trace.clear();

        // Step 1: the rover path on the prior.
        let t = Instant::now();
        let first = self.rover.plan(
            inputs.cost,
            inputs.prior,
            &self.mask,
            inputs.rover_start,
            inputs.rover_goal,
            settings.objective,
        )?;
        let (initial_cost, initial_surrogate_cost) = (first.cost, first.surrogate_cost);
        self.initial_path.clear();
        self.initial_path.extend_from_slice(first.path);
        self.path.clear();
        self.path.extend_from_slice(first.path);
        times.rover_ns += t.elapsed().as_nanos() as u64;
        let (mut final_cost, mut final_surrogate_cost) = (initial_cost, initial_surrogate_cost);
        self.predicted.copy_from_slice(inputs.prior);

        let mut converged = false;
        let mut rule = IterationRule::new(settings.iteration_cap);
        while rule.next_step() == NextPlan::Plan {
            // Step 2: the copter plan for the current rover path, on the prior.
            let t = Instant::now();
            let problem = CopterProblem {
                grid: inputs.grid,
                belief: inputs.prior,
                texture: inputs.texture,
                rover_path: &self.path,
                cost: inputs.cost,
                camera: inputs.camera,
                constraints: inputs.constraints,
                lattice: inputs.lattice,
                options: inputs.options,
            };
            let plan = *self.copter.plan(&problem, settings.solver, settings.seed)?;
            times.copter_ns += t.elapsed().as_nanos() as u64;
            self.plan = plan;
            if rule.record(plan) == IterationStep::Converged {
                // The plan is the one the current rover path was planned for: done.
                converged = true;
                break;
            }
            // Step 3: the predicted belief from the prior and that plan.
            let t = Instant::now();
            predict_belief(
                inputs.prior,
                inputs.texture,
                inputs.grid,
                inputs.camera,
                plan.observations(),
                &mut self.predicted,
            )?;
            times.predict_ns += t.elapsed().as_nanos() as u64;
            // Step 4: the rover path on the predicted belief.
            let t = Instant::now();
            let sol = self.rover.plan(
                inputs.cost,
                &self.predicted,
                &self.mask,
                inputs.rover_start,
                inputs.rover_goal,
                settings.objective,
            )?;
            final_cost = sol.cost;
            final_surrogate_cost = sol.surrogate_cost;
            self.path.clear();
            self.path.extend_from_slice(sol.path);
            times.rover_ns += t.elapsed().as_nanos() as u64;
            // The trace has room for every pass: the cap is at most MAX_ITERATIONS.
            let _ = self.trace.push(IterationRecord {
                plan,
                rover_cost: final_cost,
                rover_path_cells: self.path.len(),
            });
        }
        times.total_ns = started.elapsed().as_nanos() as u64;
        let reduction_rate_pct = 100.0 * (initial_cost.j - final_cost.j) / initial_cost.j;
        let paper_reduction_rate_pct =
            100.0 * (initial_cost.paper_j - final_cost.paper_j) / initial_cost.paper_j;
        Ok(IterationOutcome {
            initial_path: &self.initial_path,
            initial_cost,
            initial_surrogate_cost,
            final_path: &self.path,
            final_cost,
            final_surrogate_cost,
            plan: &self.plan,
            predicted: &self.predicted,
            rover_mask: &self.mask,
            trace: &self.trace,
            converged,
            reduction_rate_pct,
            paper_reduction_rate_pct,
            times,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::copter::{CopterSolverKind, Observation};

    fn plan_at(points: &[(f64, f64, f64)]) -> CopterPlan {
        let obs: Vec<Observation> = points
            .iter()
            .map(|&(x, y, z)| Observation { x, y, z, footprint_side_m: 2.0 * z, noise_var: 0.1 })
            .collect();
        CopterPlan::with_observations(CopterSolverKind::Exact, &obs)
    }

    /// The rule without IPC: a changed plan continues, a repeated one converges, the cap
    /// makes the last plan final, and an iteration that is over plans nothing more.
    #[test]
    fn rule_continues_converges_and_caps() {
        let (a, b) = (plan_at(&[(1.0, 2.0, 5.0)]), plan_at(&[(3.0, 2.0, 5.0)]));
        let mut rule = IterationRule::new(5);
        assert_eq!(rule.next_step(), NextPlan::Plan);
        assert_eq!(rule.record(a), IterationStep::Continue);
        assert_eq!(rule.next_step(), NextPlan::Plan);
        assert_eq!(rule.record(b), IterationStep::Continue);
        assert_eq!(rule.next_step(), NextPlan::Plan);
        assert_eq!(rule.record(b), IterationStep::Converged);
        assert!(rule.is_over());
        assert_eq!(rule.next_step(), NextPlan::Over);
        assert_eq!(rule.plans(), 2, "the converging plan is not a new one");

        let mut capped = IterationRule::new(2);
        assert_eq!(capped.record(a), IterationStep::Continue);
        assert_eq!(capped.next_step(), NextPlan::Plan);
        assert_eq!(capped.record(b), IterationStep::Continue);
        assert_eq!(capped.next_step(), NextPlan::CapReached);
        assert_eq!(capped.last(), Some(&b), "at the cap the last plan stands");
        assert_eq!(capped.next_step(), NextPlan::Over);

        // A different image count, or the same positions in another order, is a change.
        assert!(!same_images(&plan_at(&[(1.0, 2.0, 5.0)]), &plan_at(&[(1.0, 2.0, 5.0), (3.0, 2.0, 5.0)])));
        assert!(!same_images(
            &plan_at(&[(1.0, 2.0, 5.0), (3.0, 2.0, 5.0)]),
            &plan_at(&[(3.0, 2.0, 5.0), (1.0, 2.0, 5.0)])
        ));
        assert!(same_images(&a, &plan_at(&[(1.0, 2.0, 5.0)])));
    }
}
