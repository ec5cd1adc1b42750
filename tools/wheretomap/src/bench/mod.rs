//! Benchmarks of `wheretomap bench ...`: each runs in one process and prints its figures;
//! none asserts a time.

pub mod rover;

use std::path::PathBuf;

use clap::{Subcommand, ValueEnum};

/// How the rover bench counts instructions (command line).
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum InstructionsArg {
    /// `perf_event_open` if the kernel allows it.
    Auto,
    /// valgrind's callgrind in a child process.
    Callgrind,
    /// None.
    Off,
}

/// `wheretomap bench ...`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Our rover solve against pathfinding::dijkstra on the same 800 x 800 grid, the hull
    /// search, and the scaling sweep over 200^2 .. 1600^2 grids.
    Rover {
        /// Write the report as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Small grids, few repetitions (CI).
        #[arg(long)]
        quick: bool,
        /// How to count instructions.
        #[arg(long, value_enum, default_value = "auto")]
        instructions: InstructionsArg,
        /// Internal: one solve on the sweep grid of this side (the callgrind child).
        #[arg(long, hide = true, value_name = "N")]
        only_sweep_size: Option<u32>,
    },
}

/// Runs a benchmark and prints its report.
pub fn run(cmd: BenchCommand) -> Result<(), String> {
    match cmd {
        BenchCommand::Rover { json, quick, instructions, only_sweep_size } => {
            let opts = rover::RoverBenchOptions {
                quick,
                json,
                instructions: match instructions {
                    InstructionsArg::Auto => rover::InstructionSource::Auto,
                    InstructionsArg::Callgrind => rover::InstructionSource::Callgrind,
                    InstructionsArg::Off => rover::InstructionSource::Off,
                },
                only_sweep_size,
            };
            let report = rover::run_rover_bench(&opts).map_err(|e| e.to_string())?;
            print!("{report}");
            Ok(())
        }
    }
}

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The planner refused a plan.
    #[error("rover planner: {0}")]
    Rover(#[from] wtm_planner::rover::RoverError),
    /// The grid could not be built.
    #[error("grid: {0}")]
    Grid(String),
    /// The reference search found no path.
    #[error("pathfinding::dijkstra found no path from start to goal")]
    NoReferencePath,
    /// Writing the JSON report failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Serialising the report failed.
    #[error("serialising the report: {0}")]
    Json(#[from] serde_json::Error),
    /// The callgrind child process failed or printed no total.
    #[error("callgrind: {0}")]
    Callgrind(String),
}
