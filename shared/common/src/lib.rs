//! What every layer of wheretomap agrees on, with no logic of its own.
//!
//! The scenario reader, the planners and the process set's messages each need the same few
//! names and numbers: which rover objective and copter solver a scenario asks for, and the
//! fixed capacities that bound a grid, a flight, a path and a measurement. They live here,
//! below all three, so that the scenario reader does not depend on the planners, the mission
//! setup does not depend on the IPC layer, and each name and number is written once.
//! `docs/capacities.md` lists every capacity with its reason.
#![deny(missing_docs)]
#![no_std]

pub mod capacity;
pub mod methods;

pub use capacity::*;
pub use methods::{CopterSolverKind, RoverObjective};
