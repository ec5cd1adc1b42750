//! Scenarios of wheretomap: the TOML schema and its validation, the synthetic Jezero-like
//! site, bring-your-own-map raster loaders (class PNG, `.npy`) and `.npy` export.
//!
//! A scenario file (`config/jezero.toml` is the default) is parsed with
//! [`Scenario::from_toml_str`] or [`Scenario::load`], both of which run
//! [`Scenario::validate`]: every error names the TOML key (or the file and raster position)
//! and the problem, and parse errors keep toml's line and column. [`Site::build`] then makes
//! the grid, the terrain-class map, the satellite prior ([`wtm_belief::MapBelief`]), the
//! hidden ground truth, the passability mask and the per-cell texture factor.
//!
//! Raster conventions (docs/model.md): arrays are row-major with `iy` as the row, row 0 the
//! southern edge. A PNG's row 0 is the top (north) of the image, so PNG rows are flipped on
//! load and save; `.npy` rasters have shape `(height, width)` with row = `iy`, so they are
//! not flipped (`np.flipud` shows them north-up).
#![deny(missing_docs)]

mod campaign;
mod error;
mod npy;
mod raster;
mod schema;
mod site;
mod synth;
mod truth;
mod validate;

pub use campaign::{CampaignConfig, MAX_BUDGET_LEVELS, MAX_CAMPAIGN_SOLS};
pub use error::ScenarioError;
pub use raster::{
    read_class_png, read_class_png_from, read_npy_f32, read_npy_f32_from, read_npy_u8, read_npy_u8_from,
    write_class_png, write_npy_f32, write_npy_u8,
};
pub use schema::{
    CameraConfig, Capacities, CopterConfig, Matrix6Spec, ModelConfig, PlannerConfig, RoverConfig, Scenario,
    SiteConfig, SiteSource, TerrainClass, TerrainConfig, TerrainRole,
};
pub use schema::{CopterSolverKind, RoverObjective};
pub use site::{MAX_CLAMP_FRACTION, NO_CLASS, Site, TRUTH_FLOOR};
pub use truth::{
    MAX_TRUTH_KERNEL_RADIUS, TRUTH_STREAM_BASE, TruthDraw, TruthSampler, expected_clamp_fraction, normal_cdf,
};

use std::path::Path;

use wtm_belief::{CameraModel, Grid};

impl Scenario {
    /// Parses and validates a scenario. `origin` names the text in error messages (a file
    /// name, or `<string>`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::parse(origin, text, &e))?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Reads, parses and validates a scenario file. Raster paths in it are relative to
    /// [`Scenario::base_dir`] of the same path.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::io(path, e))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The directory a scenario file's relative paths start from: the file's directory.
    pub fn base_dir(path: &Path) -> &Path {
        match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        }
    }

    /// The scenario as TOML text (comments are not kept).
    pub fn to_toml_string(&self) -> Result<String, ScenarioError> {
        toml::to_string(self)
            .map_err(|e| ScenarioError::Contradiction(format!("cannot write scenario as TOML: {e}")))
    }

    /// The same scenario with another site seed (`--seed`): the synthetic site and the
    /// hidden ground truth change, nothing else.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.site.seed = seed;
        self
    }

    /// The grid of `[site]`.
    pub fn grid(&self) -> Result<Grid, ScenarioError> {
        Ok(Grid::new(self.site.width, self.site.height, self.site.resolution_m)?)
    }

    /// The correlation length the synthetic truth is drawn with: `site.truth_correlation_m`
    /// when set, else the model's.
    pub fn truth_correlation_m(&self) -> f64 {
        self.site.truth_correlation_m.unwrap_or(self.model.correlation_m)
    }

    /// Checks that a flight of `images` images fits this scenario: `1 ..=
    /// capacities.max_images`, and the hover time of that many images leaves flight time.
    pub fn check_images(&self, images: usize) -> Result<(), ScenarioError> {
        let c = &self.copter;
        let cap = self.capacities.max_images;
        if images == 0 || images > cap {
            return Err(ScenarioError::range(
                "images",
                images,
                &format!("must be within [1, capacities.max_images = {cap}]"),
            ));
        }
        let hover = c.hover_s_per_image * images as f64;
        if hover >= c.flight_budget_s {
            return Err(ScenarioError::Contradiction(format!(
                "{images} images x copter.hover_s_per_image = {} s need {hover} s, not less than copter.flight_budget_s = {} s",
                c.hover_s_per_image, c.flight_budget_s
            )));
        }
        Ok(())
    }

    /// The camera preset called `name`.
    pub fn camera(&self, name: &str) -> Result<CameraModel, ScenarioError> {
        let Some((i, c)) = self.cameras.iter().enumerate().find(|(_, c)| c.name == name) else {
            let known: Vec<&str> = self.cameras.iter().map(|c| c.name.as_str()).collect();
            return Err(ScenarioError::UnknownCamera {
                key: "camera".into(),
                name: name.into(),
                known: known.join(", "),
            });
        };
        let model = CameraModel {
            name: c.name.clone(),
            fov_deg: c.fov_deg,
            pixels: c.pixels,
            w_ref: c.w_ref,
            gsd_ref_m: c.gsd_ref_m,
        };
        model.validate().map_err(|source| ScenarioError::Camera {
            key: format!("cameras[{i}] ('{}')", c.name),
            source,
        })?;
        Ok(model)
    }

    /// The default camera (`copter.camera`).
    pub fn default_camera(&self) -> Result<CameraModel, ScenarioError> {
        self.camera(&self.copter.camera)
    }

    /// The class with this name.
    pub fn class(&self, name: &str) -> Result<&TerrainClass, ScenarioError> {
        self.terrain.classes.iter().find(|c| c.name == name).ok_or_else(|| ScenarioError::UnknownClass {
            key: "terrain.classes".into(),
            name: name.into(),
            known: self.terrain.classes.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }
}
