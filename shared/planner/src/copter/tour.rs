//! The shortest flight through a set of image points (the paper's TSP step).
//!
//! Take-off and landing are fixed; the images are visited in the order that minimises the
//! total length of the straight 3D legs. With a safety constraint, only orders whose every
//! leg stays more than `Delta` (horizontally) from the rover's start are allowed, and the
//! shortest of those is returned. Exact: depth-first enumeration of the orders (pruned by
//! the best length so far, which never discards an optimum because every remaining leg
//! sequence is at least the straight distance to the landing) for up to
//! [`PERMUTATION_MAX`] images, Held-Karp dynamic programming in preallocated tables above.

use super::MAX_IMAGES;

/// Largest image count solved by enumerating orders; above it, Held-Karp.
pub const PERMUTATION_MAX: usize = 8;

/// Which exact method to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TourMethod {
    /// Orders for up to [`PERMUTATION_MAX`] images, Held-Karp above.
    Auto,
    /// Enumerate the orders (any count up to [`MAX_IMAGES`], slow above 10).
    Permutations,
    /// Held-Karp dynamic programming (needs a solver built with that capacity).
    HeldKarp,
}

/// The keep-out disk the flight must stay out of: every point of every leg must be strictly
/// farther than `radius_m` (horizontal distance) from `centre`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeepOut {
    /// Centre `(x, y)`, metres (the rover's start).
    pub centre: [f64; 2],
    /// Radius `Delta`, metres.
    pub radius_m: f64,
}

impl KeepOut {
    /// Whether the horizontal projection of the segment `a -> b` stays strictly outside the
    /// disk.
    #[inline]
    pub fn leg_is_safe(&self, a: [f64; 3], b: [f64; 3]) -> bool {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let (px, py) = (self.centre[0] - a[0], self.centre[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        // Closest point of the segment to the centre: the projection, clamped to the ends.
        let t = if len2 > 0.0 { ((px * dx + py * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let (ex, ey) = (px - t * dx, py - t * dy);
        ex * ex + ey * ey > self.radius_m * self.radius_m
    }

    /// Whether a point lies strictly outside the disk.
    #[inline]
    pub fn point_is_safe(&self, p: [f64; 3]) -> bool {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        dx * dx + dy * dy > self.radius_m * self.radius_m
    }
}

/// Straight 3D distance.
#[inline]
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (dx * dx + dy * dy + dz * dz).sqrt()
}

const NODES: usize = MAX_IMAGES + 2;

/// Exact shortest-tour solver with all its tables allocated once.
#[derive(Debug, Clone)]
pub struct TourSolver {
    /// Node 0 is the take-off, 1..=k the images, k+1 the landing.
    dist: [[f64; NODES]; NODES],
    ok: [[bool; NODES]; NODES],
    order: [u8; MAX_IMAGES],
    best_order: [u8; MAX_IMAGES],
    n_points: usize,
    best_len: f64,
    /// Held-Karp: `dp[mask * cap + j]`, the shortest safe path from take-off through the
    /// images of `mask`, ending at image `j`, and the image before `j` on it.
    dp: Vec<f64>,
    parent: Vec<u8>,
    held_karp_capacity: usize,
}

impl TourSolver {
    /// A solver for up to `max_images` images (at most [`MAX_IMAGES`]). Held-Karp tables
    /// (`2^max_images x max_images`) are allocated only when `max_images` exceeds
    /// [`PERMUTATION_MAX`] or `held_karp` is set.
    pub fn new(max_images: usize, held_karp: bool) -> Self {
        let cap = max_images.min(MAX_IMAGES);
        let hk = if held_karp || cap > PERMUTATION_MAX { cap } else { 0 };
        let size = if hk > 0 { (1usize << hk) * hk } else { 0 };
        Self {
            dist: [[0.0; NODES]; NODES],
            ok: [[true; NODES]; NODES],
            order: [0; MAX_IMAGES],
            best_order: [0; MAX_IMAGES],
            n_points: 0,
            best_len: f64::INFINITY,
            dp: vec![f64::INFINITY; size],
            parent: vec![0; size],
            held_karp_capacity: hk,
        }
    }

    /// The shortest tour `start -> points (some order) -> goal` no longer than `bound`, with
    /// every leg safe when `keep_out` is given. Returns its length, or `None` when no order
    /// satisfies both (or there are more points than the solver supports). The order is
    /// then in [`order`](Self::order). Ties keep the lexicographically first order found.
    pub fn solve(
        &mut self,
        start: [f64; 3],
        goal: [f64; 3],
        points: &[[f64; 3]],
        keep_out: Option<&KeepOut>,
        bound: f64,
        method: TourMethod,
    ) -> Option<f64> {
        let k = points.len();
        self.n_points = 0;
        if k > MAX_IMAGES {
            return None;
        }
        let node = |i: usize| {
            if i == 0 {
                start
            } else if i <= k {
                points[i - 1]
            } else {
                goal
            }
        };
        for a in 0..k + 2 {
            for b in a..k + 2 {
                let (pa, pb) = (node(a), node(b));
                let d = distance(pa, pb);
                let safe = keep_out.is_none_or(|ko| ko.leg_is_safe(pa, pb));
                self.dist[a][b] = d;
                self.dist[b][a] = d;
                self.ok[a][b] = safe;
                self.ok[b][a] = safe;
            }
        }
        let use_hk = match method {
            TourMethod::Auto => k > PERMUTATION_MAX,
            TourMethod::Permutations => false,
            TourMethod::HeldKarp => true,
        };
        let len = if k == 0 {
            let d = self.dist[0][1];
            (self.ok[0][1] && d <= bound).then_some(d)
        } else if use_hk {
            if k > self.held_karp_capacity {
                return None;
            }
            self.held_karp(k, bound)
        } else {
            self.best_len = bound;
            let mut found = false;
            self.permute(k, 0, 0, 0, 0.0, &mut found);
            found.then_some(self.best_len)
        }?;
        self.n_points = k;
        Some(len)
    }

    /// The order of the last successful [`solve`](Self::solve): indices into its `points`.
    pub fn order(&self) -> &[u8] {
        &self.best_order[..self.n_points]
    }

    /// Depth-first over orders: `depth` images placed, `used` their mask, `last` the current
    /// node, `len` the length so far.
    fn permute(&mut self, k: usize, depth: usize, used: u32, last: usize, len: f64, found: &mut bool) {
        if depth == k {
            let total = len + self.dist[last][k + 1];
            // `<=` for the first tour (so one exactly at the bound is accepted), `<` after,
            // so ties keep the first order found.
            if self.ok[last][k + 1] && (total < self.best_len || (!*found && total <= self.best_len)) {
                self.best_len = total;
                self.best_order[..k].copy_from_slice(&self.order[..k]);
                *found = true;
            }
            return;
        }
        for i in 0..k {
            if used & (1 << i) != 0 || !self.ok[last][i + 1] {
                continue;
            }
            let l = len + self.dist[last][i + 1];
            // Whatever follows is at least the straight line to the landing.
            let lower = l + self.dist[i + 1][k + 1];
            if lower > self.best_len || (*found && lower >= self.best_len) {
                continue;
            }
            self.order[depth] = i as u8;
            self.permute(k, depth + 1, used | (1 << i), i + 1, l, found);
        }
    }

    fn held_karp(&mut self, k: usize, bound: f64) -> Option<f64> {
        let cap = self.held_karp_capacity;
        let full = (1usize << k) - 1;
        for mask in 1..=full {
            for j in 0..k {
                let slot = mask * cap + j;
                if mask & (1 << j) == 0 {
                    continue;
                }
                let prev_mask = mask & !(1 << j);
                if prev_mask == 0 {
                    self.dp[slot] = if self.ok[0][j + 1] { self.dist[0][j + 1] } else { f64::INFINITY };
                    self.parent[slot] = u8::MAX;
                    continue;
                }
                let (mut best, mut arg) = (f64::INFINITY, u8::MAX);
                for i in 0..k {
                    if prev_mask & (1 << i) == 0 || !self.ok[i + 1][j + 1] {
                        continue;
                    }
                    let l = self.dp[prev_mask * cap + i] + self.dist[i + 1][j + 1];
                    if l < best {
                        best = l;
                        arg = i as u8;
                    }
                }
                self.dp[slot] = best;
                self.parent[slot] = arg;
            }
        }
        let (mut best, mut last) = (f64::INFINITY, usize::MAX);
        for j in 0..k {
            if !self.ok[j + 1][k + 1] {
                continue;
            }
            let l = self.dp[full * cap + j] + self.dist[j + 1][k + 1];
            if l < best {
                best = l;
                last = j;
            }
        }
        if last == usize::MAX || best > bound {
            return None;
        }
        // Walk the parents back from the last image.
        let mut mask = full;
        let mut j = last;
        for depth in (0..k).rev() {
            self.best_order[depth] = j as u8;
            let p = self.parent[mask * cap + j];
            mask &= !(1 << j);
            if p == u8::MAX {
                break;
            }
            j = p as usize;
        }
        Some(best)
    }
}
