//! The names of the planners' methods, as a scenario's `[planner]` table and the command
//! line spell them.

use serde::{Deserialize, Serialize};

/// Which objective the rover planner minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RoverObjective {
    /// The exact p-quantile path: least `J = M + z_p sqrt(V)` (a convex-hull search over the
    /// weight `lambda` of the variance).
    #[default]
    Quantile,
    /// The paper's additive surrogate `sum d_i a_i (mu_i + z_p sqrt(var_i))` (one Dijkstra).
    Surrogate,
}

/// Which copter solver chooses the images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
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
