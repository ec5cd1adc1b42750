//! The TOML schema of a scenario: one struct per section, every table `deny_unknown_fields`.
//!
//! Units are in the key names (`_m` metres, `_s` seconds, `_mps` metres per second, `_deg`
//! degrees). Paths are relative to the scenario file's directory.

use std::path::PathBuf;

use nalgebra::Matrix6;
use serde::{Deserialize, Serialize};
pub use wtm_common::{CopterSolverKind, RoverObjective};

/// A whole scenario: the site, its terrain classes, the cost model, the two vehicles, the
/// cameras, the planner settings and the capacities.
///
/// Build it with [`Scenario::from_toml_str`] or [`Scenario::load`] (both validate); the
/// fields are public so a command line can override them, after which
/// [`Scenario::validate`] must be called again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// `[site]`: the grid and where its rasters come from.
    pub site: SiteConfig,
    /// `[terrain]`: the terrain-class table.
    pub terrain: TerrainConfig,
    /// `[model]`: the pose-uncertainty model and the quantile.
    pub model: ModelConfig,
    /// `[rover]`: start and goal.
    pub rover: RoverConfig,
    /// `[copter]`: take-off, landing and the flight constraints.
    pub copter: CopterConfig,
    /// `[[cameras]]`: the camera presets.
    pub cameras: Vec<CameraConfig>,
    /// `[planner]`: candidate lattice and solver settings.
    pub planner: PlannerConfig,
    /// `[capacities]`: fixed bounds of the buffers (optional, defaults apply).
    #[serde(default)]
    pub capacities: Capacities,
    /// `[campaign]`: the multi-sol campaign (optional; `wheretomap campaign` needs it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub campaign: Option<crate::campaign::CampaignConfig>,
}

/// Where the site's rasters come from (`site.source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SiteSource {
    /// Generated from `site.seed` by the synthetic Jezero-like generator.
    Synthetic,
    /// A terrain-class PNG (`site.class_png`) and the class table.
    ClassPng,
    /// Prior mean and variance rasters (`site.mean_npy`, `site.var_npy`).
    Npy,
}

/// `[site]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    /// A name for reports.
    pub name: String,
    /// Cells along x (east).
    pub width: u32,
    /// Cells along y (north).
    pub height: u32,
    /// Side of one cell, metres.
    pub resolution_m: f64,
    /// Seed of the synthetic generator and of the hidden ground truth.
    pub seed: u64,
    /// Where the rasters come from.
    pub source: SiteSource,
    /// `class_png`: the terrain-class raster (8-bit grey/indexed value = class id, or RGB
    /// equal to a class colour). Row 0 of the image is the north edge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_png: Option<PathBuf>,
    /// `npy`: prior mean, f32, shape (height, width), row = iy (row 0 = south).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_npy: Option<PathBuf>,
    /// `npy`: prior variance, f32, shape (height, width), row = iy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub var_npy: Option<PathBuf>,
    /// `npy`, optional: the correlated share of each cell's sd, f32 in `[0, sqrt(var)]`,
    /// shape (height, width), row = iy (what `plan --export` writes as `prior_corr_sd.npy` and
    /// `predicted_corr_sd.npy`). Default: `sqrt(var)`, a satellite prior's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corr_sd_npy: Option<PathBuf>,
    /// `class_png`/`npy`, optional: passability, u8 0/1, shape (height, width), row = iy;
    /// ANDed with the classes' `passable`. Default: all passable (npy) or from the classes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passable_npy: Option<PathBuf>,
    /// `class_png`/`npy`, optional: the hidden ground truth, f32 > 0. Default: drawn from
    /// the prior with `seed`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth_npy: Option<PathBuf>,
    /// `class_png`/`npy`, optional: per-cell texture (noise) factor, f32 > 0. Default: the
    /// class's `texture` (class_png) or 1 (npy).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_npy: Option<PathBuf>,
    /// Correlation length of the synthetic ground truth's deviation from the prior, metres
    /// (0 = independent cells). Default: the model's `model.correlation_m`, so the truth is
    /// what the belief says it is; set it to study a misspecified model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth_correlation_m: Option<f64>,
    /// `synthetic`: points `[x, y]` (metres) the generator keeps clear of hazards (rover and
    /// copter starts and goals of the experiments). The site depends on `[site]` and
    /// `[terrain]` only, so moving a vehicle never changes the map.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub keep_clear_m: Vec<[f64; 2]>,
    /// `synthetic`: no hazard comes within this distance of a `keep_clear_m` point, metres.
    #[serde(default = "default_keep_clear_radius_m")]
    pub keep_clear_radius_m: f64,
}

fn default_keep_clear_radius_m() -> f64 {
    6.0
}

/// `[terrain]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainConfig {
    /// `[[terrain.classes]]`, at most 255.
    #[serde(default)]
    pub classes: Vec<TerrainClass>,
}

/// The part a terrain class plays in the synthetic generator (`role`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainRole {
    /// Feature-rich bedrock outcrops.
    Bedrock,
    /// Mixed regolith, the background.
    Regolith,
    /// Rock fields: clusters of small rocks.
    RockField,
    /// Feature-poor sand sheets with ripples.
    SandRipples,
    /// Dune patches, the cores of the sand sheets.
    Dunes,
    /// Impassable hazards: large rocks, a crater rim, scarps.
    Hazard,
}

impl TerrainRole {
    /// Every role, in the order the generator uses them.
    pub const ALL: [TerrainRole; 6] = [
        TerrainRole::Bedrock,
        TerrainRole::Regolith,
        TerrainRole::RockField,
        TerrainRole::SandRipples,
        TerrainRole::Dunes,
        TerrainRole::Hazard,
    ];

    /// The role's TOML spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            TerrainRole::Bedrock => "bedrock",
            TerrainRole::Regolith => "regolith",
            TerrainRole::RockField => "rock_field",
            TerrainRole::SandRipples => "sand_ripples",
            TerrainRole::Dunes => "dunes",
            TerrainRole::Hazard => "hazard",
        }
    }
}

/// One `[[terrain.classes]]` entry: the satellite's prior for a terrain type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainClass {
    /// Unique name.
    pub name: String,
    /// Unique raster value of the class in an 8-bit grey or indexed class PNG.
    pub id: u8,
    /// Unique RGB colour: for rendering, and the class's value in an RGB class PNG.
    pub colour: [u8; 3],
    /// Prior mean of the localizability index (dimensionless, > 0; 1 = nominal terrain).
    pub prior_mean: f64,
    /// Prior variance of the localizability index (> 0): the satellite's confidence.
    pub prior_var: f64,
    /// Whether the rover may drive on it.
    #[serde(default = "default_true")]
    pub passable: bool,
    /// Copter measurement noise factor (> 0): `w` is multiplied by it on this class
    /// (feature-poor terrain > 1).
    #[serde(default = "default_one")]
    pub texture: f64,
    /// The class's part in the synthetic generator (each role exactly once for
    /// `site.source = "synthetic"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<TerrainRole>,
}

fn default_true() -> bool {
    true
}
fn default_one() -> f64 {
    1.0
}

/// A 6x6 matrix in TOML: either its 6 diagonal entries `[a, b, c, d, e, f]` or 6 rows of 6
/// entries. Order: position (x, y, z) then rotation (roll, pitch, yaw about x, y, z).
#[derive(Debug, Clone, PartialEq)]
pub enum Matrix6Spec {
    /// The diagonal; off-diagonal entries are 0.
    Diagonal([f64; 6]),
    /// Row-major, row `i` is `rows[i]`.
    Full(Box<[[f64; 6]; 6]>),
}

impl Matrix6Spec {
    /// The 6x6 identity.
    pub fn identity() -> Self {
        Matrix6Spec::Diagonal([1.0; 6])
    }

    /// The 6x6 zero matrix.
    pub fn zeros() -> Self {
        Matrix6Spec::Diagonal([0.0; 6])
    }

    /// The matrix.
    pub fn matrix(&self) -> Matrix6<f64> {
        match self {
            Matrix6Spec::Diagonal(d) => Matrix6::from_fn(|i, j| if i == j { d[i] } else { 0.0 }),
            Matrix6Spec::Full(rows) => Matrix6::from_fn(|i, j| rows[i][j]),
        }
    }

    /// Every entry with its TOML sub-key (`[i]` or `[i][j]`), for validation messages.
    pub(crate) fn entries(&self) -> Vec<(String, f64)> {
        match self {
            Matrix6Spec::Diagonal(d) => d.iter().enumerate().map(|(i, &v)| (format!("[{i}]"), v)).collect(),
            Matrix6Spec::Full(rows) => rows
                .iter()
                .enumerate()
                .flat_map(|(i, r)| r.iter().enumerate().map(move |(j, &v)| (format!("[{i}][{j}]"), v)))
                .collect(),
        }
    }
}

impl Serialize for Matrix6Spec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Matrix6Spec::Diagonal(d) => d.serialize(s),
            Matrix6Spec::Full(rows) => rows.as_ref().serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Matrix6Spec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        const EXPECTED: &str = "expected 6 numbers (the diagonal) or 6 rows of 6 numbers";
        let value = toml::Value::deserialize(d)?;
        let number = |v: &toml::Value| match v {
            toml::Value::Float(f) => Some(*f),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        };
        let toml::Value::Array(items) = value else {
            return Err(D::Error::custom(format!("{EXPECTED}, found a {}", value.type_str())));
        };
        if items.len() != 6 {
            return Err(D::Error::custom(format!("{EXPECTED}, found {} entries", items.len())));
        }
        if items.iter().all(|v| number(v).is_some()) {
            let mut diag = [0.0; 6];
            for (dst, v) in diag.iter_mut().zip(&items) {
                *dst = number(v).unwrap_or(f64::NAN);
            }
            return Ok(Matrix6Spec::Diagonal(diag));
        }
        let mut rows = [[0.0; 6]; 6];
        for (i, item) in items.iter().enumerate() {
            let toml::Value::Array(row) = item else {
                return Err(D::Error::custom(format!("{EXPECTED}: entry {i} is a {}", item.type_str())));
            };
            if row.len() != 6 {
                return Err(D::Error::custom(format!("{EXPECTED}: row {i} has {} entries", row.len())));
            }
            for (j, v) in row.iter().enumerate() {
                rows[i][j] = number(v).ok_or_else(|| {
                    D::Error::custom(format!("{EXPECTED}: entry [{i}][{j}] is a {}", v.type_str()))
                })?;
            }
        }
        Ok(Matrix6Spec::Full(Box::new(rows)))
    }
}

/// `[model]`: the hyper-belief cost's parameters (docs/model.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// The quantile `p` of the objective, in (0, 1).
    pub quantile_p: f64,
    /// `Sigma_unit`: odometry error covariance per metre driven on nominal terrain
    /// (m^2/m for position, rad^2/m for rotation).
    pub sigma_unit: Matrix6Spec,
    /// `W` of `tr(W P)`; default identity (the paper's trace).
    #[serde(default = "Matrix6Spec::identity")]
    pub weight: Matrix6Spec,
    /// `P0`: the pose covariance at the start (m^2, rad^2); default zero.
    #[serde(default = "Matrix6Spec::zeros")]
    pub p0: Matrix6Spec,
    /// `l`, the correlation length of the belief's errors, metres: the prior error field's
    /// kernel is `rho(r) = exp(-r^2 / (2 l^2))` between cell centres (0 = independent
    /// cells). Required: it sets how much of a path's uncertainty averages out.
    pub correlation_m: f64,
}

/// `[rover]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoverConfig {
    /// Start `[x, y]`, metres, map frame.
    pub start_m: [f64; 2],
    /// Goal `[x, y]`, metres, map frame.
    pub goal_m: [f64; 2],
}

/// `[copter]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CopterConfig {
    /// Take-off `[x, y, z]`, metres, map frame (z above ground).
    pub start_m: [f64; 3],
    /// Landing `[x, y, z]`, metres, map frame.
    pub goal_m: [f64; 3],
    /// Flight time available, seconds.
    pub flight_budget_s: f64,
    /// Cruise speed, metres per second.
    pub speed_mps: f64,
    /// Hover time per image, seconds.
    pub hover_s_per_image: f64,
    /// Lowest imaging altitude, metres.
    pub altitude_min_m: f64,
    /// Highest imaging altitude, metres.
    pub altitude_max_m: f64,
    /// Safety distance between copter and rover, metres.
    pub safety_distance_m: f64,
    /// Default number of images.
    #[serde(default = "default_max_images")]
    pub max_images: usize,
    /// Default camera (a `[[cameras]]` name).
    pub camera: String,
}

fn default_max_images() -> usize {
    1
}

/// One `[[cameras]]` preset (see `wtm_belief::CameraModel`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Unique name, e.g. `high-res`.
    pub name: String,
    /// Full field of view across the square footprint, degrees, in (0, 180).
    pub fov_deg: f64,
    /// Pixels across the footprint side.
    pub pixels: u32,
    /// Noise variance of a reading at the reference GSD.
    pub w_ref: f64,
    /// Reference ground sample distance, metres per pixel.
    pub gsd_ref_m: f64,
}

/// `[planner]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Copter candidate lattice spacing in x and y, metres.
    pub lattice_spacing_m: f64,
    /// Candidate imaging altitudes, metres, strictly increasing, within
    /// `[copter.altitude_min_m, copter.altitude_max_m]`.
    pub altitudes_m: Vec<f64>,
    /// Samples of the paper's Algorithm 1 (`sampling` solver).
    pub sampling_iterations: u32,
    /// Runs averaged for the random-mapping baseline.
    pub random_runs: u32,
    /// Cap on the rover-copter iterations (Algorithm 2).
    pub iteration_cap: u32,
    /// Default copter solver.
    #[serde(default = "default_solver")]
    pub solver: CopterSolverKind,
    /// Default rover objective.
    #[serde(default)]
    pub rover_objective: RoverObjective,
}

fn default_solver() -> CopterSolverKind {
    CopterSolverKind::Exact
}

/// `[capacities]`: the fixed bounds buffers are sized from at start-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capacities {
    /// Most cells a grid may have (at most `wtm_common::MAX_GRID_CELLS`, 2^30).
    #[serde(default = "default_max_cells")]
    pub max_cells: u64,
    /// Most cells a rover path may have.
    #[serde(default = "default_max_path_cells")]
    pub max_path_cells: u32,
    /// Most images a copter plan may have.
    #[serde(default = "default_max_images_cap")]
    pub max_images: usize,
    /// Most copter candidates (lattice points x altitudes).
    #[serde(default = "default_max_candidates")]
    pub max_candidates: u64,
}

fn default_max_cells() -> u64 {
    4096 * 4096
}
fn default_max_path_cells() -> u32 {
    65_536
}
fn default_max_images_cap() -> usize {
    16
}
fn default_max_candidates() -> u64 {
    200_000
}

impl Default for Capacities {
    fn default() -> Self {
        Self {
            max_cells: default_max_cells(),
            max_path_cells: default_max_path_cells(),
            max_images: default_max_images_cap(),
            max_candidates: default_max_candidates(),
        }
    }
}
