//! The gridded map belief: one Gaussian over the localizability index per cell, the copter
//! camera model, Bayesian fusion of copter readings and the predictive update.
//!
//! Conventions (docs/model.md): cell `(ix, iy)` has its centre at `((ix + 0.5) res, (iy + 0.5)
//! res)`, arrays are row-major with `iy` as the row (`index = iy * width + ix`), row 0 is the
//! southern edge. The localizability index `m_i > 0` scales the odometry error per metre
//! driven on the cell (`m_i * Sigma_unit`).
//!
//! **Correlated errors.** The satellite's error on one cell goes with its neighbours'. Each
//! cell's estimate error is `e_i = s_i g_i + u_i n_i`: `g` is a unit-variance field with the
//! stationary kernel `rho(r) = exp(-r^2 / (2 l^2))` (`l` the model's correlation length), `n`
//! independent unit noise, `s_i` the cell's *correlated share* of its standard deviation
//! ([`BeliefCell::corr_sd`]) and `u_i^2 = var_i - s_i^2`. On the prior `s_i = sqrt(var_i)`.
//! The per-cell Bayes update shrinks `s` by `(1 - K)` and the rest of the new variance is
//! independent noise, so the `(s, u)` form stays exact after fusion (see [`gaussian_update`]).
//!
//! Every operation works on plain slices of [`BeliefCell`], so the same code runs on an owned
//! [`MapBelief`] and on a belief that lives in shared memory.
#![deny(missing_docs)]

mod camera;
mod grid;

pub use camera::{CameraError, CameraModel, Footprint};
pub use grid::{Grid, GridError};

use sha2::{Digest, Sha256};

/// One cell of the map belief: `m_i ~ N(mean, var)`, of whose standard deviation `corr_sd`
/// is the share correlated with the neighbours' errors.
///
/// `#[repr(C)]`, 12 bytes, align 4: `mean` at offset 0, `var` at 4, `corr_sd` at 8, each a
/// little-endian `f32` on every supported target. This is also the element type of the
/// shared-memory belief slice, so the planners read the belief straight out of shared
/// memory.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BeliefCell {
    /// Mean of the localizability index (dimensionless, > 0).
    pub mean: f32,
    /// Variance of the localizability index (> 0).
    pub var: f32,
    /// `s`, the correlated share of the standard deviation: `0 <= corr_sd <= sqrt(var)`.
    /// The cell's error is `corr_sd g + u n` with `u^2 = var - corr_sd^2` (module docs).
    pub corr_sd: f32,
}

const _: () = assert!(std::mem::size_of::<BeliefCell>() == 12);

/// Relative slack of the check `corr_sd^2 <= var` ([`validate_cells`]): `corr_sd` is a
/// rounded square root or a rounded product, so it may exceed `sqrt(var)` by an ulp or two.
pub const CORR_SD_SLACK: f64 = 1e-6;

impl BeliefCell {
    /// A prior cell: every bit of its error is the correlated field's, `corr_sd = sqrt(var)`
    /// (computed in `f64`, rounded once).
    #[inline]
    pub fn prior(mean: f32, var: f32) -> Self {
        Self { mean, var, corr_sd: (var as f64).max(0.0).sqrt() as f32 }
    }

    /// A cell whose error is wholly independent of its neighbours' (`corr_sd = 0`).
    #[inline]
    pub fn independent(mean: f32, var: f32) -> Self {
        Self { mean, var, corr_sd: 0.0 }
    }

    /// `u^2 = var - corr_sd^2`, the independent part of the variance, in `f64`, never
    /// below 0 (rounding can make `corr_sd^2` exceed `var` by an ulp).
    #[inline]
    pub fn independent_var(self) -> f64 {
        let s = self.corr_sd as f64;
        (self.var as f64 - s * s).max(0.0)
    }

    /// Whether the cell is a valid Gaussian with a valid split: finite mean, finite
    /// `var > 0`, finite `corr_sd >= 0` with `corr_sd^2 <= var` (up to [`CORR_SD_SLACK`]).
    #[inline]
    pub fn is_valid(self) -> bool {
        let s = self.corr_sd as f64;
        self.mean.is_finite()
            && self.var.is_finite()
            && self.var > 0.0
            && self.corr_sd.is_finite()
            && self.corr_sd >= 0.0
            && s * s <= self.var as f64 * (1.0 + CORR_SD_SLACK)
    }
}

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
    /// A belief cell is not a valid Gaussian (see [`BeliefCell::is_valid`]).
    #[error(
        "belief cell {index}: mean {mean}, var {var}, corr_sd {corr_sd} is not a valid belief \
         (need a finite mean, a finite var > 0 and a finite corr_sd with 0 <= corr_sd <= sqrt(var))"
    )]
    InvalidCell {
        /// Cell index.
        index: usize,
        /// Mean.
        mean: f32,
        /// Variance.
        var: f32,
        /// Correlated share of the standard deviation.
        corr_sd: f32,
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

/// The Gaussian (Kalman) update of one cell by a reading `z` with noise variance `w`, with
/// gain `K = var / (var + w)`: `mean' = mean + K (z - mean)`, `var' = var w / (var + w)` and
/// `corr_sd' = (1 - K) corr_sd`.
///
/// Why `corr_sd` shrinks by `(1 - K)`: the new error is `(1 - K) e - K n_z`, the old error
/// `e = s g + u n` scaled, plus the reading's own independent noise. Its correlated part is
/// `(1 - K) s g` and everything else is independent, with variance
/// `var' - ((1 - K) s)^2`. This per-cell estimator ignores what the neighbours' readings say
/// about the cell, and in exchange its error keeps the exact `(s, u)` form, so the
/// variance of a path cost stays honest after fusion.
///
/// Departure from the plain Gaussian update, on purpose: the localizability index is never
/// negative (it scales a covariance), but a noisy reading of a feature-rich cell can pull
/// the mean below 0. The mean is then projected onto the feasible set, `mean' = max(mean',
/// 0)` (the usual estimate projection of a constrained Kalman filter); the variance is the
/// Gaussian one. Without it a single low reading would make the cell's drift negative and
/// the rover planner's edge weights meaningless.
///
/// Computed in `f64` and rounded once per field to `f32`, so the result is the same on every
/// target.
#[inline]
pub fn gaussian_update(cell: BeliefCell, z: f32, w: f32) -> BeliefCell {
    let (m, v, z, w) = (cell.mean as f64, cell.var as f64, z as f64, w as f64);
    let gain = v / (v + w);
    BeliefCell {
        mean: (m + gain * (z - m)).max(0.0) as f32,
        var: (v * w / (v + w)) as f32,
        corr_sd: (w / (v + w) * cell.corr_sd as f64) as f32,
    }
}

/// The predictive update: the most likely reading is `z = mean`, so the mean stays and only
/// the variance and its correlated share shrink, exactly as in [`gaussian_update`].
#[inline]
pub fn predicted_cell(cell: BeliefCell, w: f32) -> BeliefCell {
    BeliefCell { mean: cell.mean, var: predicted_variance(cell.var, w), corr_sd: predicted_corr_sd(cell, w) }
}

/// The variance after a reading of noise variance `w`: `var w / (var + w)`.
#[inline]
pub fn predicted_variance(var: f32, w: f32) -> f32 {
    let (v, w) = (var as f64, w as f64);
    (v * w / (v + w)) as f32
}

/// The correlated share of the standard deviation after a reading of noise variance `w`:
/// `(1 - K) corr_sd = w / (var + w) corr_sd`, rounded as in [`gaussian_update`].
#[inline]
pub fn predicted_corr_sd(cell: BeliefCell, w: f32) -> f32 {
    let (v, w) = (cell.var as f64, w as f64);
    (w / (v + w) * cell.corr_sd as f64) as f32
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
        // no later reading can move). Checked by tests/prop_fusion.rs.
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

/// Checks that every cell is valid ([`BeliefCell::is_valid`]).
pub fn validate_cells(cells: &[BeliefCell]) -> Result<(), BeliefError> {
    match cells.iter().position(|c| !c.is_valid()) {
        Some(index) => {
            let c = cells[index];
            Err(BeliefError::InvalidCell { index, mean: c.mean, var: c.var, corr_sd: c.corr_sd })
        }
        None => Ok(()),
    }
}

/// Bytes of one cell in the fingerprint (and in every serialised belief): `mean`, `var`,
/// `corr_sd`, little-endian `f32`, interleaved per cell.
pub const CELL_BYTES: usize = 12;

/// Writes one cell's [`CELL_BYTES`] bytes: `mean`, `var`, `corr_sd`, little-endian `f32`.
#[inline]
pub fn encode_cell(c: &BeliefCell, dst: &mut [u8]) {
    dst[..4].copy_from_slice(&c.mean.to_le_bytes());
    dst[4..8].copy_from_slice(&c.var.to_le_bytes());
    dst[8..12].copy_from_slice(&c.corr_sd.to_le_bytes());
}

/// The belief's fingerprint: SHA-256 over the cells in index order, each cell's fields in
/// order (`mean`, `var`, `corr_sd`), little-endian `f32`, interleaved per cell.
pub fn fingerprint(cells: &[BeliefCell]) -> [u8; 32] {
    let mut hasher = Sha256::new();
    // Hash in blocks so the bytes are produced without allocating a copy of the belief.
    let mut block = [0u8; CELL_BYTES * 512];
    for chunk in cells.chunks(512) {
        for (dst, c) in block.chunks_exact_mut(CELL_BYTES).zip(chunk) {
            encode_cell(c, dst);
        }
        hasher.update(&block[..chunk.len() * CELL_BYTES]);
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
            let post = gaussian_update(BeliefCell::prior(m, v), z, w);
            let (m, v, z, w) = (m as f64, v as f64, z as f64, w as f64);
            let precision = 1.0 / v + 1.0 / w;
            let mean = (m / v + z / w) / precision;
            assert!((post.var as f64 - 1.0 / precision).abs() < 1e-6 * (1.0 / precision));
            assert!((post.mean as f64 - mean).abs() < 1e-6 * mean.abs().max(1.0));
        }
    }

    /// The `(s, u)` split after an update against its closed form. The new error is
    /// `(1 - K)(s g + u n) - K n_z`: its correlated part is `(1 - K) s` and its independent
    /// variance `(1 - K)^2 u^2 + K^2 w`, which must equal `var' - s'^2`. Also checked by
    /// simulation: two cells that share the field `g` (correlation 1), each updated by its
    /// own reading; the covariance of their errors is `s'_1 s'_2`, each variance `var'`.
    #[test]
    fn split_update_matches_closed_form() {
        for (v, s, w) in [(0.5f32, 0.7f32, 0.1f32), (0.04, 0.1, 0.5), (2.0, 0.0, 1.0), (1.0, 1.0, 1e-3)] {
            let c = BeliefCell { mean: 1.0, var: v, corr_sd: s };
            let post = gaussian_update(c, 1.3, w);
            let (v, s, w) = (v as f64, s as f64, w as f64);
            let k = v / (v + w);
            let u2 = v - s * s;
            let closed_s = (1.0 - k) * s;
            let closed_u2 = (1.0 - k).powi(2) * u2 + k * k * w;
            assert!((post.corr_sd as f64 - closed_s).abs() <= 1e-6 * closed_s.max(1e-12), "{c:?}");
            assert!((post.independent_var() - closed_u2).abs() <= 1e-5 * closed_u2.max(1e-9), "{c:?}");
            assert!(post.is_valid());
        }
        // Simulation (a fixed-seed LCG with Box-Muller, so the test needs no RNG crate).
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut normal = move || {
            let mut uniform = || {
                state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (uniform(), uniform());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let (c1, c2) = (
            BeliefCell { mean: 3.0, var: 0.5, corr_sd: 0.6 },
            BeliefCell { mean: 4.0, var: 0.8, corr_sd: 0.5 },
        );
        let (w1, w2) = (0.2f32, 0.9f32);
        let (p1, p2) = (gaussian_update(c1, 0.0, w1), gaussian_update(c2, 0.0, w2));
        let n = 200_000;
        let (mut s11, mut s22, mut s12) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let g = normal();
            let mut truth =
                |c: BeliefCell| c.mean as f64 + c.corr_sd as f64 * g + c.independent_var().sqrt() * normal();
            let (m1, m2) = (truth(c1), truth(c2));
            let z1 = (m1 + (w1 as f64).sqrt() * normal()) as f32;
            let z2 = (m2 + (w2 as f64).sqrt() * normal()) as f32;
            // The mean projection at 0 all but never binds here (5 sd away).
            let (e1, e2) =
                (m1 - gaussian_update(c1, z1, w1).mean as f64, m2 - gaussian_update(c2, z2, w2).mean as f64);
            s11 += e1 * e1;
            s22 += e2 * e2;
            s12 += e1 * e2;
        }
        let (s11, s22, s12) = (s11 / n as f64, s22 / n as f64, s12 / n as f64);
        let tol = 0.02;
        assert!((s11 / p1.var as f64 - 1.0).abs() < tol, "var 1: {s11} vs {}", p1.var);
        assert!((s22 / p2.var as f64 - 1.0).abs() < tol, "var 2: {s22} vs {}", p2.var);
        let cov = p1.corr_sd as f64 * p2.corr_sd as f64;
        assert!((s12 / cov - 1.0).abs() < 3.0 * tol, "cov: {s12} vs {cov}");
    }

    #[test]
    fn mean_is_projected_onto_non_negative_values() {
        // 0.1 + 0.5 / 0.6 (-1 - 0.1) < 0: the Gaussian mean would be -0.82.
        let post = gaussian_update(BeliefCell::prior(0.1, 0.5), -1.0, 0.1);
        assert_eq!(post.mean, 0.0);
        assert!((post.var as f64 - 0.5 * 0.1 / 0.6).abs() < 1e-7);
    }

    #[test]
    fn predictive_update_keeps_mean_and_shrinks_variance() {
        let c = BeliefCell { mean: 1.7, var: 0.4, corr_sd: 0.5 };
        let p = gaussian_update(c, c.mean, 0.1);
        assert_eq!(p.mean, c.mean);
        assert_eq!(p, predicted_cell(c, 0.1));
        assert_eq!(p.var, predicted_variance(c.var, 0.1));
        assert_eq!(p.corr_sd, predicted_corr_sd(c, 0.1));
        assert!(p.var < c.var && p.var < 0.1 && p.corr_sd < c.corr_sd);
    }

    #[test]
    fn bad_reading_leaves_belief_untouched() {
        let grid = Grid::new(4, 3, 0.2).expect("valid grid");
        let mut b = MapBelief::new(grid, vec![BeliefCell::prior(1.0, 0.5); 12]).expect("valid");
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
    fn fingerprint_is_sha256_of_le_interleaved_cells() {
        let cells: Vec<BeliefCell> =
            (0..1500).map(|i| BeliefCell::prior(i as f32 * 0.5, 1.0 + i as f32)).collect();
        let mut bytes = Vec::new();
        for c in &cells {
            bytes.extend_from_slice(&c.mean.to_le_bytes());
            bytes.extend_from_slice(&c.var.to_le_bytes());
            bytes.extend_from_slice(&c.corr_sd.to_le_bytes());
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
        let good = BeliefCell::prior(1.0, 0.5);
        for bad in [
            BeliefCell { var: 0.0, ..good },
            BeliefCell { corr_sd: -0.1, ..good },
            BeliefCell { corr_sd: f32::NAN, ..good },
            BeliefCell { corr_sd: 0.71, ..good },
        ] {
            let r = MapBelief::new(grid, vec![good, bad]);
            assert!(matches!(r, Err(BeliefError::InvalidCell { index: 1, .. })), "{bad:?}: {r:?}");
        }
        // sqrt(var) rounded up is still valid, as is an independent cell.
        assert!(MapBelief::new(grid, vec![good, BeliefCell::independent(1.0, 0.5)]).is_ok());
        assert!(matches!(MapBelief::new(grid, vec![]), Err(BeliefError::SizeMismatch { .. })));
    }
}
