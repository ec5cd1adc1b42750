//! The copter's nadir camera: footprint and noise as functions of altitude (docs/model.md).
//!
//! A camera with field of view `fov` at altitude `z` sees a square of side
//! `2 z tan(fov / 2)`; a cell is seen when its centre lies inside the square (boundary
//! included). Ground sample distance `gsd = side / pixels`; noise variance
//! `w = w_ref (gsd / gsd_ref)^2`.

use crate::Grid;
use serde::{Deserialize, Serialize};

/// A nadir camera preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Preset name, e.g. `high-res`.
    pub name: String,
    /// Full field of view across the square footprint, degrees.
    pub fov_deg: f64,
    /// Pixels across the footprint side.
    pub pixels: u32,
    /// Noise variance of the localizability reading at the reference GSD (dimensionless^2).
    pub w_ref: f64,
    /// Reference ground sample distance, metres per pixel.
    pub gsd_ref_m: f64,
}

/// Why a camera or a camera pose was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// Field of view not in (0, 180) degrees.
    #[error("camera `{name}`: field of view {fov_deg} deg must be in (0, 180)")]
    BadFov {
        /// Camera name.
        name: String,
        /// Field of view given.
        fov_deg: f64,
    },
    /// Zero pixels, or non-positive reference figures.
    #[error(
        "camera `{name}`: pixels ({pixels}), w_ref ({w_ref}) and gsd_ref_m ({gsd_ref_m}) must be positive"
    )]
    BadParameters {
        /// Camera name.
        name: String,
        /// Pixels.
        pixels: u32,
        /// Reference noise variance.
        w_ref: f64,
        /// Reference GSD.
        gsd_ref_m: f64,
    },
    /// Altitude not positive and finite.
    #[error("camera altitude {0} m must be positive and finite")]
    BadAltitude(f64),
}

impl CameraModel {
    /// Checks the preset's numbers.
    pub fn validate(&self) -> Result<(), CameraError> {
        if !(self.fov_deg.is_finite() && self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(CameraError::BadFov { name: self.name.clone(), fov_deg: self.fov_deg });
        }
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if self.pixels == 0 || !ok(self.w_ref) || !ok(self.gsd_ref_m) {
            return Err(CameraError::BadParameters {
                name: self.name.clone(),
                pixels: self.pixels,
                w_ref: self.w_ref,
                gsd_ref_m: self.gsd_ref_m,
            });
        }
        Ok(())
    }

    fn check_altitude(z: f64) -> Result<(), CameraError> {
        if z.is_finite() && z > 0.0 { Ok(()) } else { Err(CameraError::BadAltitude(z)) }
    }

    /// Side of the square footprint at altitude `z`, metres: `2 z tan(fov/2)`.
    pub fn footprint_side_m(&self, z: f64) -> Result<f64, CameraError> {
        Self::check_altitude(z)?;
        Ok(2.0 * z * (self.fov_deg.to_radians() / 2.0).tan())
    }

    /// Ground sample distance at altitude `z`, metres per pixel.
    pub fn gsd_m(&self, z: f64) -> Result<f64, CameraError> {
        Ok(self.footprint_side_m(z)? / self.pixels as f64)
    }

    /// Noise variance `w = w_ref (gsd / gsd_ref)^2` at altitude `z` (before texture factors).
    pub fn noise_var(&self, z: f64) -> Result<f64, CameraError> {
        let ratio = self.gsd_m(z)? / self.gsd_ref_m;
        Ok(self.w_ref * ratio * ratio)
    }

    /// The footprint of an image taken at `(x, y, z)` with heading `yaw` (radians).
    pub fn footprint(&self, x: f64, y: f64, z: f64, yaw: f64) -> Result<Footprint, CameraError> {
        Ok(Footprint::new(x, y, self.footprint_side_m(z)?, yaw))
    }
}

/// A square image footprint on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Centre x, metres.
    pub x: f64,
    /// Centre y, metres.
    pub y: f64,
    /// Side, metres.
    pub side_m: f64,
    /// Heading of the square's edges, radians (0: axis-aligned).
    pub yaw: f64,
    cos: f64,
    sin: f64,
}

impl Footprint {
    /// A footprint centred at `(x, y)` with side `side_m`, rotated by `yaw`.
    pub fn new(x: f64, y: f64, side_m: f64, yaw: f64) -> Self {
        Self { x, y, side_m, yaw, cos: yaw.cos(), sin: yaw.sin() }
    }

    /// Whether a ground point (a cell centre) lies inside the square, boundary included.
    #[inline]
    pub fn contains(&self, px: f64, py: f64) -> bool {
        let (dx, dy) = (px - self.x, py - self.y);
        // Rotate into the footprint's frame.
        let u = self.cos * dx + self.sin * dy;
        let v = -self.sin * dx + self.cos * dy;
        let h = 0.5 * self.side_m;
        u.abs() <= h && v.abs() <= h
    }

    /// The inclusive cell-index box `(ix0, iy0, ix1, iy1)` that can hold seen cells, clipped
    /// to the grid; `None` when the footprint misses the map.
    pub fn cell_box(&self, grid: &Grid) -> Option<(u32, u32, u32, u32)> {
        // Half-extent of the (possibly rotated) square's bounding box.
        let h = 0.5 * self.side_m * (self.cos.abs() + self.sin.abs());
        let r = grid.resolution_m;
        // Cell ix is inside when (ix + 0.5) r in [x - h, x + h].
        let lo = |c: f64| ((c - h) / r - 0.5).ceil();
        let hi = |c: f64| ((c + h) / r - 0.5).floor();
        let (ix0, ix1, iy0, iy1) = (lo(self.x), hi(self.x), lo(self.y), hi(self.y));
        let (wmax, hmax) = (grid.width as f64 - 1.0, grid.height as f64 - 1.0);
        // Written so that a NaN bound (a NaN centre or side, or an infinite centre) gives
        // `None`: with `ix0 > ix1`-style tests NaN compares false and the box would clip to
        // the whole map, so a NaN footprint would "see" every cell (tests/prop_fusion.rs).
        let hits = ix1 >= 0.0 && iy1 >= 0.0 && ix0 <= wmax && iy0 <= hmax && ix0 <= ix1 && iy0 <= iy1;
        if !hits {
            return None;
        }
        Some((ix0.max(0.0) as u32, iy0.max(0.0) as u32, ix1.min(wmax) as u32, iy1.min(hmax) as u32))
    }

    /// Calls `f(index)` for every cell of `grid` whose centre lies inside, in index order.
    pub fn for_each_cell(&self, grid: &Grid, mut f: impl FnMut(u32)) {
        let axis_aligned = self.sin == 0.0;
        // A rotated square's bounding box, computed by division, can miss a row or column
        // whose centres `contains` accepts on an edge (e.g. yaw pi/2, where cos is 6e-17,
        // not 0). Scan the box of a square one cell larger all round; `contains` decides.
        // Checked by tests/prop_fusion.rs. (Yaw 0 keeps the exact box: the planner uses it.)
        let padded = Footprint::new(self.x, self.y, self.side_m + 2.0 * grid.resolution_m, self.yaw);
        let b = if axis_aligned { self.cell_box(grid) } else { padded.cell_box(grid) };
        let Some((ix0, iy0, ix1, iy1)) = b else { return };
        for iy in iy0..=iy1 {
            for ix in ix0..=ix1 {
                let (cx, cy) = grid.centre(ix, iy);
                if axis_aligned || self.contains(cx, cy) {
                    f(grid.index(ix, iy));
                }
            }
        }
    }

    /// Number of cells seen.
    pub fn cell_count(&self, grid: &Grid) -> usize {
        let mut n = 0;
        self.for_each_cell(grid, |_| n += 1);
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(pixels: u32) -> CameraModel {
        CameraModel { name: "t".into(), fov_deg: 90.0, pixels, w_ref: 0.01, gsd_ref_m: 0.01 }
    }

    #[test]
    fn footprint_and_noise_follow_altitude() {
        let c = cam(1000);
        assert!((c.footprint_side_m(5.0).expect("ok") - 10.0).abs() < 1e-9);
        assert!((c.gsd_m(5.0).expect("ok") - 0.01).abs() < 1e-12);
        assert!((c.noise_var(5.0).expect("ok") - 0.01).abs() < 1e-12);
        assert!((c.noise_var(10.0).expect("ok") - 0.04).abs() < 1e-12);
        // Fewer pixels: coarser GSD, more noise.
        assert!((cam(500).noise_var(5.0).expect("ok") - 0.04).abs() < 1e-12);
        assert!(c.noise_var(0.0).is_err() && c.noise_var(f64::NAN).is_err());
        assert!(CameraModel { fov_deg: 180.0, ..cam(10) }.validate().is_err());
        assert!(CameraModel { pixels: 0, ..cam(10) }.validate().is_err());
    }

    /// The cell iteration against a brute-force test of every cell centre.
    #[test]
    fn footprint_cells_match_brute_force() {
        let grid = Grid::new(60, 50, 0.2).expect("valid");
        for fp in [
            Footprint::new(5.0, 5.0, 2.0, 0.0),
            Footprint::new(0.3, 9.9, 3.1, 0.0),
            Footprint::new(6.0, 4.0, 2.5, 0.6),
            Footprint::new(-5.0, 4.0, 2.0, 0.0),
            Footprint::new(5.05, 5.05, 0.1, 0.0),
        ] {
            let mut got = Vec::new();
            fp.for_each_cell(&grid, |i| got.push(i));
            let want: Vec<u32> = (0..grid.cells() as u32)
                .filter(|&i| {
                    let (x, y) = grid.centre_of(i);
                    fp.contains(x, y)
                })
                .collect();
            assert_eq!(got, want, "{fp:?}");
        }
        // A 2 m square at 0.2 m holds 10 x 10 or 11 x 11 centres depending on alignment.
        assert_eq!(Footprint::new(5.0, 5.0, 2.0, 0.0).cell_count(&grid), 100);
    }
}
