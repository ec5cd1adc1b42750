//! The shortest tour against brute force over all orders, Held-Karp against the order
//! enumeration, and the leg safety test against sampled points.

use crate::common::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wtm_planner::copter::{KeepOut, TourMethod, TourSolver};

fn random_points(rng: &mut ChaCha8Rng, k: usize) -> Vec<[f64; 3]> {
    (0..k)
        .map(|_| [rng.random_range(0.0..50.0), rng.random_range(0.0..50.0), rng.random_range(1.0..10.0)])
        .collect()
}

/// Length of the solver's order, recomputed, and whether each leg is safe.
fn order_length(
    start: [f64; 3],
    goal: [f64; 3],
    pts: &[[f64; 3]],
    order: &[u8],
    ko: Option<&KeepOut>,
) -> f64 {
    assert_eq!(order.len(), pts.len());
    let mut seen = vec![false; pts.len()];
    let mut seq = vec![start];
    for &o in order {
        assert!(!seen[o as usize], "order repeats a point");
        seen[o as usize] = true;
        seq.push(pts[o as usize]);
    }
    seq.push(goal);
    if let Some(ko) = ko {
        for w in seq.windows(2) {
            assert!(sampled_leg_distance(w[0], w[1], ko.centre) > ko.radius_m - 1e-6);
        }
    }
    seq.windows(2).map(|w| dist(w[0], w[1])).sum()
}

#[test]
fn shortest_tour_equals_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut solver = TourSolver::new(8, true);
    let mut constrained = 0;
    for trial in 0..300 {
        let k = 1 + trial % 7;
        let pts = random_points(&mut rng, k);
        let (start, goal) = ([0.0, 0.0, 2.0], [50.0, 50.0, 2.0]);
        let ko =
            KeepOut { centre: [rng.random_range(5.0..45.0), rng.random_range(5.0..45.0)], radius_m: 6.0 };
        for keep in [None, Some(&ko)] {
            let want = brute_tour(start, goal, &pts, keep.map(|k| (k.centre, k.radius_m)));
            for method in [TourMethod::Auto, TourMethod::Permutations, TourMethod::HeldKarp] {
                let got = solver.solve(start, goal, &pts, keep, f64::INFINITY, method);
                match (got, want) {
                    (Some(g), Some(w)) => {
                        assert!((g - w).abs() < 1e-9, "trial {trial} {method:?}: {g} vs {w}");
                        let l = order_length(start, goal, &pts, solver.order(), keep);
                        assert!((l - g).abs() < 1e-9);
                    }
                    (None, None) => {}
                    other => panic!("trial {trial} {method:?}: {other:?}"),
                }
            }
            if keep.is_some() && want != brute_tour(start, goal, &pts, None) {
                constrained += 1;
            }
            // A bound just below the optimum refuses; at the optimum it accepts.
            if let Some(w) = want {
                assert_eq!(solver.solve(start, goal, &pts, keep, w * (1.0 - 1e-9), TourMethod::Auto), None);
                assert!(solver.solve(start, goal, &pts, keep, w * (1.0 + 1e-12), TourMethod::Auto).is_some());
            }
        }
    }
    assert!(constrained > 30, "the keep-out changed only {constrained} tours");
}

/// Held-Karp and the order enumeration agree beyond the brute-force range too.
#[test]
fn held_karp_equals_permutations() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut solver = TourSolver::new(10, true);
    for trial in 0..40 {
        let k = 6 + trial % 5;
        let pts = random_points(&mut rng, k);
        let (start, goal) = ([25.0, 0.0, 2.0], [25.0, 50.0, 2.0]);
        let ko =
            KeepOut { centre: [rng.random_range(10.0..40.0), rng.random_range(10.0..40.0)], radius_m: 5.0 };
        for keep in [None, Some(&ko)] {
            let a = solver.solve(start, goal, &pts, keep, f64::INFINITY, TourMethod::Permutations);
            let la = a.map(|_| order_length(start, goal, &pts, solver.order(), keep));
            let b = solver.solve(start, goal, &pts, keep, f64::INFINITY, TourMethod::HeldKarp);
            let lb = b.map(|_| order_length(start, goal, &pts, solver.order(), keep));
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert!((a - b).abs() < 1e-9, "trial {trial}: {a} vs {b}");
                    assert!((la.unwrap_or(0.0) - a).abs() < 1e-9 && (lb.unwrap_or(0.0) - b).abs() < 1e-9);
                }
                (None, None) => {}
                other => panic!("trial {trial}: {other:?}"),
            }
        }
    }
    // More points than the tables hold: refused, not a panic.
    let pts = random_points(&mut rng, 11);
    assert_eq!(solver.solve([0.0; 3], [1.0; 3], &pts, None, f64::INFINITY, TourMethod::HeldKarp), None);
}

#[test]
fn leg_safety_matches_sampled_distance() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..2000 {
        let a = [rng.random_range(0.0..30.0), rng.random_range(0.0..30.0), 2.0];
        let b = if rng.random_bool(0.05) {
            a
        } else {
            [rng.random_range(0.0..30.0), rng.random_range(0.0..30.0), 5.0]
        };
        let ko =
            KeepOut { centre: [rng.random_range(0.0..30.0), rng.random_range(0.0..30.0)], radius_m: 4.0 };
        let d = sampled_leg_distance(a, b, ko.centre);
        // Sampling overestimates by at most half a step; skip the ambiguous band.
        if (d - ko.radius_m).abs() < 0.05 {
            continue;
        }
        assert_eq!(ko.leg_is_safe(a, b), d > ko.radius_m, "{a:?} {b:?} {ko:?}: {d}");
    }
}
