//! Binds a scenario to the planners.
//!
//! `wheretomap plan`, `wheretomap tables` and the three onboard processes all start the same
//! way: read a scenario file, apply the command line's overrides, build the site (prior,
//! hidden truth, passability, texture) and derive the planners' inputs. [`MissionSetup`] does
//! that once, in one place, so every entry point plans on exactly the same inputs.
#![deny(missing_docs)]

pub mod calibration;

use std::path::{Path, PathBuf};

use wtm_belief::{BeliefCell, CameraModel, Grid, GridError};
use wtm_planner::CostModel;
use wtm_planner::copter::{
    CandidateLattice, CopterCapacities, CopterSolverKind, FlightConstraints, MAX_IMAGES, SolverOptions,
};
use wtm_planner::iteration::{
    IterationError, IterationSettings, MAX_ITERATIONS, MissionCapacities, MissionInputs,
};
use wtm_planner::rover::RoverObjective;
use wtm_scenario::{Scenario, ScenarioError, Site};

/// The default scenario file, relative to the repository root.
pub const DEFAULT_SCENARIO: &str = "config/jezero.toml";

/// The default scenario, built into every binary so it runs from any directory (its site is
/// synthetic: it needs no raster files).
pub const DEFAULT_SCENARIO_TOML: &str = include_str!("../../../config/jezero.toml");

/// Command-line overrides of a scenario; `None` keeps the scenario's value.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Overrides {
    /// `--seed`: the site generator's seed.
    pub seed: Option<u64>,
    /// `--images`: images per flight (n).
    pub images: Option<usize>,
    /// `--camera`: camera preset name.
    pub camera: Option<String>,
    /// `--copter-solver`.
    pub solver: Option<CopterSolverKind>,
    /// `--rover-objective`.
    pub objective: Option<RoverObjective>,
    /// `--rover-start X,Y` metres.
    pub rover_start: Option<[f64; 2]>,
    /// `--rover-goal X,Y` metres.
    pub rover_goal: Option<[f64; 2]>,
    /// `--copter-start X,Y,Z` metres.
    pub copter_start: Option<[f64; 3]>,
    /// `--copter-goal X,Y,Z` metres.
    pub copter_goal: Option<[f64; 3]>,
}

/// Why a mission could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The scenario file or its rasters are invalid.
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// A start or goal lies outside the map.
    #[error("{what}: {source}")]
    Position {
        /// Which position (`rover start`, `rover goal`).
        what: &'static str,
        /// The grid's complaint.
        source: GridError,
    },
    /// The planners refused the setup.
    #[error("{0}")]
    Iteration(#[from] IterationError),
    /// The scenario needs more than a fixed capacity of the planners or of the process set's
    /// messages allows (docs/capacities.md lists them all).
    #[error("{what} is {needed}, more than the fixed capacity {capacity_name} = {capacity}: {hint}")]
    Capacity {
        /// What the scenario needs, with the keys it comes from.
        what: String,
        /// How much of it.
        needed: u64,
        /// The capacity's name in code or configuration.
        capacity_name: &'static str,
        /// The capacity's value.
        capacity: u64,
        /// What to change.
        hint: &'static str,
    },
}

/// A scenario with its site built and every planner input derived.
pub struct MissionSetup {
    /// The scenario, overrides applied.
    pub scenario: Scenario,
    /// The file it came from.
    pub scenario_path: PathBuf,
    /// The built site: prior, hidden truth, passability, texture.
    pub site: Site,
    /// The hyper-belief cost model.
    pub cost: CostModel,
    /// The camera in use.
    pub camera: CameraModel,
    /// The flight constraints (with n images).
    pub constraints: FlightConstraints,
    /// The copter candidate lattice.
    pub lattice: CandidateLattice,
    /// Copter solver tuning.
    pub options: SolverOptions,
    /// Iteration settings (objective, solver, seed, cap).
    pub settings: IterationSettings,
    /// Rover start cell.
    pub rover_start: u32,
    /// Rover goal cell.
    pub rover_goal: u32,
    /// Capacities the planners are built with.
    pub capacities: MissionCapacities,
}

/// Applies overrides to a scenario and validates the result.
pub fn apply_overrides(mut scenario: Scenario, o: &Overrides) -> Result<Scenario, ScenarioError> {
    if let Some(seed) = o.seed {
        scenario = scenario.with_seed(seed);
    }
    if let Some(n) = o.images {
        scenario.copter.max_images = n;
    }
    if let Some(c) = &o.camera {
        scenario.copter.camera = c.clone();
    }
    if let Some(s) = o.solver {
        scenario.planner.solver = s;
    }
    if let Some(p) = o.rover_start {
        scenario.rover.start_m = p;
    }
    if let Some(p) = o.rover_goal {
        scenario.rover.goal_m = p;
    }
    if let Some(p) = o.copter_start {
        scenario.copter.start_m = p;
    }
    if let Some(p) = o.copter_goal {
        scenario.copter.goal_m = p;
    }
    scenario.validate()?;
    Ok(scenario)
}

impl MissionSetup {
    /// Reads `path`, applies `overrides`, builds the site and derives the inputs.
    pub fn load(path: &Path, overrides: &Overrides) -> Result<Self, MissionError> {
        let scenario = apply_overrides(Scenario::load(path)?, overrides)?;
        let site = Site::build(&scenario, Scenario::base_dir(path))?;
        Self::from_parts(scenario, path.to_path_buf(), site, overrides.objective)
    }

    /// The same from scenario text; `origin` names it in errors and relative raster paths
    /// start at `base_dir`.
    pub fn from_toml(
        text: &str,
        origin: &str,
        base_dir: &Path,
        overrides: &Overrides,
    ) -> Result<Self, MissionError> {
        let scenario = apply_overrides(Scenario::from_toml_str(text, origin)?, overrides)?;
        let site = Site::build(&scenario, base_dir)?;
        Self::from_parts(scenario, PathBuf::from(origin), site, overrides.objective)
    }

    /// Loads `path`, or the built-in default scenario when `path` is `None`.
    pub fn load_or_default(path: Option<&Path>, overrides: &Overrides) -> Result<Self, MissionError> {
        match path {
            Some(p) => Self::load(p, overrides),
            None => Self::from_toml(DEFAULT_SCENARIO_TOML, DEFAULT_SCENARIO, Path::new("."), overrides),
        }
    }

    /// Derives the inputs from a validated scenario and its built site (for callers that
    /// build many setups from one site, such as the Table II sweep).
    pub fn from_parts(
        scenario: Scenario,
        scenario_path: PathBuf,
        site: Site,
        objective: Option<RoverObjective>,
    ) -> Result<Self, MissionError> {
        let grid = site.grid;
        let cost = scenario.cost_model()?;
        let camera = scenario.camera(&scenario.copter.camera)?;
        let constraints = scenario.flight_constraints(scenario.copter.max_images)?;
        let lattice = scenario.lattice();
        let cell = |what, p: [f64; 2]| {
            grid.index_at(p[0], p[1]).map_err(|source| MissionError::Position { what, source })
        };
        let rover_start = cell("rover start", scenario.rover.start_m)?;
        let rover_goal = cell("rover goal", scenario.rover.goal_m)?;
        let options = SolverOptions {
            sampling_iterations: scenario.planner.sampling_iterations as usize,
            ..SolverOptions::default()
        };
        let settings = IterationSettings {
            objective: objective.unwrap_or(match scenario.planner.rover_objective {
                wtm_scenario::RoverObjective::Quantile => RoverObjective::Quantile,
                wtm_scenario::RoverObjective::Surrogate => RoverObjective::Surrogate,
            }),
            solver: scenario.planner.solver,
            seed: scenario.site.seed,
            iteration_cap: scenario.planner.iteration_cap as usize,
        };
        let caps = &scenario.capacities;
        let copter = CopterCapacities {
            max_candidates: caps.max_candidates as usize,
            max_images: caps.max_images,
            max_path_cells: caps.max_path_cells as usize,
            ..CopterCapacities::default()
        };
        let capacities = MissionCapacities { max_path_cells: caps.max_path_cells as usize, copter };
        check_fixed_capacities(&scenario, &grid, &camera, &settings, rover_start, rover_goal)?;
        Ok(Self {
            scenario,
            scenario_path,
            site,
            cost,
            camera,
            constraints,
            lattice,
            options,
            settings,
            rover_start,
            rover_goal,
            capacities,
        })
    }

    /// The setup of a process of the set: the scenario its supervisor names (or the built-in
    /// one), the seed override, and the overrides in the process's own flags
    /// ([`Overrides::from_args`]).
    pub fn for_process(
        scenario: Option<&Path>,
        seed: Option<u64>,
        args: &[String],
    ) -> Result<Self, ProcessSetupError> {
        let mut overrides = Overrides::from_args(args)?;
        overrides.seed = seed.or(overrides.seed);
        Ok(Self::load_or_default(scenario, &overrides)?)
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.site.grid
    }

    /// The iteration's inputs, starting from the satellite prior.
    pub fn inputs(&self) -> MissionInputs<'_> {
        self.inputs_on(self.site.prior.cells())
    }

    /// The iteration's inputs, starting from another belief on the same grid (a fused one).
    pub fn inputs_on<'a>(&'a self, belief: &'a [BeliefCell]) -> MissionInputs<'a> {
        MissionInputs {
            grid: &self.site.grid,
            prior: belief,
            texture: Some(&self.site.texture),
            passable: &self.site.passable,
            cost: &self.cost,
            camera: &self.camera,
            constraints: &self.constraints,
            lattice: &self.lattice,
            options: self.options,
            rover_start: self.rover_start,
            rover_goal: self.rover_goal,
        }
    }
}

/// Most cells whose centres an axis-aligned square footprint of side `side_m` can hold on a
/// grid of `resolution_m` (centres on the boundary count): `floor(side / res) + 1` per axis.
/// The quotient is rounded up by a relative 1e-9 first, so a side that is a whole number of
/// cells in decimal (26 m / 0.2 m = 129.99999999999997 in f64) counts as that whole number:
/// the bound stays conservative against the footprint's own floating-point edge tests.
pub fn worst_case_footprint_cells(side_m: f64, resolution_m: f64) -> u64 {
    let q = side_m / resolution_m;
    let per_axis = (q + q.abs() * 1e-9).floor().max(0.0).min(u32::MAX as f64) as u64 + 1;
    per_axis.saturating_mul(per_axis)
}

/// The cross-checks of a scenario against the compile-time capacities that
/// `Scenario::validate` cannot see (the scenario crate does not depend on the planners'
/// constants or on wtm-ipc's message layouts). Run by every [`MissionSetup`] constructor.
fn check_fixed_capacities(
    scenario: &Scenario,
    grid: &Grid,
    camera: &CameraModel,
    settings: &IterationSettings,
    rover_start: u32,
    rover_goal: u32,
) -> Result<(), MissionError> {
    let over =
        |what: String, needed: u64, capacity_name: &'static str, capacity: usize, hint: &'static str| {
            Err(MissionError::Capacity { what, needed, capacity_name, capacity: capacity as u64, hint })
        };
    // Images: the copter planner's fixed arrays and the copter-plan message.
    let images = scenario.capacities.max_images;
    if images > MAX_IMAGES {
        return over(
            "capacities.max_images".into(),
            images as u64,
            "wtm_planner::copter::MAX_IMAGES",
            MAX_IMAGES,
            "lower capacities.max_images",
        );
    }
    if images > wtm_ipc::MAX_IMAGES {
        return over(
            "capacities.max_images".into(),
            images as u64,
            "wtm_ipc::MAX_IMAGES (CopterPlan.observations)",
            wtm_ipc::MAX_IMAGES,
            "lower capacities.max_images",
        );
    }
    // Cells per measurement: the largest footprint the copter can take (at
    // copter.altitude_max_m, with the camera in use) must fit one CopterMeasurement.
    let z = scenario.copter.altitude_max_m;
    let side = camera.footprint_side_m(z).map_err(|source| ScenarioError::Camera {
        key: format!("cameras['{}'] at copter.altitude_max_m = {z} m", camera.name),
        source,
    })?;
    let cells = worst_case_footprint_cells(side, grid.resolution_m);
    if cells > wtm_ipc::MAX_CELLS_PER_MEASUREMENT as u64 {
        return over(
            format!(
                "the footprint of camera '{}' at copter.altitude_max_m = {z} m ({side:.2} m square on {} m cells: up to {cells} cells)",
                camera.name, grid.resolution_m
            ),
            cells,
            "wtm_ipc::MAX_CELLS_PER_MEASUREMENT (cells per measurement)",
            wtm_ipc::MAX_CELLS_PER_MEASUREMENT,
            "lower copter.altitude_max_m, narrow the camera's fov_deg or coarsen site.resolution_m",
        );
    }
    // Path cells: the process set sends the rover path in a RoverPath message; the shortest
    // possible path (the Chebyshev distance, start included) must fit it.
    let ((sx, sy), (gx, gy)) = (grid.coords(rover_start), grid.coords(rover_goal));
    let shortest = sx.abs_diff(gx).max(sy.abs_diff(gy)) as u64 + 1;
    if shortest > wtm_ipc::MAX_PATH_CELLS as u64 {
        return over(
            "the shortest rover path from rover.start_m to rover.goal_m".into(),
            shortest,
            "wtm_ipc::MAX_PATH_CELLS (RoverPath.cells)",
            wtm_ipc::MAX_PATH_CELLS,
            "move rover.start_m and rover.goal_m closer or coarsen site.resolution_m",
        );
    }
    // The iteration's trace.
    if settings.iteration_cap > MAX_ITERATIONS {
        return over(
            "planner.iteration_cap".into(),
            settings.iteration_cap as u64,
            "wtm_planner::iteration::MAX_ITERATIONS",
            MAX_ITERATIONS,
            "lower planner.iteration_cap",
        );
    }
    Ok(())
}

/// Why a process could not set its mission up.
#[derive(Debug, thiserror::Error)]
pub enum ProcessSetupError {
    /// Its flags are invalid.
    #[error("{0}")]
    Args(#[from] OverrideArgsError),
    /// The scenario is invalid.
    #[error("{0}")]
    Mission(#[from] MissionError),
}

/// Why process arguments were refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OverrideArgsError {
    /// A flag without a value.
    #[error("{0} needs a value")]
    MissingValue(String),
    /// A value that does not parse.
    #[error("invalid value `{value}` for {flag}: {reason}")]
    Invalid {
        /// The flag.
        flag: String,
        /// The value.
        value: String,
        /// Why.
        reason: String,
    },
    /// A flag this parser does not know.
    #[error("unknown argument `{0}`")]
    Unknown(String),
}

fn numbers<const N: usize>(flag: &str, v: &str) -> Result<[f64; N], OverrideArgsError> {
    let bad = |reason: String| OverrideArgsError::Invalid { flag: flag.into(), value: v.into(), reason };
    let parts: Vec<&str> = v.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(bad(format!("expected {N} comma-separated numbers")));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p.parse::<f64>().map_err(|_| bad(format!("`{p}` is not a number")))?;
        if !o.is_finite() {
            return Err(bad(format!("`{p}` is not finite")));
        }
    }
    Ok(out)
}

fn serde_value<T: serde::de::DeserializeOwned>(flag: &str, v: &str) -> Result<T, OverrideArgsError> {
    serde::Deserialize::deserialize(serde::de::value::StrDeserializer::<serde::de::value::Error>::new(v))
        .map_err(|e| OverrideArgsError::Invalid { flag: flag.into(), value: v.into(), reason: e.to_string() })
}

impl Overrides {
    /// The overrides as command-line flags (`--images 3 --camera low-res ...`), for passing to
    /// the processes of the set; [`Overrides::from_args`] reads them back. The seed is not
    /// included (the processes take `--seed` directly).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        let mut push = |flag: &str, v: String| {
            a.push(flag.to_string());
            a.push(v);
        };
        let join = |p: &[f64]| p.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(",");
        if let Some(n) = self.images {
            push("--images", n.to_string());
        }
        if let Some(c) = &self.camera {
            push("--camera", c.clone());
        }
        if let Some(s) = self.solver {
            push("--copter-solver", variant_name(&s));
        }
        if let Some(o) = self.objective {
            push("--rover-objective", variant_name(&o));
        }
        if let Some(p) = self.rover_start {
            push("--rover-start", join(&p));
        }
        if let Some(p) = self.rover_goal {
            push("--rover-goal", join(&p));
        }
        if let Some(p) = self.copter_start {
            push("--copter-start", join(&p));
        }
        if let Some(p) = self.copter_goal {
            push("--copter-goal", join(&p));
        }
        a
    }

    /// Parses the flags written by [`Overrides::to_args`].
    pub fn from_args(args: &[String]) -> Result<Self, OverrideArgsError> {
        let mut o = Overrides::default();
        let mut it = args.iter();
        while let Some(flag) = it.next() {
            let mut value =
                || it.next().cloned().ok_or_else(|| OverrideArgsError::MissingValue(flag.clone()));
            match flag.as_str() {
                "--images" => {
                    let v = value()?;
                    o.images = Some(v.parse().map_err(|_| OverrideArgsError::Invalid {
                        flag: flag.clone(),
                        value: v.clone(),
                        reason: "not a whole number".into(),
                    })?);
                }
                "--camera" => o.camera = Some(value()?),
                "--copter-solver" => o.solver = Some(serde_value(flag, &value()?)?),
                "--rover-objective" => o.objective = Some(serde_value(flag, &value()?)?),
                "--rover-start" => o.rover_start = Some(numbers(flag, &value()?)?),
                "--rover-goal" => o.rover_goal = Some(numbers(flag, &value()?)?),
                "--copter-start" => o.copter_start = Some(numbers(flag, &value()?)?),
                "--copter-goal" => o.copter_goal = Some(numbers(flag, &value()?)?),
                other => return Err(OverrideArgsError::Unknown(other.to_string())),
            }
        }
        Ok(o)
    }
}

/// The name of a unit enum variant as the configuration and the JSON spell it (`exact`,
/// `quantile`, ...).
pub fn variant_name<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        other => format!("{other:?}"),
    }
}
