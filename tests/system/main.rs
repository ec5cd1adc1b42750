//! The system tests: every test that starts the flight processes, as one harness so that the
//! workspace's binaries are built once for all of them (`common::ensure_process_binaries`).
//!
//! - `process_set`: `launch` equals the single-process `plan`, a stalled launcher, a killed
//!   process restarted, the bare set (`serve`) with `inject` and `status`;
//! - `chaos`, `recovery`, `max_rate`, `inject_resume`: measurement streams against a set
//!   whose processes are killed, or at the maximum rate, or a killed injector;
//! - `copter_sched_late_belief`: a rover path that arrives before its belief;
//! - `campaign_set`: the multi-sol campaign on the process set, and killed mid-campaign;
//! - `python_client`: the Python client reads what the processes publish;
//! - `process_alloc`: the processes' allocations after start-up.

mod campaign_set;
mod chaos;
mod copter_sched_late_belief;
mod inject_resume;
mod max_rate;
mod process_alloc;
mod process_set;
mod python_client;
mod recovery;
