//! `wheretomap tables`: the paper's Table I (observation points and reduction rate for
//! n = 1, 2, 3 with each camera) and Table II (rover starts (10..100, 20) m, n = 1, the
//! proposed planner against the random-mapping baseline averaged over N runs).
//!
//! Every rate is given in two measures, on the same plans: the calibrated `J` (correlated
//! belief) and the paper's own `J_paper` (per-cell quantiles summed), which is the measure
//! the paper's own tables use; the paper's figures are printed beside them.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use wtm_mission::{MissionError, MissionSetup, Overrides, apply_overrides};
use wtm_planner::copter::CopterSolverKind;
use wtm_planner::iteration::{IterationError, Mission};

/// A row of Table I.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// Camera preset.
    pub camera: String,
    /// Images allowed.
    pub n: usize,
    /// The planned images `[x, y, z]`, metres.
    pub observations: Vec<[f64; 3]>,
    /// Reduction rate in the calibrated `J`, percent.
    pub reduction_rate_pct: f64,
    /// Reduction rate in the paper's measure `J_paper`, percent.
    pub paper_reduction_rate_pct: f64,
}

/// A row of Table II.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table2Row {
    /// Rover start, metres.
    pub start: [f64; 2],
    /// Reduction rate of the proposed planner, percent (calibrated `J`).
    pub proposed_pct: f64,
    /// Mean reduction rate of the random-mapping baseline over the runs, percent.
    pub baseline_pct: f64,
    /// Standard deviation of the baseline over the runs, percent.
    pub baseline_std_pct: f64,
    /// Reduction rate of the proposed planner in the paper's measure, percent.
    pub paper_proposed_pct: f64,
    /// Mean reduction rate of the baseline in the paper's measure, percent.
    pub paper_baseline_pct: f64,
}

/// The paper's Table I reduction rates, percent: high-res n = 1, 2, 3, then low-res.
pub const PAPER_TABLE1_PCT: [[f64; 3]; 2] = [[14.15, 27.49, 40.66], [7.35, 14.19, 20.93]];

/// The paper's Table II, percent: (proposed, random baseline) for starts s1..s10.
pub const PAPER_TABLE2_PCT: [(f64, f64); 10] = [
    (13.36, 6.04),
    (14.15, 6.59),
    (15.12, 7.25),
    (15.83, 7.73),
    (16.37, 8.16),
    (16.42, 7.62),
    (15.67, 7.36),
    (18.38, 8.39),
    (18.18, 9.51),
    (18.41, 10.19),
];

/// Both tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tables {
    /// Table I.
    pub table1: Vec<Table1Row>,
    /// Table II.
    pub table2: Vec<Table2Row>,
    /// Baseline runs per start.
    pub runs: usize,
}

/// Why the tables could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TablesError {
    /// Setup failed.
    #[error("{0}")]
    Setup(#[from] MissionError),
    /// Planning failed.
    #[error("{0}")]
    Iteration(#[from] IterationError),
    /// `--runs 0`.
    #[error("--runs must be at least 1")]
    NoRuns,
}

/// The rover starts of Table II, metres.
pub fn table2_starts() -> Vec<[f64; 2]> {
    (1..=10).map(|k| [10.0 * k as f64, 20.0]).collect()
}

fn variant(base: &MissionSetup, o: &Overrides) -> Result<MissionSetup, MissionError> {
    let scenario = apply_overrides(base.scenario.clone(), o)?;
    MissionSetup::from_parts(
        scenario,
        base.scenario_path.clone(),
        base.site.clone(),
        Some(base.settings.objective),
    )
}

/// The reduction rates in both measures.
#[derive(Debug, Clone, Copy, Default)]
struct Rates {
    calibrated: f64,
    paper: f64,
}

fn reduction(setup: &MissionSetup, mission: &mut Mission) -> Result<(Rates, Vec<[f64; 3]>), IterationError> {
    let out = mission.run(&setup.inputs(), &setup.settings)?;
    Ok((
        Rates { calibrated: out.reduction_rate_pct, paper: out.paper_reduction_rate_pct },
        out.plan.observations().iter().map(|o| [o.x, o.y, o.z]).collect(),
    ))
}

/// Computes both tables; `progress` shows a bar on the terminal.
pub fn run_tables(
    scenario: Option<&Path>,
    overrides: &Overrides,
    runs: usize,
    progress: bool,
) -> Result<Tables, TablesError> {
    if runs == 0 {
        return Err(TablesError::NoRuns);
    }
    let base = MissionSetup::load_or_default(scenario, overrides)?;
    let cameras: Vec<String> = base.scenario.cameras.iter().map(|c| c.name.clone()).collect();
    let starts = table2_starts();
    let bar = if progress {
        let b = ProgressBar::new((cameras.len() * 3 + starts.len() * (1 + runs)) as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{prefix:>8} [{bar:40}] {pos}/{len} plans, {elapsed} elapsed, eta {eta}",
        ) {
            b.set_style(style.progress_chars("=> "));
        }
        b
    } else {
        ProgressBar::hidden()
    };

    bar.set_prefix("table I");
    let mut mission = Mission::new(*base.grid(), base.capacities)?;
    let mut table1 = Vec::new();
    for camera in &cameras {
        for n in 1..=3 {
            let setup = variant(
                &base,
                &Overrides { camera: Some(camera.clone()), images: Some(n), ..Overrides::default() },
            )?;
            let (rates, observations) = reduction(&setup, &mut mission)?;
            table1.push(Table1Row {
                camera: camera.clone(),
                n,
                observations,
                reduction_rate_pct: rates.calibrated,
                paper_reduction_rate_pct: rates.paper,
            });
            bar.inc(1);
        }
    }

    // Table II: one job per (start, run); run 0 of each start also does the proposed planner.
    bar.set_prefix("table II");
    let setups: Vec<(MissionSetup, MissionSetup)> = starts
        .iter()
        .map(|&s| {
            let proposed =
                variant(&base, &Overrides { rover_start: Some(s), images: Some(1), ..Overrides::default() })?;
            let mut random = variant(
                &base,
                &Overrides {
                    rover_start: Some(s),
                    images: Some(1),
                    solver: Some(CopterSolverKind::Random),
                    ..Overrides::default()
                },
            )?;
            // The baseline maps once, for the path planned on the prior, then the rover replans.
            random.settings.iteration_cap = 1;
            Ok((proposed, random))
        })
        .collect::<Result<_, MissionError>>()?;
    let jobs = starts.len() * (runs + 1);
    let next = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(4);
    let results: Vec<Result<Vec<(usize, Rates)>, TablesError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| -> Result<Vec<(usize, Rates)>, TablesError> {
                    let mut mission = Mission::new(*base.grid(), base.capacities)?;
                    let mut done = Vec::new();
                    loop {
                        let job = next.fetch_add(1, Ordering::Relaxed);
                        if job >= jobs {
                            return Ok(done);
                        }
                        let (start, run) = (job / (runs + 1), job % (runs + 1));
                        let (proposed, random) = &setups[start];
                        let r = if run == 0 {
                            reduction(proposed, &mut mission)?.0
                        } else {
                            // Each baseline run draws its own random point (seed = run).
                            let mut setup_seed = random.settings;
                            setup_seed.seed = run as u64;
                            let out = mission.run(&random.inputs(), &setup_seed)?;
                            Rates { calibrated: out.reduction_rate_pct, paper: out.paper_reduction_rate_pct }
                        };
                        done.push((job, r));
                        bar.inc(1);
                    }
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Ok(Vec::new()))).collect()
    });
    let mut by_job = vec![Rates { calibrated: f64::NAN, paper: f64::NAN }; jobs];
    for part in results {
        for (job, r) in part? {
            by_job[job] = r;
        }
    }
    bar.finish_and_clear();
    let table2 = starts
        .iter()
        .enumerate()
        .map(|(k, &start)| {
            let row = &by_job[k * (runs + 1)..(k + 1) * (runs + 1)];
            let base = &row[1..];
            let mean = base.iter().map(|r| r.calibrated).sum::<f64>() / runs as f64;
            let var = base.iter().map(|r| (r.calibrated - mean).powi(2)).sum::<f64>() / runs as f64;
            let paper_mean = base.iter().map(|r| r.paper).sum::<f64>() / runs as f64;
            Table2Row {
                start,
                proposed_pct: row[0].calibrated,
                baseline_pct: mean,
                baseline_std_pct: var.sqrt(),
                paper_proposed_pct: row[0].paper,
                paper_baseline_pct: paper_mean,
            }
        })
        .collect();
    Ok(Tables { table1, table2, runs })
}

impl Tables {
    /// The tables as text, laid out like the paper's, each rate in both measures beside the
    /// paper's figure.
    pub fn render(&self) -> String {
        let mut s = String::from(
            "Table I: observation positions (OP) and reduction rates: calibrated J | paper's measure J_paper | the paper\n",
        );
        s.push_str(&format!(
            "{:<10} {:>2}  {:<62} {:>9} {:>9} {:>9}\n",
            "camera", "n", "OP #1 .. #n [m]", "J", "J_paper", "paper"
        ));
        for r in &self.table1 {
            let ops: Vec<String> =
                r.observations.iter().map(|o| format!("({:.1}, {:.1}, {:.1})", o[0], o[1], o[2])).collect();
            let ops = if ops.is_empty() { "-".to_string() } else { ops.join(" ") };
            let paper = match (r.camera.as_str(), r.n) {
                ("high-res", n @ 1..=3) => format!("{:>7.2} %", PAPER_TABLE1_PCT[0][n - 1]),
                ("low-res", n @ 1..=3) => format!("{:>7.2} %", PAPER_TABLE1_PCT[1][n - 1]),
                _ => format!("{:>9}", "-"),
            };
            s.push_str(&format!(
                "{:<10} {:>2}  {:<62} {:>7.2} % {:>7.2} % {paper}\n",
                r.camera, r.n, ops, r.reduction_rate_pct, r.paper_reduction_rate_pct
            ));
        }
        s.push_str(&format!(
            "\nTable II: reduction rates, n = 1, random baseline averaged over {} runs: calibrated J | J_paper | the paper\n",
            self.runs
        ));
        s.push_str(&format!(
            "{:<4} {:<14} {:>10} {:>18} {:>10} {:>10} {:>16}\n",
            "", "rover start", "proposed", "random baseline", "proposed", "random", "paper"
        ));
        for (k, r) in self.table2.iter().enumerate() {
            let paper = PAPER_TABLE2_PCT
                .get(k)
                .filter(|_| (r.start[0] - 10.0 * (k + 1) as f64).abs() < 1e-9 && r.start[1] == 20.0)
                .map_or_else(|| "-".to_string(), |(p, b)| format!("{p:.2} % ({b:.2} %)"));
            s.push_str(&format!(
                "s{:<3} ({:>5.1}, {:>4.1}) {:>8.2} % {:>8.2} % (sd {:.2}) {:>8.2} % {:>8.2} % {:>16}\n",
                k + 1,
                r.start[0],
                r.start[1],
                r.proposed_pct,
                r.baseline_pct,
                r.baseline_std_pct,
                r.paper_proposed_pct,
                r.paper_baseline_pct,
                paper
            ));
        }
        s
    }
}
