//! The calibration check (docs/model.md, "Calibration"): is the p-quantile `J` a plan
//! promises really exceeded with probability `1 - p` against the truth?
//!
//! For a plan (its initial rover path on the prior, its copter images, its final rover
//! path), draw `N` truths from the scenario's prior exactly as the synthetic truth is drawn
//! ([`TruthSampler`], draws `1..=N`; draw 0 is the scenario's own hidden truth). For each
//! draw:
//!
//! 1. synthesise the plan's images, `z = m + N(0, w)` per seen cell (`w` the camera's noise at
//!    the image's altitude times the cell's texture factor, rounded to `f32` as a reading is;
//!    one noise stream per draw), and fuse them into the prior in flight order
//!    ([`gaussian_update`], as map-fusion does);
//! 2. evaluate the realised terminal cost `Omega_true = tr(W P0) + sum c_i m_i` on the initial
//!    and on the final path;
//! 3. compare it with `J` of the initial path on the prior, and with `J` of the final path on
//!    the draw's fused belief.
//!
//! Coverage is the fraction of draws with `Omega_true <= J`: a faithful model gives `p`
//! within binomial noise `sqrt(p (1 - p) / N)`. It is reported for the declared correlation
//! length, for independent cells (`l = 0`, the same belief) and for the paper's `J_paper`.
//!
//! Draws are independent, so they run on several threads; each draw's result lands in its
//! own slot, so the figures do not depend on the threads' schedule.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use wtm_belief::{BeliefCell, gaussian_update};
use wtm_planner::CostModel;
use wtm_planner::copter::Observation;
use wtm_scenario::{ScenarioError, TruthSampler};

use crate::MissionSetup;

/// The plan to calibrate, as `wheretomap plan` makes it.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationPlan {
    /// The first rover path, on the prior (cell indices, start first).
    pub initial_path: Vec<u32>,
    /// The copter's images, in flight order.
    pub observations: Vec<Observation>,
    /// The final rover path, planned on the predicted belief.
    pub final_path: Vec<u32>,
}

/// How to run the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CalibrationOptions {
    /// Truth draws (`N`).
    pub runs: usize,
    /// Worker threads (at least 1).
    pub threads: usize,
    /// Seed of the synthetic readings' noise (draw `k` uses stream `k` of it).
    pub noise_seed: u64,
}

/// Coverage and the figures behind it, for one path.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PathCalibration {
    /// Fraction of draws with `Omega_true <= J` (declared correlation length).
    pub coverage: f64,
    /// The same with `J` of independent cells (`l = 0`).
    pub coverage_independent: f64,
    /// The same with the paper's `J_paper`.
    pub coverage_paper: f64,
    /// `J` (mean over draws for the final path, whose belief differs per draw).
    pub j: f64,
    /// `J` of independent cells, likewise.
    pub j_independent: f64,
    /// `J_paper`, likewise.
    pub j_paper: f64,
    /// The model's `M` (mean over draws).
    pub model_mean: f64,
    /// The model's `sqrt(V)` (mean over draws).
    pub model_sd: f64,
    /// `sqrt(V)` of independent cells (mean over draws).
    pub independent_sd: f64,
    /// Mean of `Omega_true` over the draws.
    pub omega_mean: f64,
    /// Standard deviation of `Omega_true - M` over the draws (to compare with `model_sd`).
    pub residual_sd: f64,
}

/// The calibration of one plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Truth draws.
    pub runs: usize,
    /// The quantile `p`.
    pub p: f64,
    /// The model's correlation length, metres.
    pub correlation_m: f64,
    /// The correlation length the truths were drawn with, metres.
    pub truth_correlation_m: f64,
    /// The binomial standard deviation of a coverage of `p` over `runs` draws.
    pub binomial_sd: f64,
    /// The initial path on the prior.
    pub initial: PathCalibration,
    /// The final path on each draw's fused belief.
    #[serde(rename = "final")]
    pub final_: PathCalibration,
    /// Mean fraction of cells per draw whose truth the clamp raised.
    pub clamped_fraction: f64,
}

/// Why the check could not run.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// `runs` is 0.
    #[error("calibration needs at least one truth draw (--runs >= 1)")]
    NoRuns,
    /// The scenario gives its truth as a raster: there is no truth model to draw from.
    #[error(
        "the scenario's truth is read from site.truth_npy, so truths cannot be drawn from the model; \
         calibrate a scenario without it"
    )]
    TruthFromRaster,
    /// The truth sampler or the independent-cells model could not be built.
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// A path is not 8-connected.
    #[error("the {which} rover path is not 8-connected at position {position}")]
    Path {
        /// `initial` or `final`.
        which: &'static str,
        /// Position of the first bad step.
        position: usize,
    },
    /// An image's camera pose is invalid.
    #[error("image {index}: {source}")]
    Camera {
        /// Image index in flight order.
        index: usize,
        /// The camera's complaint.
        source: wtm_belief::CameraError,
    },
}

/// One draw's figures.
#[derive(Debug, Clone, Copy, Default)]
struct DrawResult {
    omega_initial: f64,
    omega_final: f64,
    /// The final path's cost on the draw's fused belief: declared, independent.
    final_cost: wtm_planner::PathCost,
    final_independent: wtm_planner::PathCost,
    clamped: usize,
}

/// A path's coefficients `c_i` (0 for the start).
fn coefficients(
    cost: &CostModel,
    setup: &MissionSetup,
    path: &[u32],
    which: &'static str,
) -> Result<Vec<f64>, CalibrationError> {
    let mut c = Vec::with_capacity(path.len());
    if !path.is_empty() {
        c.push(0.0);
    }
    cost.for_each_step(setup.grid(), path, |_, ci| c.push(ci))
        .map_err(|position| CalibrationError::Path { which, position })?;
    Ok(c)
}

/// Runs the check on `plan` (see the module docs). `progress(done)` is called after each
/// draw, from the worker threads.
pub fn calibrate(
    setup: &MissionSetup,
    plan: &CalibrationPlan,
    options: CalibrationOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Calibration, CalibrationError> {
    if options.runs == 0 {
        return Err(CalibrationError::NoRuns);
    }
    if setup.scenario.site.truth_npy.is_some() {
        return Err(CalibrationError::TruthFromRaster);
    }
    let grid = *setup.grid();
    let prior = setup.site.prior.cells();
    let cost = &setup.cost;
    let independent = setup.scenario.cost_model_with_correlation(0.0)?;
    let c_initial = coefficients(cost, setup, &plan.initial_path, "initial")?;
    let c_final = coefficients(cost, setup, &plan.final_path, "final")?;
    let trace = cost.trace_wp0();
    // Footprint boxes and noise of the images, checked once.
    let mut images = Vec::with_capacity(plan.observations.len());
    for (index, o) in plan.observations.iter().enumerate() {
        let bad = |source| CalibrationError::Camera { index, source };
        let footprint = setup.camera.footprint(o.x, o.y, o.z, 0.0).map_err(bad)?;
        let w = setup.camera.noise_var(o.z).map_err(bad)?;
        images.push((footprint, w));
    }
    let initial_prior = cost
        .evaluate_path(&grid, prior, &plan.initial_path)
        .map_err(|position| CalibrationError::Path { which: "initial", position })?;
    let initial_independent = independent
        .evaluate_path(&grid, prior, &plan.initial_path)
        .map_err(|position| CalibrationError::Path { which: "initial", position })?;
    let truth_l = setup.scenario.truth_correlation_m();
    // Build one sampler here, so its errors surface before any thread starts.
    let sampler = TruthSampler::new(&grid, truth_l, setup.scenario.site.seed)?;

    let results = Mutex::new(vec![DrawResult::default(); options.runs]);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let threads = options.threads.clamp(1, options.runs);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            let mut sampler = sampler.clone();
            let (results, next, done) = (&results, &next, &done);
            let (images, c_initial, c_final, independent) = (&images, &c_initial, &c_final, &independent);
            scope.spawn(move || {
                let mut truth = vec![0.0f32; grid.cells()];
                let mut fused: Vec<BeliefCell> = prior.to_vec();
                loop {
                    let slot = next.fetch_add(1, Ordering::Relaxed);
                    if slot >= options.runs {
                        return;
                    }
                    let draw = slot as u64 + 1;
                    let drawn = sampler.draw(prior, draw, &mut truth);
                    let omega = |path: &[u32], c: &[f64]| {
                        trace + path.iter().zip(c).map(|(&i, &ci)| ci * truth[i as usize] as f64).sum::<f64>()
                    };
                    // The plan's images, fused in flight order; one noise stream per draw.
                    let mut rng = ChaCha8Rng::seed_from_u64(options.noise_seed);
                    rng.set_stream(draw);
                    for (footprint, w) in images {
                        footprint.for_each_cell(&grid, |i| {
                            let i = i as usize;
                            let wi = (w * setup.site.texture[i] as f64) as f32;
                            let noise: f64 = StandardNormal.sample(&mut rng);
                            let z = (truth[i] as f64 + (wi as f64).sqrt() * noise) as f32;
                            fused[i] = gaussian_update(fused[i], z, wi);
                        });
                    }
                    // The path was checked above, so the evaluations cannot fail.
                    let final_cost = cost.evaluate_path(&grid, &fused, &plan.final_path).unwrap_or_default();
                    let final_independent =
                        independent.evaluate_path(&grid, &fused, &plan.final_path).unwrap_or_default();
                    let result = DrawResult {
                        omega_initial: omega(&plan.initial_path, c_initial),
                        omega_final: omega(&plan.final_path, c_final),
                        final_cost,
                        final_independent,
                        clamped: drawn.clamped_cells,
                    };
                    // Back to the prior where the images changed it.
                    for (footprint, _) in images {
                        footprint.for_each_cell(&grid, |i| fused[i as usize] = prior[i as usize]);
                    }
                    if let Ok(mut r) = results.lock() {
                        r[slot] = result;
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_default();

    let n = options.runs as f64;
    let frac = |f: &dyn Fn(&DrawResult) -> bool| results.iter().filter(|r| f(r)).count() as f64 / n;
    let mean = |f: &dyn Fn(&DrawResult) -> f64| results.iter().map(f).sum::<f64>() / n;
    let sd = |f: &dyn Fn(&DrawResult) -> f64| {
        let m = mean(f);
        (results.iter().map(|r| (f(r) - m).powi(2)).sum::<f64>() / n).sqrt()
    };
    let initial = PathCalibration {
        coverage: frac(&|r| r.omega_initial <= initial_prior.j),
        coverage_independent: frac(&|r| r.omega_initial <= initial_independent.j),
        coverage_paper: frac(&|r| r.omega_initial <= initial_prior.paper_j),
        j: initial_prior.j,
        j_independent: initial_independent.j,
        j_paper: initial_prior.paper_j,
        model_mean: initial_prior.mean,
        model_sd: initial_prior.var.sqrt(),
        independent_sd: initial_independent.var.sqrt(),
        omega_mean: mean(&|r| r.omega_initial),
        residual_sd: sd(&|r| r.omega_initial - initial_prior.mean),
    };
    let final_ = PathCalibration {
        coverage: frac(&|r| r.omega_final <= r.final_cost.j),
        coverage_independent: frac(&|r| r.omega_final <= r.final_independent.j),
        coverage_paper: frac(&|r| r.omega_final <= r.final_cost.paper_j),
        j: mean(&|r| r.final_cost.j),
        j_independent: mean(&|r| r.final_independent.j),
        j_paper: mean(&|r| r.final_cost.paper_j),
        model_mean: mean(&|r| r.final_cost.mean),
        model_sd: mean(&|r| r.final_cost.var.sqrt()),
        independent_sd: mean(&|r| r.final_independent.var.sqrt()),
        omega_mean: mean(&|r| r.omega_final),
        residual_sd: sd(&|r| r.omega_final - r.final_cost.mean),
    };
    let p = cost.quantile_p();
    Ok(Calibration {
        runs: options.runs,
        p,
        correlation_m: cost.correlation().length_m(),
        truth_correlation_m: truth_l,
        binomial_sd: (p * (1.0 - p) / n).sqrt(),
        initial,
        final_,
        clamped_fraction: mean(&|r| r.clamped as f64) / grid.cells() as f64,
    })
}
