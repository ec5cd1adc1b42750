//! `wheretomap`: where should the copter map, and where should the rover drive?
//!
//! One command for everything a mission planner or researcher runs: `plan` (the rover-copter
//! iteration on a scenario), `tables` (the paper's Tables I and II), and the onboard process
//! set's `launch`, `inject`, `status` and `bench`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use wheretomap::plan::{PlanOutputs, run_plan};
use wheretomap::tables::run_tables;
use wtm_mission::Overrides;
use wtm_planner::copter::CopterSolverKind;
use wtm_planner::rover::RoverObjective;

#[derive(Parser)]
#[command(name = "wheretomap", version, about = "Iterative rover-copter path planning for Mars exploration")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum SolverArg {
    Exact,
    Greedy,
    Sampling,
    Random,
}

#[derive(Clone, Copy, ValueEnum)]
enum ObjectiveArg {
    Quantile,
    Surrogate,
}

/// Scenario selection and overrides shared by `plan` and `tables`.
#[derive(clap::Args)]
struct ScenarioArgs {
    /// Scenario file (default: the built-in config/jezero.toml).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The site generator's seed (overrides [site] seed).
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
}

#[derive(Subcommand)]
enum Command {
    /// Plan the copter's images and the rover's path on a scenario.
    Plan {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Images the copter may take (n).
        #[arg(long, value_name = "N")]
        images: Option<usize>,
        /// Camera preset (e.g. high-res, low-res).
        #[arg(long, value_name = "NAME")]
        camera: Option<String>,
        /// Copter solver.
        #[arg(long, value_enum, value_name = "SOLVER")]
        copter_solver: Option<SolverArg>,
        /// Rover objective (default quantile: the exact p-quantile path).
        #[arg(long, value_enum, value_name = "OBJECTIVE")]
        rover_objective: Option<ObjectiveArg>,
        /// Rover start, metres.
        #[arg(long, value_name = "X,Y", value_parser = parse_xy)]
        rover_start: Option<[f64; 2]>,
        /// Rover goal, metres.
        #[arg(long, value_name = "X,Y", value_parser = parse_xy)]
        rover_goal: Option<[f64; 2]>,
        /// Copter take-off point, metres.
        #[arg(long, value_name = "X,Y,Z", value_parser = parse_xyz)]
        copter_start: Option<[f64; 3]>,
        /// Copter landing point, metres.
        #[arg(long, value_name = "X,Y,Z", value_parser = parse_xyz)]
        copter_goal: Option<[f64; 3]>,
        /// Write the plan as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Draw the plan (the paper's Fig. 3) as PNG.
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
        /// Write prior_mean.npy, prior_var.npy, predicted_var.npy and passable.npy here.
        #[arg(long, value_name = "DIR")]
        export: Option<PathBuf>,
    },
    /// The paper's Table I and Table II on a scenario.
    Tables {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Write both tables as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Random-baseline runs per rover start (Table II).
        #[arg(long, default_value_t = 100)]
        runs: usize,
    },
}

fn parse_numbers<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("expected {N} comma-separated numbers, got `{s}`"));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p.parse::<f64>().map_err(|_| format!("`{p}` is not a number"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` is not a finite number"));
        }
    }
    Ok(out)
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    parse_numbers::<2>(s)
}

fn parse_xyz(s: &str) -> Result<[f64; 3], String> {
    parse_numbers::<3>(s)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wheretomap: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn write_json<T: serde::Serialize>(path: &std::path::Path, value: &T) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Plan {
            scenario,
            images,
            camera,
            copter_solver,
            rover_objective,
            rover_start,
            rover_goal,
            copter_start,
            copter_goal,
            json,
            png,
            export,
        } => {
            let overrides = Overrides {
                seed: scenario.seed,
                images,
                camera,
                solver: copter_solver.map(|s| match s {
                    SolverArg::Exact => CopterSolverKind::Exact,
                    SolverArg::Greedy => CopterSolverKind::Greedy,
                    SolverArg::Sampling => CopterSolverKind::Sampling,
                    SolverArg::Random => CopterSolverKind::Random,
                }),
                objective: rover_objective.map(|o| match o {
                    ObjectiveArg::Quantile => RoverObjective::Quantile,
                    ObjectiveArg::Surrogate => RoverObjective::Surrogate,
                }),
                rover_start,
                rover_goal,
                copter_start,
                copter_goal,
            };
            let outputs = PlanOutputs { json, png, export };
            let report = run_plan(scenario.scenario.as_deref(), &overrides, &outputs).map_err(|e| e.to_string())?;
            print!("{}", report.summary());
            Ok(())
        }
        Command::Tables { scenario, json, runs } => {
            let overrides = Overrides { seed: scenario.seed, ..Overrides::default() };
            let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
            let tables = run_tables(scenario.scenario.as_deref(), &overrides, runs, progress).map_err(|e| e.to_string())?;
            print!("{}", tables.render());
            if let Some(path) = json {
                write_json(&path, &tables)?;
            }
            Ok(())
        }
    }
}
