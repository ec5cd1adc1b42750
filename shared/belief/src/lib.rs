//! The gridded map belief: one Gaussian over the localizability index per cell, the copter
//! camera model, Bayesian fusion of copter readings and the predictive update.
//!
//! Conventions (MODEL.md): cell `(ix, iy)` has its centre at `((ix + 0.5) res, (iy + 0.5) res)`,
//! arrays are row-major with `iy` as the row (`index = iy * width + ix`), row 0 is the
//! southern edge. The localizability index `m_i > 0` scales the odometry error per metre
//! driven on the cell (`m_i * Sigma_unit`).
//!
//! Every operation works on plain slices of [`BeliefCell`], so the same code runs on an owned
//! [`MapBelief`] and on a belief that lives in shared memory.
#![deny(missing_docs)]

mod camera;
mod grid;

pub use camera::{CameraError, CameraModel, Footprint};
pub use grid::{Grid, GridError};

use sha2::{Digest, Sha256};

/// One cell of the map belief: `m_i ~ N(mean, var)`.
///
/// `#[repr(C)]`, 8 bytes, `mean` at offset 0 and `var` at offset 4, both little-endian `f32`
/// on every supported target. This is also the element type of the shared-memory belief
/// slice, so the planners read the belief straight out of shared memory.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BeliefCell {
    /// Mean of the localizability index (dimensionless, > 0).
    pub mean: f32,
    /// Variance of the localizability index (> 0).
    pub var: f32,
}

const _: () = assert!(std::mem::size_of::<BeliefCell>() == 8);

/// One reading of one cell by a copter image: `z = m_i + N(0, noise_var)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellReading {
    /// Cell index (`iy * width + ix`).
    pub index: u32,
    /// The measured localizability index.
    pub value: f32,
    /// Measurement noise variance `w` for this cell (texture factor included).
    pub noise_var: f32,
}

/// Why a measurement or a belief was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BeliefError {
    /// A reading names a cell outside the grid.
    #[error("reading {position}: cell index {index} is outside the {cells}-cell map")]
    CellOutOfMap {
        /// Position of the reading in its measurement.
        position: usize,
        /// The offending index.
        index: u32,
        /// Number of cells in the map.
        cells: usize,
    },
    /// A reading's value is NaN or infinite.
    #[error("reading {position} (cell {index}): value {value} is not finite")]
    NonFiniteReading {
        /// Position of the reading in its measurement.
        position: usize,
        /// Cell index.
        index: u32,
        /// The value.
        value: f32,
    },
    /// A reading's noise variance is not a positive, finite, normal (not subnormal) `f32`.
    #[error(
        "reading {position} (cell {index}): noise variance {noise_var} is not positive, finite and normal (>= f32::MIN_POSITIVE)"
    )]
    BadNoiseVariance {
        /// Position of the reading in its measurement.
        position: usize,
        /// Cell index.
        index: u32,
        /// The variance.
        noise_var: f32,
    },
    /// A measurement with no readings.
    #[error("measurement has no readings")]
    EmptyMeasurement,
    /// A belief cell is not a valid Gaussian (mean or variance not finite, variance <= 0).
    #[error(
        "belief cell {index}: mean {mean}, var {var} is not a valid Gaussian (finite mean, finite var > 0)"
    )]
    InvalidCell {
        /// Cell index.
        index: usize,
        /// Mean.
        mean: f32,
        /// Variance.
        var: f32,
    },
    /// The number of cells does not match the grid.
    #[error("belief has {got} cells, the grid needs {expected}")]
    SizeMismatch {
        /// Cells expected from the grid.
        expected: usize,
        /// Cells given.
        got: usize,
    },
}

/// The Gaussian (Kalman) update of one cell by a reading `z` with noise variance `w`:
/// `var' = var w / (var + w)`, `mean' = mean + var / (var + w) (z - mean)`.
///
/// Departure from MODEL.md, on purpose: the localizability index is never negative (it
/// scales a covariance), but a noisy reading of a feature-rich cell can pull the Gaussian
/// mean below 0. The mean is then projected onto the feasible set, `mean' = max(mean', 0)`
/// (the usual estimate projection of a constrained Kalman filter); the variance is the
/// Gaussian one. Without it a single low reading would make the cell's drift negative and
/// the rover planner's edge weights meaningless.
///
/// Computed in `f64` and rounded once to `f32`, so the result is the same on every target.
#[inline]
pub fn gaussian_update(cell: BeliefCell, z: f32, w: f32) -> BeliefCell {
    let (m, v, z, w) = (cell.mean as f64, cell.var as f64, z as f64, w as f64);
    let gain = v / (v + w);
    BeliefCell { mean: (m + gain * (z - m)).max(0.0) as f32, var: (v * w / (v + w)) as f32 }
}

/// The predictive update: the most likely reading is `z = mean`, so only the variance shrinks.
#[inline]
pub fn predicted_variance(var: f32, w: f32) -> f32 {
    let (v, w) = (var as f64, w as f64);
    (v * w / (v + w)) as f32
}

/// Checks every reading of a measurement against a map of `cells` cells.
pub fn validate_readings(readings: &[CellReading], cells: usize) -> Result<(), BeliefError> {
    if readings.is_empty() {
        return Err(BeliefError::EmptyMeasurement);
    }
    for (position, r) in readings.iter().enumerate() {
        if r.index as usize >= cells {
            return Err(BeliefError::CellOutOfMap { position, index: r.index, cells });
        }
        if !r.value.is_finite() {
            return Err(BeliefError::NonFiniteReading { position, index: r.index, value: r.value });
        }
        // A subnormal noise variance (below f32::MIN_POSITIVE) is refused with zero and
        // negative ones: `v w / (v + w)` then rounds to a subnormal or to 0 in f32, so two
        // such readings of one cell drive its variance to exactly 0 (an invalid belief that
        // no later reading can move). Found by tests/prop_fusion.rs.
        if !(r.noise_var.is_normal() && r.noise_var > 0.0) {
            return Err(BeliefError::BadNoiseVariance { position, index: r.index, noise_var: r.noise_var });
        }
    }
    Ok(())
}

/// Fuses one copter measurement into a belief, in reading order.
///
/// All readings are validated first; on any error the belief is left untouched, so a bad
/// measurement can never half-apply. Returns the number of cells updated.
pub fn fuse_readings(cells: &mut [BeliefCell], readings: &[CellReading]) -> Result<usize, BeliefError> {
    validate_readings(readings, cells.len())?;
    for r in readings {
        let c = &mut cells[r.index as usize];
        *c = gaussian_update(*c, r.value, r.noise_var);
    }
    Ok(readings.len())
}

/// Checks that every cell is a valid Gaussian: finite mean, finite variance > 0.
pub fn validate_cells(cells: &[BeliefCell]) -> Result<(), BeliefError> {
    match cells.iter().position(|c| !(c.mean.is_finite() && c.var.is_finite() && c.var > 0.0)) {
        Some(index) => {
            Err(BeliefError::InvalidCell { index, mean: cells[index].mean, var: cells[index].var })
        }
        None => Ok(()),
    }
}

/// The belief's fingerprint (MODEL.md): SHA-256 over the cells in index order, each as
/// `mean` then `var`, little-endian `f32`.
pub fn fingerprint(cells: &[BeliefCell]) -> [u8; 32] {
    let mut hasher = Sha256::new();
    // Hash in blocks so the bytes are produced without allocating a copy of the belief.
    let mut block = [0u8; 8 * 512];
    for chunk in cells.chunks(512) {
        for (dst, c) in block.chunks_exact_mut(8).zip(chunk) {
            dst[..4].copy_from_slice(&c.mean.to_le_bytes());
            dst[4..].copy_from_slice(&c.var.to_le_bytes());
        }
        hasher.update(&block[..chunk.len() * 8]);
    }
    hasher.finalize().into()
}

/// Lower-case hex of a fingerprint.
pub fn fingerprint_hex(digest: &[u8; 32]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// An owned map belief: the grid and one [`BeliefCell`] per cell.
#[derive(Debug, Clone, PartialEq)]
pub struct MapBelief {
    grid: Grid,
    cells: Vec<BeliefCell>,
}

impl MapBelief {
    /// Builds a belief, checking the size and that every cell is a valid Gaussian.
    pub fn new(grid: Grid, cells: Vec<BeliefCell>) -> Result<Self, BeliefError> {
        if cells.len() != grid.cells() {
            return Err(BeliefError::SizeMismatch { expected: grid.cells(), got: cells.len() });
        }
        validate_cells(&cells)?;
        Ok(Self { grid, cells })
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The cells, in index order.
    pub fn cells(&self) -> &[BeliefCell] {
        &self.cells
    }

    /// Overwrites this belief with `other`'s cells (same grid), reusing the allocation.
    pub fn copy_from(&mut self, other: &[BeliefCell]) -> Result<(), BeliefError> {
        if other.len() != self.cells.len() {
            return Err(BeliefError::SizeMismatch { expected: self.cells.len(), got: other.len() });
        }
        self.cells.copy_from_slice(other);
        Ok(())
    }

    /// Fuses a measurement (see [`fuse_readings`]); the belief is untouched on error.
    pub fn fuse(&mut self, readings: &[CellReading]) -> Result<usize, BeliefError> {
        fuse_readings(&mut self.cells, readings)
    }

    /// Mutable access to the cells, for in-place predictive updates.
    ///
    /// The caller keeps every cell a valid Gaussian; [`validate_cells`] checks it.
    pub fn cells_mut(&mut self) -> &mut [BeliefCell] {
        &mut self.cells
    }

    /// The fingerprint of this belief (see [`fingerprint`]).
    pub fn fingerprint(&self) -> [u8; 32] {
        fingerprint(&self.cells)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Gaussian update against the closed form of the product of two Gaussians:
    /// precision adds, and the mean is the precision-weighted average.
    #[test]
    fn gaussian_update_matches_closed_form() {
        for (m, v, z, w) in [(1.0f32, 0.5f32, 2.0f32, 0.1f32), (0.3, 0.01, 0.9, 2.0), (2.5, 1.0, 2.5, 1.0)] {
            let post = gaussian_update(BeliefCell { mean: m, var: v }, z, w);
            let (m, v, z, w) = (m as f64, v as f64, z as f64, w as f64);
            let precision = 1.0 / v + 1.0 / w;
            let mean = (m / v + z / w) / precision;
            assert!((post.var as f64 - 1.0 / precision).abs() < 1e-6 * (1.0 / precision));
            assert!((post.mean as f64 - mean).abs() < 1e-6 * mean.abs().max(1.0));
        }
    }

    #[test]
    fn mean_is_projected_onto_non_negative_values() {
        // 0.1 + 0.5 / 0.6 (-1 - 0.1) < 0: the Gaussian mean would be -0.82.
        let post = gaussian_update(BeliefCell { mean: 0.1, var: 0.5 }, -1.0, 0.1);
        assert_eq!(post.mean, 0.0);
        assert!((post.var as f64 - 0.5 * 0.1 / 0.6).abs() < 1e-7);
    }

    #[test]
    fn predictive_update_keeps_mean_and_shrinks_variance() {
        let c = BeliefCell { mean: 1.7, var: 0.4 };
        let p = gaussian_update(c, c.mean, 0.1);
        assert_eq!(p.mean, c.mean);
        assert_eq!(p.var, predicted_variance(c.var, 0.1));
        assert!(p.var < c.var && p.var < 0.1);
    }

    #[test]
    fn bad_reading_leaves_belief_untouched() {
        let grid = Grid::new(4, 3, 0.2).expect("valid grid");
        let mut b = MapBelief::new(grid, vec![BeliefCell { mean: 1.0, var: 0.5 }; 12]).expect("valid");
        let before = b.fingerprint();
        let good = CellReading { index: 0, value: 1.2, noise_var: 0.1 };
        for bad in [
            CellReading { index: 12, value: 1.0, noise_var: 0.1 },
            CellReading { index: 1, value: f32::NAN, noise_var: 0.1 },
            CellReading { index: 1, value: f32::INFINITY, noise_var: 0.1 },
            CellReading { index: 1, value: 1.0, noise_var: 0.0 },
            CellReading { index: 1, value: 1.0, noise_var: -1.0 },
            CellReading { index: 1, value: 1.0, noise_var: f32::NAN },
        ] {
            assert!(b.fuse(&[good, bad]).is_err(), "{bad:?} must be refused");
            assert_eq!(b.fingerprint(), before, "{bad:?} changed the belief");
        }
        assert_eq!(b.fuse(&[]), Err(BeliefError::EmptyMeasurement));
        assert_eq!(b.fuse(&[good]), Ok(1));
        assert_ne!(b.fingerprint(), before);
    }

    #[test]
    fn fingerprint_is_sha256_of_le_mean_var_pairs() {
        let cells: Vec<BeliefCell> =
            (0..1500).map(|i| BeliefCell { mean: i as f32 * 0.5, var: 1.0 + i as f32 }).collect();
        let mut bytes = Vec::new();
        for c in &cells {
            bytes.extend_from_slice(&c.mean.to_le_bytes());
            bytes.extend_from_slice(&c.var.to_le_bytes());
        }
        let direct: [u8; 32] = Sha256::digest(&bytes).into();
        assert_eq!(fingerprint(&cells), direct);
        // The SHA-256 of the empty input, a published test vector.
        assert_eq!(
            fingerprint_hex(&fingerprint(&[])),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    #[test]
    fn invalid_cells_are_refused() {
        let grid = Grid::new(2, 1, 1.0).expect("valid grid");
        let bad = vec![BeliefCell { mean: 1.0, var: 0.5 }, BeliefCell { mean: 1.0, var: 0.0 }];
        assert!(matches!(MapBelief::new(grid, bad), Err(BeliefError::InvalidCell { index: 1, .. })));
        assert!(matches!(MapBelief::new(grid, vec![]), Err(BeliefError::SizeMismatch { .. })));
    }
}
