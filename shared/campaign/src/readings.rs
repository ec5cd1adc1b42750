//! Synthetic readings of the hidden truth (docs/model.md, "What the rover learns"):
//! the copter's images and the rover's own odometry readings of the cells it drove.
//!
//! A reading of cell `i` is `z = m_i + sqrt(w) n`, `n ~ N(0, 1)`: for an image `w` is the
//! camera's noise at its altitude times the cell's texture factor (docs/model.md, "Copter
//! measurements and fusion"); for the rover `w = campaign.rover_noise_var`. Each measurement draws its
//! noise from a ChaCha8 stream of its own, named by the site seed, the truth draw, the sol,
//! the source and the image's index, so a measurement sent again (after a crash) carries the
//! very same readings and a campaign is reproducible bit for bit.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use wtm_belief::{CameraError, CameraModel, CellReading, Grid};
use wtm_planner::copter::Observation;

/// Mixed into the site seed so the readings' streams never meet the truth's or the site
/// generator's.
const READING_SEED_SALT: u64 = 0x7265_6164_696e_6773; // "readings"

/// Who took a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A copter image.
    Image,
    /// The rover's odometry over the cells it drove in a sol.
    Rover,
}

/// The noise stream of one measurement.
pub fn reading_rng(site_seed: u64, draw: u64, sol: u32, source: Source, index: u32) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(site_seed ^ READING_SEED_SALT);
    let tag = match source {
        Source::Image => 1u64,
        Source::Rover => 2,
    };
    rng.set_stream((draw << 32) ^ ((sol as u64 & 0xffff) << 16) ^ (tag << 8) ^ (index as u64 & 0xff));
    rng
}

/// The readings of image `o` (footprint cells in index order) into `out` (cleared first).
/// `texture` scales each cell's noise variance.
pub fn image_readings(
    grid: &Grid,
    camera: &CameraModel,
    texture: &[f32],
    truth: &[f32],
    o: &Observation,
    rng: &mut ChaCha8Rng,
    out: &mut Vec<CellReading>,
) -> Result<(), CameraError> {
    out.clear();
    let footprint = camera.footprint(o.x, o.y, o.z, 0.0)?;
    let w = camera.noise_var(o.z)?;
    footprint.for_each_cell(grid, |i| {
        let wi = (w * texture.get(i as usize).copied().unwrap_or(1.0) as f64) as f32;
        let n: f64 = rng.sample(StandardNormal);
        let m = truth.get(i as usize).copied().unwrap_or(f32::NAN) as f64;
        out.push(CellReading { index: i, value: (m + (wi as f64).sqrt() * n) as f32, noise_var: wi });
    });
    Ok(())
}

/// The rover's readings of the cells it entered (in driving order) into `out` (cleared
/// first), each of noise variance `noise_var`.
pub fn rover_readings(
    cells: &[u32],
    truth: &[f32],
    noise_var: f32,
    rng: &mut ChaCha8Rng,
    out: &mut Vec<CellReading>,
) {
    out.clear();
    let sd = (noise_var as f64).sqrt();
    for &i in cells {
        let n: f64 = rng.sample(StandardNormal);
        let m = truth.get(i as usize).copied().unwrap_or(f32::NAN) as f64;
        out.push(CellReading { index: i, value: (m + sd * n) as f32, noise_var });
    }
}
