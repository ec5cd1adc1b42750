//! The journal's integration tests: recovery from every kind of damage, SIGKILL mid-write,
//! permissions and throughput. One test binary for all (the allocation test is a binary of its
//! own: it counts the process's allocations).

#[path = "../common/mod.rs"]
mod common;
mod perf;
mod permissions;
mod recovery;
mod sigkill;
