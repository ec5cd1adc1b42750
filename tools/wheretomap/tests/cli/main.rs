//! The `wheretomap` command as a user runs it, one harness: `plan` (and `calibrate`,
//! `clean`) and `campaign`. The tests that start the process set are the workspace's system
//! tests (`tests/system/` at the root).

use std::process::{Command, Output};

mod campaign;
mod plan;

/// Runs the `wheretomap` binary of this build with `args`.
fn wheretomap(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wheretomap")).args(args).output().expect("runs")
}
