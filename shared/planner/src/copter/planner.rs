//! The copter planner: candidate generation and the four solvers.
//!
//! The value of a set `S` of images is a monotone function of its total reduction of the
//! planning variance on the rover path, `R(S) = sum_i max_{k in S} r_ik`, where `r_ik` is
//! the drop of cell `i`'s term `c_i^2 (var_i + s_i^2 (kappa_i - 1))` of `V_plan` (see
//! [`crate::cost`]) when image `k` sees it: `V_plan' = V_plan - R(S)` and the value is
//! `z_p (sqrt V_plan - sqrt V_plan')`. So every solver maximises `R`, which is a weighted
//! coverage function (monotone and submodular); all of them share one candidate table.

use super::tour::{KeepOut, TourMethod, TourSolver, distance};
use super::{
    CopterCapacities, CopterError, CopterPlan, CopterProblem, CopterSolverKind, MAX_IMAGES, Observation,
    PlanStatus,
};
use crate::cost::{CostModel, PathCost, PathTerm};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wtm_belief::{BeliefCell, Footprint, Grid, predicted_corr_sd, predicted_variance};

/// Side of a path-index bucket, cells. 16 cells (3.2 m at 0.2 m) keeps a 20 m footprint to
/// about 8 x 8 buckets while a bucket rarely holds more than a few dozen path cells.
const BUCKET: u32 = 16;

/// One rover-path position.
#[derive(Debug, Clone, Copy, Default)]
struct PathCell {
    ix: u32,
    iy: u32,
    /// `(d_i a_i)^2`.
    coef: f64,
    /// `d_i a_i`.
    c: f64,
    /// `kappa(d_i) - 1` of the move that enters the position.
    extra: f64,
    /// The belief the plan starts from.
    cell: BeliefCell,
    /// Texture factor (1 without texture).
    tex: f32,
    /// The cell under the chosen images' predictive update (written by `finish`).
    predicted: BeliefCell,
}

/// The rover path bucketed on a coarse grid, so an image's covered path cells are found by
/// visiting the few buckets under its footprint instead of every footprint cell.
#[derive(Debug, Clone)]
struct PathIndex {
    cells: Vec<PathCell>,
    bucket_start: Vec<u32>,
    bucket_fill: Vec<u32>,
    items: Vec<u32>,
    nbx: u32,
    nby: u32,
    /// Bounding box `(ix0, iy0, ix1, iy1)` of the positions with a positive coefficient.
    bbox: (u32, u32, u32, u32),
}

impl PathIndex {
    fn new(grid: &Grid, max_path_cells: usize) -> Self {
        let nbx = grid.width.div_ceil(BUCKET);
        let nby = grid.height.div_ceil(BUCKET);
        let nb = nbx as usize * nby as usize;
        Self {
            cells: Vec::with_capacity(max_path_cells),
            bucket_start: vec![0; nb + 1],
            bucket_fill: vec![0; nb],
            items: vec![0; max_path_cells],
            nbx,
            nby,
            bbox: (0, 0, 0, 0),
        }
    }

    /// Counting sort of the useful positions (positive coefficient) into their buckets.
    fn rebuild(&mut self) {
        self.bucket_start.fill(0);
        let mut bbox = (u32::MAX, u32::MAX, 0, 0);
        for c in self.cells.iter().filter(|c| c.coef > 0.0) {
            let b = (c.iy / BUCKET * self.nbx + c.ix / BUCKET) as usize;
            self.bucket_start[b + 1] += 1;
            bbox = (bbox.0.min(c.ix), bbox.1.min(c.iy), bbox.2.max(c.ix), bbox.3.max(c.iy));
        }
        self.bbox = bbox;
        let nb = self.bucket_fill.len();
        for b in 0..nb {
            self.bucket_start[b + 1] += self.bucket_start[b];
        }
        self.bucket_fill.copy_from_slice(&self.bucket_start[..nb]);
        for (p, c) in self.cells.iter().enumerate() {
            if c.coef > 0.0 {
                let b = (c.iy / BUCKET * self.nbx + c.ix / BUCKET) as usize;
                self.items[self.bucket_fill[b] as usize] = p as u32;
                self.bucket_fill[b] += 1;
            }
        }
    }

    /// Calls `f(position, cell)` for every useful path position inside the inclusive cell
    /// box (the footprint's, so the test is exactly `Footprint::for_each_cell`'s).
    #[inline]
    fn for_each_in_box(&self, b: (u32, u32, u32, u32), mut f: impl FnMut(usize, &PathCell)) {
        let (x0, y0, x1, y1) = b;
        let (px0, py0, px1, py1) = self.bbox;
        if x1 < px0 || x0 > px1 || y1 < py0 || y0 > py1 {
            return;
        }
        for by in y0 / BUCKET..=(y1 / BUCKET).min(self.nby - 1) {
            for bx in x0 / BUCKET..=(x1 / BUCKET).min(self.nbx - 1) {
                let bi = (by * self.nbx + bx) as usize;
                let (s, e) = (self.bucket_start[bi] as usize, self.bucket_start[bi + 1] as usize);
                for &p in &self.items[s..e] {
                    let c = &self.cells[p as usize];
                    if c.ix >= x0 && c.ix <= x1 && c.iy >= y0 && c.iy <= y1 {
                        f(p as usize, c);
                    }
                }
            }
        }
    }
}

/// The reduction of one path cell's `V_plan` term by an image of noise variance `noise`
/// (before texture): the same `f32` rounding as `predict_belief`, so the two agree. Written
/// as the variance's drop plus the correlated excess's, so independent cells (`extra` = 0)
/// give the variance's drop exactly.
#[inline]
fn reduction(c: &PathCell, noise: f64) -> f64 {
    let w = (noise * c.tex as f64) as f32;
    let p = predicted_cell(c, w);
    let (s, sp) = (c.cell.corr_sd as f64, p.corr_sd as f64);
    c.coef * ((c.cell.var as f64 - p.var as f64) + c.extra * (s * s - sp * sp))
}

/// The path cell's belief after a reading of noise variance `w` (texture included).
#[inline]
fn predicted_cell(c: &PathCell, w: f32) -> BeliefCell {
    BeliefCell {
        mean: c.cell.mean,
        var: predicted_variance(c.cell.var, w),
        corr_sd: predicted_corr_sd(c.cell, w),
    }
}

/// One image position: a candidate or a point of the `Random` baseline.
#[derive(Debug, Clone, Copy, Default)]
struct Point {
    pos: [f64; 3],
    noise_var: f64,
    side_m: f64,
}

/// A candidate: its point and its slice of the coverage table.
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    point: Point,
    entry_start: u32,
    entry_len: u32,
}

/// A candidate with a gain, for sorted lists.
#[derive(Debug, Clone, Copy, Default)]
struct Scored {
    gain: f64,
    id: u32,
}

/// Best gain first; equal gains by candidate id, so every order is deterministic.
fn by_gain(a: &Scored, b: &Scored) -> std::cmp::Ordering {
    b.gain.total_cmp(&a.gain).then(a.id.cmp(&b.id))
}

/// Per-call context, derived from the problem.
#[derive(Debug, Clone, Copy)]
struct Context {
    start: [f64; 3],
    goal: [f64; 3],
    keep_out: KeepOut,
    n: usize,
    /// `l_max(k)` for `k = 0..=n`.
    l_max: [f64; MAX_IMAGES + 1],
    /// Values within this of each other are ties (a relative 1e-12 of the prior `V`).
    tol: f64,
    /// `z_p` of the cost model.
    z_p: f64,
    nodes: u64,
    node_limit: u64,
    moves_limit: usize,
    truncated: bool,
}

/// The copter planner (docs/model.md, "Copter planning"). Built once with its capacities; every
/// [`plan`](Self::plan) call reuses its buffers and allocates nothing.
#[derive(Debug, Clone)]
pub struct CopterPlanner {
    grid: Grid,
    caps: CopterCapacities,
    path: PathIndex,
    cands: Vec<Candidate>,
    entry_pos: Vec<u32>,
    entry_r: Vec<f64>,
    /// Per path position, the best reduction of the images applied so far.
    best: Vec<f64>,
    undo: Vec<(u32, f64)>,
    /// Branch-and-bound candidate lists, one block of `max_candidates` per depth.
    levels: Vec<Scored>,
    level_len: [usize; MAX_IMAGES + 1],
    in_set: Vec<bool>,
    perm: Vec<u32>,
    set: [u32; MAX_IMAGES],
    best_set: [u32; MAX_IMAGES],
    best_len: usize,
    best_r: f64,
    chosen: [Point; MAX_IMAGES],
    pts: [[f64; 3]; MAX_IMAGES],
    tour: TourSolver,
    rng: ChaCha8Rng,
    ctx: Context,
    plan: CopterPlan,
}

impl CopterPlanner {
    /// Builds a planner for `grid`, allocating every buffer from `caps`.
    pub fn new(grid: Grid, caps: CopterCapacities) -> Result<Self, CopterError> {
        if caps.max_images > MAX_IMAGES {
            return Err(CopterError::ImageCapacity(caps.max_images));
        }
        let kc = caps.max_candidates;
        Ok(Self {
            grid,
            caps,
            path: PathIndex::new(&grid, caps.max_path_cells),
            cands: Vec::with_capacity(kc),
            entry_pos: Vec::with_capacity(caps.max_coverage_entries),
            entry_r: Vec::with_capacity(caps.max_coverage_entries),
            best: vec![0.0; caps.max_path_cells],
            undo: Vec::with_capacity(caps.max_images * caps.max_path_cells),
            levels: vec![Scored::default(); (caps.max_images + 1) * kc],
            level_len: [0; MAX_IMAGES + 1],
            in_set: vec![false; kc],
            perm: vec![0; kc],
            set: [0; MAX_IMAGES],
            best_set: [0; MAX_IMAGES],
            best_len: 0,
            best_r: 0.0,
            chosen: [Point::default(); MAX_IMAGES],
            pts: [[0.0; 3]; MAX_IMAGES],
            tour: TourSolver::new(caps.max_images, false),
            rng: ChaCha8Rng::seed_from_u64(0),
            ctx: Context {
                start: [0.0; 3],
                goal: [0.0; 3],
                keep_out: KeepOut { centre: [0.0; 2], radius_m: 0.0 },
                n: 0,
                l_max: [0.0; MAX_IMAGES + 1],
                tol: 0.0,
                z_p: 0.0,
                nodes: 0,
                node_limit: 0,
                moves_limit: 0,
                truncated: false,
            },
            plan: CopterPlan::empty(CopterSolverKind::Exact),
        })
    }

    /// The capacities the planner was built with.
    pub fn capacities(&self) -> &CopterCapacities {
        &self.caps
    }

    /// The last plan (the one [`plan`](Self::plan) returned).
    pub fn last_plan(&self) -> &CopterPlan {
        &self.plan
    }

    /// The candidates of the last call, `[x, y, z]` in generation order (altitude, then
    /// lattice row, then column).
    pub fn candidates(&self) -> impl Iterator<Item = [f64; 3]> + '_ {
        self.cands.iter().map(|c| c.point.pos)
    }

    /// Plans the images for `problem` with `solver`; `seed` drives the `Sampling` and
    /// `Random` solvers (the others ignore it). Allocation-free.
    ///
    /// A plan without images is a valid result (see [`PlanStatus`]); errors are reserved
    /// for invalid problems and exceeded capacities.
    // Out of line so `wheretomap bench flight` can attribute its instructions.
    #[inline(never)]
    pub fn plan(
        &mut self,
        problem: &CopterProblem<'_>,
        solver: CopterSolverKind,
        seed: u64,
    ) -> Result<&CopterPlan, CopterError> {
        self.load(problem)?;
        self.plan = CopterPlan::empty(solver);
        let prior = problem
            .cost
            .evaluate_path(problem.grid, problem.belief, problem.rover_path)
            .map_err(|position| CopterError::RoverPathNotConnected { position })?;
        self.plan.prior_cost = prior;
        self.plan.predicted_cost = prior;
        self.ctx.tol = 1e-12 * prior.var_plan.max(f64::MIN_POSITIVE);
        self.ctx.z_p = problem.cost.z_p();
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.cands.clear();
        self.entry_pos.clear();
        self.entry_r.clear();
        // Without images or candidates the empty plan is trivially optimal.
        self.plan.proven_optimal = solver == CopterSolverKind::Exact;
        if self.ctx.n == 0 {
            self.plan.status = PlanStatus::NoImagesRequested;
            return Ok(&self.plan);
        }
        // The random baseline draws its own points off the rover path, not candidates.
        if solver != CopterSolverKind::Random {
            self.generate_candidates(problem)?;
        }
        self.plan.candidates = self.cands.len();
        if self.cands.is_empty() && solver != CopterSolverKind::Random {
            self.plan.status = PlanStatus::NoCandidates;
            return Ok(&self.plan);
        }
        self.best_len = 0;
        self.best_r = 0.0;
        let k = match solver {
            CopterSolverKind::Exact => {
                self.exact();
                self.plan.proven_optimal = !self.ctx.truncated;
                self.chosen_from_best_set()
            }
            CopterSolverKind::Greedy => {
                self.greedy();
                self.chosen_from_best_set()
            }
            CopterSolverKind::Sampling => {
                self.sampling(problem.options.sampling_iterations);
                self.chosen_from_best_set()
            }
            CopterSolverKind::Random => self.random(problem),
        };
        self.plan.nodes_explored = self.ctx.nodes;
        self.finish(k, problem.cost);
        Ok(&self.plan)
    }

    /// Validates the problem and loads the rover path; fills the context.
    fn load(&mut self, p: &CopterProblem<'_>) -> Result<(), CopterError> {
        if *p.grid != self.grid {
            return Err(CopterError::GridMismatch { expected: self.grid, got: *p.grid });
        }
        let cells = self.grid.cells();
        if p.belief.len() != cells {
            return Err(CopterError::SizeMismatch { what: "belief", expected: cells, got: p.belief.len() });
        }
        if let Some(t) = p.texture
            && t.len() != cells
        {
            return Err(CopterError::SizeMismatch { what: "texture", expected: cells, got: t.len() });
        }
        p.camera.validate()?;
        let fc = p.constraints;
        let finite = |name, value: f64, ok: bool, expected| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(CopterError::BadConstraint { name, value, expected })
            }
        };
        finite("speed_mps", fc.speed_mps, fc.speed_mps > 0.0, "finite and > 0")?;
        finite("flight_budget_s", fc.flight_budget_s, fc.flight_budget_s >= 0.0, "finite and >= 0")?;
        finite("hover_s_per_image", fc.hover_s_per_image, fc.hover_s_per_image >= 0.0, "finite and >= 0")?;
        finite("safety_distance_m", fc.safety_distance_m, fc.safety_distance_m >= 0.0, "finite and >= 0")?;
        for (name, v) in [("start z", fc.start[2]), ("goal z", fc.goal[2])] {
            finite(name, v, true, "finite")?;
        }
        let (amin, amax) = (fc.altitude_min_m, fc.altitude_max_m);
        if !(amin.is_finite() && amax.is_finite() && amin > 0.0 && amin <= amax) {
            return Err(CopterError::AltitudeRange { min: amin, max: amax });
        }
        let (w, h) = self.grid.extent_m();
        for (what, x, y) in [
            ("copter start", fc.start[0], fc.start[1]),
            ("copter goal", fc.goal[0], fc.goal[1]),
            ("rover start", fc.rover_start[0], fc.rover_start[1]),
        ] {
            if !(x.is_finite() && y.is_finite() && (0.0..=w).contains(&x) && (0.0..=h).contains(&y)) {
                return Err(CopterError::OutOfMap { what, x, y, w, h });
            }
        }
        let lat = p.lattice;
        if lat.altitudes_m.is_empty() {
            return Err(CopterError::NoLatticeAltitudes);
        }
        if let Some(&altitude) = lat.altitudes_m.iter().find(|&&z| !(z >= amin && z <= amax)) {
            return Err(CopterError::LatticeAltitude { altitude, min: amin, max: amax });
        }
        // A lattice finer than the grid only repeats footprints, and would make the lattice
        // walk unbounded.
        if !(lat.spacing_m.is_finite() && lat.spacing_m >= self.grid.resolution_m) {
            return Err(CopterError::LatticeSpacing {
                spacing_m: lat.spacing_m,
                resolution_m: self.grid.resolution_m,
            });
        }
        let n = fc.max_images;
        if n > self.caps.max_images {
            return Err(CopterError::TooManyImages { requested: n, capacity: self.caps.max_images });
        }
        let direct = distance(fc.start, fc.goal);
        let l1 = fc.max_flight_length_m(1);
        if l1 < direct {
            return Err(CopterError::BudgetTooShort { l_max_1_m: l1, direct_m: direct });
        }
        let path = p.rover_path;
        if path.is_empty() {
            return Err(CopterError::EmptyRoverPath);
        }
        if path.len() > self.caps.max_path_cells {
            return Err(CopterError::RoverPathTooLong {
                len: path.len(),
                capacity: self.caps.max_path_cells,
            });
        }
        if let Some(position) = path.iter().position(|&i| i as usize >= cells) {
            return Err(CopterError::RoverPathCell { position, index: path[position], cells });
        }
        // Coefficients: position 0 (the start) has d = 0.
        self.path.cells.clear();
        let (sx, sy) = self.grid.coords(path[0]);
        let unit = BeliefCell::prior(1.0, 1.0);
        let start = PathCell { ix: sx, iy: sy, cell: unit, predicted: unit, tex: 1.0, ..PathCell::default() };
        self.path.cells.push(start);
        let grid = self.grid;
        let cells_buf = &mut self.path.cells;
        let corr = p.cost.correlation();
        p.cost
            .for_each_move(&grid, path, |i, k, c| {
                let (ix, iy) = grid.coords(i);
                let extra = corr.kappa_extra(k);
                cells_buf.push(PathCell { ix, iy, coef: c * c, c, extra, tex: 1.0, ..PathCell::default() });
            })
            .map_err(|position| CopterError::RoverPathNotConnected { position })?;
        for (c, &i) in self.path.cells.iter_mut().zip(path) {
            let cell = p.belief[i as usize];
            if !cell.is_valid() {
                return Err(CopterError::BadBeliefCell { index: i, var: cell.var, corr_sd: cell.corr_sd });
            }
            c.cell = cell;
            c.predicted = cell;
            if let Some(t) = p.texture {
                let value = t[i as usize];
                if !(value.is_finite() && value > 0.0) {
                    return Err(CopterError::BadTexture { index: i, value });
                }
                c.tex = value;
            }
        }
        self.path.rebuild();
        self.ctx.start = fc.start;
        self.ctx.goal = fc.goal;
        self.ctx.keep_out = KeepOut { centre: fc.rover_start, radius_m: fc.safety_distance_m };
        self.ctx.n = n;
        for k in 0..=n {
            self.ctx.l_max[k] = fc.max_flight_length_m(k);
        }
        self.ctx.nodes = 0;
        self.ctx.node_limit = p.options.exact_node_limit;
        self.ctx.moves_limit = p.options.local_search_max_moves;
        self.ctx.truncated = false;
        Ok(())
    }

    /// Lattice points x altitudes that see at least one path cell with a positive reduction,
    /// lie outside the safety disk and fit `start -> point -> goal` within `l_max(1)`.
    ///
    /// Both filters are necessary conditions for any plan holding the point (a tour through
    /// more points is never shorter, by the triangle inequality, and `l_max` shrinks with
    /// images), so the filter loses no optimum. A point whose direct legs cross the safety
    /// disk is kept: another image can route around it.
    fn generate_candidates(&mut self, p: &CopterProblem<'_>) -> Result<(), CopterError> {
        let s = p.lattice.spacing_m;
        let (wm, hm) = self.grid.extent_m();
        let (mut needed_c, mut needed_e) = (0usize, 0usize);
        let (cap_c, cap_e) = (self.caps.max_candidates, self.caps.max_coverage_entries);
        let ctx = self.ctx;
        for &z in &p.lattice.altitudes_m {
            let side = p.camera.footprint_side_m(z)?;
            let noise = p.camera.noise_var(z)?;
            let mut row = 0u32;
            loop {
                let y = s * (row as f64 + 0.5);
                if y >= hm {
                    break;
                }
                row += 1;
                let mut col = 0u32;
                loop {
                    let x = s * (col as f64 + 0.5);
                    if x >= wm {
                        break;
                    }
                    col += 1;
                    let pos = [x, y, z];
                    if !ctx.keep_out.point_is_safe(pos)
                        || distance(ctx.start, pos) + distance(pos, ctx.goal) > ctx.l_max[1]
                    {
                        continue;
                    }
                    let Some(b) = Footprint::new(x, y, side, 0.0).cell_box(&self.grid) else { continue };
                    let e0 = self.entry_pos.len();
                    let mut count = 0usize;
                    let (entry_pos, entry_r) = (&mut self.entry_pos, &mut self.entry_r);
                    self.path.for_each_in_box(b, |pos, c| {
                        let r = reduction(c, noise);
                        if r > 0.0 {
                            count += 1;
                            if entry_pos.len() < cap_e {
                                entry_pos.push(pos as u32);
                                entry_r.push(r);
                            }
                        }
                    });
                    if count == 0 {
                        continue;
                    }
                    needed_c += 1;
                    needed_e += count;
                    if self.entry_pos.len() - e0 != count || self.cands.len() >= cap_c {
                        // Over capacity: keep counting to report the need, store nothing.
                        self.entry_pos.truncate(e0);
                        self.entry_r.truncate(e0);
                        continue;
                    }
                    self.cands.push(Candidate {
                        point: Point { pos, noise_var: noise, side_m: side },
                        entry_start: e0 as u32,
                        entry_len: count as u32,
                    });
                }
            }
        }
        if needed_c > cap_c {
            return Err(CopterError::TooManyCandidates { needed: needed_c, capacity: cap_c });
        }
        if needed_e > cap_e {
            return Err(CopterError::TooManyCoverageEntries { needed: needed_e, capacity: cap_e });
        }
        Ok(())
    }

    /// The coverage entries of candidate `c`.
    #[inline]
    fn entries(&self, c: u32) -> (&[u32], &[f64]) {
        let cand = &self.cands[c as usize];
        let (s, e) = (cand.entry_start as usize, (cand.entry_start + cand.entry_len) as usize);
        (&self.entry_pos[s..e], &self.entry_r[s..e])
    }

    /// Marginal gain of candidate `c` over the images applied to `best`.
    #[inline]
    fn gain(&self, c: u32) -> f64 {
        let (pos, r) = self.entries(c);
        let mut g = 0.0;
        for (&p, &r) in pos.iter().zip(r) {
            let d = r - self.best[p as usize];
            if d > 0.0 {
                g += d;
            }
        }
        g
    }

    /// Applies candidate `c` to `best`, logging old values; returns the undo mark.
    fn apply(&mut self, c: u32) -> usize {
        let mark = self.undo.len();
        let cand = self.cands[c as usize];
        let (s, e) = (cand.entry_start as usize, (cand.entry_start + cand.entry_len) as usize);
        for t in s..e {
            let (p, r) = (self.entry_pos[t] as usize, self.entry_r[t]);
            if r > self.best[p] {
                self.undo.push((p as u32, self.best[p]));
                self.best[p] = r;
            }
        }
        mark
    }

    fn undo_to(&mut self, mark: usize) {
        while self.undo.len() > mark {
            if let Some((p, old)) = self.undo.pop() {
                self.best[p as usize] = old;
            }
        }
    }

    /// `R(S)` of a set, from scratch; leaves `best` as it found it.
    fn set_reduction(&mut self, ids: &[u32]) -> f64 {
        let mark = self.undo.len();
        let mut r = 0.0;
        for &c in ids {
            r += self.gain(c);
            self.apply(c);
        }
        self.undo_to(mark);
        r
    }

    /// Copies the candidates of `ids` into the tour points; returns their count.
    fn load_points(&mut self, ids: &[u32]) -> usize {
        for (slot, &c) in ids.iter().enumerate() {
            self.pts[slot] = self.cands[c as usize].point.pos;
        }
        ids.len()
    }

    /// Shortest tour through the first `k` tour points, no longer than `l_max(k)`; with or
    /// without the safety constraint.
    fn tour_within(&mut self, k: usize, safe: bool) -> Option<f64> {
        let ko = self.ctx.keep_out;
        let bound = self.ctx.l_max[k];
        self.tour.solve(
            self.ctx.start,
            self.ctx.goal,
            &self.pts[..k],
            safe.then_some(&ko),
            bound,
            TourMethod::Auto,
        )
    }

    /// Whether the safe shortest tour of the first `k` tour points fits `l_max(k)`.
    fn feasible(&mut self, k: usize) -> bool {
        self.ctx.nodes += 1;
        self.tour_within(k, true).is_some()
    }

    /// Whether the last tour's order is safe on every leg.
    fn last_order_is_safe(&self, k: usize) -> bool {
        let ko = &self.ctx.keep_out;
        let mut prev = self.ctx.start;
        for &o in self.tour.order() {
            let p = self.pts[o as usize];
            if !ko.leg_is_safe(prev, p) {
                return false;
            }
            prev = p;
        }
        debug_assert_eq!(self.tour.order().len(), k);
        ko.leg_is_safe(prev, self.ctx.goal)
    }

    fn store_best(&mut self, k: usize, r: f64) {
        self.best_set[..k].copy_from_slice(&self.set[..k]);
        self.best_len = k;
        self.best_r = r;
    }

    /// Copies the best set into `chosen` and recomputes its `R` from scratch, so the plan's
    /// figures do not depend on the order the solver summed gains in.
    fn chosen_from_best_set(&mut self) -> usize {
        for slot in 0..self.best_len {
            self.chosen[slot] = self.cands[self.best_set[slot] as usize].point;
        }
        let set = self.best_set;
        self.best_r = self.set_reduction(&set[..self.best_len]);
        self.best_len
    }

    /// Fills the candidate list of `depth` with the candidates whose gain over the current
    /// `best` is positive (`skip_set`: leave out members of `in_set`), sorted best first.
    fn fill_level_all(&mut self, depth: usize, skip_set: bool) -> usize {
        let base = depth * self.caps.max_candidates;
        let mut len = 0;
        for c in 0..self.cands.len() as u32 {
            if skip_set && self.in_set[c as usize] {
                continue;
            }
            let g = self.gain(c);
            if g > self.ctx.tol {
                self.levels[base + len] = Scored { gain: g, id: c };
                len += 1;
            }
        }
        self.levels[base..base + len].sort_unstable_by(by_gain);
        self.level_len[depth] = len;
        len
    }

    /// Greedy by marginal gain under feasibility, then best-improvement local search over
    /// swaps (replace one image) and additions, until no move improves `R`. Leaves the
    /// result in `best_set` / `best_r` and `best` cleared.
    fn greedy(&mut self) {
        let n = self.ctx.n;
        let tol = self.ctx.tol;
        let np = self.path.cells.len();
        self.best[..np].fill(0.0);
        self.undo.clear();
        self.in_set[..self.cands.len()].fill(false);
        let (mut k, mut r) = (0usize, 0.0);
        while k < n {
            let len = self.fill_level_all(0, true);
            let mut added = false;
            for t in 0..len {
                let Scored { gain, id } = self.levels[t];
                let mut trial = self.set;
                trial[k] = id;
                let m = self.load_points(&trial[..k + 1]);
                if self.feasible(m) {
                    self.set[k] = id;
                    self.apply(id);
                    self.in_set[id as usize] = true;
                    r += gain;
                    k += 1;
                    added = true;
                    break;
                }
            }
            if !added {
                break;
            }
        }
        self.undo.clear();
        // Local search. Slot `k` (when k < n) stands for "add without removing".
        let mut moves = 0;
        while moves < self.ctx.moves_limit {
            let (mut best_r, mut best_move) = (r, None);
            let slots = if k < n { k + 1 } else { k };
            for slot in 0..slots {
                // `best` = the set without `slot`.
                self.best[..np].fill(0.0);
                let mut r_base = 0.0;
                for j in 0..k {
                    if j != slot {
                        r_base += self.gain(self.set[j]);
                        self.apply(self.set[j]);
                    }
                }
                self.undo.clear();
                let len = self.fill_level_all(0, true);
                let size = if slot < k { k } else { k + 1 };
                for t in 0..len {
                    let Scored { gain, id } = self.levels[t];
                    // Sorted best first: nothing later can beat the best move so far.
                    if r_base + gain <= best_r + tol {
                        break;
                    }
                    let mut trial = self.set;
                    trial[slot] = id;
                    let m = self.load_points(&trial[..size]);
                    if self.feasible(m) {
                        best_r = r_base + gain;
                        best_move = Some((slot, id));
                        break;
                    }
                }
            }
            let Some((slot, id)) = best_move else { break };
            if slot < k {
                self.in_set[self.set[slot] as usize] = false;
            } else {
                k += 1;
            }
            self.set[slot] = id;
            self.in_set[id as usize] = true;
            r = best_r;
            moves += 1;
        }
        self.best[..np].fill(0.0);
        self.undo.clear();
        self.in_set[..self.cands.len()].fill(false);
        let set = self.set;
        let rr = self.set_reduction(&set[..k]);
        self.store_best(k, rr);
    }

    /// Branch and bound over candidate sets of at most `n`, seeded with the greedy plan.
    ///
    /// A node is a set `S` with an ordered list `A` of the candidates that may still join
    /// it, sorted by marginal gain over `S`. Its `i`-th child adds `A_i` and may only add
    /// `A_{i+1..}` afterwards, so every set is reached once. Submodularity makes
    /// `R(S) + g(A_i) + ... + g(A_{i+m-1})` (`m` = images left) an upper bound on all of
    /// child `i`'s descendants, and it shrinks with `i`, so the loop stops at the first
    /// child whose bound does not beat the incumbent. A set whose tour without the safety
    /// constraint exceeds `l_max(|S|)` is cut with all its supersets: adding a point never
    /// shortens that tour (triangle inequality) and `l_max` shrinks with images. (The safe
    /// tour is not monotone in that way, since removing an image can make a leg cross the
    /// safety disk, so it is only used to accept a set.)
    fn exact(&mut self) {
        self.greedy();
        self.ctx.nodes = 0;
        let np = self.path.cells.len();
        self.best[..np].fill(0.0);
        self.undo.clear();
        self.fill_level_all(0, false);
        self.node(0, 0.0);
        self.undo.clear();
        self.best[..np].fill(0.0);
    }

    /// Whether `S = set[..k]` (points loaded) is feasible, given its unconstrained tour
    /// fits: reuse that tour when it happens to be safe.
    fn safe_after_free(&mut self, k: usize) -> bool {
        self.last_order_is_safe(k) || self.tour_within(k, true).is_some()
    }

    fn node(&mut self, depth: usize, r_s: f64) {
        let n = self.ctx.n;
        let m = n - depth;
        let tol = self.ctx.tol;
        let base = depth * self.caps.max_candidates;
        let len = self.level_len[depth];
        for i in 0..len {
            let end = (i + m).min(len);
            let window: f64 = self.levels[base + i..base + end].iter().map(|s| s.gain).sum();
            if r_s + window <= self.best_r + tol {
                break;
            }
            if self.ctx.nodes >= self.ctx.node_limit {
                self.ctx.truncated = true;
                return;
            }
            self.ctx.nodes += 1;
            let Scored { gain, id } = self.levels[base + i];
            self.set[depth] = id;
            let k = depth + 1;
            let r_t = r_s + gain;
            let set = self.set;
            self.load_points(&set[..k]);
            let Some(free) = self.tour_within(k, false) else { continue };
            if r_t > self.best_r + tol && self.safe_after_free(k) {
                self.store_best(k, r_t);
            }
            if m < 2 || free > self.ctx.l_max[k + 1] {
                continue;
            }
            let mark = self.apply(id);
            if m == 2 {
                // Last image: scan the rest lazily. The gains over `S` bound those over
                // `S + A_i`, so the sorted list still allows an early stop.
                for t in i + 1..len {
                    let Scored { gain: upper, id: c2 } = self.levels[base + t];
                    if r_t + upper <= self.best_r + tol {
                        break;
                    }
                    if self.ctx.nodes >= self.ctx.node_limit {
                        self.ctx.truncated = true;
                        break;
                    }
                    self.ctx.nodes += 1;
                    let g = self.gain(c2);
                    if r_t + g <= self.best_r + tol {
                        continue;
                    }
                    self.set[k] = c2;
                    let set = self.set;
                    self.load_points(&set[..k + 1]);
                    if self.tour_within(k + 1, false).is_some() && self.safe_after_free(k + 1) {
                        self.store_best(k + 1, r_t + g);
                    }
                }
            } else {
                let cbase = k * self.caps.max_candidates;
                let mut cl = 0;
                for t in i + 1..len {
                    let c2 = self.levels[base + t].id;
                    let g = self.gain(c2);
                    if g > tol {
                        self.levels[cbase + cl] = Scored { gain: g, id: c2 };
                        cl += 1;
                    }
                }
                self.levels[cbase..cbase + cl].sort_unstable_by(by_gain);
                self.level_len[k] = cl;
                self.node(k, r_t);
            }
            self.undo_to(mark);
            if self.ctx.truncated {
                return;
            }
        }
    }

    /// The paper's Algorithm 1: `iterations` uniform random sets of `min(n, candidates)`
    /// distinct candidates, each ordered by its shortest safe tour; the best feasible kept.
    /// A sample's value is computed first, and its tour only when the value would improve
    /// (which changes nothing in the result).
    fn sampling(&mut self, iterations: usize) {
        let kc = self.cands.len();
        let k = self.ctx.n.min(kc);
        for (slot, v) in self.perm[..kc].iter_mut().enumerate() {
            *v = slot as u32;
        }
        for _ in 0..iterations {
            // Partial Fisher-Yates: the first k entries become a uniform random k-subset of
            // the permutation, whatever its current order.
            for i in 0..k {
                let j = self.rng.random_range(i..kc);
                self.perm.swap(i, j);
            }
            self.set[..k].copy_from_slice(&self.perm[..k]);
            let set = self.set;
            let r = self.set_reduction(&set[..k]);
            if r > self.best_r {
                self.load_points(&set[..k]);
                if self.tour_within(k, true).is_some() {
                    self.store_best(k, r);
                }
            }
        }
        self.ctx.nodes = iterations as u64;
    }

    /// The paper's random-mapping baseline: `n` images at the centres of random rover-path
    /// cells, each at a random lattice altitude; redrawn until the set is feasible, at most
    /// `random_attempts` times. Returns the image count (0 when every attempt failed).
    fn random(&mut self, p: &CopterProblem<'_>) -> usize {
        let n = self.ctx.n;
        let alts = &p.lattice.altitudes_m;
        let np = p.rover_path.len();
        for attempt in 0..p.options.random_attempts {
            for slot in 0..n {
                let cell = p.rover_path[self.rng.random_range(0..np)];
                let z = alts[self.rng.random_range(0..alts.len())];
                let (x, y) = self.grid.centre_of(cell);
                // Altitudes were validated with the camera when the candidates were built.
                let side = p.camera.footprint_side_m(z).unwrap_or(0.0);
                let noise = p.camera.noise_var(z).unwrap_or(f64::INFINITY);
                self.chosen[slot] = Point { pos: [x, y, z], noise_var: noise, side_m: side };
                self.pts[slot] = [x, y, z];
            }
            if self.tour_within(n, true).is_some() {
                self.ctx.nodes = attempt as u64 + 1;
                // R of these points: straight from the path index, as they are no
                // candidates.
                let npc = self.path.cells.len();
                self.best[..npc].fill(0.0);
                for slot in 0..n {
                    let pt = self.chosen[slot];
                    let side = pt.side_m;
                    let Some(b) = Footprint::new(pt.pos[0], pt.pos[1], side, 0.0).cell_box(&self.grid) else {
                        continue;
                    };
                    let best = &mut self.best;
                    self.path.for_each_in_box(b, |pos, c| {
                        let r = reduction(c, pt.noise_var);
                        if r > best[pos] {
                            best[pos] = r;
                        }
                    });
                }
                self.best_r = self.best[..npc].iter().sum();
                self.best[..npc].fill(0.0);
                return n;
            }
        }
        self.ctx.nodes = p.options.random_attempts as u64;
        self.best_r = 0.0;
        0
    }

    /// Orders the `k` chosen points by their shortest safe tour and writes the plan.
    fn finish(&mut self, k: usize, cost: &CostModel) {
        let plan = &mut self.plan;
        if k == 0 {
            plan.status = PlanStatus::NoFeasiblePlan;
            return;
        }
        for slot in 0..k {
            self.pts[slot] = self.chosen[slot].pos;
        }
        let Some(len) = self.tour_within(k, true) else {
            // Unreachable: every solver only keeps sets whose safe tour fits.
            self.plan.status = PlanStatus::NoFeasiblePlan;
            return;
        };
        let plan = &mut self.plan;
        plan.status = PlanStatus::Planned;
        plan.flight_path[0] = self.ctx.start;
        for (slot, &o) in self.tour.order().iter().enumerate() {
            let pt = self.chosen[o as usize];
            plan.observations[slot] = Observation {
                x: pt.pos[0],
                y: pt.pos[1],
                z: pt.pos[2],
                footprint_side_m: pt.side_m,
                noise_var: pt.noise_var,
            };
            plan.flight_path[slot + 1] = pt.pos;
        }
        plan.flight_path[k + 1] = self.ctx.goal;
        plan.n_observations = k;
        plan.n_flight_path = k + 2;
        plan.flight_length_m = len;
        plan.max_flight_length_m = self.ctx.l_max[k];
        plan.variance_reduction = self.best_r;
        let prior = plan.prior_cost;
        let var_plan = (prior.var_plan - self.best_r).max(0.0);
        // z_p (sqrt V_plan - sqrt V_plan') written without the cancellation of the difference.
        let (sv, svp) = (prior.var_plan.sqrt(), var_plan.sqrt());
        let value =
            if sv + svp > 0.0 { self.ctx.z_p * (prior.var_plan - var_plan) / (sv + svp) } else { 0.0 };
        plan.value = value;
        let (exact, paper_j) = self.predicted_measures(k, cost);
        // Independent cells: V is V_plan, as the planning measure computes it.
        let var = if cost.correlation().is_independent() { var_plan } else { exact };
        let z = self.ctx.z_p;
        self.plan.predicted_cost = PathCost {
            mean: prior.mean,
            var,
            var_plan,
            j: prior.mean + z * var.max(0.0).sqrt(),
            j_plan: prior.mean + z * svp,
            paper_j,
        };
    }

    /// The exact `V` and `J_paper` of the rover path on the predicted belief of the `k`
    /// chosen images: each path cell takes the image with the least noise that sees it, as
    /// `predict_belief` does. Writes each position's predicted cell.
    fn predicted_measures(&mut self, k: usize, cost: &CostModel) -> (f64, f64) {
        let mut boxes = [None; MAX_IMAGES];
        for (slot, b) in boxes.iter_mut().enumerate().take(k) {
            let pt = self.chosen[slot];
            *b = Footprint::new(pt.pos[0], pt.pos[1], pt.side_m, 0.0).cell_box(&self.grid);
        }
        let chosen = &self.chosen;
        let z = self.ctx.z_p;
        let mut paper = cost.trace_wp0();
        for c in self.path.cells.iter_mut() {
            let mut noise = f64::INFINITY;
            for (slot, b) in boxes.iter().enumerate().take(k) {
                let inside =
                    b.is_some_and(|(x0, y0, x1, y1)| c.ix >= x0 && c.ix <= x1 && c.iy >= y0 && c.iy <= y1);
                if inside && chosen[slot].noise_var < noise {
                    noise = chosen[slot].noise_var;
                }
            }
            c.predicted =
                if noise.is_finite() { predicted_cell(c, (noise * c.tex as f64) as f32) } else { c.cell };
            paper += c.c * (c.predicted.mean as f64 + z * (c.predicted.var as f64).sqrt());
        }
        let cells = &self.path.cells;
        let var = cost.correlated_variance(
            self.grid.resolution_m,
            cells.len(),
            |p| (cells[p].ix, cells[p].iy),
            |p| PathTerm { ix: cells[p].ix, iy: cells[p].iy, coef: cells[p].c, cell: cells[p].predicted },
        );
        (var, paper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bucketed lookup finds exactly the useful path positions inside a box.
    #[test]
    fn path_index_matches_a_scan() {
        let grid = Grid::new(100, 70, 0.2).expect("grid");
        let mut idx = PathIndex::new(&grid, 500);
        for p in 0..400u32 {
            let (ix, iy) = ((p * 7 + p * p / 13) % 100, (p * 3 + p / 7) % 70);
            let coef = if p % 11 == 0 { 0.0 } else { 1.0 };
            idx.cells.push(PathCell { ix, iy, coef, tex: 1.0, ..PathCell::default() });
        }
        idx.rebuild();
        for b in [(0, 0, 99, 69), (10, 5, 30, 40), (95, 60, 99, 69), (50, 50, 50, 50), (33, 0, 17, 69)] {
            let mut got = Vec::new();
            idx.for_each_in_box(b, |p, _| got.push(p));
            got.sort_unstable();
            let want: Vec<usize> = (0..idx.cells.len())
                .filter(|&p| {
                    let c = idx.cells[p];
                    c.coef > 0.0 && c.ix >= b.0 && c.ix <= b.2 && c.iy >= b.1 && c.iy <= b.3
                })
                .collect();
            assert_eq!(got, want, "{b:?}");
        }
    }
}
