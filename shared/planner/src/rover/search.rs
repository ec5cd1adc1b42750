//! One probe of the rover planner: an exact A* search on the 8-connected grid for the
//! additive weight `w(k, v) = c (alpha_v + beta_v c)`, `c = d_v a_v` of the cell `v` entered
//! by move `k`, either **backward** (from the goal towards the start, guided by a ring bound
//! centred on the start) or **forward** (from the start, guided by exact distances to the
//! goal from earlier backward probes).
//!
//! Why backward: the step coefficient `a` grows with the distance from the start (about
//! `|t|^2`), so the cheap part of every path is near the start. A* settles the cells whose
//! detour is below the heuristic's error at them; a bound towards the *start* errs only by
//! a fraction of the cheap part, while a bound towards the goal errs by a fraction of the
//! expensive part and lets the search flood the cheap region around the start (the old
//! forward search settled ~90 % of an 800 x 800 map, the backward one ~10-30 %).
//!
//! **Queue:** a monotone radix heap on the `u64` bit patterns of the non-negative `f64`
//! keys (for non-negative floats the bit order is the numeric order), with 65 buckets of
//! intrusive doubly-linked lists threaded through the per-cell records: push and
//! decrease-key are O(1), a pop is amortised O(64 / cell), capacity is exactly the grid
//! (each cell is in at most one bucket), and the order is exact (it pops the least key;
//! equal keys in LIFO order, deterministic). A consistent bound makes the popped keys
//! non-decreasing; a key that f64 rounding puts an ulp below the last popped key is
//! clamped up to it, which keeps the heap valid and changes only the order of keys equal
//! up to rounding.
//!
//! Everything here works in preallocated arrays sized to the grid when the planner is
//! built; cells are "reset" lazily by a generation stamp, so a probe costs what it reaches.

use wtm_belief::{BeliefCell, Grid};

use super::bound::RingSums;
use crate::cost::{CostModel, MOVES};

/// The additive weight of one probe. `c` is the step coefficient `d_i a_i` (>= 0) and every
/// belief on a passable cell was checked finite with mean >= 0 and var >= 0, so every
/// weight is finite and >= 0, which Dijkstra needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Weighting {
    /// The paper's surrogate: `c (mu + z_p sqrt(var))`.
    Surrogate {
        /// `z_p >= 0`.
        z: f64,
    },
    /// `c mu + lambda c^2 var`: the supporting line of slope `lambda` of the (M, V) hull.
    Lambda(f64),
    /// `c^2 var`: the variance alone (the `lambda = infinity` end of the hull).
    VarianceOnly,
}

impl Weighting {
    /// `(alpha, beta)` of a cell: the weight of entering it is `c (alpha + beta c)`.
    /// `surr` is the cell's precomputed `mu + z_p sqrt(var)`.
    #[inline(always)]
    fn coefficients(self, cell: BeliefCell, surr: f64) -> (f64, f64) {
        let (mu, var) = (cell.mean as f64, cell.var as f64);
        match self {
            Weighting::Surrogate { .. } => (surr, 0.0),
            Weighting::Lambda(lambda) => (mu, lambda * var),
            Weighting::VarianceOnly => (0.0, var),
        }
    }

    /// `(A, B)` such that every weight is at least `A c + B c^2`, from the least belief
    /// values over the passable cells.
    pub(crate) fn lower_coefficients(self, least: &LeastBelief) -> (f64, f64) {
        match self {
            Weighting::Surrogate { .. } => (least.surrogate, 0.0),
            Weighting::Lambda(lambda) => (least.mean, lambda * least.var),
            Weighting::VarianceOnly => (0.0, least.var),
        }
    }
}

/// Least belief values over the passable cells, for the goal bound.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct LeastBelief {
    /// Least mean.
    pub mean: f64,
    /// Least variance.
    pub var: f64,
    /// Least `mu + z_p sqrt(var)`.
    pub surrogate: f64,
}

/// What a probe needs besides the planner's buffers.
pub(crate) struct Query<'a> {
    pub model: &'a CostModel,
    pub cells: &'a [BeliefCell],
    pub passable: &'a [u8],
    pub start: u32,
    pub goal: u32,
}

const NIL: u32 = u32::MAX;
const BUCKETS: usize = 65;

/// Per-cell search record (32 bytes, so one relaxation touches one cache line): the
/// weight, the queue key and links, the stamp and the move.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
struct Node {
    /// Queue key (`f64` bits of `g + h`) while open.
    key: u64,
    /// Best known weight from the search's source.
    g: f64,
    /// Bucket list links while open.
    next: u32,
    prev: u32,
    /// `2 * generation` while open, `2 * generation + 1` once settled; anything else
    /// means "not reached in this probe".
    stamp: u32,
    /// Forward search: the move that entered the cell. Backward search: the move that
    /// leaves the cell towards the goal.
    mv: u8,
    /// Radix bucket while open.
    bucket: u8,
}

impl Default for Node {
    fn default() -> Self {
        Self { key: 0, g: 0.0, next: NIL, prev: NIL, stamp: 0, mv: 0, bucket: 0 }
    }
}

/// Exact weights to the goal recorded by the two end probes (backward searches) of a
/// quantile plan, valid where the stamp equals the plan's stamp.
#[derive(Debug, Clone, Copy, Default)]
struct ToGoal {
    mean: f64,
    var: f64,
    stamp_mean: u32,
    stamp_var: u32,
}

/// Which per-plan table a backward search fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Record {
    /// Nothing (the surrogate probe).
    Nothing,
    /// The `M` weights to the goal (the `lambda = 0` probe).
    Mean,
    /// The `V` weights to the goal (the variance-only probe).
    Var,
}

/// The hull probes' goal bound, from the two end probes: `h = S (h_M + lambda h_V)`, where
/// `h_M(v)` is the exact least `M`-weight from `v` to the goal where the `M` end probe
/// settled `v`, and `max(0, C_M - s_M(v))` elsewhere (`C_M` the least `M`-weight of the
/// start, `s_M` the start-centred ring bound that guided that probe); same for `V`.
///
/// Admissible: a settled cell's value is exact; an unsettled cell `v` had `d(v) + s(v) >=
/// C` when the probe stopped (A* pops in key order), so `d(v) >= C - s(v)`. Consistent
/// for the `M` weights (each edge `u -> v`): both settled, `d(u) <= w + d(v)`; `u` settled,
/// `v` not: `d(u) + s(u) <= C` and `s(v) <= s(u) + w` give `d(u) <= w + C - s(v)`; `u` not
/// settled: `C - s(u) <= d(u) <= w + d(v)` (and `<= w + C - s(v)` by consistency of `s`);
/// `max(., 0)` keeps it. Same for `V`; `M + lambda V` is the hull probe's weight, so the
/// sum is consistent for it; `S = 1 - 1e-9` leaves a slack against rounding.
pub(crate) struct HullBound<'a> {
    pub sums_mean: &'a RingSums,
    pub sums_var: &'a RingSums,
    pub start_mean: f64,
    pub start_var: f64,
}

const HULL_SCALE: f64 = 1.0 - 1e-9;

/// The [`HullBound`] at cell `(x, y)` with table entry `t`.
#[inline(always)]
fn hull_h(t: ToGoal, plan_stamp: u32, hb: &HullBound<'_>, lambda: f64, x: u32, y: u32) -> f64 {
    let hm = if t.stamp_mean == plan_stamp { t.mean } else { (hb.start_mean - hb.sums_mean.eval(x, y)).max(0.0) };
    let hv = if t.stamp_var == plan_stamp { t.var } else { (hb.start_var - hb.sums_var.eval(x, y)).max(0.0) };
    HULL_SCALE * (hm + lambda * hv)
}

/// The search buffers, allocated once for a grid.
#[derive(Debug, Clone)]
pub(crate) struct Search {
    grid: Grid,
    nodes: Vec<Node>,
    heads: [u32; BUCKETS],
    nonempty: u128,
    last: u64,
    generation: u32,
    /// Cells settled by the last probe.
    pub settled: u64,
    /// Per plan: `mu + z_p sqrt(var)` of each passable cell (the surrogate's `alpha`).
    surr: Vec<f64>,
    /// Per plan: the end probes' exact weights to the goal.
    to_goal: Vec<ToGoal>,
    plan_stamp: u32,
}

#[inline(always)]
fn bucket_of(key: u64, last: u64) -> usize {
    (64 - (key ^ last).leading_zeros()) as usize
}

impl Search {
    pub(crate) fn new(grid: Grid) -> Self {
        let n = grid.cells();
        Self {
            grid,
            nodes: vec![Node::default(); n],
            heads: [NIL; BUCKETS],
            nonempty: 0,
            last: 0,
            generation: 0,
            settled: 0,
            surr: vec![0.0; n],
            to_goal: vec![ToGoal::default(); n],
            plan_stamp: 0,
        }
    }

    /// Per plan: stores a passable cell's surrogate coefficient.
    #[inline]
    pub(crate) fn set_surrogate(&mut self, cell: usize, value: f64) {
        self.surr[cell] = value;
    }

    /// Per plan: starts a new stamp for the end probes' tables.
    pub(crate) fn next_plan(&mut self) {
        if self.plan_stamp == u32::MAX {
            for t in &mut self.to_goal {
                t.stamp_mean = 0;
                t.stamp_var = 0;
            }
            self.plan_stamp = 0;
        }
        self.plan_stamp += 1;
    }

    /// Starts a new generation; on the (after 2^31 probes) wrap, clears the stamps.
    fn next_generation(&mut self) {
        if self.generation >= (u32::MAX >> 1) - 1 {
            for n in &mut self.nodes {
                n.stamp = 0;
            }
            self.generation = 0;
        }
        self.generation += 1;
        self.heads = [NIL; BUCKETS];
        self.nonempty = 0;
        self.last = 0;
        self.settled = 0;
    }

    /// The move recorded for `cell` by the last probe (entering for a forward probe,
    /// leaving towards the goal for a backward one; valid for cells on the found path).
    #[inline]
    pub(crate) fn cell_move(&self, cell: u32) -> usize {
        self.nodes[cell as usize].mv as usize
    }

    // ---- radix heap -------------------------------------------------------------------

    #[inline(always)]
    fn q_push(&mut self, v: u32, key: u64) {
        let b = bucket_of(key, self.last);
        let head = self.heads[b];
        let n = &mut self.nodes[v as usize];
        n.key = key;
        n.next = head;
        n.prev = NIL;
        n.bucket = b as u8;
        if head != NIL {
            self.nodes[head as usize].prev = v;
        }
        self.heads[b] = v;
        self.nonempty |= 1u128 << b;
    }

    #[inline(always)]
    fn q_unlink(&mut self, v: u32) {
        let n = self.nodes[v as usize];
        if n.prev != NIL {
            self.nodes[n.prev as usize].next = n.next;
        } else {
            self.heads[n.bucket as usize] = n.next;
            if n.next == NIL {
                self.nonempty &= !(1u128 << n.bucket);
            }
        }
        if n.next != NIL {
            self.nodes[n.next as usize].prev = n.prev;
        }
    }

    /// Lowers an open cell's key (it is never below the last popped key).
    #[inline(always)]
    fn q_decrease(&mut self, v: u32, key: u64) {
        let b = bucket_of(key, self.last);
        if b == self.nodes[v as usize].bucket as usize {
            self.nodes[v as usize].key = key;
        } else {
            self.q_unlink(v);
            self.q_push(v, key);
        }
    }

    /// Removes and returns an open cell of least key, or `None` when the queue is empty.
    #[inline(always)]
    fn q_pop(&mut self) -> Option<u32> {
        if self.heads[0] == NIL {
            if self.nonempty == 0 {
                return None;
            }
            // The first non-empty bucket holds the least key: make it the new `last` and
            // redistribute that bucket (every element moves to a lower bucket).
            let i = self.nonempty.trailing_zeros() as usize;
            let mut e = self.heads[i];
            let mut least = u64::MAX;
            while e != NIL {
                let n = &self.nodes[e as usize];
                least = least.min(n.key);
                e = n.next;
            }
            self.last = least;
            let mut e = self.heads[i];
            self.heads[i] = NIL;
            self.nonempty &= !(1u128 << i);
            while e != NIL {
                let n = self.nodes[e as usize];
                self.q_push(e, n.key);
                e = n.next;
            }
        }
        let v = self.heads[0];
        let next = self.nodes[v as usize].next;
        self.heads[0] = next;
        if next != NIL {
            self.nodes[next as usize].prev = NIL;
        } else {
            self.nonempty &= !1;
        }
        Some(v)
    }

    /// The key of `f >= 0`, clamped to the last popped key (see the module docs).
    #[inline(always)]
    fn key(&self, f: f64) -> u64 {
        f.to_bits().max(self.last)
    }

    // ---- searches ---------------------------------------------------------------------

    /// Which of the 8 neighbours `cell + MOVES[n]` are joined to `cell` by a legal move
    /// (in the map, passable, and for a diagonal both orthogonals it passes beside
    /// passable; the rule is symmetric, so it serves both directions).
    #[inline(always)]
    fn joined(&self, pass: &[u8], ui: usize, ux: u32, uy: u32) -> [bool; 8] {
        let (w, h) = (self.grid.width, self.grid.height);
        let wu = w as usize;
        let e = ux + 1 < w && pass[ui + 1] != 0;
        let n = uy + 1 < h && pass[ui + wu] != 0;
        let wst = ux > 0 && pass[ui - 1] != 0;
        let s = uy > 0 && pass[ui - wu] != 0;
        [
            e,
            e && n && pass[ui + wu + 1] != 0,
            n,
            n && wst && pass[ui + wu - 1] != 0,
            wst,
            wst && s && pass[ui - wu - 1] != 0,
            s,
            s && e && pass[ui - wu + 1] != 0,
        ]
    }

    /// A backward probe: A* from the goal to the start on the reversed grid, guided by the
    /// start-centred ring bound `towards_start`. Returns the least weight from the start to
    /// the goal, or `None` if the start is unreachable. The path is read from the start
    /// through [`Search::cell_move`]. With `record`, every settled cell's exact weight to
    /// the goal is kept for the hull bound.
    pub(crate) fn backward(
        &mut self,
        q: &Query<'_>,
        weighting: Weighting,
        towards_start: &RingSums,
        record: Record,
    ) -> Option<f64> {
        // Monomorphise the hot loop per weighting, so the weight is inlined branch-free.
        match (weighting, record) {
            (Weighting::Surrogate { z }, Record::Nothing) => {
                self.backward_with::<0>(q, towards_start, move |c, s| Weighting::Surrogate { z }.coefficients(c, s))
            }
            (Weighting::Lambda(l), Record::Mean) => {
                self.backward_with::<1>(q, towards_start, move |c, s| Weighting::Lambda(l).coefficients(c, s))
            }
            (Weighting::VarianceOnly, Record::Var) => {
                self.backward_with::<2>(q, towards_start, |c, s| Weighting::VarianceOnly.coefficients(c, s))
            }
            (w, Record::Nothing) => self.backward_with::<0>(q, towards_start, move |c, s| w.coefficients(c, s)),
            (w, Record::Mean) => self.backward_with::<1>(q, towards_start, move |c, s| w.coefficients(c, s)),
            (w, Record::Var) => self.backward_with::<2>(q, towards_start, move |c, s| w.coefficients(c, s)),
        }
    }

    #[inline(always)]
    fn backward_with<const REC: u8>(
        &mut self,
        q: &Query<'_>,
        bound: &RingSums,
        coefficients: impl Fn(BeliefCell, f64) -> (f64, f64),
    ) -> Option<f64> {
        self.next_generation();
        let open = self.generation << 1;
        let closed = open | 1;
        let w = self.grid.width;
        let res = self.grid.resolution_m;
        let (sx, sy) = self.grid.coords(q.start);
        let wi = w as i64;
        let offsets: [i64; 8] = std::array::from_fn(|k| MOVES[k].0 as i64 + MOVES[k].1 as i64 * wi);
        let pass = q.passable;
        let plan_stamp = self.plan_stamp;

        let gi = q.goal as usize;
        self.nodes[gi].g = 0.0;
        self.nodes[gi].stamp = open;
        let (gx, gy) = self.grid.coords(q.goal);
        let k0 = self.key(bound.eval(gx, gy));
        self.q_push(q.goal, k0);

        while let Some(v) = self.q_pop() {
            let vi = v as usize;
            self.nodes[vi].stamp = closed;
            self.settled += 1;
            let gv = self.nodes[vi].g;
            if REC == 1 {
                self.to_goal[vi].mean = gv;
                self.to_goal[vi].stamp_mean = plan_stamp;
            } else if REC == 2 {
                self.to_goal[vi].var = gv;
                self.to_goal[vi].stamp_var = plan_stamp;
            }
            if v == q.start {
                return Some(gv);
            }
            let (vx, vy) = (v % w, v / w);
            let joined = self.joined(pass, vi, vx, vy);
            let (alpha, beta) = coefficients(q.cells[vi], self.surr[vi]);
            // Same expression as CostModel::for_each_step, so the coefficient is the one
            // the exact evaluation uses.
            let tx = (vx as f64 - sx as f64) * res;
            let ty = (vy as f64 - sy as f64) * res;
            for n in 0..8 {
                if !joined[n] {
                    continue;
                }
                let u = (vi as i64 + offsets[n]) as usize;
                let node = self.nodes[u];
                if node.stamp == closed {
                    continue;
                }
                // The move from u into v is the opposite of n.
                let k = (n + 4) & 7;
                let c = q.model.step_coefficient(k, tx, ty, res);
                let ng = gv + c * (alpha + beta * c);
                if node.stamp != open {
                    let (ux, uy) = ((vx as i32 + MOVES[n].0) as u32, (vy as i32 + MOVES[n].1) as u32);
                    let key = self.key(ng + bound.eval(ux, uy));
                    let nu = &mut self.nodes[u];
                    nu.g = ng;
                    nu.stamp = open;
                    nu.mv = k as u8;
                    self.q_push(u as u32, key);
                } else if ng < node.g {
                    let (ux, uy) = ((vx as i32 + MOVES[n].0) as u32, (vy as i32 + MOVES[n].1) as u32);
                    let key = self.key(ng + bound.eval(ux, uy));
                    let nu = &mut self.nodes[u];
                    nu.g = ng;
                    nu.mv = k as u8;
                    self.q_decrease(u as u32, key);
                }
            }
        }
        None
    }

    /// A forward hull probe for weight `c mu + lambda c^2 var`, guided by the end probes'
    /// [`HullBound`]. Returns whether the goal was reached; the path is read back from the
    /// goal through [`Search::cell_move`].
    pub(crate) fn forward_hull(&mut self, q: &Query<'_>, lambda: f64, hb: &HullBound<'_>) -> bool {
        self.next_generation();
        let open = self.generation << 1;
        let closed = open | 1;
        let w = self.grid.width;
        let res = self.grid.resolution_m;
        let (sx, sy) = self.grid.coords(q.start);
        let wi = w as i64;
        let offsets: [i64; 8] = std::array::from_fn(|k| MOVES[k].0 as i64 + MOVES[k].1 as i64 * wi);
        let pass = q.passable;
        let plan_stamp = self.plan_stamp;
        let si = q.start as usize;
        self.nodes[si].g = 0.0;
        self.nodes[si].stamp = open;
        let k0 = hull_h(self.to_goal[si], plan_stamp, hb, lambda, sx, sy).to_bits();
        self.q_push(q.start, k0);

        while let Some(u) = self.q_pop() {
            let ui = u as usize;
            self.nodes[ui].stamp = closed;
            self.settled += 1;
            if u == q.goal {
                return true;
            }
            let gu = self.nodes[ui].g;
            let (ux, uy) = (u % w, u / w);
            let joined = self.joined(pass, ui, ux, uy);
            for k in 0..8 {
                if !joined[k] {
                    continue;
                }
                let v = (ui as i64 + offsets[k]) as usize;
                let node = self.nodes[v];
                if node.stamp == closed {
                    continue;
                }
                let vx = (ux as i32 + MOVES[k].0) as u32;
                let vy = (uy as i32 + MOVES[k].1) as u32;
                let tx = (vx as f64 - sx as f64) * res;
                let ty = (vy as f64 - sy as f64) * res;
                let c = q.model.step_coefficient(k, tx, ty, res);
                let cell = q.cells[v];
                let ng = gu + c * (cell.mean as f64 + lambda * c * cell.var as f64);
                if node.stamp != open {
                    let key = (ng + hull_h(self.to_goal[v], plan_stamp, hb, lambda, vx, vy)).to_bits().max(self.last);
                    let nv = &mut self.nodes[v];
                    nv.g = ng;
                    nv.stamp = open;
                    nv.mv = k as u8;
                    self.q_push(v as u32, key);
                } else if ng < node.g {
                    let key = (ng + hull_h(self.to_goal[v], plan_stamp, hb, lambda, vx, vy)).to_bits().max(self.last);
                    let nv = &mut self.nodes[v];
                    nv.g = ng;
                    nv.mv = k as u8;
                    self.q_decrease(v as u32, key);
                }
            }
        }
        false
    }
}
