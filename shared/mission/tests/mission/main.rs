//! The mission setup's integration tests: the fixed capacities, the calibration check, the
//! independent-cells golden figures and the planners' inputs. One test binary for all (the
//! allocation test is a binary of its own).

mod calibration;
mod capacities;
mod independent_cells;
mod scenario_planning;
