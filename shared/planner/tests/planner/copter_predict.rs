//! The predicted belief against a direct per-cell computation, and the observed cells.

use crate::common::*;
use wtm_belief::{BeliefCell, Grid, predicted_variance};
use wtm_planner::copter::{CopterError, Observation, for_each_observed_cell, predict_belief};

fn obs(x: f64, y: f64, z: f64) -> Observation {
    Observation { x, y, z, footprint_side_m: 0.0, noise_var: 0.0 }
}

/// Per cell: every image whose square holds the centre, the smallest `w` counts.
#[test]
fn predicted_belief_matches_direct_computation() {
    let grid = Grid::new(60, 50, 0.5).expect("grid");
    let prior = belief(&grid, 4);
    let tex = texture(&grid);
    let cam = camera(70.0, 1000);
    // Overlapping images at different altitudes, one hanging off the map edge.
    let images = [obs(10.1, 10.1, 4.0), obs(12.3, 11.7, 2.0), obs(13.9, 9.2, 3.0), obs(1.1, 23.9, 4.0)];
    for texture in [None, Some(&tex[..])] {
        let mut out = vec![BeliefCell::default(); grid.cells()];
        predict_belief(&prior, texture, &grid, &cam, &images, &mut out).expect("valid");
        let half_tan = (cam.fov_deg.to_radians() / 2.0).tan();
        let mut changed = 0;
        for i in 0..grid.cells() as u32 {
            let (cx, cy) = grid.centre_of(i);
            let tf = texture.map_or(1.0, |t| t[i as usize] as f64);
            let w = images
                .iter()
                .filter(|o| (cx - o.x).abs() <= o.z * half_tan && (cy - o.y).abs() <= o.z * half_tan)
                .map(|o| {
                    let gsd = 2.0 * o.z * half_tan / cam.pixels as f64;
                    (cam.w_ref * (gsd / cam.gsd_ref_m).powi(2) * tf) as f32
                })
                .fold(f32::INFINITY, f32::min);
            let p = prior[i as usize];
            let want = if w.is_finite() { predicted_variance(p.var, w) } else { p.var };
            assert_eq!(out[i as usize].mean, p.mean, "cell {i}: the mean must be kept");
            assert_eq!(out[i as usize].var, want, "cell {i}");
            changed += usize::from(w.is_finite());
        }
        assert!(changed > 100);
    }
    // No image: the prior unchanged.
    let mut out = vec![BeliefCell::default(); grid.cells()];
    predict_belief(&prior, None, &grid, &cam, &[], &mut out).expect("valid");
    assert_eq!(out, prior);
}

#[test]
fn observed_cells_match_brute_force() {
    let grid = Grid::new(60, 50, 0.5).expect("grid");
    let cam = camera(70.0, 1000);
    let half_tan = (cam.fov_deg.to_radians() / 2.0).tan();
    for o in [obs(10.1, 10.1, 4.0), obs(0.3, 0.4, 3.0), obs(29.9, 24.9, 2.0)] {
        let mut got = Vec::new();
        for_each_observed_cell(&grid, &cam, &o, |i| got.push(i)).expect("valid");
        let want: Vec<u32> = (0..grid.cells() as u32)
            .filter(|&i| {
                let (cx, cy) = grid.centre_of(i);
                (cx - o.x).abs() <= o.z * half_tan && (cy - o.y).abs() <= o.z * half_tan
            })
            .collect();
        assert_eq!(got, want);
    }
}

#[test]
fn predict_refuses_bad_inputs_and_leaves_output() {
    let grid = Grid::new(10, 10, 0.5).expect("grid");
    let prior = belief(&grid, 1);
    let cam = camera(70.0, 1000);
    let mut out = vec![BeliefCell::prior(9.0, 9.0); grid.cells()];
    let before = out.clone();
    let im = [obs(2.0, 2.0, 2.0)];
    assert!(matches!(
        predict_belief(&prior[..5], None, &grid, &cam, &im, &mut out),
        Err(CopterError::SizeMismatch { what: "prior belief", .. })
    ));
    let bad_tex = vec![0.0f32; grid.cells()];
    assert!(matches!(
        predict_belief(&prior, Some(&bad_tex), &grid, &cam, &im, &mut out),
        Err(CopterError::BadTexture { index: 0, .. })
    ));
    assert!(matches!(
        predict_belief(&prior, None, &grid, &cam, &[obs(2.0, 2.0, -1.0)], &mut out),
        Err(CopterError::Camera(_))
    ));
    assert_eq!(out, before);
}
