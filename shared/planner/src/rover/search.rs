//! One probe of the rover planner: an A* search (Dijkstra with an exact, consistent
//! goal-directed bound) on the 8-connected grid, for the additive weight
//! `w(k, v) = c (alpha_v + beta_v c)`, `c = d_v a_v` of the cell `v` entered by move `k`.
//!
//! Everything here works in preallocated arrays: the per-cell node records, the entering
//! moves and the indexed 4-ary heap are sized to the grid when the planner is built, and a
//! probe only overwrites them. Cells are "reset" lazily by a generation stamp, so a probe
//! costs what it settles, not the size of the grid.

use wtm_belief::{BeliefCell, Grid};

use super::bound::GoalBound;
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
    #[inline(always)]
    fn weight(self, cell: BeliefCell, c: f64) -> f64 {
        let (mu, var) = (cell.mean as f64, cell.var as f64);
        match self {
            Weighting::Surrogate { z } => c * (mu + z * var.sqrt()),
            Weighting::Lambda(lambda) => c * (mu + lambda * c * var),
            Weighting::VarianceOnly => c * c * var,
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

/// Per-cell search record, kept together so one relaxation touches one cache line.
#[derive(Debug, Clone, Copy, Default)]
struct Node {
    /// Best known weight from the start.
    g: f64,
    /// `2 * generation` while open (in the heap), `2 * generation + 1` once settled;
    /// anything else means "not reached in this probe".
    stamp: u32,
    /// Position in the heap while open.
    heap_pos: u32,
}

#[derive(Debug, Clone, Copy, Default)]
struct HeapEntry {
    key: f64,
    cell: u32,
}

/// What a probe needs besides the planner's buffers.
pub(crate) struct Query<'a> {
    pub model: &'a CostModel,
    pub cells: &'a [BeliefCell],
    pub passable: &'a [u8],
    pub start: u32,
    pub goal: u32,
}

/// The search buffers, allocated once for a grid.
#[derive(Debug, Clone)]
pub(crate) struct Search {
    grid: Grid,
    nodes: Vec<Node>,
    /// The move id (index into [`MOVES`]) that entered each reached cell.
    moves: Vec<u8>,
    /// Indexed 4-ary min-heap on `g + h`; its length is fixed, `heap_len` is the live part.
    heap: Vec<HeapEntry>,
    heap_len: usize,
    generation: u32,
    /// Cells settled by the last probe.
    pub settled: u64,
}

const ARITY: usize = 4;

impl Search {
    pub(crate) fn new(grid: Grid) -> Self {
        let n = grid.cells();
        Self {
            grid,
            nodes: vec![Node::default(); n],
            moves: vec![0; n],
            heap: vec![HeapEntry::default(); n],
            heap_len: 0,
            generation: 0,
            settled: 0,
        }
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
        self.heap_len = 0;
    }

    /// The move that entered `cell` in the last probe (valid for cells on the found path).
    #[inline]
    pub(crate) fn entering_move(&self, cell: u32) -> usize {
        self.moves[cell as usize] as usize
    }

    /// Runs one probe. Returns whether the goal was reached; the path is then read back
    /// through [`Search::entering_move`] from the goal.
    pub(crate) fn run(&mut self, q: &Query<'_>, weighting: Weighting, bound: &GoalBound) -> bool {
        // Monomorphise the hot loop per weighting, so the weight is inlined branch-free.
        match weighting {
            Weighting::Surrogate { z } => {
                self.run_with(q, bound, move |cell, c| Weighting::Surrogate { z }.weight(cell, c))
            }
            Weighting::Lambda(l) => {
                self.run_with(q, bound, move |cell, c| Weighting::Lambda(l).weight(cell, c))
            }
            Weighting::VarianceOnly => {
                self.run_with(q, bound, |cell, c| Weighting::VarianceOnly.weight(cell, c))
            }
        }
    }

    #[inline(always)]
    fn run_with(
        &mut self,
        q: &Query<'_>,
        bound: &GoalBound,
        weight: impl Fn(BeliefCell, f64) -> f64,
    ) -> bool {
        self.next_generation();
        self.settled = 0;
        let open = self.generation << 1;
        let closed = open | 1;
        let (w, h) = (self.grid.width, self.grid.height);
        let res = self.grid.resolution_m;
        let (sx, sy) = self.grid.coords(q.start);
        let (gx, gy) = self.grid.coords(q.goal);
        let wi = w as i64;
        // Index offsets of the 8 moves, in the fixed order of MOVES (determinism).
        let offsets: [i64; 8] = std::array::from_fn(|k| MOVES[k].0 as i64 + MOVES[k].1 as i64 * wi);
        let pass = q.passable;

        self.nodes[q.start as usize] = Node { g: 0.0, stamp: open, heap_pos: 0 };
        self.heap_push(bound.eval(sx, sy, gx, gy), q.start);

        while self.heap_len > 0 {
            let u = self.heap_pop();
            let ui = u as usize;
            self.nodes[ui].stamp = closed;
            self.settled += 1;
            if u == q.goal {
                return true;
            }
            let gu = self.nodes[ui].g;
            let (ux, uy) = (u % w, u / w);
            // Orthogonal neighbours first; a diagonal needs both orthogonals it passes
            // (no corner cutting) and its own target.
            let e = ux + 1 < w && pass[ui + 1] != 0;
            let n = uy + 1 < h && pass[ui + w as usize] != 0;
            let wst = ux > 0 && pass[ui - 1] != 0;
            let s = uy > 0 && pass[ui - w as usize] != 0;
            let allowed = [
                e,
                e && n && pass[ui + w as usize + 1] != 0,
                n,
                n && wst && pass[ui + w as usize - 1] != 0,
                wst,
                wst && s && pass[ui - w as usize - 1] != 0,
                s,
                s && e && pass[ui - w as usize + 1] != 0,
            ];
            for k in 0..8 {
                if !allowed[k] {
                    continue;
                }
                let v = (ui as i64 + offsets[k]) as usize;
                let node = self.nodes[v];
                if node.stamp == closed {
                    continue;
                }
                let vx = (ux as i32 + MOVES[k].0) as u32;
                let vy = (uy as i32 + MOVES[k].1) as u32;
                // Same expression as CostModel::for_each_step, so the coefficient is the
                // one the exact evaluation uses.
                let tx = (vx as f64 - sx as f64) * res;
                let ty = (vy as f64 - sy as f64) * res;
                let c = q.model.step_coefficient(k, tx, ty, res);
                let ng = gu + weight(q.cells[v], c);
                if node.stamp != open {
                    self.nodes[v] = Node { g: ng, stamp: open, heap_pos: 0 };
                    self.moves[v] = k as u8;
                    self.heap_push(ng + bound.eval(vx, vy, gx, gy), v as u32);
                } else if ng < node.g {
                    self.nodes[v].g = ng;
                    self.moves[v] = k as u8;
                    self.heap_decrease(node.heap_pos as usize, ng + bound.eval(vx, vy, gx, gy), v as u32);
                }
            }
        }
        false
    }

    #[inline]
    fn heap_push(&mut self, key: f64, cell: u32) {
        let i = self.heap_len;
        self.heap_len += 1;
        self.sift_up(i, HeapEntry { key, cell });
    }

    #[inline]
    fn heap_decrease(&mut self, pos: usize, key: f64, cell: u32) {
        self.sift_up(pos, HeapEntry { key, cell });
    }

    /// Removes and returns the cell of least key (the heap is not empty).
    #[inline]
    fn heap_pop(&mut self) -> u32 {
        let top = self.heap[0].cell;
        self.heap_len -= 1;
        if self.heap_len > 0 {
            let last = self.heap[self.heap_len];
            self.sift_down(0, last);
        }
        top
    }

    #[inline]
    fn sift_up(&mut self, mut i: usize, e: HeapEntry) {
        while i > 0 {
            let parent = (i - 1) / ARITY;
            let p = self.heap[parent];
            // Strict comparison: equal keys keep their order, which is deterministic.
            if e.key >= p.key {
                break;
            }
            self.heap[i] = p;
            self.nodes[p.cell as usize].heap_pos = i as u32;
            i = parent;
        }
        self.heap[i] = e;
        self.nodes[e.cell as usize].heap_pos = i as u32;
    }

    #[inline]
    fn sift_down(&mut self, mut i: usize, e: HeapEntry) {
        let len = self.heap_len;
        loop {
            let first = i * ARITY + 1;
            if first >= len {
                break;
            }
            let end = (first + ARITY).min(len);
            let mut best = first;
            let mut best_key = self.heap[first].key;
            for j in first + 1..end {
                let kj = self.heap[j].key;
                if kj < best_key {
                    best = j;
                    best_key = kj;
                }
            }
            if best_key >= e.key {
                break;
            }
            let child = self.heap[best];
            self.heap[i] = child;
            self.nodes[child.cell as usize].heap_pos = i as u32;
            i = best;
        }
        self.heap[i] = e;
        self.nodes[e.cell as usize].heap_pos = i as u32;
    }
}
