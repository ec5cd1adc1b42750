//! `wtm-bench`: wheretomap's benchmarks, each printing its figures (none asserts a time).
//! `wheretomap bench ARGS` runs this binary with the same arguments.

use std::process::ExitCode;

use clap::Parser;
use wtm_benches::BenchCommand;

/// wheretomap's benchmarks.
#[derive(Parser)]
#[command(name = "wtm-bench", version, about)]
struct Cli {
    #[command(subcommand)]
    which: BenchCommand,
}

fn main() -> ExitCode {
    match wtm_benches::run(Cli::parse().which) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wtm-bench: {e}");
            ExitCode::FAILURE
        }
    }
}
