//! Inputs and outputs of the copter planner.

use crate::cost::{CostModel, PathCost};
use serde::{Deserialize, Serialize};
use wtm_belief::{BeliefCell, CameraModel, Grid};

/// The copter's flight constraints (docs/model.md, "Copter planning").
///
/// The flight path is take-off -> images (in shortest-tour order) -> landing, straight 3D
/// legs. Its length may not exceed `l_max = speed (budget - hover * images)`. Every point of
/// it stays more than `safety_distance_m` (horizontally) from the rover's start, where the
/// rover waits during the flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightConstraints {
    /// At most this many images.
    pub max_images: usize,
    /// Flight time available, seconds (the paper: 90 s).
    pub flight_budget_s: f64,
    /// Cruise speed, metres per second.
    pub speed_mps: f64,
    /// Hover time per image, seconds.
    pub hover_s_per_image: f64,
    /// Lowest imaging altitude, metres above ground.
    pub altitude_min_m: f64,
    /// Highest imaging altitude, metres above ground.
    pub altitude_max_m: f64,
    /// Safety distance `Delta` between copter and rover, metres.
    pub safety_distance_m: f64,
    /// Take-off point `(x, y, z)`, metres, map frame.
    pub start: [f64; 3],
    /// Landing point `(x, y, z)`, metres, map frame.
    pub goal: [f64; 3],
    /// The rover's start `(x, y)`, metres, map frame (the rover waits there during the flight).
    pub rover_start: [f64; 2],
}

impl FlightConstraints {
    /// The longest flight path allowed with `images` images: `speed (budget - hover images)`.
    pub fn max_flight_length_m(&self, images: usize) -> f64 {
        self.speed_mps * (self.flight_budget_s - self.hover_s_per_image * images as f64)
    }
}

/// The discretised copter state space: an `(x, y)` lattice times a set of altitudes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateLattice {
    /// Lattice spacing in x and y, metres; lattice points at `spacing/2 + k spacing`.
    pub spacing_m: f64,
    /// Imaging altitudes, metres (each within the flight constraints' altitude range).
    pub altitudes_m: Vec<f64>,
}

/// Which copter solver to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CopterSolverKind {
    /// Branch and bound over the candidates: provably optimal on the lattice, for small n.
    Exact,
    /// Greedy by marginal value, then swap local search: for large n.
    Greedy,
    /// The paper's Algorithm 1: random TSP-ordered samples, the best feasible kept.
    Sampling,
    /// The paper's random-mapping baseline: images at random points of the rover path.
    Random,
}

/// One planned image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// x, metres, map frame.
    pub x: f64,
    /// y, metres, map frame.
    pub y: f64,
    /// Altitude, metres.
    pub z: f64,
    /// Side of the square footprint, metres.
    pub footprint_side_m: f64,
    /// Noise variance `w` of the image (before per-cell texture factors).
    pub noise_var: f64,
}

/// Hard upper bound on the images of one flight. Plans and tour tables are sized from it, so
/// nothing grows at run time; 16 keeps the Held-Karp table at `2^16 x 16` entries.
pub const MAX_IMAGES: usize = 16;

/// Fixed capacities of a [`CopterPlanner`](super::CopterPlanner), fixed when it is built.
///
/// Every buffer a planning call needs is allocated from these; a problem that needs more is
/// refused with a [`CopterError`](super::CopterError) naming the capacity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CopterCapacities {
    /// Candidates (lattice points x altitudes) that see the rover path and are feasible alone.
    pub max_candidates: usize,
    /// Total `(path position, reduction)` pairs over all candidates: the sum over candidates
    /// of the rover-path cells each one sees.
    pub max_coverage_entries: usize,
    /// Images per flight, at most [`MAX_IMAGES`].
    pub max_images: usize,
    /// Cells of the rover path, start included.
    pub max_path_cells: usize,
}

impl Default for CopterCapacities {
    /// Sized for the default scenario (800 x 800 at 0.2 m, a rover path of a few hundred
    /// metres, a 2 m lattice, a handful of altitudes), with margin.
    fn default() -> Self {
        Self { max_candidates: 16_384, max_coverage_entries: 4_000_000, max_images: 8, max_path_cells: 8_192 }
    }
}

/// Tuning of the solvers; part of a [`CopterProblem`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SolverOptions {
    /// Samples drawn by the `Sampling` solver (the paper's "max iteration" of Algorithm 1).
    pub sampling_iterations: usize,
    /// Attempts of the `Random` baseline before it gives up with no image.
    pub random_attempts: usize,
    /// Node limit of the `Exact` branch and bound. When it is reached the best plan found so
    /// far is returned with [`CopterPlan::proven_optimal`] false.
    pub exact_node_limit: u64,
    /// Improving moves the `Greedy` local search may make (each strictly improves the value,
    /// so this only caps pathological cases).
    pub local_search_max_moves: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            sampling_iterations: 2_000,
            random_attempts: 1_000,
            exact_node_limit: 20_000_000,
            local_search_max_moves: 10_000,
        }
    }
}

/// Everything one copter planning call reads. Borrowed, so the belief can live in shared
/// memory.
#[derive(Debug, Clone, Copy)]
pub struct CopterProblem<'a> {
    /// The map grid (must equal the planner's).
    pub grid: &'a Grid,
    /// The current belief, one cell per grid cell, index order.
    pub belief: &'a [BeliefCell],
    /// Optional per-cell texture factor multiplying the image noise variance (> 0).
    pub texture: Option<&'a [f32]>,
    /// The current rover path, cell indices, start first, 8-connected.
    pub rover_path: &'a [u32],
    /// The hyper-belief cost model.
    pub cost: &'a CostModel,
    /// The copter's camera.
    pub camera: &'a CameraModel,
    /// Flight constraints; `max_images` is the `n` of the plan.
    pub constraints: &'a FlightConstraints,
    /// Candidate lattice.
    pub lattice: &'a CandidateLattice,
    /// Solver tuning.
    pub options: SolverOptions,
}

/// What a plan holds, beyond its images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    /// At least one image is planned.
    Planned,
    /// `max_images` is 0: the copter stays on the ground.
    NoImagesRequested,
    /// No lattice point both sees a rover-path cell (with a positive reduction) and is
    /// reachable alone within the budget outside the safety distance: no image, value 0.
    NoCandidates,
    /// Candidates exist but the solver found no feasible set of them (length or safety), or
    /// the `Random` baseline ran out of attempts: no image, value 0.
    NoFeasiblePlan,
}

/// The result of one copter planning call.
///
/// Fixed-size (no heap), so it can be copied into shared memory as is. A plan without
/// images (see [`PlanStatus`]) has an empty flight path, a flight length of 0 and value 0:
/// the copter does not fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CopterPlan {
    pub(crate) observations: [Observation; MAX_IMAGES],
    pub(crate) n_observations: usize,
    pub(crate) flight_path: [[f64; 3]; MAX_IMAGES + 2],
    pub(crate) n_flight_path: usize,
    /// Why the plan has (or lacks) images.
    pub status: PlanStatus,
    /// The solver that produced the plan.
    pub solver: CopterSolverKind,
    /// Length of the flight path (3D straight legs), metres; 0 without images.
    pub flight_length_m: f64,
    /// The limit `l_max` for the plan's image count, metres.
    pub max_flight_length_m: f64,
    /// The value: decrease of `J` on the rover path under the predictive update.
    pub value: f64,
    /// Total variance reduction `R = V - V'` on the rover path.
    pub variance_reduction: f64,
    /// `M`, `V`, `J` of the rover path on the current belief.
    pub prior_cost: PathCost,
    /// `M`, `V'`, `J'` of the rover path on the predicted belief.
    pub predicted_cost: PathCost,
    /// Candidates generated (lattice points that see the path and are feasible alone); 0 for
    /// the `Random` baseline, which draws its points off the rover path.
    pub candidates: usize,
    /// Work done: branch-and-bound nodes (`Exact`), sets evaluated (`Greedy`), samples drawn
    /// (`Sampling`) or attempts (`Random`).
    pub nodes_explored: u64,
    /// Whether the plan is proven optimal over the lattice (`Exact` within its node limit).
    pub proven_optimal: bool,
}

impl CopterPlan {
    pub(crate) fn empty(solver: CopterSolverKind) -> Self {
        let obs = Observation { x: 0.0, y: 0.0, z: 0.0, footprint_side_m: 0.0, noise_var: 0.0 };
        Self {
            observations: [obs; MAX_IMAGES],
            n_observations: 0,
            flight_path: [[0.0; 3]; MAX_IMAGES + 2],
            n_flight_path: 0,
            status: PlanStatus::NoImagesRequested,
            solver,
            flight_length_m: 0.0,
            max_flight_length_m: 0.0,
            value: 0.0,
            variance_reduction: 0.0,
            prior_cost: PathCost::default(),
            predicted_cost: PathCost::default(),
            candidates: 0,
            nodes_explored: 0,
            proven_optimal: false,
        }
    }

    /// A planned plan of these images (flight path take-off and landing at the origin), for
    /// tests of what is done with plans.
    #[cfg(test)]
    pub(crate) fn for_test(solver: CopterSolverKind, observations: &[Observation]) -> Self {
        let mut plan = Self::empty(solver);
        plan.status = PlanStatus::Planned;
        plan.n_observations = observations.len().min(MAX_IMAGES);
        plan.observations[..plan.n_observations].copy_from_slice(&observations[..plan.n_observations]);
        plan
    }

    /// The images, in flight order.
    pub fn observations(&self) -> &[Observation] {
        &self.observations[..self.n_observations]
    }

    /// The flight path `[x, y, z]`, take-off first, then the images, landing last; empty
    /// when the copter does not fly.
    pub fn flight_path(&self) -> &[[f64; 3]] {
        &self.flight_path[..self.n_flight_path]
    }
}
