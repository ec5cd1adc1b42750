//! `Scenario::validate`: every check, in file order, with the TOML key in each message.

use std::collections::HashSet;

use crate::ScenarioError;
use crate::schema::{Matrix6Spec, Scenario, SiteSource, TerrainRole};

type Result<T = ()> = std::result::Result<T, ScenarioError>;

fn finite(key: &str, v: f64) -> Result<f64> {
    if v.is_finite() { Ok(v) } else { Err(ScenarioError::NotFinite { key: key.into(), value: v }) }
}

fn positive(key: &str, v: f64) -> Result<f64> {
    if finite(key, v)? > 0.0 { Ok(v) } else { Err(ScenarioError::range(key, v, "must be > 0")) }
}

fn non_negative(key: &str, v: f64) -> Result<f64> {
    if finite(key, v)? >= 0.0 { Ok(v) } else { Err(ScenarioError::range(key, v, "must be >= 0")) }
}

/// The synthetic truth's kernel for correlation length `l` on cells of `res` fits
/// [`crate::MAX_TRUTH_KERNEL_RADIUS`] (see [`crate::TruthSampler`]).
fn truth_kernel_fits(key: &str, l: f64, res: f64) -> Result {
    let radius = (4.0 * l / (std::f64::consts::SQRT_2 * res)).ceil();
    if radius > crate::MAX_TRUTH_KERNEL_RADIUS as f64 {
        return Err(ScenarioError::range(
            key,
            l,
            &format!(
                "needs a synthetic-truth kernel of radius {radius} cells of {res} m, more than {}",
                crate::MAX_TRUTH_KERNEL_RADIUS
            ),
        ));
    }
    Ok(())
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn fmt_point(p: &[f64]) -> String {
    let parts: Vec<String> = p.iter().map(|v| format!("{v}")).collect();
    format!("[{}]", parts.join(", "))
}

impl Scenario {
    /// Checks every value and every relation between values; the first problem found is
    /// returned, naming its TOML key.
    pub fn validate(&self) -> Result {
        self.validate_site()?;
        self.validate_terrain()?;
        self.validate_model()?;
        self.validate_vehicles()?;
        self.validate_cameras()?;
        self.validate_planner()?;
        if let Some(c) = &self.campaign {
            c.validate(self)?;
        }
        Ok(())
    }

    fn extent(&self) -> (f64, f64) {
        let r = self.site.resolution_m;
        (self.site.width as f64 * r, self.site.height as f64 * r)
    }

    fn in_map(&self, key: &str, p: &[f64]) -> Result {
        for (i, &v) in p.iter().enumerate().take(2) {
            finite(&format!("{key}[{i}]"), v)?;
        }
        let (w, h) = self.extent();
        if !((0.0..=w).contains(&p[0]) && (0.0..=h).contains(&p[1])) {
            return Err(ScenarioError::range(
                key,
                fmt_point(p),
                &format!("is outside the {w} m x {h} m map (x in [0, {w}], y in [0, {h}])"),
            ));
        }
        Ok(())
    }

    fn validate_site(&self) -> Result {
        let s = &self.site;
        if s.name.trim().is_empty() {
            return Err(ScenarioError::range("site.name", "\"\"", "must not be empty"));
        }
        if s.width == 0 {
            return Err(ScenarioError::range("site.width", 0, "must be >= 1 cell"));
        }
        if s.height == 0 {
            return Err(ScenarioError::range("site.height", 0, "must be >= 1 cell"));
        }
        let cells = s.width as u64 * s.height as u64;
        let too_large = |limit: u64, limit_name: &str| ScenarioError::GridTooLarge {
            width: s.width as u64,
            height: s.height as u64,
            cells,
            limit,
            limit_name: limit_name.into(),
        };
        // The rover planner's limit (2^30 cells: its queue links keep two flag bits above
        // the cell index) is below the 32-bit cell index's.
        let max_grid = wtm_common::MAX_GRID_CELLS as u64;
        if cells > max_grid {
            return Err(too_large(max_grid, "the rover planner's limit"));
        }
        let cap = &self.capacities;
        if cap.max_cells > max_grid {
            return Err(ScenarioError::range(
                "capacities.max_cells",
                cap.max_cells,
                &format!("must be <= {max_grid} (the rover planner's limit)"),
            ));
        }
        if cells > cap.max_cells {
            return Err(too_large(cap.max_cells, "capacities.max_cells"));
        }
        positive("site.resolution_m", s.resolution_m)?;
        if let Some(l) = s.truth_correlation_m {
            truth_kernel_fits(
                "site.truth_correlation_m",
                non_negative("site.truth_correlation_m", l)?,
                s.resolution_m,
            )?;
        }
        non_negative("site.keep_clear_radius_m", s.keep_clear_radius_m)?;
        for (i, p) in s.keep_clear_m.iter().enumerate() {
            self.in_map(&format!("site.keep_clear_m[{i}]"), p)?;
        }
        let source_name = match s.source {
            SiteSource::Synthetic => "synthetic",
            SiteSource::ClassPng => "class_png",
            SiteSource::Npy => "npy",
        };
        let uses = |key: &str| -> bool {
            matches!(
                (s.source, key),
                (SiteSource::ClassPng, "class_png")
                    | (SiteSource::Npy, "mean_npy" | "var_npy" | "corr_sd_npy")
                    | (SiteSource::ClassPng | SiteSource::Npy, "passable_npy" | "truth_npy" | "texture_npy")
            )
        };
        let paths = [
            ("class_png", &s.class_png),
            ("mean_npy", &s.mean_npy),
            ("var_npy", &s.var_npy),
            ("corr_sd_npy", &s.corr_sd_npy),
            ("passable_npy", &s.passable_npy),
            ("truth_npy", &s.truth_npy),
            ("texture_npy", &s.texture_npy),
        ];
        for (key, path) in paths {
            if path.is_some() && !uses(key) {
                return Err(ScenarioError::Contradiction(format!(
                    "site.{key} is set, but site.source = \"{source_name}\" does not read it"
                )));
            }
            if let Some(p) = path
                && p.as_os_str().is_empty()
            {
                return Err(ScenarioError::range(format!("site.{key}"), "\"\"", "must not be empty"));
            }
        }
        let need = |key: &str, present: bool| -> Result {
            if present {
                Ok(())
            } else {
                Err(ScenarioError::Missing {
                    key: format!("site.{key}"),
                    why: format!("site.source = \"{source_name}\" reads it"),
                })
            }
        };
        match s.source {
            SiteSource::ClassPng => need("class_png", s.class_png.is_some())?,
            SiteSource::Npy => {
                need("mean_npy", s.mean_npy.is_some())?;
                need("var_npy", s.var_npy.is_some())?;
            }
            SiteSource::Synthetic => {}
        }
        Ok(())
    }

    fn validate_terrain(&self) -> Result {
        let classes = &self.terrain.classes;
        if classes.len() > 255 {
            return Err(ScenarioError::range(
                "terrain.classes",
                classes.len(),
                "entries: at most 255 classes",
            ));
        }
        if classes.is_empty() && self.site.source != SiteSource::Npy {
            return Err(ScenarioError::Missing {
                key: "terrain.classes".into(),
                why: "site.source = \"synthetic\" and \"class_png\" need the class table".into(),
            });
        }
        let (mut names, mut ids, mut colours, mut roles) =
            (HashSet::new(), HashSet::new(), HashSet::new(), HashSet::new());
        for (i, c) in classes.iter().enumerate() {
            let at = format!("terrain.classes[{i}]");
            if c.name.trim().is_empty() {
                return Err(ScenarioError::range(format!("{at}.name"), "\"\"", "must not be empty"));
            }
            let key = |field: &str| format!("terrain class '{}': {at}.{field}", c.name);
            if !names.insert(c.name.as_str()) {
                return Err(ScenarioError::Duplicate {
                    key: format!("{at}.name"),
                    what: format!("name '{}'", c.name),
                });
            }
            if !ids.insert(c.id) {
                return Err(ScenarioError::Duplicate { key: key("id"), what: format!("id {}", c.id) });
            }
            if !colours.insert(c.colour) {
                let [r, g, b] = c.colour;
                return Err(ScenarioError::Duplicate {
                    key: key("colour"),
                    what: format!("colour [{r}, {g}, {b}]"),
                });
            }
            positive(&key("prior_mean"), c.prior_mean)?;
            positive(&key("prior_var"), c.prior_var)?;
            positive(&key("texture"), c.texture)?;
            if c.prior_mean > f32::MAX as f64 || c.prior_var > f32::MAX as f64 || c.texture > f32::MAX as f64
            {
                return Err(ScenarioError::Contradiction(format!(
                    "terrain class '{}': prior_mean, prior_var and texture must fit in f32",
                    c.name
                )));
            }
            // The synthetic generator scales the texture by up to MAX_TEXTURE_MODULATION; a
            // class texture near f32::MAX would become infinite there (tests/prop_scenario.rs
            // tries texture = 3.14e38).
            let max_texture = f64::from(f32::MAX / crate::synth::MAX_TEXTURE_MODULATION);
            if c.texture > max_texture {
                return Err(ScenarioError::range(
                    key("texture"),
                    format!("{:e}", c.texture),
                    &format!(
                        "must be <= {max_texture:e} (the synthetic generator scales it by up to {}, \
                         and the product must fit in f32)",
                        crate::synth::MAX_TEXTURE_MODULATION
                    ),
                ));
            }
            // The prior mean and the texture are stored as f32 and must stay > 0 there: a
            // positive f64 below f32's normal range (e.g. 1e-50) rounds to 0 (or to a
            // subnormal that a texture modulation rounds to 0), a prior mean of 0 breaks
            // `m_i > 0`. (A tiny prior_var is raised to f32::MIN_POSITIVE by Site::build.)
            // Checked by tests/prop_scenario.rs.
            for (field, v) in [("prior_mean", c.prior_mean), ("texture", c.texture)] {
                if v < f32::MIN_POSITIVE as f64 {
                    return Err(ScenarioError::range(
                        key(field),
                        v,
                        &format!(
                            "must be >= {:e} (the smallest normal f32), or it rounds to 0",
                            f32::MIN_POSITIVE
                        ),
                    ));
                }
            }
            // A truth drawn from the prior is clamped at TRUTH_FLOOR; a prior wide enough for
            // the clamp to touch many cells makes the drawn truth no longer what the belief
            // says (its mean rises), and the calibration meaningless.
            let clamped = crate::expected_clamp_fraction(c.prior_mean, c.prior_var);
            if c.passable && clamped > crate::MAX_CLAMP_FRACTION {
                return Err(ScenarioError::range(
                    key("prior_var"),
                    c.prior_var,
                    &format!(
                        "puts {:.1} % of the class's truth below the floor {} (sd {:.3} for mean {}): at most \
                         {:.1} % is allowed; keep the prior's sd below about 0.4 x its mean",
                        100.0 * clamped,
                        crate::TRUTH_FLOOR,
                        c.prior_var.sqrt(),
                        c.prior_mean,
                        100.0 * crate::MAX_CLAMP_FRACTION
                    ),
                ));
            }
            if let Some(role) = c.role {
                if !roles.insert(role) {
                    return Err(ScenarioError::Duplicate {
                        key: key("role"),
                        what: format!("role \"{}\"", role.as_str()),
                    });
                }
                if c.passable == (role == TerrainRole::Hazard) {
                    return Err(ScenarioError::Contradiction(format!(
                        "terrain class '{}': role = \"{}\" needs passable = {}",
                        c.name,
                        role.as_str(),
                        role != TerrainRole::Hazard
                    )));
                }
            }
        }
        if !classes.is_empty() && !classes.iter().any(|c| c.passable) {
            return Err(ScenarioError::Contradiction(
                "terrain.classes: no class is passable, the rover could not move".into(),
            ));
        }
        if self.site.source == SiteSource::Synthetic {
            for role in TerrainRole::ALL {
                if !roles.contains(&role) {
                    let known: Vec<&str> = classes.iter().map(|c| c.name.as_str()).collect();
                    return Err(ScenarioError::Missing {
                        key: format!("a [[terrain.classes]] entry with role = \"{}\"", role.as_str()),
                        why: format!(
                            "site.source = \"synthetic\" needs one class per role (classes defined: {})",
                            known.join(", ")
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    fn validate_model(&self) -> Result {
        let m = &self.model;
        let p = finite("model.quantile_p", m.quantile_p)?;
        if !(p > 0.0 && p < 1.0) {
            return Err(ScenarioError::range("model.quantile_p", p, "must be strictly between 0 and 1"));
        }
        check_matrix("model.sigma_unit", &m.sigma_unit)?;
        check_matrix("model.weight", &m.weight)?;
        check_matrix("model.p0", &m.p0)?;
        let l = non_negative("model.correlation_m", m.correlation_m)?;
        let reach = wtm_common::CORRELATION_REACH_LENGTHS * l / self.site.resolution_m;
        let max_reach = wtm_common::MAX_CORRELATION_REACH;
        if reach > max_reach as f64 {
            return Err(ScenarioError::range(
                "model.correlation_m",
                l,
                &format!(
                    "reaches {:.0} cells of {} m (5 lengths), more than the cost model's {max_reach}",
                    reach.ceil(),
                    self.site.resolution_m
                ),
            ));
        }
        if self.site.truth_correlation_m.is_none() {
            // The truth is drawn with the model's length: its kernel must fit too.
            truth_kernel_fits("model.correlation_m", l, self.site.resolution_m)?;
        }
        if m.sigma_unit.entries().iter().all(|(_, v)| *v == 0.0) {
            return Err(ScenarioError::range(
                "model.sigma_unit",
                "0",
                "must not be all zero (no path would cost anything)",
            ));
        }
        if m.weight.entries().iter().all(|(_, v)| *v == 0.0) {
            return Err(ScenarioError::range("model.weight", "0", "must not be all zero"));
        }
        Ok(())
    }

    fn validate_vehicles(&self) -> Result {
        let (r, c) = (&self.rover, &self.copter);
        self.in_map("rover.start_m", &r.start_m)?;
        self.in_map("rover.goal_m", &r.goal_m)?;
        let grid = self.grid()?;
        let start = grid.cell_at(r.start_m[0], r.start_m[1])?;
        let goal = grid.cell_at(r.goal_m[0], r.goal_m[1])?;
        if start == goal {
            return Err(ScenarioError::Contradiction(format!(
                "rover.start_m = {} and rover.goal_m = {} are in the same cell",
                fmt_point(&r.start_m),
                fmt_point(&r.goal_m)
            )));
        }
        let cheb = start.0.abs_diff(goal.0).max(start.1.abs_diff(goal.1)) as u64 + 1;
        if cheb > self.capacities.max_path_cells as u64 {
            return Err(ScenarioError::Contradiction(format!(
                "the shortest rover path has {cheb} cells, more than capacities.max_path_cells = {}",
                self.capacities.max_path_cells
            )));
        }

        positive("copter.flight_budget_s", c.flight_budget_s)?;
        positive("copter.speed_mps", c.speed_mps)?;
        non_negative("copter.hover_s_per_image", c.hover_s_per_image)?;
        positive("copter.altitude_min_m", c.altitude_min_m)?;
        positive("copter.altitude_max_m", c.altitude_max_m)?;
        if c.altitude_max_m < c.altitude_min_m {
            return Err(ScenarioError::Contradiction(format!(
                "copter.altitude_max_m = {} is below copter.altitude_min_m = {}",
                c.altitude_max_m, c.altitude_min_m
            )));
        }
        non_negative("copter.safety_distance_m", c.safety_distance_m)?;
        for (key, p) in [("copter.start_m", &c.start_m), ("copter.goal_m", &c.goal_m)] {
            self.in_map(key, p)?;
            let z = finite(&format!("{key}[2]"), p[2])?;
            if !(0.0..=c.altitude_max_m).contains(&z) {
                return Err(ScenarioError::range(
                    format!("{key}[2]"),
                    z,
                    &format!("must be within [0, copter.altitude_max_m = {}] m", c.altitude_max_m),
                ));
            }
        }
        let cap = self.capacities.max_images;
        if c.max_images == 0 || c.max_images > cap {
            return Err(ScenarioError::range(
                "copter.max_images",
                c.max_images,
                &format!("must be within [1, capacities.max_images = {cap}]"),
            ));
        }
        self.check_images(c.max_images)?;
        let delta = c.safety_distance_m;
        let xy = |p: &[f64; 3]| [p[0], p[1]];
        let pairs = [
            (
                "copter.start_m",
                xy(&c.start_m),
                "rover.start_m",
                r.start_m,
                "the rover waits there during the flight",
            ),
            (
                "copter.goal_m",
                xy(&c.goal_m),
                "rover.start_m",
                r.start_m,
                "the rover waits there during the flight",
            ),
            (
                "copter.goal_m",
                xy(&c.goal_m),
                "rover.goal_m",
                r.goal_m,
                "the disk around the landing site is rover keep-out, so the goal would be unreachable",
            ),
        ];
        for (ka, a, kb, b, why) in pairs {
            let d = dist2(a, b);
            if d <= delta {
                return Err(ScenarioError::Contradiction(format!(
                    "{ka} is {d:.2} m from {kb}, not more than copter.safety_distance_m = {delta} m ({why})"
                )));
            }
        }
        let direct = ((c.goal_m[0] - c.start_m[0]).powi(2)
            + (c.goal_m[1] - c.start_m[1]).powi(2)
            + (c.goal_m[2] - c.start_m[2]).powi(2))
        .sqrt();
        let reach = c.speed_mps * c.flight_budget_s;
        if direct > reach {
            return Err(ScenarioError::Contradiction(format!(
                "the direct flight from copter.start_m to copter.goal_m is {direct:.1} m, beyond copter.speed_mps x copter.flight_budget_s = {reach:.1} m"
            )));
        }
        Ok(())
    }

    fn validate_cameras(&self) -> Result {
        if self.cameras.is_empty() {
            return Err(ScenarioError::Missing {
                key: "cameras".into(),
                why: "the copter needs a camera".into(),
            });
        }
        let mut names = HashSet::new();
        for (i, cam) in self.cameras.iter().enumerate() {
            if cam.name.trim().is_empty() {
                return Err(ScenarioError::range(format!("cameras[{i}].name"), "\"\"", "must not be empty"));
            }
            if !names.insert(cam.name.as_str()) {
                return Err(ScenarioError::Duplicate {
                    key: format!("cameras[{i}].name"),
                    what: format!("name '{}'", cam.name),
                });
            }
            self.camera(&cam.name)?;
        }
        self.camera(&self.copter.camera).map_err(|e| match e {
            ScenarioError::UnknownCamera { name, known, .. } => {
                ScenarioError::UnknownCamera { key: "copter.camera".into(), name, known }
            }
            other => other,
        })?;
        Ok(())
    }

    fn validate_planner(&self) -> Result {
        let p = &self.planner;
        let c = &self.copter;
        let spacing = positive("planner.lattice_spacing_m", p.lattice_spacing_m)?;
        let (w, h) = self.extent();
        if spacing > w.max(h) {
            return Err(ScenarioError::range(
                "planner.lattice_spacing_m",
                spacing,
                &format!("is larger than the {w} m x {h} m map"),
            ));
        }
        if p.altitudes_m.is_empty() {
            return Err(ScenarioError::range("planner.altitudes_m", "[]", "must list at least one altitude"));
        }
        for (i, &z) in p.altitudes_m.iter().enumerate() {
            let key = format!("planner.altitudes_m[{i}]");
            finite(&key, z)?;
            if z < c.altitude_min_m || z > c.altitude_max_m {
                return Err(ScenarioError::range(
                    key,
                    z,
                    &format!(
                        "is outside [copter.altitude_min_m, copter.altitude_max_m] = [{}, {}] m",
                        c.altitude_min_m, c.altitude_max_m
                    ),
                ));
            }
            if i > 0 && z <= p.altitudes_m[i - 1] {
                return Err(ScenarioError::range(
                    key,
                    z,
                    "must be greater than the altitude before it (strictly increasing)",
                ));
            }
        }
        for (key, v) in [
            ("planner.sampling_iterations", p.sampling_iterations),
            ("planner.random_runs", p.random_runs),
            ("planner.iteration_cap", p.iteration_cap),
        ] {
            if v == 0 {
                return Err(ScenarioError::range(key, v, "must be >= 1"));
            }
        }
        let candidates = self.candidate_count();
        if candidates > self.capacities.max_candidates {
            return Err(ScenarioError::Contradiction(format!(
                "planner.lattice_spacing_m = {spacing} m and {} altitudes give {candidates} copter candidates, more than capacities.max_candidates = {}",
                p.altitudes_m.len(),
                self.capacities.max_candidates
            )));
        }
        Ok(())
    }

    /// Number of copter candidates: lattice points (at `spacing/2 + k spacing` inside the
    /// map) times altitudes.
    pub fn candidate_count(&self) -> u64 {
        let (w, h) = self.extent();
        let s = self.planner.lattice_spacing_m;
        if !(s.is_finite() && s > 0.0) {
            return u64::MAX;
        }
        // Points at s/2 + k s with s/2 + k s <= len: floor(len / s + 1/2) of them.
        let along = |len: f64| ((len / s + 0.5).floor().max(0.0)).min(u32::MAX as f64) as u64;
        along(w).saturating_mul(along(h)).saturating_mul(self.planner.altitudes_m.len() as u64)
    }
}

fn check_matrix(key: &str, m: &Matrix6Spec) -> Result {
    for (sub, v) in m.entries() {
        finite(&format!("{key}{sub}"), v)?;
    }
    let mat = m.matrix();
    let scale = mat.abs().max().max(1e-300);
    if (mat - mat.transpose()).abs().max() > 1e-12 * scale {
        return Err(ScenarioError::range(key, "(matrix)", "must be symmetric"));
    }
    if let Matrix6Spec::Diagonal(d) = m
        && let Some(i) = d.iter().position(|v| *v < 0.0)
    {
        return Err(ScenarioError::range(format!("{key}[{i}]"), d[i], "must be >= 0 (a variance)"));
    }
    if mat.symmetric_eigenvalues().min() < -1e-12 * scale {
        return Err(ScenarioError::range(key, "(matrix)", "must be positive semi-definite"));
    }
    Ok(())
}
