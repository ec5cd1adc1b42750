//! `wheretomap plan`: the whole iteration on one scenario, with its summary, JSON, picture
//! and raster export.

use std::path::{Path, PathBuf};
use std::time::Instant;

use wtm_mission::{MissionError, MissionSetup, Overrides};
use wtm_planner::iteration::{IterationError, IterationOutcome, Mission};

use crate::render::{PlanPicture, RenderError, write_png};
use crate::report::PlanReport;

/// What `plan` writes besides its summary.
#[derive(Debug, Clone, Default)]
pub struct PlanOutputs {
    /// `--json FILE`.
    pub json: Option<PathBuf>,
    /// `--png FILE`.
    pub png: Option<PathBuf>,
    /// `--export DIR`.
    pub export: Option<PathBuf>,
}

/// Why `plan` failed.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The scenario or the overrides are invalid.
    #[error("{0}")]
    Setup(#[from] MissionError),
    /// The planners refused the problem (unreachable goal, start in keep-out, ...).
    #[error("{0}")]
    Iteration(#[from] IterationError),
    /// The picture could not be drawn.
    #[error("{0}")]
    Render(#[from] RenderError),
    /// A raster could not be written.
    #[error("{0}")]
    Export(#[from] wtm_scenario::ScenarioError),
    /// An output file could not be written.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// File.
        path: String,
        /// Why.
        reason: String,
    },
}

/// `wheretomap plan`: loads the scenario, runs the iteration, writes the outputs and returns
/// the report.
pub fn run_plan(
    scenario: Option<&Path>,
    overrides: &Overrides,
    outputs: &PlanOutputs,
) -> Result<PlanReport, PlanError> {
    let t = Instant::now();
    let setup = MissionSetup::load_or_default(scenario, overrides)?;
    let site_ns = t.elapsed().as_nanos() as u64;
    let mut mission = Mission::new(*setup.grid(), setup.capacities)?;
    let out = mission.run(&setup.inputs(), &setup.settings)?;
    let report = PlanReport::new(&setup, &out, site_ns, t.elapsed().as_nanos() as u64);
    write_outputs(&setup, &out, &report, outputs)?;
    Ok(report)
}

fn write_outputs(
    setup: &MissionSetup,
    out: &IterationOutcome<'_>,
    report: &PlanReport,
    outputs: &PlanOutputs,
) -> Result<(), PlanError> {
    if let Some(path) = &outputs.json {
        crate::report::write_json(path, report)
            .map_err(|e| PlanError::Write { path: path.display().to_string(), reason: e.cause() })?;
    }
    let grid = *setup.grid();
    if let Some(path) = &outputs.png {
        let title = format!(
            "{}: n = {}, {} camera, reduction {:.1} %",
            setup.scenario.site.name, setup.constraints.max_images, setup.camera.name, out.reduction_rate_pct
        );
        write_png(
            path,
            &PlanPicture {
                grid,
                prior: setup.site.prior.cells(),
                passable: out.rover_mask,
                initial_path: out.initial_path,
                final_path: out.final_path,
                final_label: "final rover path",
                flight_path: out.plan.flight_path(),
                observations: out.plan.observations(),
                title: &title,
            },
        )?;
    }
    if let Some(dir) = &outputs.export {
        std::fs::create_dir_all(dir)
            .map_err(|e| PlanError::Write { path: dir.display().to_string(), reason: e.to_string() })?;
        let prior = setup.site.prior.cells();
        let column = |f: fn(&wtm_belief::BeliefCell) -> f32, cells: &[wtm_belief::BeliefCell]| -> Vec<f32> {
            cells.iter().map(f).collect()
        };
        wtm_scenario::write_npy_f32(&dir.join("prior_mean.npy"), &grid, &column(|c| c.mean, prior))?;
        wtm_scenario::write_npy_f32(&dir.join("prior_var.npy"), &grid, &column(|c| c.var, prior))?;
        wtm_scenario::write_npy_f32(&dir.join("prior_corr_sd.npy"), &grid, &column(|c| c.corr_sd, prior))?;
        wtm_scenario::write_npy_f32(
            &dir.join("predicted_var.npy"),
            &grid,
            &column(|c| c.var, out.predicted),
        )?;
        wtm_scenario::write_npy_f32(
            &dir.join("predicted_corr_sd.npy"),
            &grid,
            &column(|c| c.corr_sd, out.predicted),
        )?;
        wtm_scenario::write_npy_f32(&dir.join("texture.npy"), &grid, &setup.site.texture)?;
        wtm_scenario::write_npy_u8(&dir.join("passable.npy"), &grid, out.rover_mask)?;
    }
    Ok(())
}
