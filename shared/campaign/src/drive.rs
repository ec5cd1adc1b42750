//! The rover's drive and its pose covariance (docs/model.md, "Rover pose").
//!
//! The rover drives its path cell by cell. Entering cell `i` by a move of length `d_i`
//! and heading `psi_i` adds `d_i m_i Ad(C_i) Sigma_unit Ad(C_i)^T` to its pose covariance
//! `P`, with `m_i` the cell's true localizability index and `C_i = (R(psi_i), t_i)`,
//! `t_i` the cell's centre minus the centre of the traverse's **original** start cell: the
//! pose frame is the original start's for the whole campaign, whichever sol a stretch is
//! driven on. A sol's drive stops before the move that would take it beyond
//! `drive_per_sol_m`.

use serde::{Deserialize, Serialize};
use wtm_belief::Grid;
use wtm_geometry::{Mat6, Pose, transport_covariance};
use wtm_planner::cost::{MOVES, is_diagonal, step_move};

/// Slack of the per-sol distance limit, metres: float sums of cell steps that reach the
/// limit exactly are not cut a cell short.
const LIMIT_SLACK_M: f64 = 1e-9;

/// Why a drive was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// The plan does not start at the rover's cell.
    #[error("the plan starts at cell {plan_start}, the rover is at cell {rover}")]
    WrongStart {
        /// The plan's first cell.
        plan_start: u32,
        /// The rover's cell.
        rover: u32,
    },
    /// Two consecutive cells of the plan are not 8-neighbours.
    #[error("plan step {position} is not a move between 8-neighbours")]
    NotConnected {
        /// Position of the step's second cell.
        position: usize,
    },
    /// A cell index outside the grid or the truth raster.
    #[error("cell {index} is outside the {cells}-cell map")]
    OutOfMap {
        /// The index.
        index: u32,
        /// Cells of the map.
        cells: usize,
    },
}

/// Length of move `k` on a grid of resolution `res`, metres.
#[inline]
pub fn move_length(k: usize, res: f64) -> f64 {
    if is_diagonal(k) { res * std::f64::consts::SQRT_2 } else { res }
}

/// `P += d m Ad(C) Sigma_unit Ad(C)^T` for entering `to` from `from` (8-neighbours), with
/// `C` = (the move's heading, the centre of `to` minus the centre of `origin`).
/// Returns the move's length, or `None` if the cells are not 8-neighbours.
pub fn add_move(
    p: &mut Mat6,
    grid: &Grid,
    origin: u32,
    from: u32,
    to: u32,
    m: f64,
    sigma_unit: &Mat6,
) -> Option<f64> {
    let k = step_move(grid, from, to)?;
    let d = move_length(k, grid.resolution_m);
    let (ox, oy) = grid.centre_of(origin);
    let (x, y) = grid.centre_of(to);
    let (dx, dy) = MOVES[k];
    let pose = Pose::planar(x - ox, y - oy, (dy as f64).atan2(dx as f64));
    *p += transport_covariance(&pose, sigma_unit) * (d * m);
    Some(d)
}

/// The rover's physical state: where it is, what it drove, and its pose covariance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoverTrack {
    /// The traverse's original start cell (the pose frame's origin).
    pub origin: u32,
    /// Every cell driven, the start first and the current cell last.
    pub driven: Vec<u32>,
    /// Metres driven.
    pub driven_m: f64,
    /// Pose covariance `P`, 6x6 row-major, position block first, in the original start's
    /// frame, accumulated with the true indices.
    pub p: [[f64; 6]; 6],
}

impl RoverTrack {
    /// A rover at `start` with covariance `p0`, room for `capacity` driven cells.
    pub fn new(start: u32, p0: &Mat6, capacity: usize) -> Self {
        let mut driven = Vec::with_capacity(capacity.max(1));
        driven.push(start);
        Self {
            origin: start,
            driven,
            driven_m: 0.0,
            p: std::array::from_fn(|r| std::array::from_fn(|c| p0[(r, c)])),
        }
    }

    /// The current cell.
    pub fn cell(&self) -> u32 {
        // `new` pushes the start and nothing removes cells.
        self.driven.last().copied().unwrap_or(self.origin)
    }

    /// `P` as a matrix.
    pub fn covariance(&self) -> Mat6 {
        Mat6::from_fn(|r, c| self.p[r][c])
    }

    /// The realized terminal cost so far, `tr(W P)`.
    pub fn omega(&self, weight: &Mat6) -> f64 {
        (weight * self.covariance()).trace()
    }

    /// The current cell's centre minus the original start's, metres: the offset of a plan
    /// that starts here ([`wtm_planner::CostModel::continued_from`]).
    pub fn offset_m(&self, grid: &Grid) -> (f64, f64) {
        let (ox, oy) = grid.centre_of(self.origin);
        let (x, y) = grid.centre_of(self.cell());
        (x - ox, y - oy)
    }

    /// Drives along `plan` (which starts at the current cell) for at most `limit_m`
    /// metres, accumulating `P` with the true indices `truth`; returns the cells entered
    /// (the new ones are the last that many of [`RoverTrack::driven`]).
    pub fn drive(
        &mut self,
        grid: &Grid,
        plan: &[u32],
        limit_m: f64,
        truth: &[f32],
        sigma_unit: &Mat6,
    ) -> Result<usize, DriveError> {
        let cells = grid.cells();
        if let Some(&bad) = plan.iter().find(|&&i| i as usize >= cells || i as usize >= truth.len()) {
            return Err(DriveError::OutOfMap { index: bad, cells });
        }
        match plan.first() {
            Some(&s) if s == self.cell() => {}
            Some(&s) => return Err(DriveError::WrongStart { plan_start: s, rover: self.cell() }),
            None => return Ok(0),
        }
        let mut p = self.covariance();
        let (mut sol_m, mut entered) = (0.0, 0usize);
        for (pos, w) in plan.windows(2).enumerate() {
            let k = step_move(grid, w[0], w[1]).ok_or(DriveError::NotConnected { position: pos + 1 })?;
            let d = move_length(k, grid.resolution_m);
            if sol_m + d > limit_m + LIMIT_SLACK_M {
                break;
            }
            // Checked just above: the cells are 8-neighbours.
            let _ = add_move(&mut p, grid, self.origin, w[0], w[1], truth[w[1] as usize] as f64, sigma_unit);
            sol_m += d;
            entered += 1;
            self.driven.push(w[1]);
        }
        self.driven_m += sol_m;
        self.p = std::array::from_fn(|r| std::array::from_fn(|c| p[(r, c)]));
        Ok(entered)
    }
}

/// The positions in `plan` where the rover starts each of the next sols if it drives the
/// plan to its end: `out[j]` is the index in `plan` at the morning of the `j`-th sol from
/// now (`out[0] = 0`), until the sol that ends at the goal (whose morning position is the
/// last pushed). At most `max` positions. Steps that are not moves end the list.
pub fn morning_positions(grid: &Grid, plan: &[u32], limit_m: f64, max: usize, out: &mut Vec<usize>) {
    out.clear();
    if plan.len() < 2 || max == 0 {
        return;
    }
    let mut pos = 0usize;
    while pos + 1 < plan.len() && out.len() < max {
        out.push(pos);
        let mut sol_m = 0.0;
        let start = pos;
        while pos + 1 < plan.len() {
            let Some(k) = step_move(grid, plan[pos], plan[pos + 1]) else { return };
            let d = move_length(k, grid.resolution_m);
            if sol_m + d > limit_m + LIMIT_SLACK_M {
                break;
            }
            sol_m += d;
            pos += 1;
        }
        if pos == start {
            return; // a limit below one move: the rover cannot move
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morning_positions_split_the_plan_by_the_daily_limit() {
        let grid = Grid::new(30, 30, 1.0).expect("grid");
        // 10 orthogonal moves then 5 diagonal ones.
        let mut plan: Vec<u32> = (0..=10).map(|x| grid.index(x, 0)).collect();
        plan.extend((1..=5).map(|k| grid.index(10 + k, k)));
        let mut out = Vec::new();
        morning_positions(&grid, &plan, 4.0, 100, &mut out);
        // Sol 1: 4 m (cells 0..4), sol 2: to 8, sol 3: 2 m + 1 diagonal (3.41 m) to 11, sol
        // 4: 2 diagonals (2.83 m) to 13, sol 5: to 15.
        assert_eq!(out, vec![0, 4, 8, 11, 13]);
        morning_positions(&grid, &plan, 4.0, 2, &mut out);
        assert_eq!(out, vec![0, 4]);
        morning_positions(&grid, &plan, 0.5, 100, &mut out);
        assert_eq!(out, vec![0]);
    }
}
