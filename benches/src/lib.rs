//! wheretomap's benchmarks (`wtm-bench`, also run as `wheretomap bench`): each runs in one
//! process and prints its figures; none asserts a time.
#![deny(missing_docs)]

pub mod copter;
pub mod flight;
pub mod ipc;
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

/// `wtm-bench ...` (also `wheretomap bench ...`).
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
    /// iceoryx2 latencies: injected measurement to fused belief and to replanned rover path on
    /// a running set; the full belief against 4 KiB, and against a Unix domain socket.
    Ipc {
        /// Write the report as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// The small scenario, few samples (CI).
        #[arg(long)]
        quick: bool,
    },
    /// Instructions of one full rover-copter iteration (n = 3, default scenario) per stage,
    /// counted by valgrind's callgrind in a child process, with the equivalent seconds on a
    /// 300-MIPS RAD750-class computer and a Snapdragon 801 core.
    Flight {
        /// Write the report as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// config/small.toml instead of the default scenario (CI).
        #[arg(long)]
        quick: bool,
        /// Internal: run the measured iteration once (the callgrind child).
        #[arg(long, hide = true)]
        callgrind_child: bool,
    },
    /// The copter solvers on the default scenario's initial rover path: exact for n = 1..3,
    /// greedy for n = 1..8 with its gap to exact where exact is feasible, sampling and random.
    Copter {
        /// Write the report as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// config/small.toml, fewer images and repetitions (CI).
        #[arg(long)]
        quick: bool,
    },
    /// Internal: the subscriber process of `bench ipc` (started by the bench itself).
    #[command(hide = true)]
    IpcPeer {
        /// The bench's private iceoryx2 domain.
        #[arg(long, value_name = "NAME")]
        domain: String,
        /// The bench's Unix socket.
        #[arg(long, value_name = "PATH")]
        socket: PathBuf,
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
        BenchCommand::Ipc { json, quick } => {
            let opts = ipc::IpcBenchOptions { quick, json, ..ipc::IpcBenchOptions::default() };
            let report = ipc::run_ipc_bench(&opts).map_err(|e| e.to_string())?;
            print!("{report}");
            Ok(())
        }
        BenchCommand::Flight { json, quick, callgrind_child } => {
            if callgrind_child {
                return flight::run_callgrind_child(quick).map_err(|e| e.to_string());
            }
            let opts = flight::FlightBenchOptions { quick, json, exe: None };
            let report = flight::run_flight_bench(&opts).map_err(|e| e.to_string())?;
            print!("{report}");
            Ok(())
        }
        BenchCommand::Copter { json, quick } => {
            let opts = copter::CopterBenchOptions { quick, json };
            let report = copter::run_copter_bench(&opts).map_err(|e| e.to_string())?;
            print!("{report}");
            Ok(())
        }
        BenchCommand::IpcPeer { domain, socket } => {
            ipc::run_ipc_peer(&domain, &socket).map_err(|e| e.to_string())
        }
    }
}

pub use wheretomap::report::ReportError;
use wheretomap::report::write_json as write_report;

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
    /// Writing the `--json` report failed.
    #[error(transparent)]
    Report(#[from] ReportError),
    /// The callgrind child process failed or printed no total.
    #[error("callgrind: {0}")]
    Callgrind(String),
    /// The IPC bench failed (iceoryx2, the process set, the peer process or the socket).
    #[error("ipc bench: {0}")]
    Ipc(#[from] ipc::IpcBenchError),
}
