//! The rover planner: graph search on the grid (docs/model.md, "Rover planning").
//!
//! The rover drives an 8-connected path of cells, start first. Diagonal moves may not cut
//! the corner of an impassable cell: a diagonal is allowed only when both orthogonal
//! neighbours it passes are passable. The step that enters cell `v` by move `k` contributes
//! `c = d_v a_v` ([`CostModel::step_coefficient`]) to the cost, and the planner minimises one
//! of two objectives ([`RoverObjective`]):
//!
//! - [`RoverObjective::Surrogate`], the paper's method: Dijkstra on the additive weight
//!   `c (mu_v + z_p sqrt(var_v))`, whose sum is the paper's measure `J_paper - tr(W P0)`.
//! - [`RoverObjective::Quantile`], the p-quantile path under the additive planning variance
//!   `V_plan` (see [`crate::cost`]): `J_plan = M + z_p sqrt(V_plan)` is concave in
//!   `(M, V_plan)`, so the optimum is a vertex of the lower-left convex hull of the
//!   achievable `(M, V_plan)` pairs, and each vertex minimises `M + lambda V_plan` for some
//!   `lambda >= 0`, an additive weight `c mu_v + lambda c^2 var_plan(v, k)` (the planning
//!   variance of cell `v` entered by move `k`). With [`HullStop::Exact`] it is exact for
//!   `V_plan`, and for `V` itself when the cells are independent; by default
//!   ([`HullStop::WithinModelError`]) the search stops once what is left to find is within
//!   `J_plan`'s own error against `J` (exact again for independent cells). The hull is searched
//!   dichotomically: probes at `lambda = 0` (least `M`) and `lambda = infinity` (least `V`)
//!   give its two ends; between hull points `a` and `b` the probe
//!   `lambda = (M_b - M_a) / (V_a - V_b)` either finds a point strictly below the segment
//!   (a new vertex, which splits it) or proves the segment a hull edge. No path between `a`
//!   and `b` has `J` below `M_a + z_p sqrt(V_b)` (the corner bound; we use a tighter one from
//!   the probes' supporting lines, see `segment_bound`), so segments are visited best bound first
//!   and the search stops when the best bound reaches the best `J` found. The surrogate
//!   path is probed first and kept as the incumbent, so `J(quantile) <= J(surrogate)`
//!   holds even if the probe budget runs out.
//!
//! Each probe is an exact A* search (see `search`): the surrogate probe and the two hull
//! end probes run **backward** from the goal, guided by a start-centred bound (the cheap
//! part of every path is near the start, where such a bound errs least): for the surrogate
//! probe a terrain lattice that sees the belief block by block, for the end probes an
//! octile-level ring bound; the end probes record their exact weights to the goal, and
//! every hull probe then runs forward guided by `h_M + lambda h_V` from them (admissible
//! and consistent: proofs in `search::HullBound`, `bound::StartBound` and
//! `bound::TerrainBlocks`). The queue is an exact circular bucket queue with intrusive
//! lists and an overflow list for far keys. Probes are compared by their additive cost
//! ([`CostModel::evaluate_additive`]); the reported costs carry the exact `V` and `J` of the
//! chosen path and of the surrogate path ([`CostModel::path_variance`], computed once each).
//!
//! Allocation: [`RoverPlanner::new`] allocates every buffer; [`RoverPlanner::plan`]
//! allocates nothing.

mod bound;
mod search;

use wtm_belief::{BeliefCell, Grid};

use crate::cost::{AdditiveCost, CostModel, MOVES, PathCost};
use bound::{BeliefScan, StartBound, TerrainBlocks};
use search::{HullBound, LeastBelief, Query, Record, Search, Weighting};

/// Default cap on the `lambda` probes of one hull search (besides its two end probes and
/// the surrogate probe). Realistic maps need a handful; the cap bounds the worst case.
pub const DEFAULT_MAX_HULL_PROBES: usize = 64;

pub use wtm_common::MAX_GRID_CELLS;
// The search's queue links keep two flag bits above the cell index (its `CellRecord`).
const _: () = assert!(MAX_GRID_CELLS == search::MAX_SEARCH_CELLS);

/// When the quantile objective's hull search may stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HullStop {
    /// When no open hull segment can hold a path whose `J_plan` is below the best one's by
    /// more than `J`'s own departure from `J_plan` on that path,
    /// `z_p |sqrt(V) - sqrt(V_plan)|` (0 for independent cells, where the search is exact).
    /// `J_plan` is the searches' additive stand-in for `J`; a path that beats the best one in
    /// `J_plan` by less than the stand-in's error on it is no reliably better path in `J`, and
    /// the probes that would find it cost as much as the rest of the search.
    #[default]
    WithinModelError,
    /// Only when the hull search has proven the least `J_plan` (to a relative `1e-12`).
    Exact,
}

pub use wtm_common::RoverObjective;

/// A planned rover path, borrowed from the planner's path buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoverSolution<'a> {
    /// Cell indices (`iy * width + ix`), start first, goal last, 8-connected.
    pub path: &'a [u32],
    /// `M`, `V`, `V_plan` and the three quantiles of `path`, recomputed from the path (the
    /// same values as [`CostModel::evaluate_path`]).
    pub cost: PathCost,
    /// Number of graph searches (Dijkstra / A* probes) the plan took.
    pub probes: u32,
    /// For [`RoverObjective::Quantile`]: the cost of the surrogate (paper's) path on the same
    /// belief, so both methods' `J` can be reported. `None` for the surrogate objective.
    pub surrogate_cost: Option<PathCost>,
    /// Whether the result is proven optimal for its objective: always for the surrogate; for
    /// the quantile, unless the hull-probe budget ran out before the bound closed (within the
    /// planner's [`HullStop`] tolerance).
    pub proven_optimal: bool,
    /// Cells settled over all probes (a measure of the search effort).
    pub settled_cells: u64,
}

/// Why a rover plan was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoverError {
    /// The belief slice does not have one cell per grid cell.
    #[error("belief has {got} cells, the {width} x {height} grid needs {expected}")]
    BeliefSize {
        /// Cells expected.
        expected: usize,
        /// Cells given.
        got: usize,
        /// Grid width.
        width: u32,
        /// Grid height.
        height: u32,
    },
    /// The passability mask does not have one entry per grid cell.
    #[error("passability mask has {got} entries, the {width} x {height} grid needs {expected}")]
    MaskSize {
        /// Entries expected.
        expected: usize,
        /// Entries given.
        got: usize,
        /// Grid width.
        width: u32,
        /// Grid height.
        height: u32,
    },
    /// The start index is outside the grid.
    #[error("start cell index {index} is outside the {width} x {height} map")]
    StartOutOfMap {
        /// The index given.
        index: u32,
        /// Grid width.
        width: u32,
        /// Grid height.
        height: u32,
    },
    /// The goal index is outside the grid.
    #[error("goal cell index {index} is outside the {width} x {height} map")]
    GoalOutOfMap {
        /// The index given.
        index: u32,
        /// Grid width.
        width: u32,
        /// Grid height.
        height: u32,
    },
    /// The start cell is keep-out or a hazard.
    #[error("start cell ({ix}, {iy}) at ({x:.2} m, {y:.2} m) is keep-out (impassable)")]
    StartKeepOut {
        /// Column.
        ix: u32,
        /// Row.
        iy: u32,
        /// Centre x, metres.
        x: f64,
        /// Centre y, metres.
        y: f64,
    },
    /// The goal cell is keep-out or a hazard.
    #[error("goal cell ({ix}, {iy}) at ({x:.2} m, {y:.2} m) is keep-out (impassable)")]
    GoalKeepOut {
        /// Column.
        ix: u32,
        /// Row.
        iy: u32,
        /// Centre x, metres.
        x: f64,
        /// Centre y, metres.
        y: f64,
    },
    /// No passable 8-connected path (without corner cutting) joins start and goal.
    #[error(
        "goal cell ({goal_ix}, {goal_iy}) is unreachable from start cell ({start_ix}, {start_iy}) \
         through passable cells without cutting corners"
    )]
    Unreachable {
        /// Start column.
        start_ix: u32,
        /// Start row.
        start_iy: u32,
        /// Goal column.
        goal_ix: u32,
        /// Goal row.
        goal_iy: u32,
    },
    /// A path found has more cells than the planner's path capacity.
    #[error(
        "path to goal cell ({goal_ix}, {goal_iy}) has {cells} cells, more than the planner's \
         capacity of {max} path cells"
    )]
    PathTooLong {
        /// Cells of the path found.
        cells: usize,
        /// The capacity (`max_path_cells`).
        max: usize,
        /// Goal column.
        goal_ix: u32,
        /// Goal row.
        goal_iy: u32,
    },
    /// A passable cell's belief cannot give a valid, non-negative step weight.
    #[error(
        "belief cell ({ix}, {iy}): mean {mean}, var {var}, corr_sd {corr_sd} is invalid for planning \
         (need finite mean >= 0, finite var >= 0 and finite corr_sd >= 0)"
    )]
    InvalidBelief {
        /// Column.
        ix: u32,
        /// Row.
        iy: u32,
        /// Mean.
        mean: f32,
        /// Variance.
        var: f32,
        /// Correlated share of the standard deviation.
        corr_sd: f32,
    },
    /// `p < 0.5` gives `z_p < 0`: the surrogate weights can be negative and `J` is no longer
    /// concave in `(M, V)`, so neither method applies.
    #[error("quantile p = {p} is below 0.5 (z_p = {z_p}); the rover planner needs p >= 0.5")]
    QuantileBelowHalf {
        /// The model's `p`.
        p: f64,
        /// Its `z_p`.
        z_p: f64,
    },
}

/// A point of the `(M, V)` plane: one probe's path.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct HullPoint {
    mean: f64,
    var: f64,
}

/// A hull segment still to be searched: `a` has the smaller `M`, `b` the smaller `V`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Segment {
    a: HullPoint,
    b: HullPoint,
    /// The `lambda` whose probe found `a` (0 for the least-`M` end) and `b`
    /// (`f64::INFINITY` for the least-`V` end).
    la: f64,
    lb: f64,
    /// No path between `a` and `b` has a smaller `J` ([`segment_bound`]).
    bound: f64,
}

impl Segment {
    fn new(a: HullPoint, la: f64, b: HullPoint, lb: f64, z: f64) -> Self {
        Self { a, b, la, lb, bound: segment_bound(a, la, b, lb, z) }
    }
}

/// Relative slack of [`segment_bound`]'s refined corner against rounding.
const SEGMENT_BOUND_SLACK: f64 = 1e-9;

/// A lower bound of `J` over the paths whose `(M, V)` could still be a hull vertex between
/// `a` and `b`.
///
/// The plain bound (docs/model.md) is `M_a + z_p sqrt(V_b)`, `J` at the corner `(M_a, V_b)` of the
/// rectangle spanned by `a` and `b`. **Departure (tighter, still exact):** `a` minimised
/// `M + la V` over all paths, so every path has `M + la V >= M_a + la V_a`; likewise for `b`
/// and `lb`. An unexplored vertex therefore lies in the triangle between the segment and
/// these two supporting lines, whose third corner `p` is the lines' intersection (inside
/// the rectangle, so `J(p) >= J(M_a, V_b)`). `J` is concave, so its least value on the
/// triangle is at a corner: the bound is `min(J(a), J(b), J(p))`. `a` and `b` are known
/// paths, so the incumbent is at most `min(J(a), J(b))` and the search stops exactly when
/// `J(p)` reaches it. For the first segment (`la = 0`, `lb = infinity`) `p` is the
/// rectangle's corner and the bound is the corner bound. It prunes the near-degenerate segments
/// that the corner bound keeps probing; the optimum found is the same. `J(p)` is
/// shrunk by a relative `1e-9` so the rounding of `p` cannot prune a segment that holds a
/// better path (improvements below that are far below the cost model's own precision).
fn segment_bound(a: HullPoint, la: f64, b: HullPoint, lb: f64, z: f64) -> f64 {
    let corner = a.mean + z * b.var.max(0.0).sqrt();
    let (m, v) = if lb.is_infinite() {
        (a.mean + la * (a.var - b.var), b.var)
    } else {
        // M + la V = M_a + la V_a and M + lb V = M_b + lb V_b, with la < lb.
        let v = ((a.mean + la * a.var) - (b.mean + lb * b.var)) / (la - lb);
        (a.mean + la * (a.var - v), v)
    };
    if !(m.is_finite() && v.is_finite()) || a.mean > b.mean || b.var > a.var {
        return corner;
    }
    let (m, v) = (m.clamp(a.mean, b.mean), v.clamp(b.var, a.var));
    let j = |m: f64, v: f64| m + z * v.max(0.0).sqrt();
    let least = j(a.mean, a.var).min(j(b.mean, b.var)).min(j(m, v) * (1.0 - SEGMENT_BOUND_SLACK));
    corner.max(least)
}

/// The rover planner. Build it once per grid; each [`plan`](RoverPlanner::plan) reuses
/// its buffers and allocates nothing.
///
/// Memory: 58 bytes per grid cell (the 32-byte search record with the weight, queue links
/// and moves, a 24-byte record of the end probes' weights to the goal, and two bytes for
/// the map the legal moves were built from and its padded copy), about 16.5 bytes per cell
/// for the terrain lattice bound (per 4 x 4 block its least belief values, step
/// coefficient, density and three centre values; per block corner three potentials, the
/// search writing its distances into one, eight bucket nodes of 8 bytes and eight fallback
/// heap entries of 16), a
/// bucket ring of up to 2^16 entries, octile-level tables of `sqrt(2) max(width, height)`
/// entries, two path buffers of `max_path_cells` and the hull bookkeeping.
///
/// Determinism: moves are relaxed in a fixed order, weights improve only on a strict `<`,
/// and the bucket queue pops the least key with ties in list order, so the same inputs
/// give the same path bit for bit.
#[derive(Debug, Clone)]
pub struct RoverPlanner {
    grid: Grid,
    max_path_cells: usize,
    max_hull_probes: usize,
    hull_stop: HullStop,
    search: Search,
    /// The current backward probe's start-centred bound, and copies kept for the hull
    /// bound.
    sums: StartBound,
    sums_mean: StartBound,
    sums_var: StartBound,
    /// Per plan: the belief's least values per terrain block, for the bounds' lattice.
    blocks: TerrainBlocks,
    /// The path of the last probe.
    scratch: Vec<u32>,
    /// The best path so far (what the solution borrows).
    best: Vec<u32>,
    /// Hull segments still open; capacity `max_hull_probes + 1`.
    segments: Vec<Segment>,
    /// Per plan: the least belief values (the probes' bounds).
    least: LeastBelief,
}

impl RoverPlanner {
    /// Builds a planner for `grid`, allocating every buffer: search arrays and heap sized to
    /// the grid, path buffers of `max_path_cells` cells, and hull bookkeeping for
    /// [`DEFAULT_MAX_HULL_PROBES`] probes.
    ///
    /// # Panics
    /// If `grid` has more than [`MAX_GRID_CELLS`] cells (a scenario that loads never has).
    pub fn new(grid: Grid, max_path_cells: usize) -> Self {
        assert!(
            grid.cells() <= MAX_GRID_CELLS,
            "a {} x {} grid has more than the rover planner's {MAX_GRID_CELLS} cells",
            grid.width,
            grid.height
        );
        Self {
            grid,
            max_path_cells,
            max_hull_probes: DEFAULT_MAX_HULL_PROBES,
            hull_stop: HullStop::default(),
            search: Search::new(grid),
            sums: StartBound::new(&grid),
            sums_mean: StartBound::new(&grid),
            sums_var: StartBound::new(&grid),
            blocks: TerrainBlocks::new(&grid),
            scratch: Vec::with_capacity(max_path_cells),
            best: Vec::with_capacity(max_path_cells),
            segments: Vec::with_capacity(DEFAULT_MAX_HULL_PROBES + 1),
            least: LeastBelief::default(),
        }
    }

    /// Sets the cap on the `lambda` probes of one hull search (at build time: reallocates
    /// the hull bookkeeping). A search that hits it reports `proven_optimal = false`.
    pub fn with_max_hull_probes(mut self, max_hull_probes: usize) -> Self {
        self.max_hull_probes = max_hull_probes;
        self.segments = Vec::with_capacity(max_hull_probes + 1);
        self
    }

    /// Sets when the hull search may stop (default [`HullStop::WithinModelError`]).
    pub fn with_hull_stop(mut self, hull_stop: HullStop) -> Self {
        self.hull_stop = hull_stop;
        self
    }

    /// When the hull search stops.
    pub fn hull_stop(&self) -> HullStop {
        self.hull_stop
    }

    /// The grid this planner was built for.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The path capacity, cells.
    pub fn max_path_cells(&self) -> usize {
        self.max_path_cells
    }

    /// The cap on `lambda` probes per hull search.
    pub fn max_hull_probes(&self) -> usize {
        self.max_hull_probes
    }

    /// Plans a rover path from cell `start` to cell `goal` (indices `iy * width + ix`).
    ///
    /// `cells` is the map belief and `passable` the mask (`0` = keep-out or hazard, any
    /// other value = passable), both one entry per grid cell. Every passable cell's belief
    /// must have a finite mean >= 0 and a finite variance >= 0 (checked up front: a negative
    /// step weight would break Dijkstra). Allocates nothing. Kept out of line so instruction
    /// counts (`wheretomap bench flight`) can attribute it.
    #[inline(never)]
    pub fn plan(
        &mut self,
        model: &CostModel,
        cells: &[BeliefCell],
        passable: &[u8],
        start: u32,
        goal: u32,
        objective: RoverObjective,
    ) -> Result<RoverSolution<'_>, RoverError> {
        let least = self.validate(model, cells, passable, start, goal)?;
        self.least = least;
        let q = Query { model, cells, start, goal };
        self.sums.prepare_plan(&self.grid, model, start);
        self.blocks.finish_plan(&self.grid, &self.sums);
        self.search.next_plan();
        let mut probes = 0u32;
        let mut settled = 0u64;

        // The surrogate path: the answer for the surrogate objective, the incumbent (and the
        // reported baseline) for the quantile objective.
        let (surrogate, _) =
            self.probe_backward(&q, Weighting::Surrogate { z: model.z_p() }, &least, Record::Nothing)?;
        probes += 1;
        settled += self.search.settled;
        std::mem::swap(&mut self.scratch, &mut self.best);
        let surrogate = self.exact_cost(&q, surrogate)?;
        if objective == RoverObjective::Surrogate {
            return Ok(RoverSolution {
                path: &self.best,
                cost: surrogate,
                probes,
                surrogate_cost: None,
                proven_optimal: true,
                settled_cells: settled,
            });
        }

        let (cost, proven, hull_searches, hull_settled) = self.hull_search(&q, &least, surrogate)?;
        probes += hull_searches;
        settled += hull_settled;
        Ok(RoverSolution {
            path: &self.best,
            cost,
            probes,
            surrogate_cost: Some(surrogate),
            proven_optimal: proven,
            settled_cells: settled,
        })
    }

    /// The full cost of the path in `best`: its additive part with the exact `V`.
    fn exact_cost(&self, q: &Query<'_>, a: AdditiveCost) -> Result<PathCost, RoverError> {
        let var = if q.model.correlation().is_independent() {
            a.var_plan
        } else {
            q.model.path_variance(&self.grid, q.cells, &self.best).map_err(|_| self.unreachable(q))?
        };
        Ok(q.model.with_exact_variance(a, var))
    }

    /// The quantile part of [`plan`](Self::plan): the two hull end probes and the
    /// dichotomic `lambda` search, with the surrogate path's cost as the incumbent. Returns
    /// the best path's full cost, whether it is proven optimal (within the [`HullStop`]
    /// tolerance), and the searches and settled cells it took. Kept out of line so
    /// instruction counts (`wheretomap bench flight`) can attribute it.
    #[inline(never)]
    fn hull_search(
        &mut self,
        q: &Query<'_>,
        least: &LeastBelief,
        surrogate: PathCost,
    ) -> Result<(PathCost, bool, u32, u64), RoverError> {
        let mut best = surrogate;
        let z = q.model.z_p();
        let (mut probes, mut settled) = (0u32, 0u64);
        let (a, start_mean) = self.probe_backward(q, Weighting::Lambda(0.0), least, Record::Mean)?;
        self.sums_mean.copy_from(&self.sums);
        probes += 1;
        settled += self.search.settled;
        self.keep_if_better(q, a, &mut best)?;
        let (b, start_var) = self.probe_backward(q, Weighting::VarianceOnly, least, Record::Var)?;
        self.sums_var.copy_from(&self.sums);
        probes += 1;
        settled += self.search.settled;
        self.keep_if_better(q, b, &mut best)?;

        self.segments.clear();
        let (pa, pb) =
            (HullPoint { mean: a.mean, var: a.var_plan }, HullPoint { mean: b.mean, var: b.var_plan });
        // If the least-M path also has the least V (up to rounding), it is optimal.
        if pa.var > pb.var && pb.mean > pa.mean {
            self.segments.push(Segment::new(pa, 0.0, pb, f64::INFINITY, z));
        }
        let mut proven = true;
        let mut hull_probes = 0usize;
        // Best bound first: a linear scan of a handful of segments beats a heap here.
        while let Some((i, seg)) =
            self.segments.iter().copied().enumerate().fold(None, |acc: Option<(usize, Segment)>, (i, s)| {
                match acc {
                    Some((_, t)) if t.bound <= s.bound => acc,
                    _ => Some((i, s)),
                }
            })
        {
            // Stop when no open segment can beat the best J_plan by more than the tolerance
            // (at least a relative 1e-12, so rounding noise of the bound cannot keep the
            // search going).
            if seg.bound >= self.stop_level(&best) {
                break;
            }
            if hull_probes >= self.max_hull_probes {
                proven = false;
                break;
            }
            self.segments.swap_remove(i);
            let lambda = (seg.b.mean - seg.a.mean) / (seg.a.var - seg.b.var);
            let c = self.probe_hull(q, lambda, start_mean, start_var)?;
            probes += 1;
            hull_probes += 1;
            settled += self.search.settled;
            self.keep_if_better(q, c, &mut best)?;
            // A new vertex lies strictly below the segment's line (and so strictly between
            // its ends); otherwise the segment is a hull edge and is done.
            let line = seg.a.mean + lambda * seg.a.var;
            let tol = 1e-12 * line.abs().max(seg.b.mean + lambda * seg.b.var);
            let pc = HullPoint { mean: c.mean, var: c.var_plan };
            let below = pc.mean + lambda * pc.var < line - tol;
            let between =
                pc.mean > seg.a.mean && pc.mean < seg.b.mean && pc.var < seg.a.var && pc.var > seg.b.var;
            if below && between {
                // At most one segment is removed and two added per probe; the capacity is
                // max_hull_probes + 1, and it is checked so the push never reallocates.
                let level = self.stop_level(&best);
                for s in
                    [Segment::new(seg.a, seg.la, pc, lambda, z), Segment::new(pc, lambda, seg.b, seg.lb, z)]
                {
                    if s.bound < level && self.segments.len() <= self.max_hull_probes {
                        self.segments.push(s);
                    } else if s.bound < level {
                        proven = false;
                    }
                }
            }
        }
        Ok((best, proven, probes, settled))
    }

    /// Keeps the last probe's path if its `J_plan` is strictly the least so far (the first
    /// found wins ties, which is deterministic), with its exact cost. Swapping the buffers
    /// copies nothing.
    fn keep_if_better(
        &mut self,
        q: &Query<'_>,
        cost: AdditiveCost,
        best: &mut PathCost,
    ) -> Result<(), RoverError> {
        if cost.j_plan < best.j_plan {
            std::mem::swap(&mut self.scratch, &mut self.best);
            *best = self.exact_cost(q, cost)?;
        }
        Ok(())
    }

    /// The `J_plan` an open hull segment's bound must reach for the search to stop, with the
    /// best path so far (see [`HullStop`]).
    fn stop_level(&self, best: &PathCost) -> f64 {
        let slack = match self.hull_stop {
            HullStop::Exact => 0.0,
            HullStop::WithinModelError => (best.j - best.j_plan).abs(),
        };
        best.j_plan - slack.max(1e-12 * best.j_plan.abs())
    }

    /// Checks sizes, start and goal, and every passable cell's belief; returns the least
    /// belief values over the passable cells (for the goal bound).
    fn validate(
        &mut self,
        model: &CostModel,
        cells: &[BeliefCell],
        passable: &[u8],
        start: u32,
        goal: u32,
    ) -> Result<LeastBelief, RoverError> {
        let g = &self.grid;
        let (width, height) = (g.width, g.height);
        let expected = g.cells();
        if cells.len() != expected {
            return Err(RoverError::BeliefSize { expected, got: cells.len(), width, height });
        }
        if passable.len() != expected {
            return Err(RoverError::MaskSize { expected, got: passable.len(), width, height });
        }
        let z = model.z_p();
        if z.is_nan() || z < 0.0 {
            return Err(RoverError::QuantileBelowHalf { p: model.quantile_p(), z_p: z });
        }
        if start as usize >= expected {
            return Err(RoverError::StartOutOfMap { index: start, width, height });
        }
        if goal as usize >= expected {
            return Err(RoverError::GoalOutOfMap { index: goal, width, height });
        }
        if passable[start as usize] == 0 {
            let (ix, iy) = g.coords(start);
            let (x, y) = g.centre(ix, iy);
            return Err(RoverError::StartKeepOut { ix, iy, x, y });
        }
        if passable[goal as usize] == 0 {
            let (ix, iy) = g.coords(goal);
            let (x, y) = g.centre(ix, iy);
            return Err(RoverError::GoalKeepOut { ix, iy, x, y });
        }
        // One pass over the grid for the validation and the terrain blocks (see
        // `TerrainBlocks::scan_row`), row by row, so the belief is read from memory once per
        // plan: the least mean and variance over the passable cells, and whether any
        // passable cell is invalid (NaN, infinite or negative). Only on that error path is
        // the grid scanned again to name the first bad cell.
        let w = width as usize;
        let mut scan = BeliefScan::new(cells[start as usize]);
        self.blocks.begin_plan();
        for (y, (row, mrow)) in cells.chunks_exact(w).zip(passable.chunks_exact(w)).enumerate() {
            self.blocks.scan_row(y, row, mrow, &mut scan);
        }
        let (mean_lo, var_lo, s_lo, nonfinite) = scan.result();
        let bad = nonfinite || mean_lo < 0.0 || var_lo < 0.0 || s_lo < 0.0;
        if bad {
            let ok = |v: f32| (0.0..=f32::MAX).contains(&v);
            let found = cells
                .iter()
                .zip(passable)
                .position(|(c, &p)| p != 0 && !(ok(c.mean) && ok(c.var) && ok(c.corr_sd)));
            if let Some(i) = found {
                let (ix, iy) = g.coords(i as u32);
                let c = cells[i];
                return Err(RoverError::InvalidBelief {
                    ix,
                    iy,
                    mean: c.mean,
                    var: c.var,
                    corr_sd: c.corr_sd,
                });
            }
        }
        let (mean, var) = (mean_lo as f64, var_lo as f64);
        // `mu + z sqrt(var)` is increasing in both, so the least mean and least variance
        // (possibly of different cells) bound every cell's surrogate below; no per-cell
        // square root is needed.
        let least = LeastBelief { mean, var, surrogate: mean + z * var.sqrt() };
        self.search.prepare_moves(passable);
        Ok(least)
    }

    /// A backward probe (surrogate or hull end): search from the goal, read the path from
    /// the start into `scratch`, evaluate its cost exactly. Also returns the search's weight
    /// of the start (what the hull bound needs).
    fn probe_backward(
        &mut self,
        q: &Query<'_>,
        weighting: Weighting,
        least: &LeastBelief,
        record: Record,
    ) -> Result<(AdditiveCost, f64), RoverError> {
        // The terrain lattice guides the surrogate probe; the hull's end probes keep the
        // ring bound alone (see `StartBound::prepare_rings`), unless the plan continues a
        // traverse, where the rings cannot guide them (see `StartBound::centred`).
        if record == Record::Nothing || !self.sums.centred() {
            self.sums.prepare(&mut self.blocks, |c| weighting.lower_cell_coefficients(c));
        } else {
            self.sums.prepare_rings(weighting.lower_coefficients(least));
        }
        let Some(weight) = self.search.backward(q, weighting, &self.sums, record) else {
            return Err(self.unreachable(q));
        };
        // Count first, so an over-long path is refused without touching the buffer's
        // capacity; then fill it front to back.
        let w = self.grid.width as i64;
        let offset = |k: usize| MOVES[k].0 as i64 + MOVES[k].1 as i64 * w;
        let mut len = 1usize;
        let mut v = q.start;
        while v != q.goal {
            v = (v as i64 + offset(self.search.cell_move(v))) as u32;
            len += 1;
        }
        self.check_len(q, len)?;
        self.scratch.clear();
        let mut v = q.start;
        self.scratch.push(v);
        while v != q.goal {
            v = (v as i64 + offset(self.search.cell_move(v))) as u32;
            self.scratch.push(v);
        }
        Ok((self.evaluate_scratch(q)?, weight))
    }

    /// A forward hull probe at slope `lambda`, guided by the end probes' exact weights.
    fn probe_hull(
        &mut self,
        q: &Query<'_>,
        lambda: f64,
        start_mean: f64,
        start_var: f64,
    ) -> Result<AdditiveCost, RoverError> {
        let hb = HullBound { sums_mean: &self.sums_mean, sums_var: &self.sums_var, start_mean, start_var };
        if !self.search.forward_hull(q, lambda, &hb) {
            return Err(self.unreachable(q));
        }
        let w = self.grid.width as i64;
        let offset = |k: usize| MOVES[k].0 as i64 + MOVES[k].1 as i64 * w;
        let mut len = 1usize;
        let mut v = q.goal;
        while v != q.start {
            v = (v as i64 - offset(self.search.cell_move(v))) as u32;
            len += 1;
        }
        self.check_len(q, len)?;
        self.scratch.clear();
        self.scratch.resize(len, 0);
        let mut v = q.goal;
        for slot in self.scratch.iter_mut().rev() {
            *slot = v;
            if v != q.start {
                v = (v as i64 - offset(self.search.cell_move(v))) as u32;
            }
        }
        self.evaluate_scratch(q)
    }

    fn unreachable(&self, q: &Query<'_>) -> RoverError {
        let (start_ix, start_iy) = self.grid.coords(q.start);
        let (goal_ix, goal_iy) = self.grid.coords(q.goal);
        RoverError::Unreachable { start_ix, start_iy, goal_ix, goal_iy }
    }

    fn check_len(&self, q: &Query<'_>, len: usize) -> Result<(), RoverError> {
        if len > self.max_path_cells {
            let (goal_ix, goal_iy) = self.grid.coords(q.goal);
            return Err(RoverError::PathTooLong { cells: len, max: self.max_path_cells, goal_ix, goal_iy });
        }
        Ok(())
    }

    /// The path is 8-connected by construction, so the evaluation cannot fail; map the
    /// impossible case to a clear error rather than panicking.
    fn evaluate_scratch(&self, q: &Query<'_>) -> Result<AdditiveCost, RoverError> {
        q.model.evaluate_additive(&self.grid, q.cells, &self.scratch).map_err(|_| self.unreachable(q))
    }
}

#[cfg(test)]
mod tests;
