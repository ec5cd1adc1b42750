//! The copter planner: where to take the images (docs/model.md, "Copter measurements and
//! fusion" and "Copter planning").
//!
//! [`CopterPlanner`] is built once with its [`CopterCapacities`] and allocates nothing while
//! planning. For a rover path on the current belief it builds the candidate table (lattice
//! points x altitudes that see the path and can be reached), then runs one of four solvers
//! ([`CopterSolverKind`]) that maximise the decrease of `J` on the path under the
//! predictive update, subject to the image count, the flight length (with the images
//! visited in shortest-tour order, [`TourSolver`]) and the safety distance around the
//! rover's start. [`predict_belief`] applies a plan's images to a belief.

mod error;
mod params;
mod planner;
mod predict;
mod tour;

pub use error::CopterError;
pub use params::{
    CandidateLattice, CopterCapacities, CopterPlan, CopterProblem, CopterSolverKind, FlightConstraints,
    MAX_IMAGES, Observation, PlanStatus, SolverOptions,
};
pub use planner::CopterPlanner;
pub use predict::{for_each_observed_cell, observation_footprint, predict_belief};
pub use tour::{KeepOut, PERMUTATION_MAX, TourMethod, TourSolver, distance};
