//! The predicted belief after a copter plan, and the cells an image sees.

use super::{CopterError, Observation};
use wtm_belief::{BeliefCell, CameraModel, Footprint, Grid, predicted_cell};

/// The footprint of an observation, recomputed from the camera and the altitude (the
/// camera is the source of truth; the observation's `footprint_side_m` is informative).
/// Axis-aligned (yaw 0), as the planner plans them.
pub fn observation_footprint(camera: &CameraModel, obs: &Observation) -> Result<Footprint, CopterError> {
    Ok(camera.footprint(obs.x, obs.y, obs.z, 0.0)?)
}

/// Calls `f(index)` for every cell an observation sees, in index order (for rendering and
/// for the readings sent over IPC). Allocation-free.
pub fn for_each_observed_cell(
    grid: &Grid,
    camera: &CameraModel,
    obs: &Observation,
    f: impl FnMut(u32),
) -> Result<(), CopterError> {
    observation_footprint(camera, obs)?.for_each_cell(grid, f);
    Ok(())
}

/// Whether cell `(ix, iy)` lies in an inclusive cell box.
#[inline]
fn in_box(b: Option<(u32, u32, u32, u32)>, ix: u32, iy: u32) -> bool {
    b.is_some_and(|(x0, y0, x1, y1)| ix >= x0 && ix <= x1 && iy >= y0 && iy <= y1)
}

/// The predicted belief (docs/model.md, predictive update): `out` = `prior`, except that
/// every cell seen by at least one observation gets [`predicted_cell`]`(cell, w)` (the
/// variance and its correlated share shrink) with `w` the smallest noise variance among the
/// observations that see it (`noise_var(z_k)` times the cell's texture factor, rounded to
/// `f32` as in a reading). Means are kept.
///
/// Validates everything before writing, so on error `out` is untouched. Allocation-free:
/// for each image's cells it asks the other images (at most
/// [`MAX_IMAGES`](super::MAX_IMAGES)) whether one of them sees the cell with less noise.
// Out of line so `wheretomap bench flight` can attribute its instructions.
#[inline(never)]
pub fn predict_belief(
    prior: &[BeliefCell],
    texture: Option<&[f32]>,
    grid: &Grid,
    camera: &CameraModel,
    observations: &[Observation],
    out: &mut [BeliefCell],
) -> Result<(), CopterError> {
    let cells = grid.cells();
    for (what, got) in [("prior belief", prior.len()), ("predicted belief", out.len())] {
        if got != cells {
            return Err(CopterError::SizeMismatch { what, expected: cells, got });
        }
    }
    if let Some(t) = texture {
        if t.len() != cells {
            return Err(CopterError::SizeMismatch { what: "texture", expected: cells, got: t.len() });
        }
        if let Some(i) = t.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(CopterError::BadTexture { index: i as u32, value: t[i] });
        }
    }
    camera.validate()?;
    if observations.len() > super::MAX_IMAGES {
        return Err(CopterError::TooManyImages {
            requested: observations.len(),
            capacity: super::MAX_IMAGES,
        });
    }
    let mut boxes = [None; super::MAX_IMAGES];
    let mut noise = [0.0f64; super::MAX_IMAGES];
    for (k, o) in observations.iter().enumerate() {
        boxes[k] = observation_footprint(camera, o)?.cell_box(grid);
        noise[k] = camera.noise_var(o.z)?;
    }
    out.copy_from_slice(prior);
    let n = observations.len();
    for k in 0..n {
        let Some((x0, y0, x1, y1)) = boxes[k] else { continue };
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                // The texture factor is the same for every image of a cell, so the smallest
                // w is the image with the smallest noise_var; ties go to the first image.
                let beaten = (0..n).any(|j| {
                    j != k
                        && (noise[j] < noise[k] || (noise[j] == noise[k] && j < k))
                        && in_box(boxes[j], ix, iy)
                });
                if beaten {
                    continue;
                }
                let i = grid.index(ix, iy) as usize;
                let tex = texture.map_or(1.0, |t| t[i] as f64);
                let w = (noise[k] * tex) as f32;
                out[i] = predicted_cell(prior[i], w);
            }
        }
    }
    Ok(())
}
