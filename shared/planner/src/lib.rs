//! The planners of wheretomap: the hyper-belief cost, the rover planner, the copter planner
//! and the rover-copter iteration (the paper's Algorithm 2).
//!
//! No I/O and no IPC here. Planners are structs that allocate every buffer they need when
//! they are built (sized from the grid and the configured capacities); a planning call
//! allocates nothing.
#![deny(missing_docs)]

pub mod copter;
pub mod cost;
pub mod iteration;
pub mod rover;

pub use cost::{CostModel, CostModelError, MOVES, PathCost, normal_quantile};
