//! Inputs and outputs of the copter planner.

use serde::{Deserialize, Serialize};

/// The copter's flight constraints (MODEL.md, "Copter planning").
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
