//! The journal's integration tests: recovery from every kind of damage, permissions and
//! throughput. One test binary for these; the allocation test (it counts the process's
//! allocations) and the SIGKILL test (it spawns processes, see there) are binaries of their own.

#[path = "../common/mod.rs"]
mod common;
mod perf;
mod permissions;
mod recovery;
