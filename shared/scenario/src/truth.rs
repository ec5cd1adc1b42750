//! The hidden ground truth of a synthetic experiment, drawn consistently with the belief's
//! error model (docs/model.md, "Map belief").
//!
//! A truth draw is `m_i = max(mu_i + sqrt(var_i) g_i, TRUTH_FLOOR)` over the prior
//! `N(mu_i, var_i)`, where `g` is a unit-variance Gaussian field with correlation
//! `rho(r) = exp(-r^2 / (2 l^2))`:
//!
//! - white `N(0, 1)` noise is drawn on the grid padded by the kernel's radius on every side
//!   (one ChaCha8 stream per draw, row by row),
//! - convolved with a discrete Gaussian of `sigma_b = l / sqrt 2` (in cells,
//!   `l / (sqrt 2 res)`), truncated at `4 sigma_b` and scaled so that its squared weights sum
//!   to 1 (the convolution of two Gaussians of `sigma_b` is one of `l`, so `g`'s correlation
//!   is `rho`; the scaling makes its variance 1),
//! - and cropped to the grid, so the variance is 1 everywhere, the edges included.
//!
//! When `sigma_b` is below about one cell the discrete kernel's own correlation departs from
//! `rho` at short lags (a kernel of a single tap is white noise); `l = 0` gives independent
//! cells exactly.
//!
//! The convolution is separable (rows, then columns) and every buffer is allocated once per
//! [`TruthSampler`], so Monte Carlo loops draw truth after truth without allocating.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use wtm_belief::{BeliefCell, Grid};

use crate::ScenarioError;
use crate::site::TRUTH_FLOOR;

/// The ChaCha8 stream of truth draw 0 (the scenario's own hidden truth) is
/// `TRUTH_STREAM_BASE`, of draw `k` `TRUTH_STREAM_BASE + k`; the site generator's layers use
/// streams below it.
pub const TRUTH_STREAM_BASE: u64 = 1 << 32;

/// The largest kernel radius accepted, cells (`4 sigma_b`): beyond it one draw would cost
/// `(2 r + 1)` multiply-adds per cell and pass, for a correlation far longer than any site.
pub const MAX_TRUTH_KERNEL_RADIUS: usize = 4096;

/// Draws ground truths for one grid and correlation length. See the module docs.
#[derive(Debug, Clone)]
pub struct TruthSampler {
    width: usize,
    height: usize,
    seed: u64,
    correlation_m: f64,
    /// The one-dimensional kernel, `2 radius + 1` taps, squared sum 1.
    kernel: Vec<f32>,
    radius: usize,
    /// White noise on the padded grid, `(height + 2 r) x (width + 2 r)`.
    noise: Vec<f32>,
    /// The rows convolved, `(height + 2 r) x width`.
    rows: Vec<f32>,
}

/// What one draw did besides writing the truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TruthDraw {
    /// Cells the clamp at [`TRUTH_FLOOR`] raised.
    pub clamped_cells: usize,
}

impl TruthSampler {
    /// A sampler for `grid`, correlation length `correlation_m` metres (0: independent
    /// cells), draws seeded from `seed` (the site's seed).
    pub fn new(grid: &Grid, correlation_m: f64, seed: u64) -> Result<Self, ScenarioError> {
        if !(correlation_m.is_finite() && correlation_m >= 0.0) {
            return Err(ScenarioError::range(
                "truth correlation length (m)",
                correlation_m,
                "must be finite and >= 0",
            ));
        }
        let sigma_b = correlation_m / (std::f64::consts::SQRT_2 * grid.resolution_m);
        let radius = (4.0 * sigma_b).ceil();
        if radius > MAX_TRUTH_KERNEL_RADIUS as f64 {
            return Err(ScenarioError::range(
                "truth correlation length (m)",
                correlation_m,
                &format!(
                    "needs a kernel of radius {radius} cells on {} m cells, more than {MAX_TRUTH_KERNEL_RADIUS}",
                    grid.resolution_m
                ),
            ));
        }
        let radius = radius as usize;
        let mut kernel: Vec<f64> = (0..=2 * radius)
            .map(|i| {
                let k = i as f64 - radius as f64;
                if sigma_b > 0.0 { (-k * k / (2.0 * sigma_b * sigma_b)).exp() } else { 1.0 }
            })
            .collect();
        let norm = kernel.iter().map(|w| w * w).sum::<f64>().sqrt();
        kernel.iter_mut().for_each(|w| *w /= norm);
        let (w, h) = (grid.width as usize, grid.height as usize);
        let (pw, ph) = (w + 2 * radius, h + 2 * radius);
        Ok(Self {
            width: w,
            height: h,
            seed,
            correlation_m,
            kernel: kernel.into_iter().map(|v| v as f32).collect(),
            radius,
            noise: vec![0.0; pw * ph],
            rows: vec![0.0; ph * w],
        })
    }

    /// The correlation length drawn with, metres.
    pub fn correlation_m(&self) -> f64 {
        self.correlation_m
    }

    /// The kernel's radius, cells.
    pub fn radius(&self) -> usize {
        self.radius
    }

    /// Writes the unit-variance field `g` of draw `draw` into `out` (one value per cell).
    ///
    /// # Panics
    /// If `out` does not have one value per grid cell (a caller's bug).
    pub fn field(&mut self, draw: u64, out: &mut [f32]) {
        assert_eq!(out.len(), self.width * self.height, "one value per cell");
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(TRUTH_STREAM_BASE.wrapping_add(draw));
        for v in self.noise.iter_mut() {
            *v = rng.sample::<f32, _>(StandardNormal);
        }
        let (w, r) = (self.width, self.radius);
        if r == 0 {
            out.copy_from_slice(&self.noise);
            return;
        }
        let pw = w + 2 * r;
        let taps = &self.kernel;
        // Rows: rows[y][x] = sum_k taps[k] noise[y][x + k].
        for (src, dst) in self.noise.chunks_exact(pw).zip(self.rows.chunks_exact_mut(w)) {
            for (x, d) in dst.iter_mut().enumerate() {
                *d = src[x..x + taps.len()].iter().zip(taps).map(|(a, b)| a * b).sum();
            }
        }
        // Columns: out[y][x] = sum_k taps[k] rows[y + k][x], accumulated row by row so the
        // inner loop runs along memory.
        for (y, dst) in out.chunks_exact_mut(w).enumerate() {
            dst.fill(0.0);
            for (k, &t) in taps.iter().enumerate() {
                let src = &self.rows[(y + k) * w..(y + k + 1) * w];
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d += t * s;
                }
            }
        }
    }

    /// Writes truth draw `draw` over `prior` into `out`:
    /// `max(mean + sqrt(var) g, TRUTH_FLOOR)`. Draw 0 is the scenario's own hidden truth.
    ///
    /// # Panics
    /// If `prior` or `out` does not have one value per grid cell (a caller's bug).
    pub fn draw(&mut self, prior: &[BeliefCell], draw: u64, out: &mut [f32]) -> TruthDraw {
        assert_eq!(prior.len(), self.width * self.height, "one prior cell per cell");
        self.field(draw, out);
        let mut clamped_cells = 0;
        for (m, c) in out.iter_mut().zip(prior) {
            let v = (c.mean as f64 + (c.var as f64).sqrt() * *m as f64) as f32;
            clamped_cells += (v < TRUTH_FLOOR) as usize;
            *m = v.max(TRUTH_FLOOR);
        }
        TruthDraw { clamped_cells }
    }
}

/// The standard normal distribution function `Phi(x)`, through [`erfc`] (relative error
/// below about 1e-7).
pub fn normal_cdf(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// The complementary error function (Numerical Recipes' `erfcc`, Chebyshev fit with
/// fractional error below 1.2e-7, which is ample for the clamp fractions it serves).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The expected fraction of a prior `N(mean, var)`'s truth draws the clamp at
/// [`TRUTH_FLOOR`] raises: `Phi((TRUTH_FLOOR - mean) / sqrt(var))`.
pub fn expected_clamp_fraction(mean: f64, var: f64) -> f64 {
    if var <= 0.0 {
        return if mean < TRUTH_FLOOR as f64 { 1.0 } else { 0.0 };
    }
    normal_cdf((TRUTH_FLOOR as f64 - mean) / var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_known_values() {
        for (x, p) in [
            (0.0, 0.5),
            (1.0, 0.841_344_746_068_542_9),
            (-1.0, 0.158_655_253_931_457_05),
            (-2.375, 0.008_774_475_095_738_369),
            (-3.0, 0.001_349_898_031_630_094_6),
            (2.0, 0.977_249_868_051_820_8),
        ] {
            assert!((normal_cdf(x) - p).abs() <= 2e-7 * p.max(1e-3), "Phi({x}) = {} vs {p}", normal_cdf(x));
        }
    }

    /// The field's variance is 1 everywhere, the edges included, and its correlation at
    /// several lags along x, y and the diagonal is `rho`, within Monte Carlo noise.
    #[test]
    fn field_has_unit_variance_and_the_gaussian_correlation() {
        let grid = Grid::new(120, 90, 0.2).expect("grid");
        let l = 0.8;
        let mut s = TruthSampler::new(&grid, l, 42).expect("sampler");
        assert_eq!(s.radius(), 12);
        let (w, h) = (120usize, 90usize);
        let mut g = vec![0.0f32; w * h];
        let lags: [(usize, usize); 7] = [(1, 0), (0, 1), (2, 0), (4, 0), (0, 6), (3, 3), (10, 0)];
        let (mut sum2, mut edge2, mut edge_n, mut n) = (0.0, 0.0, 0usize, 0usize);
        let mut cross = [0.0f64; 7];
        let mut cross_n = [0usize; 7];
        let draws = 60;
        for d in 0..draws {
            s.field(d, &mut g);
            for y in 0..h {
                for x in 0..w {
                    let v = g[y * w + x] as f64;
                    sum2 += v * v;
                    n += 1;
                    if x == 0 || y == 0 || x == w - 1 || y == h - 1 {
                        edge2 += v * v;
                        edge_n += 1;
                    }
                    for (k, &(dx, dy)) in lags.iter().enumerate() {
                        if x + dx < w && y + dy < h {
                            cross[k] += v * g[(y + dy) * w + x + dx] as f64;
                            cross_n[k] += 1;
                        }
                    }
                }
            }
        }
        let var = sum2 / n as f64;
        let edge = edge2 / edge_n as f64;
        assert!((var - 1.0).abs() < 0.03, "variance {var}");
        assert!((edge - 1.0).abs() < 0.06, "variance at the edges {edge}");
        for (k, &(dx, dy)) in lags.iter().enumerate() {
            let r2 = 0.04 * (dx * dx + dy * dy) as f64;
            let rho = (-r2 / (2.0 * l * l)).exp();
            let got = cross[k] / cross_n[k] as f64;
            assert!((got - rho).abs() < 0.04, "lag ({dx}, {dy}): correlation {got} vs rho {rho}");
        }
    }

    /// Independent cells: white noise, correlation 0 at lag 1; the same draw twice gives the
    /// same bits, another draw other values.
    #[test]
    fn zero_length_is_white_and_draws_are_reproducible() {
        let grid = Grid::new(200, 100, 0.2).expect("grid");
        let mut s = TruthSampler::new(&grid, 0.0, 3).expect("sampler");
        assert_eq!(s.radius(), 0);
        let mut a = vec![0.0f32; grid.cells()];
        let mut b = vec![0.0f32; grid.cells()];
        s.field(5, &mut a);
        let lag1 = a.windows(2).map(|p| p[0] as f64 * p[1] as f64).sum::<f64>() / (a.len() - 1) as f64;
        assert!(lag1.abs() < 0.02, "lag-1 correlation {lag1}");
        s.field(5, &mut b);
        assert_eq!(a, b);
        s.field(6, &mut b);
        assert_ne!(a, b);
    }

    /// The clamp: a draw counts the cells it raised, and their fraction is near the prior's
    /// expected one.
    #[test]
    fn clamp_is_counted() {
        let grid = Grid::new(300, 300, 0.2).expect("grid");
        let mut s = TruthSampler::new(&grid, 0.6, 9).expect("sampler");
        let prior = vec![BeliefCell::prior(1.0, 0.25); grid.cells()];
        let mut truth = vec![0.0f32; grid.cells()];
        let drawn = s.draw(&prior, 1, &mut truth);
        assert!(truth.iter().all(|&m| m >= TRUTH_FLOOR));
        let below = truth.iter().filter(|&&m| m == TRUTH_FLOOR).count();
        assert_eq!(drawn.clamped_cells, below);
        let expected = expected_clamp_fraction(1.0, 0.25);
        let got = drawn.clamped_cells as f64 / grid.cells() as f64;
        assert!((expected - 0.0287).abs() < 1e-3, "{expected}");
        assert!((got - expected).abs() < 0.012, "clamped {got} vs expected {expected}");
    }

    #[test]
    fn bad_lengths_are_refused() {
        let grid = Grid::new(10, 10, 0.2).expect("grid");
        for l in [-1.0, f64::NAN, f64::INFINITY, 1e6] {
            assert!(TruthSampler::new(&grid, l, 1).is_err(), "{l}");
        }
    }
}
