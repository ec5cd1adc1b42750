//! The supervisor's tests, against `wtm-test-process` (a process of the set that only runs
//! the harness and heartbeats, with flags to crash, hang or exit): restarts with backoff,
//! hangs, shutdown, and the remains of a killed supervisor. One test binary for all.

mod common;
mod hang;
mod restart;
mod shutdown;
mod stale;
