//! The site: grid, terrain classes, satellite prior, hidden ground truth, passability and
//! texture, from any of the three sources.

use std::path::Path;

use wtm_belief::{BeliefCell, Grid, MapBelief};

use crate::raster::{check_values, read_class_png, read_npy_f32, read_npy_u8};
use crate::schema::{Scenario, SiteSource, TerrainClass};
use crate::truth::{TruthSampler, expected_clamp_fraction};
use crate::{ScenarioError, synth};

/// `class_map` value of a cell with no terrain class (a site from `.npy` rasters).
pub const NO_CLASS: u8 = 255;

/// The ground truth is clamped to at least this (dimensionless): a localizability index
/// must be positive, and a Gaussian draw from a wide prior can fall below zero.
pub const TRUTH_FLOOR: f32 = 0.05;

/// The largest expected fraction of a passable class's (or an `.npy` prior's passable)
/// cells whose truth the clamp may raise: 2.5 %, a prior sd of about half its mean. Wider
/// priors are refused, because their truth is no longer what the belief says it is.
pub const MAX_CLAMP_FRACTION: f64 = 0.025;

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
    /// The fraction of cells whose drawn truth the clamp at [`TRUTH_FLOOR`] raised (0 for a
    /// truth read from `site.truth_npy`).
    pub truth_clamped_fraction: f64,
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
    /// Ground truth, unless `site.truth_npy` gives it: draw 0 of a [`crate::TruthSampler`]
    /// over the prior, `truth_i = max(mean_i + sqrt(var_i) g_i, TRUTH_FLOOR)` with `g` the
    /// unit-variance Gaussian field of correlation length [`Scenario::truth_correlation_m`]
    /// seeded by `site.seed`. The prior's cells are [`BeliefCell::prior`]: their whole error
    /// is the correlated field's.
    ///
    /// A prior whose truth the clamp would raise on more than [`MAX_CLAMP_FRACTION`] of the
    /// passable cells is refused (the class table's check is in [`Scenario::validate`]).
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
                let mut cells: Vec<BeliefCell> =
                    mean.iter().zip(&var).map(|(&mean, &var)| BeliefCell::prior(mean, var)).collect();
                if let Some(p) = &s.corr_sd_npy {
                    let p = path(p);
                    let corr_sd = read_npy_f32(&p, &grid)?;
                    let limit =
                        |i: usize| ((var[i] as f64).sqrt() * (1.0 + wtm_belief::CORR_SD_SLACK)) as f32;
                    check_values(&p, &grid, &corr_sd, |v: f32| {
                        (v.is_nan() || v < 0.0).then_some("must be >= 0 (a share of the sd)")
                    })?;
                    if let Some(i) = (0..n).find(|&i| corr_sd[i] > limit(i)) {
                        let (ix, iy) = grid.coords(i as u32);
                        return Err(ScenarioError::range(
                            "site.corr_sd_npy",
                            format!("{} at cell ({ix}, {iy}) of {}", corr_sd[i], p.display()),
                            &format!("must be <= sqrt(var) = {}", (var[i] as f64).sqrt()),
                        ));
                    }
                    cells.iter_mut().zip(&corr_sd).for_each(|(c, &s)| c.corr_sd = s);
                }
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
        // Variances below f32's normal range would make the Bayes update lose precision.
        for c in &mut cells {
            if c.var < f32::MIN_POSITIVE {
                *c = BeliefCell::prior(c.mean, f32::MIN_POSITIVE);
            }
        }
        let (truth, truth_clamped_fraction) = match &s.truth_npy {
            Some(t) => {
                let t = path(t);
                let truth = read_npy_f32(&t, &grid)?;
                check_values(&t, &grid, &truth, positive)?;
                (truth, 0.0)
            }
            None => {
                if s.source == SiteSource::Npy {
                    check_npy_clamp(s.var_npy.as_deref(), &cells, &passable)?;
                }
                let mut sampler = TruthSampler::new(&grid, scenario.truth_correlation_m(), s.seed)?;
                let mut truth = vec![0.0; n];
                let drawn = sampler.draw(&cells, 0, &mut truth);
                (truth, drawn.clamped_cells as f64 / n.max(1) as f64)
            }
        };
        let prior = MapBelief::new(grid, cells)?;
        Ok(Site { grid, classes, class_map, prior, truth, truth_clamped_fraction, passable, texture })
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

    /// The prior's correlated shares of the sd, one per cell (for export).
    pub fn prior_corr_sd(&self) -> Vec<f32> {
        self.prior.cells().iter().map(|c| c.corr_sd).collect()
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

/// An `.npy` prior's truth: refused when the clamp would raise more than
/// [`MAX_CLAMP_FRACTION`] of its passable cells on average.
fn check_npy_clamp(
    var_path: Option<&Path>,
    cells: &[BeliefCell],
    passable: &[u8],
) -> Result<(), ScenarioError> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (c, _) in cells.iter().zip(passable).filter(|(_, p)| **p != 0) {
        sum += expected_clamp_fraction(c.mean as f64, c.var as f64);
        n += 1;
    }
    let fraction = if n > 0 { sum / n as f64 } else { 0.0 };
    if fraction > MAX_CLAMP_FRACTION {
        let file = var_path.map_or_else(|| "site.var_npy".to_string(), |p| p.display().to_string());
        return Err(ScenarioError::range(
            "site.var_npy",
            file,
            &format!(
                "puts {:.1} % of the passable cells' drawn truth below the floor {TRUTH_FLOOR} (at most {:.1} % \
                 is allowed): narrow the prior, or give the truth with site.truth_npy",
                100.0 * fraction,
                100.0 * MAX_CLAMP_FRACTION
            ),
        ));
    }
    Ok(())
}
