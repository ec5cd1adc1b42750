//! The copter planner: where to take the images (MODEL.md, "Copter measurements" and
//! "Copter planning").

mod params;

pub use params::{CandidateLattice, CopterSolverKind, FlightConstraints, Observation};
