//! `wheretomap calibrate`: the calibration check of the plan `wheretomap plan` makes with the
//! same flags (see `wtm_mission::calibration`), with a progress bar, a table and JSON.

use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use wtm_mission::calibration::{
    Calibration, CalibrationError, CalibrationOptions, CalibrationPlan, calibrate,
};
use wtm_mission::{MissionError, MissionSetup, Overrides};
use wtm_planner::iteration::{IterationError, Mission};

/// Why `calibrate` failed.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// The scenario or the overrides are invalid.
    #[error("{0}")]
    Setup(#[from] MissionError),
    /// The planners refused the problem.
    #[error("{0}")]
    Iteration(#[from] IterationError),
    /// The check itself refused to run.
    #[error("{0}")]
    Calibration(#[from] CalibrationError),
}

/// What `calibrate` reports: the check's figures and the time it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrateReport {
    /// The scenario's name.
    pub scenario: String,
    /// The site seed.
    pub seed: u64,
    /// The check.
    #[serde(flatten)]
    pub calibration: Calibration,
    /// Wall-clock seconds of the draws (planning excluded).
    pub seconds: f64,
}

/// Plans as `wheretomap plan` does with `overrides`, then draws `runs` truths and measures the
/// coverage of `J`. `progress` shows a bar on the terminal.
pub fn run_calibrate(
    scenario: Option<&Path>,
    overrides: &Overrides,
    runs: usize,
    progress: bool,
) -> Result<CalibrateReport, CalibrateError> {
    let setup = MissionSetup::load_or_default(scenario, overrides)?;
    let mut mission = Mission::new(*setup.grid(), setup.capacities)?;
    let out = mission.run(&setup.inputs(), &setup.settings)?;
    let plan = CalibrationPlan {
        initial_path: out.initial_path.to_vec(),
        observations: out.plan.observations().to_vec(),
        final_path: out.final_path.to_vec(),
    };
    let bar = if progress {
        let b = ProgressBar::new(runs as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "calibrate [{bar:40}] {pos}/{len} truth draws, {elapsed} elapsed, eta {eta}",
        ) {
            b.set_style(style.progress_chars("=> "));
        }
        b
    } else {
        ProgressBar::hidden()
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t = Instant::now();
    let calibration = calibrate(
        &setup,
        &plan,
        CalibrationOptions { runs, threads, noise_seed: setup.scenario.site.seed },
        &|_| bar.inc(1),
    )?;
    bar.finish_and_clear();
    Ok(CalibrateReport {
        scenario: setup.scenario.site.name.clone(),
        seed: setup.scenario.site.seed,
        calibration,
        seconds: t.elapsed().as_secs_f64(),
    })
}

impl CalibrateReport {
    /// The check as a table.
    pub fn render(&self) -> String {
        let c = &self.calibration;
        let mut s = format!(
            "calibration of {} (seed {}): {} truth draws, p = {} (binomial sd {:.4}), model l = {} m, truth l = {} m\n",
            self.scenario, self.seed, c.runs, c.p, c.binomial_sd, c.correlation_m, c.truth_correlation_m
        );
        s.push_str(&format!(
            "{:<8} {:>9} {:>12} {:>9}   {:>9} {:>9} {:>9}   {:>9} {:>9} {:>9}\n",
            "path",
            "coverage",
            "independent",
            "paper",
            "J",
            "J_indep",
            "J_paper",
            "sqrt(V)",
            "sd(resid)",
            "indep sd"
        ));
        for (name, p) in [("initial", &c.initial), ("final", &c.final_)] {
            s.push_str(&format!(
                "{:<8} {:>9.3} {:>12.3} {:>9.3}   {:>9.4} {:>9.4} {:>9.4}   {:>9.4} {:>9.4} {:>9.4}\n",
                name,
                p.coverage,
                p.coverage_independent,
                p.coverage_paper,
                p.j,
                p.j_independent,
                p.j_paper,
                p.model_sd,
                p.residual_sd,
                p.independent_sd
            ));
        }
        s.push_str(&format!(
            "(final path: J and sd are means over the draws' fused beliefs); truth clamped on {:.3} % of cells; {:.1} s\n",
            100.0 * c.clamped_fraction,
            self.seconds
        ));
        s
    }
}
