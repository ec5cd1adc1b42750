//! The benchmarks in quick mode: each runs and its report is well-formed. No time or
//! instruction count is asserted against a target. One test binary for all.

mod copter;
mod flight;
mod ipc;
mod rover;

mod common {
    use std::path::PathBuf;

    pub use wtm_system_tests::common::{ensure_process_binaries, root};

    /// The `wtm-bench` binary.
    pub fn bench_exe() -> PathBuf {
        PathBuf::from(env!("CARGO_BIN_EXE_wtm-bench"))
    }
}
