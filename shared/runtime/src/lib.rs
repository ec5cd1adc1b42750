//! # wtm-runtime
//!
//! The harness every process of the wheretomap set runs in:
//! * [`alloc`]: [`CountingAllocator`] (a counting global allocator, installed with
//!   [`install_counting_allocator!`], which after start-up serves small requests from a
//!   fixed block pool in static memory) and [`AllocationProbe`] (scoped counts, per process
//!   or per thread, heap and pool apart) — how "no heap allocation after start-up" is proved
//!   and reported;
//! * [`args`]: the common command line (`--domain`, `--scenario`, `--seed`, `--config`,
//!   `--heartbeat-ms`);
//! * [`harness`]: the node in the domain, the wait loop (listeners + heartbeat interval, no
//!   busy polling, no allocation per wake-up), cycle timing, the heartbeat publisher, clean exit on SIGINT/SIGTERM;
//! * [`signals`]: the SIGINT/SIGTERM flag shared by the harness and the supervisor;
//! * [`clock`]: monotonic timestamps and state-change log lines on stderr;
//! * [`test_process`]: the fault-injecting test process used by supervisor tests.
#![deny(missing_docs)]

pub mod alloc;
pub mod args;
pub mod clock;
pub mod harness;
pub mod signals;
pub mod test_process;

pub use alloc::{AllocationProbe, CountingAllocator, ProbeScope, allocations, counting_installed};
pub use args::CommonArgs;
pub use harness::{Cycle, Flow, Harness, MeasurementFigures, RunExit, RuntimeError, Wake};

/// The `main` of every process of the set: runs `run`, logs a fatal error with the process
/// name and turns it into a failing exit code (the supervisor then restarts the process).
pub fn process_main(
    name: &str,
    run: impl FnOnce() -> Result<(), Box<dyn std::error::Error>>,
) -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            wtm_log!(name, "fatal: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
