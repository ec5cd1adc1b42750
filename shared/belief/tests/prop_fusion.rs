//! Property tests of the belief: Gaussian fusion, measurement validation, the footprint's
//! cell iteration, the camera noise model and `Grid::cell_at` (README, "Faults and bad
//! input": bad input gets a clear error, never a panic, never a corrupted belief).
//!
//! What is checked, and why:
//! - Any sequence of valid measurements (finite values, including huge and negative ones;
//!   noise variances from 1e-9 to 1e6; random cells) keeps every variance positive, finite
//!   and non-increasing, and every mean finite. Each update's posterior variance is at most
//!   `min(prior var, w)`: `v w / (v + w)` is below both in exact arithmetic, and the single
//!   f64 -> f32 rounding cannot lift it above an f32 that it is below, so `<=` is exact
//!   (`<` is not: with `w >> v` the posterior rounds back to `v`).
//! - A measurement with any invalid reading (NaN or infinite value; NaN, infinite, zero,
//!   negative or subnormal noise variance; a cell outside the map) or no reading at all is
//!   refused and leaves the belief byte for byte unchanged (same fingerprint): a bad
//!   measurement can never half-apply.
//! - Fusing readings one by one equals fusing them as one measurement, bit for bit, and
//!   fusion is deterministic: map-fusion's journal replay relies on it.
//! - The update is commutative in information form (precisions add), so `z1` then `z2`
//!   gives the same variance as `z2` then `z1` up to f32 rounding (and the same mean
//!   while `gaussian_update`'s projection onto mean >= 0 is inactive): each step rounds its
//!   result to f32 once (relative error <= 2^-24), two steps compound to a few f32 ulps, so
//!   the variances must agree within 4 f32 epsilons relative, and the means within 16 f32
//!   epsilons of the largest magnitude involved (the mean is a convex combination, its
//!   rounding error scales with `max(|mu|, |z1|, |z2|)`).
//! - `Footprint::for_each_cell` (a clipped bounding box, with a fast path for yaw 0) visits
//!   exactly the cells a brute-force `contains` test over the whole grid finds, including
//!   footprints whose edges fall exactly on cell centres, where rounding decides.
//! - Camera noise and footprint side are non-decreasing in altitude; bad altitudes are
//!   refused.
//! - `Grid::cell_at` never panics for any `f64` (NaN, infinities, huge, tiny) on any valid
//!   grid, and returns `Ok` exactly for positions inside the map, with a cell that holds
//!   the position.
//!
//! Case counts are chosen so this file runs in a few seconds in debug.

use std::f64::consts::PI;

use proptest::prelude::*;
use wtm_belief::{
    BeliefCell, BeliefError, CameraModel, CellReading, Footprint, Grid, MapBelief, fuse_readings,
    gaussian_update, validate_cells, validate_readings,
};

/// A log-uniform positive number in `[10^lo, 10^hi]`, as f32.
fn log_uniform(lo: f64, hi: f64) -> impl Strategy<Value = f32> {
    (lo..=hi).prop_map(|e| 10f64.powf(e) as f32)
}

/// A valid prior cell: finite mean (negative and large included), var in [1e-6, 1e3].
fn prior_cell() -> impl Strategy<Value = BeliefCell> {
    (prop_oneof![-1e6f32..1e6f32, 0.01f32..10.0], log_uniform(-6.0, 3.0))
        .prop_map(|(mean, var)| BeliefCell::prior(mean, var))
}

/// A valid reading value: finite, typical, negative or huge.
fn reading_value() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => 0.0f32..10.0,
        2 => -1e6f32..1e6f32,
        1 => prop::sample::select(vec![-1e6f32, 1e6, 0.0, -0.0, 1e-30, -1e-30]),
    ]
}

/// A valid noise variance, in [1e-9, 1e6].
fn noise_var() -> impl Strategy<Value = f32> {
    prop_oneof![4 => log_uniform(-9.0, 6.0), 1 => prop::sample::select(vec![1e-9f32, 1e6, 1.0])]
}

/// A small grid and a valid prior on it.
fn grid_and_prior() -> impl Strategy<Value = (Grid, Vec<BeliefCell>)> {
    (1u32..=16, 1u32..=16).prop_flat_map(|(w, h)| {
        let grid = Grid::new(w, h, 0.2).expect("valid grid");
        (Just(grid), prop::collection::vec(prior_cell(), grid.cells()))
    })
}

/// One valid reading of a map of `cells` cells.
fn reading(cells: usize) -> impl Strategy<Value = CellReading> {
    (0..cells as u32, reading_value(), noise_var()).prop_map(|(index, value, noise_var)| CellReading {
        index,
        value,
        noise_var,
    })
}

/// A valid measurement: 1 to 40 readings (cells may repeat).
fn measurement(cells: usize) -> impl Strategy<Value = Vec<CellReading>> {
    prop::collection::vec(reading(cells), 1..40)
}

/// A belief, and a sequence of 1 to 6 valid measurements for it.
fn belief_and_measurements() -> impl Strategy<Value = (MapBelief, Vec<Vec<CellReading>>)> {
    grid_and_prior().prop_flat_map(|(grid, cells)| {
        let n = grid.cells();
        (Just(MapBelief::new(grid, cells).expect("valid prior")), prop::collection::vec(measurement(n), 1..6))
    })
}

/// Every way a single reading can be invalid on a map of `cells` cells.
#[derive(Debug, Clone, Copy)]
enum Bad {
    Value(f32),
    Noise(f32),
    Index(u32),
}

fn bad_kind(cells: usize) -> impl Strategy<Value = Bad> {
    let cells = cells as u32;
    prop_oneof![
        prop::sample::select(vec![f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY])
            .prop_map(Bad::Value),
        prop::sample::select(vec![
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            -1.0,
            -1e-9,
            -f32::MAX,
            f32::from_bits(1),           // the smallest subnormal
            f32::MIN_POSITIVE / 2.0,     // a subnormal
            f32::from_bits(0x007f_ffff), // the largest subnormal
        ])
        .prop_map(Bad::Noise),
        prop::num::f32::SUBNORMAL.prop_map(|v| Bad::Noise(v.abs())),
        prop_oneof![Just(cells), cells..=u32::MAX, Just(u32::MAX)].prop_map(Bad::Index),
    ]
}

fn assert_valid_cells(cells: &[BeliefCell]) -> Result<(), TestCaseError> {
    for (i, c) in cells.iter().enumerate() {
        prop_assert!(c.mean.is_finite(), "cell {i}: mean {} not finite", c.mean);
        prop_assert!(c.var.is_finite() && c.var > 0.0, "cell {i}: var {} not positive and finite", c.var);
    }
    prop_assert!(validate_cells(cells).is_ok());
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 2048,
        // Failures are shrunk and printed; the cases that found bugs are pinned as plain
        // tests below instead of a regressions file in the source tree.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Any sequence of valid measurements keeps the belief valid; variances only shrink,
    /// each update below `min(var, w)`; fusing is deterministic and reading by reading.
    #[test]
    fn valid_measurements_keep_the_belief_valid((belief, measurements) in belief_and_measurements()) {
        let mut fused = belief.clone();
        let mut stepwise = belief.clone();
        for m in &measurements {
            let before: Vec<BeliefCell> = fused.cells().to_vec();
            prop_assert_eq!(fused.fuse(m), Ok(m.len()));
            assert_valid_cells(fused.cells())?;
            for (i, (a, b)) in before.iter().zip(fused.cells()).enumerate() {
                prop_assert!(b.var <= a.var, "cell {}: var rose from {} to {}", i, a.var, b.var);
            }
            // The same readings one at a time, each checked against its own update.
            for r in m {
                let prior = stepwise.cells()[r.index as usize];
                prop_assert_eq!(stepwise.fuse(std::slice::from_ref(r)), Ok(1));
                let post = stepwise.cells()[r.index as usize];
                prop_assert!(post.var <= prior.var.min(r.noise_var),
                    "posterior var {} above min(prior {}, w {})", post.var, prior.var, r.noise_var);
                prop_assert!(post.var > 0.0 && post.mean.is_finite());
                // The mean moves towards the reading and stays between the two, projected
                // onto [0, inf) (gaussian_update keeps the index non-negative).
                let (lo, hi) = (prior.mean.min(r.value).max(0.0), prior.mean.max(r.value).max(0.0));
                prop_assert!(post.mean >= lo && post.mean <= hi, "mean {} outside [{}, {}]", post.mean, lo, hi);
            }
            prop_assert_eq!(stepwise.fingerprint(), fused.fingerprint(), "one by one differs from all at once");
        }
        // Deterministic: a replay from the same prior gives the same bytes.
        let mut replay = belief.clone();
        for m in &measurements {
            prop_assert!(replay.fuse(m).is_ok());
        }
        prop_assert_eq!(replay.fingerprint(), fused.fingerprint());
    }

    /// Any finite reading value at all (up to +-f32::MAX) and any normal noise variance
    /// keep a valid cell valid: the mean is a convex combination of mean and reading.
    #[test]
    fn extreme_finite_readings_keep_cells_valid(
        prior in prior_cell(),
        steps in prop::collection::vec(
            (
                prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO,
                prop::num::f32::POSITIVE | prop::num::f32::NORMAL,
            ),
            1..64,
        ),
    ) {
        let mut cells = [prior];
        for (value, noise_var) in steps {
            let r = CellReading { index: 0, value, noise_var };
            prop_assert_eq!(fuse_readings(&mut cells, &[r]), Ok(1));
            assert_valid_cells(&cells)?;
        }
    }

    /// A measurement with one invalid reading anywhere is refused with the matching error,
    /// and the belief is untouched.
    #[test]
    fn invalid_reading_leaves_belief_untouched(
        (belief, good, bad, at) in belief_and_measurements().prop_flat_map(|(b, ms)| {
            let n = b.cells().len();
            let good = ms[0].clone();
            let len = good.len();
            (Just(b), Just(good), (reading(n), bad_kind(n)), 0..=len)
        })
    ) {
        let (base, kind) = bad;
        let bad_reading = match kind {
            Bad::Value(v) => CellReading { value: v, ..base },
            Bad::Noise(w) => CellReading { noise_var: w, ..base },
            Bad::Index(i) => CellReading { index: i, ..base },
        };
        let mut readings = good.clone();
        readings.insert(at, bad_reading);
        let mut b = belief.clone();
        let before = b.fingerprint();
        let err = b.fuse(&readings);
        prop_assert!(err.is_err(), "{:?} accepted", bad_reading);
        prop_assert_eq!(b.fingerprint(), before, "{:?} changed the belief", bad_reading);
        prop_assert_eq!(b.cells(), belief.cells());
        let err = err.unwrap_err();
        prop_assert!(!err.to_string().is_empty());
        // The error names the first bad reading, which is ours (the rest are valid).
        let position = match err {
            BeliefError::CellOutOfMap { position, .. }
            | BeliefError::NonFiniteReading { position, .. }
            | BeliefError::BadNoiseVariance { position, .. } => position,
            other => return Err(TestCaseError::fail(format!("unexpected error {other:?}"))),
        };
        prop_assert_eq!(position, at);
        prop_assert!(validate_readings(&readings, belief.cells().len()).is_err());
        // And the empty measurement.
        prop_assert_eq!(b.fuse(&[]), Err(BeliefError::EmptyMeasurement));
        prop_assert_eq!(b.fingerprint(), before);
    }

    /// Two readings of one cell commute up to f32 rounding (information form: precisions
    /// add, the mean is the precision-weighted average).
    #[test]
    fn two_updates_commute(
        prior in prior_cell(),
        (z1, w1) in (reading_value(), noise_var()),
        (z2, w2) in (reading_value(), noise_var()),
    ) {
        let a = gaussian_update(gaussian_update(prior, z1, w1), z2, w2);
        let b = gaussian_update(gaussian_update(prior, z2, w2), z1, w1);
        let var_tol = 4.0 * f32::EPSILON * a.var.max(b.var);
        prop_assert!((a.var - b.var).abs() <= var_tol, "var {} vs {}", a.var, b.var);
        // The mean commutes while the projection onto mean >= 0 stays inactive, which it
        // does when the prior mean and both readings are >= 0 (convex combinations).
        if prior.mean >= 0.0 && z1 >= 0.0 && z2 >= 0.0 {
            let scale = prior.mean.abs().max(z1.abs()).max(z2.abs()).max(f32::MIN_POSITIVE);
            prop_assert!((a.mean - b.mean).abs() <= 16.0 * f32::EPSILON * scale, "mean {} vs {}", a.mean, b.mean);
        }
        prop_assert!(a.mean >= 0.0 && b.mean >= 0.0);
        // Against the closed form in f64.
        let (v, w1, w2) = (prior.var as f64, w1 as f64, w2 as f64);
        let exact = 1.0 / (1.0 / v + 1.0 / w1 + 1.0 / w2);
        prop_assert!((a.var as f64 - exact).abs() <= 4.0 * f32::EPSILON as f64 * exact);
    }

    /// The footprint's cell iteration equals a brute-force `contains` over every cell.
    #[test]
    fn footprint_cells_match_brute_force(
        (w, h, res) in (1u32..=40, 1u32..=40, prop::sample::select(vec![0.05f64, 0.1, 0.2, 0.25, 0.3, 1.0])),
        (fx, fy) in (-0.3f64..1.3, -0.3f64..1.3),
        (qx, qy, qside) in (-20i32..100, -20i32..100, 0i32..60),
        side_frac in 0.0f64..1.5,
        quantised in any::<bool>(),
        non_finite in prop_oneof![
            6 => Just(None),
            1 => (0usize..3, prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300]))
                .prop_map(Some),
        ],
        yaw in prop_oneof![
            3 => Just(0.0f64),
            1 => Just(-0.0f64),
            2 => (-2i32..=2).prop_map(|k| k as f64 * PI / 2.0),
            1 => (-8i32..=8).prop_map(|k| k as f64 * PI / 8.0),
            4 => -PI..PI,
        ],
    ) {
        let grid = Grid::new(w, h, res).expect("valid grid");
        let (wm, hm) = grid.extent_m();
        // Quantised footprints put edges exactly on cell centres (half-cell steps), where
        // the bounding-box arithmetic and `contains` must agree on rounding.
        let fp = match (quantised, non_finite) {
            (_, Some((k, v))) => {
                let mut p = [fx * wm, fy * hm, side_frac * wm.max(hm)];
                p[k] = v;
                Footprint::new(p[0], p[1], p[2], yaw)
            }
            (true, None) => {
                Footprint::new(qx as f64 * res / 2.0, qy as f64 * res / 2.0, qside as f64 * res / 2.0, yaw)
            }
            (false, None) => Footprint::new(fx * wm, fy * hm, side_frac * wm.max(hm), yaw),
        };
        let mut got = Vec::new();
        fp.for_each_cell(&grid, |i| got.push(i));
        let want: Vec<u32> = (0..grid.cells() as u32)
            .filter(|&i| {
                let (x, y) = grid.centre_of(i);
                fp.contains(x, y)
            })
            .collect();
        prop_assert_eq!(fp.cell_count(&grid), got.len());
        if fp.yaw.sin() != 0.0 || got == want {
            prop_assert_eq!(&got, &want, "{:?} on {}x{} at {} m", fp, w, h, res);
        } else {
            // Yaw 0: `for_each_cell` is the cell box alone (the planner and the predictive
            // update use that box as the seen set), computed by division, while
            // `contains` subtracts. They may disagree only on a centre that lies on an
            // edge up to rounding; everywhere else they must agree.
            let half = 0.5 * fp.side_m;
            let on_edge = |i: u32| {
                let (cx, cy) = grid.centre_of(i);
                let tol = 1e-9 * (res + half + fp.x.abs() + fp.y.abs());
                let (dx, dy) = ((cx - fp.x).abs(), (cy - fp.y).abs());
                ((dx - half).abs() <= tol && dy <= half + tol) || ((dy - half).abs() <= tol && dx <= half + tol)
            };
            for i in got.iter().filter(|i| !want.contains(i)).chain(want.iter().filter(|i| !got.contains(i))) {
                prop_assert!(on_edge(*i), "cell {} differs off the edge: {:?} on {}x{} at {} m", i, fp, w, h, res);
            }
        }
    }

    /// Noise and footprint grow with altitude; bad altitudes are refused.
    #[test]
    fn camera_noise_is_monotone_in_altitude(
        fov_deg in 1.0f64..179.0,
        pixels in 1u32..20_000,
        w_ref in (-6.0f64..2.0).prop_map(|e| 10f64.powf(e)),
        gsd_ref_m in (-4.0f64..0.0).prop_map(|e| 10f64.powf(e)),
        z1 in 1e-3f64..1e3,
        dz in 0.0f64..1e3,
        bad_z in prop::sample::select(vec![0.0f64, -0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY]),
    ) {
        let cam = CameraModel { name: "p".into(), fov_deg, pixels, w_ref, gsd_ref_m };
        prop_assert!(cam.validate().is_ok());
        let z2 = z1 + dz;
        let (n1, n2) = (cam.noise_var(z1).expect("valid z"), cam.noise_var(z2).expect("valid z"));
        prop_assert!(n1.is_finite() && n1 > 0.0, "noise {} at {} m", n1, z1);
        prop_assert!(n1 <= n2, "noise fell from {} at {} m to {} at {} m", n1, z1, n2, z2);
        let (s1, s2) = (cam.footprint_side_m(z1).expect("ok"), cam.footprint_side_m(z2).expect("ok"));
        prop_assert!(s1 > 0.0 && s1 <= s2);
        prop_assert!(cam.gsd_m(z1).expect("ok") <= cam.gsd_m(z2).expect("ok"));
        prop_assert!(cam.noise_var(bad_z).is_err());
        prop_assert!(cam.footprint(1.0, 1.0, bad_z, 0.0).is_err());
    }

    /// `cell_at` never panics, and is `Ok` exactly inside the map, with a cell that holds
    /// the position (boundary points may belong to either neighbour, up to rounding).
    #[test]
    fn cell_at_never_panics_and_is_ok_only_inside(
        (w, h) in prop_oneof![(1u32..=50, 1u32..=50), (1u32..=65_535, 1u32..=65_535)],
        res in prop_oneof![
            3 => (-3.0f64..1.0).prop_map(|e| 10f64.powf(e)),
            1 => prop::num::f64::POSITIVE | prop::num::f64::NORMAL,
        ],
        xs in prop::collection::vec(
            prop_oneof![
                2 => -0.2f64..1.2,
                1 => prop::num::f64::ANY,
                1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX, -f64::MAX,
                    f64::MIN_POSITIVE, -0.0, 0.0, 1e300, -1e300]),
            ],
            2..16,
        ),
    ) {
        let Ok(grid) = Grid::new(w, h, res) else {
            // Only too many cells for a u32 index can be refused here.
            prop_assert!(w as u64 * h as u64 > u32::MAX as u64);
            return Ok(());
        };
        let (wm, hm) = grid.extent_m();
        // Fractions in [-0.2, 1.2] are scaled to the map; raw values are used as they are.
        let coord = |v: f64, extent: f64| if (-0.2..=1.2).contains(&v) { v * extent } else { v };
        for pair in xs.chunks_exact(2) {
            let (x, y) = (coord(pair[0], wm), coord(pair[1], hm));
            let inside = x.is_finite() && y.is_finite() && (0.0..=wm).contains(&x) && (0.0..=hm).contains(&y);
            match grid.cell_at(x, y) {
                Ok((ix, iy)) => {
                    prop_assert!(inside, "({}, {}) is outside {} x {} m but gave a cell", x, y, wm, hm);
                    prop_assert!(ix < w && iy < h);
                    // The cell holds the position, to a relative tolerance of the snap in
                    // `cell_at` (1e-9 cells) plus rounding of `x / res`.
                    let tol = res * 1e-6;
                    prop_assert!(ix as f64 * res - tol <= x && x <= (ix as f64 + 1.0) * res + tol || ix == w - 1,
                        "x {} not in column {} of {} m", x, ix, res);
                    prop_assert!(iy as f64 * res - tol <= y && y <= (iy as f64 + 1.0) * res + tol || iy == h - 1,
                        "y {} not in row {} of {} m", y, iy, res);
                    prop_assert_eq!(grid.index_at(x, y), Ok(grid.index(ix, iy)));
                }
                Err(e) => {
                    prop_assert!(!inside, "({}, {}) is inside {} x {} m but was refused: {}", x, y, wm, hm, e);
                    prop_assert!(!e.to_string().is_empty());
                }
            }
        }
    }
}

/// Pinned from `invalid_reading_leaves_belief_untouched`: subnormal noise variances are
/// refused, since two of them would zero a cell's variance.
#[test]
fn subnormal_noise_is_refused() {
    let tiny = f32::from_bits(1);
    // What accepting it would do: the variance rounds to exactly 0 in two steps.
    let c = gaussian_update(gaussian_update(BeliefCell::prior(1.0, 1.0), 1.0, tiny), 1.0, tiny);
    assert_eq!(c.var, 0.0);
    let mut cells = [BeliefCell::prior(1.0, 1.0)];
    for w in [tiny, f32::MIN_POSITIVE / 2.0, f32::from_bits(0x007f_ffff)] {
        let r = CellReading { index: 0, value: 1.0, noise_var: w };
        assert!(matches!(fuse_readings(&mut cells, &[r, r]), Err(BeliefError::BadNoiseVariance { .. })));
        assert_eq!(cells[0], BeliefCell::prior(1.0, 1.0));
    }
    // The smallest normal f32 is still accepted.
    let r = CellReading { index: 0, value: 1.0, noise_var: f32::MIN_POSITIVE };
    assert_eq!(fuse_readings(&mut cells, &[r]), Ok(1));
    assert!(cells[0].var > 0.0);
}

/// Pinned from `footprint_cells_match_brute_force`: a footprint with a NaN centre or side
/// sees no cell (rather than every cell of the map).
#[test]
fn non_finite_footprints_see_nothing() {
    let grid = Grid::new(5, 4, 0.2).expect("valid grid");
    for fp in [
        Footprint::new(f64::NAN, 0.4, 1.0, 0.0),
        Footprint::new(0.4, f64::NAN, 1.0, 0.0),
        Footprint::new(0.4, 0.4, f64::NAN, 0.0),
        Footprint::new(f64::INFINITY, 0.4, 1.0, 0.0),
        Footprint::new(0.4, 0.4, 1.0, f64::NAN),
    ] {
        assert_eq!(fp.cell_box(&grid), None, "{fp:?}");
        assert_eq!(fp.cell_count(&grid), 0, "{fp:?}");
    }
}
