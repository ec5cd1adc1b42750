//! The JSON a plan is written as (`wheretomap plan --json`, and the `plan` part of the
//! mission-day summary). Paths list cell centres in metres, start first, goal last.

use std::path::Path;

use serde::{Deserialize, Serialize};
use wtm_belief::Grid;
use wtm_mission::{MissionSetup, variant_name};
use wtm_planner::PathCost;
use wtm_planner::copter::{CopterPlan, Observation};
use wtm_planner::iteration::{IterationOutcome, StageTimes};

/// Writing a JSON output file (`--json` of every command) failed.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Writing the file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Serialising the value failed.
    #[error("serialising the report: {0}")]
    Json(#[from] serde_json::Error),
}

impl ReportError {
    /// The cause alone, without the file (for errors that name the file themselves).
    pub fn cause(&self) -> String {
        match self {
            ReportError::Io { source, .. } => source.to_string(),
            ReportError::Json(e) => e.to_string(),
        }
    }
}

/// Writes `value` to `path` as pretty JSON: the one writer of every `--json` output.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), ReportError> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text).map_err(|source| ReportError::Io { path: path.display().to_string(), source })
}

/// `grid`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridJson {
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell side, metres.
    pub resolution_m: f64,
}

/// `model`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelJson {
    /// The quantile p.
    pub quantile_p: f64,
    /// `z_p = Phi^{-1}(p)`.
    pub z_p: f64,
    /// `Sigma_unit`, row-major 6x6.
    pub sigma_unit: [[f64; 6]; 6],
    /// `W`, row-major 6x6.
    pub weight: [[f64; 6]; 6],
    /// `P0`, row-major 6x6.
    pub p0: [[f64; 6]; 6],
    /// Rover start, metres (centre of the start cell).
    pub rover_start: [f64; 2],
    /// `l`, the correlation length of the belief's errors, metres (0: independent cells).
    pub correlation_m: f64,
}

/// `truth`: how the scenario's hidden ground truth was drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthJson {
    /// Correlation length the truth was drawn with, metres (the model's unless the scenario
    /// sets `site.truth_correlation_m`; `null` when the truth was read from a raster).
    pub correlation_m: Option<f64>,
    /// Fraction of cells whose drawn truth the clamp at the floor raised.
    pub clamped_fraction: f64,
}

/// `cost`: mean, variances and p-quantiles of the terminal cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CostJson {
    /// `M`.
    pub mean: f64,
    /// `V`, exact under the correlated belief.
    pub var: f64,
    /// `V_plan`, the additive approximation the rover search optimises.
    pub var_plan: f64,
    /// `J = M + z_p sqrt(V)`, the calibrated p-quantile.
    pub j: f64,
    /// `J_plan = M + z_p sqrt(V_plan)`.
    pub j_plan: f64,
    /// `J_paper = tr(W P0) + sum c_i (mu_i + z_p sqrt(var_i))`, the paper's measure.
    pub paper_j: f64,
}

impl From<PathCost> for CostJson {
    fn from(c: PathCost) -> Self {
        Self { mean: c.mean, var: c.var, var_plan: c.var_plan, j: c.j, j_plan: c.j_plan, paper_j: c.paper_j }
    }
}

/// A rover path with its cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoverJson {
    /// Cell centres, metres, start first.
    pub rover_path: Vec<[f64; 2]>,
    /// Its cost.
    pub cost: CostJson,
    /// The paper's surrogate path's cost on the same belief (quantile objective only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surrogate_cost: Option<CostJson>,
}

/// One observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObservationJson {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Altitude, metres.
    pub z: f64,
    /// Footprint side, metres.
    pub footprint_side_m: f64,
    /// Noise variance.
    pub noise_var: f64,
}

impl From<&Observation> for ObservationJson {
    fn from(o: &Observation) -> Self {
        Self { x: o.x, y: o.y, z: o.z, footprint_side_m: o.footprint_side_m, noise_var: o.noise_var }
    }
}

/// `copter`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CopterJson {
    /// The planned images, in flight order.
    pub observations: Vec<ObservationJson>,
    /// Take-off, images, landing, metres.
    pub flight_path: Vec<[f64; 3]>,
    /// Length of the flight path, metres.
    pub flight_length_m: f64,
    /// The budget's length limit for this many images, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_flight_length_m: Option<f64>,
    /// Decrease of J on the rover path it was planned for.
    pub value: f64,
    /// Solver used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
    /// Why the plan has (or lacks) images.
    pub status: String,
    /// Candidates considered.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub candidates: Option<usize>,
    /// Whether proven optimal over the lattice.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub proven_optimal: Option<bool>,
}

impl From<&CopterPlan> for CopterJson {
    fn from(p: &CopterPlan) -> Self {
        Self {
            observations: p.observations().iter().map(ObservationJson::from).collect(),
            flight_path: p.flight_path().to_vec(),
            flight_length_m: p.flight_length_m,
            max_flight_length_m: Some(p.max_flight_length_m),
            value: p.value,
            solver: Some(variant_name(&p.solver)),
            status: variant_name(&p.status),
            candidates: Some(p.candidates),
            proven_optimal: Some(p.proven_optimal),
        }
    }
}

/// `final`: the last rover path and the copter plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalJson {
    /// Cell centres, metres.
    pub rover_path: Vec<[f64; 2]>,
    /// Cost on the final predicted belief.
    pub cost: CostJson,
    /// The surrogate path's cost on the same belief (quantile objective only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surrogate_cost: Option<CostJson>,
    /// The copter plan.
    pub copter: CopterJson,
}

/// One pass of the iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationJson {
    /// The plan's images `[x, y, z]`.
    pub observations: Vec<[f64; 3]>,
    /// The plan's value on the path it was made for.
    pub plan_value: f64,
    /// J of the rover path planned on that plan's predicted belief.
    pub rover_j: f64,
}

/// `timing_ms`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingJson {
    /// Everything, site building included.
    pub total: f64,
    /// Building the site from the scenario.
    pub site: f64,
    /// The iteration.
    pub iteration: f64,
    /// Rover solves.
    pub rover: f64,
    /// Copter solves.
    pub copter: f64,
    /// Predictive updates.
    pub predict: f64,
}

/// What the run was asked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunJson {
    /// Scenario name.
    pub scenario: String,
    /// Site seed.
    pub seed: u64,
    /// Camera preset.
    pub camera: String,
    /// Images allowed.
    pub images: usize,
    /// Copter solver.
    pub copter_solver: String,
    /// Rover objective.
    pub rover_objective: String,
}

/// The whole plan report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanReport {
    /// The grid.
    pub grid: GridJson,
    /// The cost model.
    pub model: ModelJson,
    /// The hidden ground truth.
    pub truth: TruthJson,
    /// What was asked.
    pub run: RunJson,
    /// The first rover path, on the prior.
    pub initial: RoverJson,
    /// The final rover path and copter plan.
    #[serde(rename = "final")]
    pub final_: FinalJson,
    /// Copter plans made (the last one, when converged, is the one that did not change).
    pub iterations: usize,
    /// Whether the copter plan stopped changing before the cap.
    pub converged: bool,
    /// Each pass.
    pub iteration_trace: Vec<IterationJson>,
    /// `100 (J_initial - J_final) / J_initial`.
    pub reduction_rate_pct: f64,
    /// The same in the paper's measure: `100 (J_paper_initial - J_paper_final) /
    /// J_paper_initial`.
    pub paper_reduction_rate_pct: f64,
    /// Wall-clock times, milliseconds (vary run to run; everything else is deterministic).
    pub timing_ms: TimingJson,
}

/// `J`, `J_paper`, `M`, `V` and `V / V_plan` of a cost, for the summaries.
pub fn cost_line(c: &CostJson) -> String {
    format!(
        "J = {:.6}, J_paper = {:.6} (M = {:.6}, V = {:.3e}, V / V_plan = {:.3})",
        c.j,
        c.paper_j,
        c.mean,
        c.var,
        c.var / c.var_plan
    )
}

/// Cell centres of a path, metres.
pub fn path_metres(grid: &Grid, path: &[u32]) -> Vec<[f64; 2]> {
    path.iter()
        .map(|&i| {
            let (x, y) = grid.centre_of(i);
            [x, y]
        })
        .collect()
}

fn rows(m: &nalgebra::Matrix6<f64>) -> [[f64; 6]; 6] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

impl PlanReport {
    /// Builds the report of one iteration on `setup`.
    pub fn new(setup: &MissionSetup, out: &IterationOutcome<'_>, site_ns: u64, total_ns: u64) -> Self {
        let grid = *setup.grid();
        let times: StageTimes = out.times;
        Self {
            grid: GridJson { width: grid.width, height: grid.height, resolution_m: grid.resolution_m },
            model: ModelJson {
                quantile_p: setup.cost.quantile_p(),
                z_p: setup.cost.z_p(),
                sigma_unit: rows(setup.cost.sigma_unit()),
                weight: rows(setup.cost.weight()),
                p0: rows(setup.cost.p0()),
                rover_start: {
                    let (x, y) = grid.centre_of(setup.rover_start);
                    [x, y]
                },
                correlation_m: setup.cost.correlation().length_m(),
            },
            truth: TruthJson {
                correlation_m: setup
                    .scenario
                    .site
                    .truth_npy
                    .is_none()
                    .then(|| setup.scenario.truth_correlation_m()),
                clamped_fraction: setup.site.truth_clamped_fraction,
            },
            run: RunJson {
                scenario: setup.scenario.site.name.clone(),
                seed: setup.scenario.site.seed,
                camera: setup.camera.name.clone(),
                images: setup.constraints.max_images,
                copter_solver: variant_name(&setup.settings.solver),
                rover_objective: variant_name(&setup.settings.objective),
            },
            initial: RoverJson {
                rover_path: path_metres(&grid, out.initial_path),
                cost: out.initial_cost.into(),
                surrogate_cost: out.initial_surrogate_cost.map(Into::into),
            },
            final_: FinalJson {
                rover_path: path_metres(&grid, out.final_path),
                cost: out.final_cost.into(),
                surrogate_cost: out.final_surrogate_cost.map(Into::into),
                copter: out.plan.into(),
            },
            iterations: out.trace.len() + usize::from(out.converged),
            converged: out.converged,
            iteration_trace: out
                .trace
                .iter()
                .map(|r| IterationJson {
                    observations: r.plan.observations().iter().map(|o| [o.x, o.y, o.z]).collect(),
                    plan_value: r.plan.value,
                    rover_j: r.rover_cost.j,
                })
                .collect(),
            reduction_rate_pct: out.reduction_rate_pct,
            paper_reduction_rate_pct: out.paper_reduction_rate_pct,
            timing_ms: TimingJson {
                total: ms(total_ns),
                site: ms(site_ns),
                iteration: ms(times.total_ns),
                rover: ms(times.rover_ns),
                copter: ms(times.copter_ns),
                predict: ms(times.predict_ns),
            },
        }
    }

    /// A short human summary.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let f = &self.final_;
        let r = &self.run;
        s.push_str(&format!(
            "scenario {} (seed {}), {} x {} cells at {} m; camera {}, n = {}, copter solver {}, rover objective {}\n",
            r.scenario,
            r.seed,
            self.grid.width,
            self.grid.height,
            self.grid.resolution_m,
            r.camera,
            r.images,
            r.copter_solver,
            r.rover_objective
        ));
        s.push_str(&format!(
            "model: p = {}, errors correlated over {} m; truth clamped on {:.2} % of cells\n",
            self.model.quantile_p,
            self.model.correlation_m,
            100.0 * self.truth.clamped_fraction
        ));
        s.push_str(&format!(
            "initial rover path: {} cells, {}\n",
            self.initial.rover_path.len(),
            cost_line(&self.initial.cost)
        ));
        if let Some(sc) = &self.initial.surrogate_cost {
            s.push_str(&format!("  (paper's surrogate path on the prior: {})\n", cost_line(sc)));
        }
        for (k, o) in f.copter.observations.iter().enumerate() {
            s.push_str(&format!(
                "image {}: ({:.1}, {:.1}, {:.1}) m, footprint {:.1} m, noise var {:.4}\n",
                k + 1,
                o.x,
                o.y,
                o.z,
                o.footprint_side_m,
                o.noise_var
            ));
        }
        if f.copter.observations.is_empty() {
            s.push_str(&format!("no image planned ({})\n", f.copter.status));
        }
        s.push_str(&format!(
            "flight path {:.1} m of {:.1} m allowed\n",
            f.copter.flight_length_m,
            f.copter.max_flight_length_m.unwrap_or(f64::NAN)
        ));
        s.push_str(&format!(
            "final rover path: {} cells on the predicted belief, {}\n",
            f.rover_path.len(),
            cost_line(&f.cost)
        ));
        s.push_str(&format!(
            "reduction rate {:.2} % (paper's measure {:.2} %) after {} copter plan(s){}; {:.0} ms in all\n",
            self.reduction_rate_pct,
            self.paper_reduction_rate_pct,
            self.iterations,
            if self.converged { ", converged" } else { ", iteration cap reached" },
            self.timing_ms.total
        ));
        s
    }
}
