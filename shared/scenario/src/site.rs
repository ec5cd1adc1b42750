//! The site: grid, terrain classes, satellite prior, hidden ground truth, passability and
//! texture, from any of the three sources.

use std::path::Path;

use wtm_belief::{BeliefCell, Grid, MapBelief};

use crate::raster::{check_values, read_class_png, read_npy_f32, read_npy_u8};
use crate::schema::{Scenario, SiteSource, TerrainClass};
use crate::{ScenarioError, synth};

/// `class_map` value of a cell with no terrain class (a site from `.npy` rasters).
pub const NO_CLASS: u8 = 255;

/// The ground truth is clamped to at least this (dimensionless): a localizability index
/// must be positive, and a Gaussian draw from a wide prior can fall below zero.
pub const TRUTH_FLOOR: f32 = 0.05;

/// A site, ready for planning and simulation. All rasters have one value per cell, index
/// `iy * width + ix`, row 0 south.
#[derive(Debug, Clone)]
pub struct Site {
    /// The grid.
    pub grid: Grid,
    /// The terrain classes (`class_map` indexes this list; may be empty for `.npy` sites).
    pub classes: Vec<TerrainClass>,
    /// Per cell, the index of its class in `classes`, or [`NO_CLASS`].
    pub class_map: Vec<u8>,
    /// The satellite prior: per cell `N(mean, var)` of the localizability index.
    pub prior: MapBelief,
    /// The hidden ground truth of the localizability index (> 0), seen only by synthetic
    /// copter measurements.
    pub truth: Vec<f32>,
    /// 1 where the rover may drive (hazards known from orbit are 0). Keep-out zones of a
    /// plan (the landing disk) are added by the planner, not here.
    pub passable: Vec<u8>,
    /// Per-cell copter measurement noise factor (> 0): a reading's `w` is multiplied by it.
    pub texture: Vec<f32>,
}

impl Site {
    /// Builds the site of a scenario. `base_dir` is where the scenario's relative raster
    /// paths start (see [`Scenario::base_dir`]). Validates the scenario first.
    ///
    /// Ground truth, unless `site.truth_npy` gives it: `truth_i = max(mean_i + sqrt(var_i)
    /// g_i, TRUTH_FLOOR)`, with `g` a spatially correlated Gaussian field of zero mean and
    /// unit variance (white noise from `site.seed`, smoothed over
    /// `site.truth_correlation_m`, renormalised). The clamp touches only cells more than
    /// `mean / sqrt(var)` standard deviations below their mean (about 8 % of the cells of a
    /// class with `var = mean^2 / 2`) and raises that class's truth mean by about 2.5 %.
    pub fn build(scenario: &Scenario, base_dir: &Path) -> Result<Site, ScenarioError> {
        scenario.validate()?;
        let grid = scenario.grid()?;
        let n = grid.cells();
        let s = &scenario.site;
        let classes = scenario.terrain.classes.clone();
        let path = |p: &Path| base_dir.join(p);
        let positive = |v: f32| if v > 0.0 { None } else { Some("must be > 0") };

        let (class_map, mut texture, mut cells) = match s.source {
            SiteSource::Synthetic => {
                let layers = synth::generate(scenario);
                let cells = class_cells(&classes, &layers.class_map);
                (layers.class_map, layers.texture, cells)
            }
            SiteSource::ClassPng => {
                let Some(png) = &s.class_png else {
                    return Err(missing("class_png"));
                };
                let class_map = read_class_png(&path(png), &grid, &classes)?;
                let texture = class_map.iter().map(|&c| classes[c as usize].texture as f32).collect();
                let cells = class_cells(&classes, &class_map);
                (class_map, texture, cells)
            }
            SiteSource::Npy => {
                let (Some(mean_path), Some(var_path)) = (&s.mean_npy, &s.var_npy) else {
                    return Err(missing("mean_npy and site.var_npy"));
                };
                let (mean_path, var_path) = (path(mean_path), path(var_path));
                let mean = read_npy_f32(&mean_path, &grid)?;
                check_values(&mean_path, &grid, &mean, positive)?;
                let var = read_npy_f32(&var_path, &grid)?;
                check_values(&var_path, &grid, &var, |v: f32| {
                    if v < 0.0 {
                        Some("is a negative variance")
                    } else if v == 0.0 {
                        Some("must be > 0 (a zero variance is certainty)")
                    } else {
                        None
                    }
                })?;
                let cells = mean.iter().zip(&var).map(|(&mean, &var)| BeliefCell::prior(mean, var)).collect();
                (vec![NO_CLASS; n], vec![1.0; n], cells)
            }
        };
        let mut passable: Vec<u8> =
            class_map.iter().map(|&c| classes.get(c as usize).is_none_or(|k| k.passable) as u8).collect();
        if let Some(p) = &s.passable_npy {
            let p = path(p);
            let mask = read_npy_u8(&p, &grid)?;
            check_values(&p, &grid, &mask, |v: u8| {
                (v > 1).then_some("must be 0 (impassable) or 1 (passable)")
            })?;
            passable.iter_mut().zip(&mask).for_each(|(a, &b)| *a &= b);
        }
        if let Some(t) = &s.texture_npy {
            let t = path(t);
            texture = read_npy_f32(&t, &grid)?;
            check_values(&t, &grid, &texture, positive)?;
        }
        let truth = match &s.truth_npy {
            Some(t) => {
                let t = path(t);
                let truth = read_npy_f32(&t, &grid)?;
                check_values(&t, &grid, &truth, positive)?;
                truth
            }
            None => draw_truth(&cells, &grid, s.truth_correlation_m, s.seed),
        };
        // Variances below f32's normal range would make the Bayes update lose precision.
        for c in &mut cells {
            c.var = c.var.max(f32::MIN_POSITIVE);
        }
        let prior = MapBelief::new(grid, cells)?;
        Ok(Site { grid, classes, class_map, prior, truth, passable, texture })
    }

    /// Whether the rover may drive on cell `index`.
    pub fn is_passable(&self, index: u32) -> bool {
        self.passable.get(index as usize).is_some_and(|&p| p == 1)
    }

    /// The fraction of cells of each class, in `classes` order.
    pub fn class_fractions(&self) -> Vec<f64> {
        let mut counts = vec![0usize; self.classes.len()];
        for &c in &self.class_map {
            if let Some(k) = counts.get_mut(c as usize) {
                *k += 1;
            }
        }
        let n = self.class_map.len().max(1) as f64;
        counts.into_iter().map(|k| k as f64 / n).collect()
    }

    /// The prior means, one per cell (for export).
    pub fn prior_mean(&self) -> Vec<f32> {
        self.prior.cells().iter().map(|c| c.mean).collect()
    }

    /// The prior variances, one per cell (for export).
    pub fn prior_var(&self) -> Vec<f32> {
        self.prior.cells().iter().map(|c| c.var).collect()
    }
}

fn missing(key: &str) -> ScenarioError {
    ScenarioError::Missing { key: format!("site.{key}"), why: "the site source reads it".into() }
}

fn class_cells(classes: &[TerrainClass], class_map: &[u8]) -> Vec<BeliefCell> {
    let table: Vec<BeliefCell> =
        classes.iter().map(|c| BeliefCell::prior(c.prior_mean as f32, c.prior_var as f32)).collect();
    class_map.iter().map(|&c| table.get(c as usize).copied().unwrap_or(BeliefCell::prior(1.0, 1.0))).collect()
}

/// `truth_i = max(mean_i + sqrt(var_i) g_i, TRUTH_FLOOR)` (see [`Site::build`]).
fn draw_truth(cells: &[BeliefCell], grid: &Grid, correlation_m: f64, seed: u64) -> Vec<f32> {
    let radius = (correlation_m / grid.resolution_m).round().clamp(0.0, 10_000.0) as usize;
    let g = synth::correlated_gaussian(grid.width as usize, grid.height as usize, radius, seed);
    cells
        .iter()
        .zip(&g)
        .map(|(c, &g)| ((c.mean as f64 + (c.var as f64).sqrt() * g as f64) as f32).max(TRUTH_FLOOR))
        .collect()
}
