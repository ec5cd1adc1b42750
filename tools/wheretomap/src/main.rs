//! `wheretomap`: where should the copter map, and where should the rover drive?
//!
//! One command for everything a mission planner or researcher runs: `plan` (the rover-copter
//! iteration on a scenario), `tables` (the paper's Tables I and II), `calibrate` (is the
//! p-quantile honest against drawn truths?), and the onboard process set's `launch`,
//! `inject`, `status` and `bench`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use std::time::Duration;

use wheretomap::calibrate::run_calibrate;
use wheretomap::inject::{InjectOptions, InjectTarget, run_inject};
use wheretomap::mission_day::{LaunchOptions, run_mission_day, supervisor_options};
use wheretomap::plan::{PlanOutputs, run_plan};
use wheretomap::tables::run_tables;
use wtm_mission::{MissionSetup, Overrides};
use wtm_planner::copter::CopterSolverKind;
use wtm_planner::rover::RoverObjective;
use wtm_supervisor::read_status;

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
enum PolicyArg {
    Never,
    OneShot,
    Greedy,
    WhenToMap,
    All,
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

/// The mission's overrides of the scenario (`plan`, `calibrate`, `launch`, `serve`; the
/// process set passes them to every process).
#[derive(clap::Args)]
struct MissionArgs {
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
}

impl MissionArgs {
    /// These overrides with the site seed `seed`.
    fn overrides(self, seed: Option<u64>) -> Overrides {
        Overrides {
            seed,
            images: self.images,
            camera: self.camera,
            solver: self.copter_solver.map(solver),
            objective: self.rover_objective.map(objective),
            ..Overrides::default()
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Plan the copter's images and the rover's path on a scenario.
    Plan {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        mission: MissionArgs,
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
        /// Write prior_mean.npy, prior_var.npy, prior_corr_sd.npy, predicted_var.npy,
        /// predicted_corr_sd.npy, texture.npy and passable.npy here.
        #[arg(long, value_name = "DIR")]
        export: Option<PathBuf>,
    },
    /// Launch the supervised process set and run a mission day (the main job).
    Launch {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        mission: MissionArgs,
        /// iceoryx2 domain (default: a fresh unique one).
        #[arg(long, value_name = "NAME")]
        domain: Option<String>,
        /// Process-set configuration (default config/processes.toml, else the built-in one).
        #[arg(long, value_name = "FILE")]
        processes: Option<PathBuf>,
        /// Seed of the synthetic measurements' noise.
        #[arg(long, default_value_t = 1, value_name = "S")]
        inject_seed: u64,
        /// Write the day's summary as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Draw the day (or the campaign) as PNG [default: mission-day.png, or campaign.png
        /// with --campaign].
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
        /// Keep the set running after the day, until Ctrl-C.
        #[arg(long, conflicts_with = "campaign")]
        serve: bool,
        /// Longest wait for each phase (with --campaign: for each step), seconds.
        #[arg(long, default_value_t = 120.0, value_name = "S")]
        timeout: f64,
        /// Run a multi-sol campaign on the process set instead of a mission day
        /// (docs/campaign.md): rover-drive joins the set (config/processes-campaign.toml).
        #[arg(long)]
        campaign: bool,
        /// The campaign's policy.
        #[arg(long, value_enum, default_value = "when-to-map", value_name = "POLICY", requires = "campaign")]
        policy: Option<PolicyArg>,
        /// The campaign's truth draw (0: the scenario's own hidden truth).
        #[arg(long, default_value_t = 0, value_name = "S", requires = "campaign")]
        truth_seed: u64,
        /// At most this many sols (caps campaign.max_sols).
        #[arg(long, value_name = "N", requires = "campaign")]
        sols: Option<u32>,
    },
    /// Start the bare supervised process set (no mission day) and keep it running until
    /// Ctrl-C: measurements come from `inject` or the deployment's own copter.
    Serve {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        mission: MissionArgs,
        /// iceoryx2 domain (default: a fresh unique one, printed at start).
        #[arg(long, value_name = "NAME")]
        domain: Option<String>,
        /// Process-set configuration (default config/processes.toml, else the built-in one).
        #[arg(long, value_name = "FILE")]
        processes: Option<PathBuf>,
    },
    /// Inject synthetic copter measurements into a running set.
    Inject {
        /// The set's iceoryx2 domain.
        #[arg(long, value_name = "NAME")]
        domain: String,
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// Camera preset of the images.
        #[arg(long, value_name = "NAME")]
        camera: Option<String>,
        /// One image at each observation of the current copter plan.
        #[arg(long, conflicts_with_all = ["at", "count"])]
        plan: bool,
        /// One image at this camera position, metres.
        #[arg(long, value_name = "X,Y,Z", value_parser = parse_xyz)]
        at: Option<[f64; 3]>,
        /// A stream of this many images (at --at, or at random points of the map).
        #[arg(long, value_name = "N")]
        count: Option<usize>,
        /// Images per second of the stream (`inf`: as fast as map-fusion answers).
        #[arg(long, default_value_t = 5.0, value_name = "HZ")]
        rate: f64,
        /// Seed of the measurement noise (and of the stream's random points).
        #[arg(long = "inject-seed", default_value_t = 1, value_name = "S")]
        inject_seed: u64,
        /// Longest wait without any answer while measurements are unanswered, seconds.
        #[arg(long, default_value_t = 30.0, value_name = "S")]
        timeout: f64,
        /// Keep the stream's definition and progress in FILE (and FILE.progress), so that
        /// `--resume` can continue it after this injector is stopped or killed.
        #[arg(long, value_name = "FILE")]
        state: Option<PathBuf>,
        /// Continue the stream of --state FILE: the same seqs, positions and readings, from
        /// the first one not answered (its options come from the file).
        #[arg(long, requires = "state", conflicts_with_all = ["plan", "at", "count", "scenario", "camera"])]
        resume: bool,
    },
    /// The processes of a running set: state, restarts, heartbeats, belief, measurements.
    Status {
        /// The set's iceoryx2 domain.
        #[arg(long, value_name = "NAME")]
        domain: String,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Remove what process sets that died without stopping (a killed supervisor, a power
    /// loss) left in shared memory: every domain named like launch's default
    /// (wtm_<pid>_<hex>_<n>) whose naming process is gone and whose nodes are all dead, or
    /// the domains given. Cleans through iceoryx2; a domain with a live node is left alone.
    Clean {
        /// Sweep only this domain (repeatable; for sets launched with --domain).
        #[arg(long, value_name = "NAME")]
        domain: Vec<String>,
        /// Only report what would be removed.
        #[arg(long)]
        dry_run: bool,
        /// Print JSON instead of lines.
        #[arg(long)]
        json: bool,
    },
    /// Benchmarks that print their figures (never asserted): runs `wtm-bench` (the
    /// benchmarks' own binary, beside this one) with these arguments, e.g. `bench rover
    /// --quick`; `bench --help` lists them.
    #[command(disable_help_flag = true)]
    Bench {
        /// `rover`, `flight`, `copter` or `ipc`, and their options.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "ARGS")]
        args: Vec<String>,
    },
    /// A multi-sol campaign in closed loop: the rover drives, the copter flies on a battery
    /// (docs/campaign.md). With --runs, a paired Monte Carlo comparison of the policies.
    Campaign {
        #[command(flatten)]
        scenario: ScenarioArgs,
        /// When the copter flies.
        #[arg(long, value_enum, default_value = "when-to-map", value_name = "POLICY")]
        policy: PolicyArg,
        /// At most this many sols (caps campaign.max_sols).
        #[arg(long, value_name = "N")]
        sols: Option<u32>,
        /// Truth draw: of the campaign (default 0, the scenario's own hidden truth), or the
        /// first of a Monte Carlo (default 1).
        #[arg(long, value_name = "S")]
        truth_seed: Option<u64>,
        /// A Monte Carlo over this many truth draws, every policy on the same draws.
        #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "100")]
        runs: Option<usize>,
        /// Images per sortie (overrides campaign.images_per_sortie).
        #[arg(long, value_name = "N")]
        images: Option<usize>,
        /// Camera preset.
        #[arg(long, value_name = "NAME")]
        camera: Option<String>,
        /// Worker threads of a Monte Carlo (default: every core).
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Write the campaign (or the Monte Carlo) as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// Draw the traverse, the sorties and the battery as PNG (the last policy's).
        #[arg(long, value_name = "FILE")]
        png: Option<PathBuf>,
        /// Write truth.npy, prior_mean.npy and passable.npy here, and the driven path into
        /// the JSON.
        #[arg(long, value_name = "DIR")]
        export: Option<PathBuf>,
    },
    /// Check the plan's p-quantile against truths drawn from the model: the fraction of
    /// draws whose realised cost stays below J must be p.
    Calibrate {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        mission: MissionArgs,
        /// Truth draws.
        #[arg(long, default_value_t = 1000, value_name = "N")]
        runs: usize,
        /// Write the check as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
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

fn solver(s: SolverArg) -> CopterSolverKind {
    match s {
        SolverArg::Exact => CopterSolverKind::Exact,
        SolverArg::Greedy => CopterSolverKind::Greedy,
        SolverArg::Sampling => CopterSolverKind::Sampling,
        SolverArg::Random => CopterSolverKind::Random,
    }
}

fn objective(o: ObjectiveArg) -> RoverObjective {
    match o {
        ObjectiveArg::Quantile => RoverObjective::Quantile,
        ObjectiveArg::Surrogate => RoverObjective::Surrogate,
    }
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
    wheretomap::report::write_json(path, value)
        .map_err(|e| format!("cannot write {}: {}", path.display(), e.cause()))
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Plan {
            scenario,
            mission,
            rover_start,
            rover_goal,
            copter_start,
            copter_goal,
            json,
            png,
            export,
        } => {
            let overrides = Overrides {
                rover_start,
                rover_goal,
                copter_start,
                copter_goal,
                ..mission.overrides(scenario.seed)
            };
            let outputs = PlanOutputs { json, png, export };
            let report =
                run_plan(scenario.scenario.as_deref(), &overrides, &outputs).map_err(|e| e.to_string())?;
            print!("{}", report.summary());
            Ok(())
        }
        Command::Launch {
            scenario,
            mission,
            domain,
            processes,
            inject_seed,
            json,
            png,
            serve,
            timeout,
            campaign,
            policy,
            truth_seed,
            sols,
        } => {
            let overrides = mission.overrides(scenario.seed);
            if campaign {
                let policy = match policy {
                    Some(PolicyArg::Never) => wtm_campaign::Policy::Never,
                    Some(PolicyArg::OneShot) => wtm_campaign::Policy::OneShot,
                    Some(PolicyArg::Greedy) => wtm_campaign::Policy::Greedy,
                    Some(PolicyArg::WhenToMap) | None => wtm_campaign::Policy::WhenToMap,
                    Some(PolicyArg::All) => {
                        return Err("--policy all compares the policies in one process: \
                                    `wheretomap campaign --policy all`; the process set runs one"
                            .into());
                    }
                };
                let opts = wheretomap::campaign_set::CampaignLaunchOptions {
                    scenario: scenario.scenario,
                    overrides,
                    policy,
                    draw: truth_seed,
                    sols,
                    domain,
                    processes,
                    json,
                    png: Some(png.unwrap_or_else(|| PathBuf::from("campaign.png"))),
                    step_timeout: Duration::from_secs_f64(timeout.max(0.1)),
                    bin_dir: None,
                    log: true,
                    progress: false,
                };
                let report = wheretomap::campaign_set::run_campaign_set(&opts).map_err(|e| e.to_string())?;
                print!("{}", report.text);
                return Ok(());
            }
            let opts = LaunchOptions {
                scenario: scenario.scenario,
                overrides,
                domain,
                processes,
                inject_seed,
                json,
                png: Some(png.unwrap_or_else(|| PathBuf::from("mission-day.png"))),
                serve,
                phase_timeout: Duration::from_secs_f64(timeout.max(0.1)),
                bin_dir: None,
                log: true,
            };
            let summary = run_mission_day(&opts).map_err(|e| e.to_string())?;
            print!("{}", summary.text());
            Ok(())
        }
        Command::Serve { scenario, mission, domain, processes } => {
            let opts = LaunchOptions {
                scenario: scenario.scenario,
                overrides: mission.overrides(scenario.seed),
                domain,
                processes,
                log: true,
                ..LaunchOptions::default()
            };
            // The scenario is checked here, so a bad one is one clear error, not three
            // processes failing to start.
            MissionSetup::load_or_default(opts.scenario.as_deref(), &opts.overrides)
                .map_err(|e| e.to_string())?;
            let sup = supervisor_options(&opts).map_err(|e| format!("supervisor: {e}"))?;
            let started =
                |domain: &str| eprintln!("wheretomap: serving in domain {domain}; stop with Ctrl-C");
            let report = wtm_supervisor::serve(sup, started).map_err(|e| format!("supervisor: {e}"))?;
            eprintln!("wheretomap: stopped ({:?})", report.reason);
            Ok(())
        }
        Command::Inject {
            domain,
            scenario,
            camera,
            plan,
            at,
            count,
            rate,
            inject_seed,
            timeout,
            state,
            resume,
        } => {
            if rate.is_nan() || rate <= 0.0 {
                return Err(format!(
                    "--rate {rate}: must be above 0 images per second (inf: as fast as answered)"
                ));
            }
            let overrides = Overrides { seed: scenario.seed, camera, ..Overrides::default() };
            let target = if plan {
                InjectTarget::Plan
            } else {
                match (at, count) {
                    (Some(p), None) => InjectTarget::At(p),
                    (at, Some(n)) => InjectTarget::Stream { at, count: n, rate_hz: rate },
                    (None, None) if resume => InjectTarget::Plan,
                    (None, None) => {
                        return Err("say where: --plan, --at X,Y,Z or --count N (or --resume)".into());
                    }
                }
            };
            let report = run_inject(&InjectOptions {
                domain,
                scenario: scenario.scenario,
                overrides,
                target,
                seed: inject_seed,
                timeout: Duration::from_secs_f64(timeout.max(0.1)),
                state,
                resume,
            })
            .map_err(|e| e.to_string())?;
            println!("{}", report.line());
            Ok(())
        }
        Command::Status { domain, json } => {
            let report = read_status(&domain).map_err(|e| e.to_string())?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
            } else {
                print!("{report}");
            }
            Ok(())
        }
        Command::Clean { domain, dry_run, json } => {
            use wtm_supervisor::sweep;
            for d in &domain {
                wtm_ipc::validate_domain(d).map_err(|e| e.to_string())?;
            }
            let domains: Vec<(String, Option<u32>)> = if domain.is_empty() {
                sweep::unique_domains_in_shm().into_iter().map(|(d, pid)| (d, Some(pid))).collect()
            } else {
                domain.into_iter().map(|d| (d, None)).collect()
            };
            let report = sweep::sweep_domains(&domains, dry_run);
            if json {
                println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
            } else if report.is_empty() {
                println!("no process-set domain found in /dev/shm");
            } else {
                for line in &report {
                    println!("{line}");
                }
            }
            Ok(())
        }
        Command::Bench { args } => {
            let exe = std::env::current_exe().map_err(|e| format!("locating this executable: {e}"))?;
            let bench = exe.with_file_name("wtm-bench");
            let status = std::process::Command::new(&bench).args(&args).status().map_err(|e| {
                format!(
                    "cannot run {}: {e} (build it with `cargo build --release -p wtm-benches`)",
                    bench.display()
                )
            })?;
            if status.success() { Ok(()) } else { Err(format!("wtm-bench exited with {status}")) }
        }
        Command::Campaign {
            scenario,
            policy,
            sols,
            truth_seed,
            runs,
            images,
            camera,
            threads,
            json,
            png,
            export,
        } => {
            use wheretomap::campaign::{CampaignOptions, PolicyChoice, run_campaign};
            use wtm_campaign::Policy;
            let policy = match policy {
                PolicyArg::Never => PolicyChoice::One(Policy::Never),
                PolicyArg::OneShot => PolicyChoice::One(Policy::OneShot),
                PolicyArg::Greedy => PolicyChoice::One(Policy::Greedy),
                PolicyArg::WhenToMap => PolicyChoice::One(Policy::WhenToMap),
                PolicyArg::All => PolicyChoice::All,
            };
            let opts = CampaignOptions {
                scenario: scenario.scenario,
                overrides: Overrides { seed: scenario.seed, images, camera, ..Overrides::default() },
                policy,
                sols,
                truth_seed,
                runs,
                json,
                png,
                export,
                progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
                workers: threads,
            };
            let (text, _) = run_campaign(&opts).map_err(|e| e.to_string())?;
            print!("{text}");
            Ok(())
        }
        Command::Calibrate { scenario, mission, runs, json } => {
            let overrides = mission.overrides(scenario.seed);
            let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
            let report = run_calibrate(scenario.scenario.as_deref(), &overrides, runs, progress)
                .map_err(|e| e.to_string())?;
            print!("{}", report.render());
            if let Some(path) = json {
                write_json(&path, &report)?;
            }
            Ok(())
        }
        Command::Tables { scenario, json, runs } => {
            let overrides = Overrides { seed: scenario.seed, ..Overrides::default() };
            let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
            let tables = run_tables(scenario.scenario.as_deref(), &overrides, runs, progress)
                .map_err(|e| e.to_string())?;
            print!("{}", tables.render());
            if let Some(path) = json {
                write_json(&path, &tables)?;
            }
            Ok(())
        }
    }
}
