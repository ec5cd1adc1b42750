//! `wheretomap bench copter`: the copter solvers on the default scenario's initial rover
//! path.
//!
//! - **Problem:** the default scenario (config/jezero.toml built in; `--quick`:
//!   config/small.toml), its prior, the landing keep-out mask and its initial rover path
//!   (the exact-quantile path on the prior, as step 1 of the iteration plans it). For each n
//!   the flight constraints are the scenario's with `max_images = n`.
//! - **Solvers:** `exact` (branch and bound) for n = 1..3 with the scenario's options (the
//!   target: n = 3 within a second), and for n = 4..8 with a node limit of
//!   [`EXACT_NODE_LIMIT`] (feasible where it proves optimality within it); `greedy` for
//!   n = 1..8 with its gap to exact wherever exact is proven optimal; the paper's `sampling`
//!   (Algorithm 1) and the `random` baseline for comparison.
//! - **Timing:** the median of `reps` calls after one warm-up, in this process; one planner
//!   built up front (the calls allocate nothing). A node-limited exact run (n >= 4) is
//!   timed once. No test asserts a time.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use wtm_mission::{MissionSetup, Overrides, ScenarioPlanning};
use wtm_planner::copter::{CopterPlanner, CopterProblem, CopterSolverKind, SolverOptions};
use wtm_planner::iteration::landing_keep_out;
use wtm_planner::rover::{RoverObjective, RoverPlanner};

/// Node limit of the exact solver beyond n = 3 (full bench; the quick bench uses a tenth).
pub const EXACT_NODE_LIMIT: u64 = 2_000_000;
/// The time target of the exact solver at n = 3, seconds.
pub const EXACT_N3_TARGET_S: f64 = 1.0;

/// Options of `wheretomap bench copter`.
#[derive(Debug, Clone, Default)]
pub struct CopterBenchOptions {
    /// config/small.toml, n up to 4, fewer repetitions (CI).
    pub quick: bool,
    /// Also write the report as JSON to this file.
    pub json: Option<PathBuf>,
}

/// Why the copter bench could not run.
#[derive(Debug, thiserror::Error)]
pub enum CopterBenchError {
    /// The scenario could not be set up.
    #[error("scenario: {0}")]
    Mission(#[from] wtm_mission::MissionError),
    /// The scenario refused a flight constraint.
    #[error("scenario: {0}")]
    Scenario(#[from] wtm_scenario::ScenarioError),
    /// The landing keep-out could not be built.
    #[error("iteration: {0}")]
    Iteration(#[from] wtm_planner::iteration::IterationError),
    /// The rover planner refused the initial path.
    #[error("rover planner: {0}")]
    Rover(#[from] wtm_planner::rover::RoverError),
    /// The copter planner refused a problem.
    #[error("copter planner: {0}")]
    Copter(#[from] wtm_planner::copter::CopterError),
    /// Writing the `--json` report failed.
    #[error(transparent)]
    Report(#[from] wheretomap::report::ReportError),
}

/// One solver at one n.
#[derive(Debug, Clone, Serialize)]
pub struct SolverRun {
    /// `exact`, `greedy`, `sampling` or `random`.
    pub solver: String,
    /// Images allowed.
    pub n: usize,
    /// Median time of one solve, ms.
    pub ms: f64,
    /// Images planned.
    pub images: usize,
    /// The plan's value: the decrease of J on the rover path.
    pub value: f64,
    /// Work: nodes (exact), sets evaluated (greedy), samples (sampling), attempts (random).
    pub nodes: u64,
    /// Proven optimal (exact within its node limit).
    pub proven_optimal: bool,
    /// The node limit the exact solver ran with (`None` for the others).
    pub node_limit: Option<u64>,
    /// Gap to the proven-optimal exact value at the same n, percent of it
    /// (`100 (exact - value) / exact`); `None` where exact is not proven.
    pub gap_to_exact_pct: Option<f64>,
}

/// The report of `wheretomap bench copter`.
#[derive(Debug, Clone, Serialize)]
pub struct CopterBenchReport {
    /// Quick mode.
    pub quick: bool,
    /// Scenario name.
    pub scenario: String,
    /// Cells of the initial rover path.
    pub rover_path_cells: usize,
    /// J of the initial rover path on the prior.
    pub rover_path_j: f64,
    /// Candidates the planner generated (lattice points that see the path, feasible alone).
    pub candidates: usize,
    /// Repetitions per timing (median reported).
    pub reps: usize,
    /// Every run, by solver then n.
    pub runs: Vec<SolverRun>,
    /// Exact at n = 3, ms (the target is within 1 s).
    pub exact_n3_ms: Option<f64>,
    /// `exact_n3_ms <= 1000`.
    pub exact_n3_within_target: Option<bool>,
}

fn name(s: CopterSolverKind) -> String {
    wtm_mission::variant_name(&s)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Runs the copter bench (see the module docs).
pub fn run_copter_bench(opts: &CopterBenchOptions) -> Result<CopterBenchReport, CopterBenchError> {
    let overrides = Overrides::default();
    let setup = if opts.quick {
        MissionSetup::from_toml(
            include_str!("../../config/small.toml"),
            "config/small.toml",
            Path::new("."),
            &overrides,
        )?
    } else {
        MissionSetup::load_or_default(None, &overrides)?
    };
    let (reps, max_n, limit) =
        if opts.quick { (1, 4, EXACT_NODE_LIMIT / 10) } else { (3, 8, EXACT_NODE_LIMIT) };
    let grid = *setup.grid();
    let prior = setup.site.prior.cells();
    let mut mask = vec![0u8; grid.cells()];
    landing_keep_out(&grid, &setup.site.passable, &setup.constraints, &mut mask)?;
    let mut rover = RoverPlanner::new(grid, setup.capacities.max_path_cells);
    let sol = rover.plan(
        &setup.cost,
        prior,
        &mask,
        setup.rover_start,
        setup.rover_goal,
        RoverObjective::Quantile,
    )?;
    let path = sol.path.to_vec();
    let rover_path_j = sol.cost.j;
    let mut caps = setup.capacities.copter;
    caps.max_images = caps.max_images.max(max_n);
    let mut planner = CopterPlanner::new(grid, caps)?;

    let mut runs = Vec::new();
    let mut candidates = 0;
    // (n, value) of every exact run proven optimal.
    let mut exact_proven: Vec<(usize, f64)> = Vec::with_capacity(max_n);
    let solvers = [
        CopterSolverKind::Exact,
        CopterSolverKind::Greedy,
        CopterSolverKind::Sampling,
        CopterSolverKind::Random,
    ];
    for solver in solvers {
        for n in 1..=max_n {
            let constraints = setup.scenario.flight_constraints(n)?;
            let (options, node_limit) = match solver {
                CopterSolverKind::Exact if n <= 3 => (setup.options, Some(setup.options.exact_node_limit)),
                CopterSolverKind::Exact => {
                    (SolverOptions { exact_node_limit: limit, ..setup.options }, Some(limit))
                }
                _ => (setup.options, None),
            };
            let problem = CopterProblem {
                grid: &grid,
                belief: prior,
                texture: Some(&setup.site.texture),
                rover_path: &path,
                cost: &setup.cost,
                camera: &setup.camera,
                constraints: &constraints,
                lattice: &setup.lattice,
                options,
            };
            let seed = setup.settings.seed;
            let t = Instant::now();
            let mut plan = *planner.plan(&problem, solver, seed)?;
            let first_ms = t.elapsed().as_secs_f64() * 1e3;
            // A node-limited exact run takes seconds and is deterministic: timed once (its
            // first call), not repeated.
            let timed = if node_limit == Some(limit) { 0 } else { reps };
            let mut times: Vec<f64> = (0..timed)
                .map(|_| {
                    let t = Instant::now();
                    let r = planner.plan(&problem, solver, seed).copied();
                    let ms = t.elapsed().as_secs_f64() * 1e3;
                    if let Ok(p) = r {
                        plan = p;
                    }
                    ms
                })
                .collect();
            if times.is_empty() {
                times.push(first_ms);
            }
            candidates = candidates.max(plan.candidates);
            if solver == CopterSolverKind::Exact && plan.proven_optimal {
                exact_proven.push((n, plan.value));
            }
            let exact_value = exact_proven.iter().find(|&&(m, _)| m == n).map(|&(_, v)| v);
            let gap_to_exact_pct = match (solver, exact_value) {
                (CopterSolverKind::Exact, _) | (_, None) => None,
                (_, Some(e)) if e > 0.0 => Some(100.0 * (e - plan.value) / e),
                (_, Some(_)) => Some(0.0),
            };
            runs.push(SolverRun {
                solver: name(solver),
                n,
                ms: median(times),
                images: plan.observations().len(),
                value: plan.value,
                nodes: plan.nodes_explored,
                proven_optimal: plan.proven_optimal,
                node_limit,
                gap_to_exact_pct,
            });
        }
    }
    let exact_n3_ms = runs.iter().find(|r| r.solver == "exact" && r.n == 3).map(|r| r.ms);
    let report = CopterBenchReport {
        quick: opts.quick,
        scenario: setup.scenario.site.name.clone(),
        rover_path_cells: path.len(),
        rover_path_j,
        candidates,
        reps,
        runs,
        exact_n3_ms,
        exact_n3_within_target: exact_n3_ms.map(|ms| ms <= EXACT_N3_TARGET_S * 1e3),
    };
    if let Some(path) = &opts.json {
        super::write_report(path, &report)?;
    }
    Ok(report)
}

impl fmt::Display for CopterBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "copter bench{}: {}, initial rover path {} cells (J {:.6}), {} candidates, median of {} run(s)",
            if self.quick { " (quick)" } else { "" },
            self.scenario,
            self.rover_path_cells,
            self.rover_path_j,
            self.candidates,
            self.reps
        )?;
        writeln!(
            f,
            "  {:<9} {:>2} {:>10} {:>6} {:>12} {:>12} {:>7} {:>10}",
            "solver", "n", "ms", "images", "value", "nodes", "proven", "gap %"
        )?;
        for r in &self.runs {
            let gap = r.gap_to_exact_pct.map_or_else(|| "-".to_string(), |g| format!("{g:.2}"));
            writeln!(
                f,
                "  {:<9} {:>2} {:>10.2} {:>6} {:>12.6} {:>12} {:>7} {:>10}",
                r.solver, r.n, r.ms, r.images, r.value, r.nodes, r.proven_optimal, gap
            )?;
        }
        match (self.exact_n3_ms, self.exact_n3_within_target) {
            (Some(ms), Some(ok)) => writeln!(
                f,
                "  exact n = 3: {ms:.1} ms (target <= {:.0} ms): {}",
                EXACT_N3_TARGET_S * 1e3,
                if ok { "within target" } else { "OVER target" }
            ),
            _ => writeln!(f, "  exact n = 3: not run"),
        }
    }
}
