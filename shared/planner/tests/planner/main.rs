//! The planners' integration tests: the copter planner's errors, predictive update, solvers and
//! tours; the rover planner against exhaustive search and its rules, also for plans that
//! start mid-traverse. One test binary for all
//! (the allocation tests are binaries of their own: they count the process's allocations).

#[path = "../copter_common/mod.rs"]
mod common;
mod continued_plans;
mod copter_errors;
mod copter_predict;
mod copter_solvers;
mod copter_tour;
mod rover_exhaustive;
mod rover_rules;
#[path = "../rover_support/mod.rs"]
mod rover_support;
