//! `wheretomap campaign`: the multi-sol campaign in closed loop (docs/campaign.md), one run
//! or a paired Monte Carlo comparison of the policies over truth draws.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use wtm_belief::{BeliefCell, Grid};
use wtm_campaign::{
    Campaign, CampaignError, CampaignSettings, CampaignState, Decision, Policy, SolRecord, truth_for,
};
use wtm_mission::{MissionError, MissionSetup, Overrides};
use wtm_scenario::ScenarioError;

use crate::report::{GridJson, ModelJson, ObservationJson, path_metres};

/// Which policies a command runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyChoice {
    /// One policy.
    One(Policy),
    /// Every policy, on the same truth draws.
    All,
}

impl PolicyChoice {
    /// The policies, in report order.
    pub fn policies(self) -> Vec<Policy> {
        match self {
            PolicyChoice::One(p) => vec![p],
            PolicyChoice::All => Policy::ALL.to_vec(),
        }
    }
}

/// What `wheretomap campaign` was asked.
#[derive(Debug, Clone)]
pub struct CampaignOptions {
    /// `--scenario` (default: the built-in one).
    pub scenario: Option<PathBuf>,
    /// `--seed` and the other overrides.
    pub overrides: Overrides,
    /// `--policy`.
    pub policy: PolicyChoice,
    /// `--sols N`: at most this many sols.
    pub sols: Option<u32>,
    /// `--truth-seed S`: the truth draw of a single campaign (default 0, the scenario's own
    /// hidden truth), or the first draw of a Monte Carlo (default 1).
    pub truth_seed: Option<u64>,
    /// `--runs N`: a Monte Carlo of N truth draws.
    pub runs: Option<usize>,
    /// `--json FILE`.
    pub json: Option<PathBuf>,
    /// `--png FILE`.
    pub png: Option<PathBuf>,
    /// `--export DIR`.
    pub export: Option<PathBuf>,
    /// Show a progress bar (on a terminal).
    pub progress: bool,
    /// Worker threads of a Monte Carlo (default: the machine's cores).
    pub workers: Option<usize>,
}

/// Why the command failed.
#[derive(Debug, thiserror::Error)]
pub enum CampaignCliError {
    /// The scenario or the overrides are invalid.
    #[error("{0}")]
    Setup(#[from] MissionError),
    /// A raster or a truth draw failed.
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// A campaign step failed.
    #[error("{0}")]
    Campaign(#[from] CampaignError),
    /// `--runs 0`, or options that do not go together.
    #[error("{0}")]
    Usage(String),
    /// An output could not be written.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// File.
        path: String,
        /// Why.
        reason: String,
    },
    /// The picture could not be drawn.
    #[error("{0}")]
    Render(#[from] crate::render::RenderError),
}

/// One sol in the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolJson {
    /// The sol, from 1.
    pub sol: u32,
    /// The rover's cell `[ix, iy]` at the end of the sol's drive.
    pub rover_cell: [u32; 2],
    /// Its centre, metres.
    pub rover_m: [f64; 2],
    /// Metres driven this sol.
    pub driven_m: f64,
    /// Charge on the morning, Wh.
    pub battery_wh: f64,
    /// Charge the next morning, Wh.
    pub battery_end_wh: f64,
    /// Whether the copter flew.
    pub flew: bool,
    /// The sortie's images (empty when it did not fly).
    pub observations: Vec<ObservationJson>,
    /// The sortie: budget, time, energy, value, flight path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sortie: Option<SortieJson>,
    /// Rover plans made this sol.
    pub rover_plans: u32,
    /// The when-to-map programme's best total variance reduction from this sol.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schedule_value: Option<f64>,
    /// `J` of the rest of the traverse as planned when the rover set off this sol.
    pub j_planned: f64,
    /// `tr(W P)` at the end of the sol: the realized cost so far.
    pub omega_true_so_far: f64,
}

/// A sortie in the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SortieJson {
    /// Budget it was planned with, s.
    pub budget_s: f64,
    /// Flight time, s.
    pub duration_s: f64,
    /// Energy, Wh.
    pub energy_wh: f64,
    /// Predicted decrease of the rest of the traverse's `J`.
    pub value: f64,
    /// Take-off, images, landing, metres.
    pub flight_path: Vec<[f64; 3]>,
    /// Flight path length, metres.
    pub flight_length_m: f64,
}

/// One campaign in the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignJson {
    /// The grid.
    pub grid: GridJson,
    /// The cost model (as in `plan`).
    pub model: ModelJson,
    /// The policy.
    pub policy: String,
    /// The truth draw (0: the scenario's own).
    pub truth_seed: u64,
    /// Every sol.
    pub sols: Vec<SolJson>,
    /// `tr(W P)` at the end: the realized terminal cost.
    pub omega_true: f64,
    /// `J` of the first plan, on the prior: the campaign's promise before it learns
    /// anything.
    pub j_initial: f64,
    /// Sorties flown.
    pub flights: u32,
    /// Energy of all sorties, Wh.
    pub energy_wh: f64,
    /// Whether the rover reached its goal within the sols.
    pub reached_goal: bool,
    /// The fingerprint of the final fused belief (`wtm_belief::fingerprint`, as `launch`
    /// prints it): the prior and every image and rover reading the campaign fused.
    pub belief_sha256: String,
    /// The driven path, cell centres in metres, start first (with `--export`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub driven_path: Option<Vec<[f64; 2]>>,
}

/// A confidence interval's two ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairedDiff {
    /// Mean of `Omega_policy - Omega_when_to_map` over the paired runs.
    pub mean: f64,
    /// Its 95 % confidence interval (Student t).
    pub ci95: [f64; 2],
}

/// One policy's Monte Carlo figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyStats {
    /// The policy.
    pub policy: String,
    /// Mean `Omega_true`.
    pub mean: f64,
    /// 95th percentile of `Omega_true` (nearest rank).
    pub p95: f64,
    /// Mean sorties flown.
    pub flights_mean: f64,
    /// Mean sortie energy, Wh.
    pub energy_wh_mean: f64,
    /// Fraction of runs with `Omega_true <= j_initial`.
    pub within_j_initial: f64,
    /// Paired difference to when-to-map (absent when it did not run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diff_to_when_to_map: Option<PairedDiff>,
    /// `Omega_true` of every run, in run order.
    pub omega_true: Vec<f64>,
}

/// The Monte Carlo JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonteCarloJson {
    /// The grid.
    pub grid: GridJson,
    /// The cost model.
    pub model: ModelJson,
    /// Runs (truth draws).
    pub runs: usize,
    /// The first truth draw; run `k` uses draw `first_truth_seed + k`.
    pub first_truth_seed: u64,
    /// `J` of the first plan on the prior (the same for every draw).
    pub j_initial: f64,
    /// Per policy.
    pub policies: Vec<PolicyStats>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// What the command produced.
#[derive(Debug, Clone)]
pub enum CampaignOutput {
    /// One campaign per policy on one truth draw.
    Single(Vec<CampaignJson>),
    /// A Monte Carlo.
    MonteCarlo(Box<MonteCarloJson>),
}

fn rows(m: &nalgebra::Matrix6<f64>) -> [[f64; 6]; 6] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn model_json(setup: &MissionSetup) -> ModelJson {
    let (x, y) = setup.grid().centre_of(setup.rover_start);
    ModelJson {
        quantile_p: setup.cost.quantile_p(),
        z_p: setup.cost.z_p(),
        sigma_unit: rows(setup.cost.sigma_unit()),
        weight: rows(setup.cost.weight()),
        p0: rows(setup.cost.p0()),
        rover_start: [x, y],
        correlation_m: setup.cost.correlation().length_m(),
    }
}

fn grid_json(g: &Grid) -> GridJson {
    GridJson { width: g.width, height: g.height, resolution_m: g.resolution_m }
}

/// The JSON of one sol.
pub fn sol_json(grid: &Grid, r: &SolRecord) -> SolJson {
    let (ix, iy) = grid.coords(r.rover_cell);
    let (x, y) = grid.centre(ix, iy);
    SolJson {
        sol: r.sol,
        rover_cell: [ix, iy],
        rover_m: [x, y],
        driven_m: r.driven_m,
        battery_wh: r.battery_wh,
        battery_end_wh: r.battery_end_wh,
        flew: r.flew,
        observations: r
            .sortie
            .iter()
            .flat_map(|s| s.observations.iter().map(ObservationJson::from))
            .collect(),
        sortie: r.sortie.as_ref().map(|s| SortieJson {
            budget_s: s.budget_s,
            duration_s: s.duration_s,
            energy_wh: s.energy_wh,
            value: s.value,
            flight_path: s.flight_path.clone(),
            flight_length_m: s.flight_length_m,
        }),
        rover_plans: r.rover_plans,
        schedule_value: r.schedule_value,
        j_planned: r.j_planned,
        omega_true_so_far: r.omega_true_so_far,
    }
}

/// The JSON of a finished campaign whose final fused belief is `belief`.
pub fn campaign_json(
    setup: &MissionSetup,
    state: &CampaignState,
    belief: &[BeliefCell],
    with_path: bool,
) -> CampaignJson {
    let grid = *setup.grid();
    CampaignJson {
        grid: grid_json(&grid),
        model: model_json(setup),
        policy: state.policy.name().to_string(),
        truth_seed: state.draw,
        sols: state.records.iter().map(|r| sol_json(&grid, r)).collect(),
        omega_true: state.track.omega(setup.cost.weight()),
        j_initial: state.j_initial.unwrap_or(f64::NAN),
        flights: state.flights,
        energy_wh: state.energy_wh,
        reached_goal: state.at_goal(setup),
        belief_sha256: wtm_belief::fingerprint_hex(&wtm_belief::fingerprint(belief)),
        driven_path: with_path.then(|| path_metres(&grid, &state.track.driven)),
    }
}

/// The line printed for a sol.
pub fn sol_line(grid: &Grid, r: &SolRecord) -> String {
    let (x, y) = grid.centre_of(r.rover_cell);
    let flight = match &r.sortie {
        Some(s) => {
            let images: Vec<String> =
                s.observations.iter().map(|o| format!("({:.1}, {:.1}, {:.1})", o.x, o.y, o.z)).collect();
            format!("flew {:.0} s, {:.2} Wh: {}", s.duration_s, s.energy_wh, images.join(" "))
        }
        None => "no flight".to_string(),
    };
    format!(
        "sol {:>2}: rover ({:>5.1}, {:>5.1}) m, drove {:>5.1} m, battery {:>5.2} -> {:>5.2} Wh, {}; J planned {:.4}, Omega so far {:.4}",
        r.sol, x, y, r.driven_m, r.battery_wh, r.battery_end_wh, flight, r.j_planned, r.omega_true_so_far
    )
}

/// Runs `wheretomap campaign`: writes the outputs and returns the report's text.
pub fn run_campaign(opts: &CampaignOptions) -> Result<(String, CampaignOutput), CampaignCliError> {
    let t = Instant::now();
    let setup = MissionSetup::load_or_default(opts.scenario.as_deref(), &opts.overrides)?;
    let settings = CampaignSettings::new(&setup, opts.sols, opts.overrides.images)?;
    if let Some(runs) = opts.runs {
        if runs == 0 {
            return Err(CampaignCliError::Usage("--runs must be at least 1".into()));
        }
        if opts.png.is_some() || opts.export.is_some() {
            return Err(CampaignCliError::Usage(
                "--png and --export draw or write one campaign; leave out --runs for them".into(),
            ));
        }
        let mc = monte_carlo(&setup, &settings, opts, runs)?;
        let mc = MonteCarloJson { seconds: t.elapsed().as_secs_f64(), ..mc };
        if let Some(path) = &opts.json {
            write_json(path, &mc)?;
        }
        return Ok((monte_carlo_text(&setup, &mc), CampaignOutput::MonteCarlo(Box::new(mc))));
    }
    let draw = opts.truth_seed.unwrap_or(0);
    let grid = *setup.grid();
    let mut truth = vec![0.0f32; grid.cells()];
    truth_for(&setup, &mut None, draw, &mut truth)?;
    let mut campaign = Campaign::new(&setup, &settings)?;
    let mut text = format!(
        "scenario {} (seed {}), truth draw {draw}; {} images per sortie, {} m per sol, battery {:.1} Wh (reserve {:.1}, +{:.1} per sol)\n",
        setup.scenario.site.name,
        setup.scenario.site.seed,
        settings.config.images_per_sortie,
        settings.config.drive_per_sol_m,
        settings.energy.capacity.wh(),
        settings.energy.reserve.wh(),
        settings.energy.recharge.wh()
    );
    let mut reports = Vec::new();
    let mut states = Vec::new();
    for policy in opts.policy.policies() {
        let started = Instant::now();
        let mut state = CampaignState::new(&setup, &settings, policy, draw);
        let mut belief: Vec<BeliefCell> = setup.site.prior.cells().to_vec();
        text.push_str(&format!("policy {}:\n", policy.name()));
        campaign.run(&setup, &settings, &mut state, &mut belief, &truth, None, |r, _| {
            let line = sol_line(&grid, r);
            if opts.progress {
                eprintln!("{line}");
            }
            text.push_str(&line);
            text.push('\n');
        })?;
        let json = campaign_json(&setup, &state, &belief, opts.export.is_some());
        text.push_str(&format!(
            "  Omega_true {:.4} (J_initial {:.4}), {} flight(s), {:.2} Wh, {}; {:.2} s\n",
            json.omega_true,
            json.j_initial,
            json.flights,
            json.energy_wh,
            if json.reached_goal {
                "goal reached".to_string()
            } else {
                format!("goal not reached in {} sols", json.sols.len())
            },
            started.elapsed().as_secs_f64()
        ));
        reports.push(json);
        states.push(state);
    }
    if let Some(path) = &opts.json {
        if let [one] = reports.as_slice() {
            write_json(path, one)?;
        } else {
            write_json(path, &serde_json::json!({ "truth_seed": draw, "campaigns": reports }))?;
        }
    }
    if let Some(path) = &opts.png {
        let state = &states[states.len() - 1];
        crate::campaign_render::write_campaign_png(path, &setup, &settings, state, campaign.mask())?;
    }
    if let Some(dir) = &opts.export {
        export(dir, &setup, &truth, campaign.mask())?;
    }
    Ok((text, CampaignOutput::Single(reports)))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), CampaignCliError> {
    crate::report::write_json(path, value)
        .map_err(|e| CampaignCliError::Write { path: path.display().to_string(), reason: e.cause() })
}

fn export(dir: &Path, setup: &MissionSetup, truth: &[f32], mask: &[u8]) -> Result<(), CampaignCliError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| CampaignCliError::Write { path: dir.display().to_string(), reason: e.to_string() })?;
    let grid = setup.grid();
    let mean: Vec<f32> = setup.site.prior.cells().iter().map(|c| c.mean).collect();
    wtm_scenario::write_npy_f32(&dir.join("truth.npy"), grid, truth)?;
    wtm_scenario::write_npy_f32(&dir.join("prior_mean.npy"), grid, &mean)?;
    wtm_scenario::write_npy_u8(&dir.join("passable.npy"), grid, mask)?;
    Ok(())
}

/// What a Monte Carlo worker returns: its runs' results, by run.
type WorkerResult = Result<Vec<(usize, Vec<RunResult>)>, CampaignCliError>;

/// One run of the Monte Carlo: `Omega_true`, flights and energy per policy.
#[derive(Debug, Clone, Copy, Default)]
struct RunResult {
    omega: f64,
    flights: u32,
    energy_wh: f64,
}

fn monte_carlo(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    opts: &CampaignOptions,
    runs: usize,
) -> Result<MonteCarloJson, CampaignCliError> {
    let policies = opts.policy.policies();
    let first_draw = opts.truth_seed.unwrap_or(1);
    let prior = setup.site.prior.cells();
    // What does not depend on the draw: each policy's first morning (its plan on the prior
    // and its sol-1 decision), made once.
    let mut campaign = Campaign::new(setup, settings)?;
    let mut firsts: Vec<(CampaignState, Decision)> = Vec::new();
    for &p in &policies {
        let mut state = CampaignState::new(setup, settings, p, 0);
        let d = campaign.first_decision(setup, settings, &mut state, prior)?;
        firsts.push((state, d));
    }
    drop(campaign);
    let j_initial = firsts[0].0.j_initial.unwrap_or(f64::NAN);
    let bar = if opts.progress {
        let b = ProgressBar::new(runs as u64);
        if let Ok(style) =
            ProgressStyle::with_template("campaign [{bar:40}] {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b
    } else {
        ProgressBar::hidden()
    };
    let next = AtomicUsize::new(0);
    let workers =
        opts.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let results: Vec<WorkerResult> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers.min(runs))
            .map(|_| {
                scope.spawn(|| -> WorkerResult {
                    let mut campaign = Campaign::new(setup, settings)?;
                    let mut sampler = None;
                    let mut truth = vec![0.0f32; prior.len()];
                    let mut done = Vec::new();
                    loop {
                        let run = next.fetch_add(1, Ordering::Relaxed);
                        if run >= runs {
                            return Ok(done);
                        }
                        let draw = first_draw + run as u64;
                        truth_for(setup, &mut sampler, draw, &mut truth)?;
                        let starts: Vec<(CampaignState, Decision)> = firsts
                            .iter()
                            .map(|(s, d)| {
                                let mut s = s.clone();
                                s.draw = draw;
                                (s, *d)
                            })
                            .collect();
                        let ends = campaign.run_shared(setup, settings, &starts, prior, &truth)?;
                        let per_policy: Vec<RunResult> = ends
                            .iter()
                            .map(|state| RunResult {
                                omega: state.track.omega(setup.cost.weight()),
                                flights: state.flights,
                                energy_wh: state.energy_wh,
                            })
                            .collect();
                        done.push((run, per_policy));
                        bar.inc(1);
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(CampaignCliError::Usage("a Monte Carlo worker panicked".into())))
            })
            .collect()
    });
    let mut by_run: Vec<Vec<RunResult>> = vec![Vec::new(); runs];
    for part in results {
        for (run, r) in part? {
            by_run[run] = r;
        }
    }
    bar.finish_and_clear();
    let wtm = policies.iter().position(|&p| p == Policy::WhenToMap);
    let stats = policies
        .iter()
        .enumerate()
        .map(|(k, &p)| {
            let omega: Vec<f64> = by_run.iter().map(|r| r[k].omega).collect();
            let n = omega.len() as f64;
            let mut sorted = omega.clone();
            sorted.sort_by(f64::total_cmp);
            let rank = ((0.95 * n).ceil() as usize).clamp(1, sorted.len()) - 1;
            PolicyStats {
                policy: p.name().to_string(),
                mean: omega.iter().sum::<f64>() / n,
                p95: sorted[rank],
                flights_mean: by_run.iter().map(|r| r[k].flights as f64).sum::<f64>() / n,
                energy_wh_mean: by_run.iter().map(|r| r[k].energy_wh).sum::<f64>() / n,
                within_j_initial: omega.iter().filter(|&&o| o <= j_initial).count() as f64 / n,
                diff_to_when_to_map: wtm.map(|w| {
                    let d: Vec<f64> = by_run.iter().map(|r| r[k].omega - r[w].omega).collect();
                    paired(&d)
                }),
                omega_true: omega,
            }
        })
        .collect();
    Ok(MonteCarloJson {
        grid: grid_json(setup.grid()),
        model: model_json(setup),
        runs,
        first_truth_seed: first_draw,
        j_initial,
        policies: stats,
        seconds: 0.0,
    })
}

/// Mean and 95 % confidence interval (Student t) of paired differences.
pub fn paired(d: &[f64]) -> PairedDiff {
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    if d.len() < 2 {
        return PairedDiff { mean, ci95: [f64::NAN, f64::NAN] };
    }
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let half = student_t_975(n - 1.0) * (var / n).sqrt();
    PairedDiff { mean, ci95: [mean - half, mean + half] }
}

/// The 0.975 quantile of Student's t with `nu` degrees of freedom (Abramowitz and Stegun
/// 26.7.5, four terms; within 1e-3 of the tables from nu = 5, exact in the limit).
pub fn student_t_975(nu: f64) -> f64 {
    let z: f64 = 1.959_963_984_540_054;
    let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
    z + (z3 + z) / (4.0 * nu)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * nu * nu)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * nu.powi(3))
}

fn monte_carlo_text(setup: &MissionSetup, mc: &MonteCarloJson) -> String {
    let mut s = format!(
        "scenario {} (seed {}): {} paired runs on truth draws {}..{}, J_initial {:.4}; {:.1} s\n",
        setup.scenario.site.name,
        setup.scenario.site.seed,
        mc.runs,
        mc.first_truth_seed,
        mc.first_truth_seed + mc.runs as u64 - 1,
        mc.j_initial,
        mc.seconds
    );
    s.push_str(&format!(
        "{:<12} {:>10} {:>10} {:>8} {:>10} {:>10}  {}\n",
        "policy",
        "mean Omega",
        "p95 Omega",
        "flights",
        "energy Wh",
        "<= J_init",
        "Omega - Omega(when-to-map): mean [95 % CI]"
    ));
    for p in &mc.policies {
        let diff = match &p.diff_to_when_to_map {
            Some(_) if p.policy == Policy::WhenToMap.name() => "-".to_string(),
            Some(d) => format!("{:+.5} [{:+.5}, {:+.5}]", d.mean, d.ci95[0], d.ci95[1]),
            None => "-".to_string(),
        };
        s.push_str(&format!(
            "{:<12} {:>10.5} {:>10.5} {:>8.2} {:>10.2} {:>9.0} %  {}\n",
            p.policy,
            p.mean,
            p.p95,
            p.flights_mean,
            p.energy_wh_mean,
            100.0 * p.within_j_initial,
            diff
        ));
    }
    s
}
