//! The start-centred lower bounds `h` of the backward A* probes (from the goal towards the
//! start): consistent for every move and 0 at the start, so every settled cell's weight
//! is exact, as in plain Dijkstra, and the first time the start is settled its weight is
//! the optimum.
//!
//! Every step weight is `c (alpha_v + beta_v c)` with `c = d_k a_k(t_v) >= 0`, and
//! `alpha_v >= A`, `beta_v >= B >= 0` over the passable cells, so a step entering `v` by
//! move `k` weighs at least `f(d_k a_k(t_v))` with `f(c) = A c + B c^2`, increasing.
//! `a_k(t) = tr(W Ad S Ad^T) = |L^T (A0 + tx Ex + ty Ey) K|_F^2` (W = L L^T, S = K K^T) is a
//! convex quadratic in `t`, growing with the distance from the start.
//!
//! Two bounds, each consistent on its own ([`StartBound`] evaluates one or the other):
//! - **Rings** around the start: the octile level of a cell and the least step
//!   coefficient beyond each level, priced with the grid's least belief values. The hull's
//!   end probes use it (see [`StartBound::prepare_rings`] for why).
//! - **The terrain lattice** ([`TerrainBlocks`]): per-block densities from the belief, an
//!   8-connected search over the block corners and a fan interpolant. The surrogate probe
//!   uses it alone: it prices each block by its own belief, so the max with the rings
//!   settles no fewer cells and would cost a second evaluation per reached cell.
//!
//! Rounding: the bound is scaled by `1 - 1e-6`, which keeps it consistent and leaves a
//! slack of `1e-6` of a step weight to absorb the rounding of the sums (about `1e-16` of
//! the bound), so the search stays exact.

use wide::bytemuck::cast;
use wide::{f32x4, i32x4};
use wtm_belief::{BeliefCell, Grid};
use wtm_geometry::TraceQuadratic;

use crate::cost::CostModel;

/// Safety factor against rounding (see the module docs).
const SCALE: f64 = 1.0 - 1e-6;

/// Least value of the convex quadratic `q` over the box `[x0, x1] x [y0, y1]` (metres).
///
/// The least value is at the interior stationary point, if there is one inside, or on an
/// edge, where the quadratic is a 1-D convex parabola minimised in closed form.
pub(crate) fn box_min(q: &TraceQuadratic, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let [_, c1, c2, c3, c4, c5] = q.c;
    let mut best = f64::INFINITY;
    // Edges x = const: q = (c0 + c1 x + c3 x^2) + (c2 + c4 x) y + c5 y^2.
    for x in [x0, x1] {
        for y in [y0, y1] {
            best = best.min(q.eval(x, y));
        }
        if c5 > 0.0 {
            let y = (-(c2 + c4 * x) / (2.0 * c5)).clamp(y0, y1);
            best = best.min(q.eval(x, y));
        }
    }
    // Edges y = const.
    for y in [y0, y1] {
        if c3 > 0.0 {
            let x = (-(c1 + c4 * y) / (2.0 * c3)).clamp(x0, x1);
            best = best.min(q.eval(x, y));
        }
    }
    // Interior stationary point: [2 c3, c4; c4, 2 c5] (x, y) = -(c1, c2).
    let det = 4.0 * c3 * c5 - c4 * c4;
    if det > 0.0 {
        let x = (c4 * c2 - 2.0 * c5 * c1) / det;
        let y = (c4 * c1 - 2.0 * c3 * c2) / det;
        if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) {
            best = best.min(q.eval(x, y));
        }
    }
    best.max(0.0)
}

/// The start-centred bound of the backward searches: a lower bound `s(v)` of the least
/// weight from the start to cell `v`, consistent for every edge `u -> v`.
///
/// Levels: `phi(v)` is the octile norm of `v - start` in cells (`max + (sqrt 2 - 1) min`
/// of `|dx|, |dy|`); one move changes it by at most its length in cells (1 or `sqrt 2`),
/// `d_k / res`, by the triangle inequality of the norm. With `m(s)` the least `a_k(t)` over
/// every heading and every point with `phi >= s`, entering `v` weighs at least
/// `f(d_k a_k(t_v)) >= (d_k / res) rho(phi_v)`, `rho(s) = A res m(s) + B res^2 m(s)^2`
/// (using `d_k >= res`). `rho` is non-decreasing (the set shrinks as `s` grows), so with
/// `H(phi) = integral_0^phi rho_hat`, `rho_hat` the step function `rho(floor(s))` (below
/// `rho`), `H(phi_v) - H(phi_u) <= (phi_v - phi_u) rho(phi_v) <= w(u, v)`: consistent,
/// and `H(0) = 0` at the start. `H` is piecewise linear, read from a prefix table.
///
/// `m(s)` in closed form: `a_k(t) = c0 + b . t + t^T Q t` with `Q` PSD is at least
/// `g(r) = c0 - |b| r + lambda_min(Q) r^2` on the circle `|t| = r`, and `phi >= s` implies
/// `|t| >= cos(pi / 8) s res` (the octile ball's inradius), so `m(s) >= min over r >=
/// r_s of g(r) = g(max(r_s, |b| / (2 lambda_min)))`, clamped at 0 (0 if `lambda_min = 0`).
/// Exact along the 8 move directions for the isotropic `Sigma` of the paper.
///
/// Rounding: scaled by `1 - 1e-6` (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct StartBound {
    /// `least_a[j] = m(j)` for the current plan (per-plan, weight independent).
    least_a: Vec<f64>,
    levels: usize,
    res: f64,
    /// Per probe: `sums[j] = (prefix, slope)` with `prefix = SCALE * (rho(0) + ... +
    /// rho(j - 1))` and `slope = SCALE * rho(j)`, side by side so an evaluation reads one
    /// cache line, not two (the table is read once per newly reached cell, and the search's
    /// per-cell arrays evict it between reads).
    sums: Vec<(f64, f64)>,
    start: (u32, u32),
    /// Per probe: the terrain lattice's potentials (see [`TerrainBlocks`]), scaled by
    /// `SCALE`, on the lattice search's padded layout (see [`Lattice`]): corner `(x, y)` at
    /// `y stride + x`, `stride = blocks_x + 2`, so the search writes its distances here
    /// directly. The padding (the last column and row) holds 0 and is never read.
    potential: Vec<f64>,
    /// Per probe: the value at each block's centre, the apex of its four fan triangles
    /// (see [`TerrainBlocks`]), `blocks_x x blocks_y`, row-major.
    centre: Vec<f64>,
    /// Row stride of `potential`, `blocks_x + 2`.
    stride: usize,
    /// Whether this probe's bound includes the lattice ([`StartBound::prepare`]) or is the
    /// rings alone ([`StartBound::prepare_rings`]).
    lattice_on: bool,
    /// Per plan: the step coefficients' quadratics of the eight headings, in `t` from the
    /// start (for the terrain blocks' box minima).
    quadratics: [TraceQuadratic; 8],
    /// Per plan: whether every heading's quadratic is least within one cell of the start,
    /// as for a plan from the traverse's own start (see [`StartBound::centred`]).
    centred: bool,
}

const INRADIUS: f64 = 0.923_879_532_511_286_7; // cos(pi / 8)
const OCTILE: f64 = std::f64::consts::SQRT_2 - 1.0;

impl StartBound {
    pub(crate) fn new(grid: &Grid) -> Self {
        let levels = (grid.width.max(grid.height) as f64 * std::f64::consts::SQRT_2).ceil() as usize + 2;
        let (bx, by) = TerrainBlocks::blocks(grid);
        Self {
            least_a: vec![0.0; levels],
            levels,
            res: grid.resolution_m,
            sums: vec![(0.0, 0.0); levels],
            start: (0, 0),
            potential: vec![0.0; (bx + 2) * (by + 2)],
            centre: vec![0.0; bx * by],
            stride: bx + 2,
            lattice_on: false,
            quadratics: [TraceQuadratic { c: [0.0; 6] }; 8],
            centred: true,
        }
    }

    /// Whether the plan's quadratics are all least within one cell of the start. A plan
    /// from the traverse's start is (the cost grows with the distance from it); a plan that
    /// continues a traverse from a later cell ([`CostModel::continued_from`]) is not: its
    /// coefficients are least back at the traverse's start, so a ring around the plan's
    /// start only knows the global least coefficient out to that distance, and the rings are
    /// too weak to guide a search (nor to size its queue). Such plans bound every block by
    /// its own box minimum too and guide the hull's end probes with the lattice.
    pub(crate) fn centred(&self) -> bool {
        self.centred
    }

    /// Fills the per-plan table `m(j)` for a plan from `start`.
    pub(crate) fn prepare_plan(&mut self, grid: &Grid, model: &CostModel, start: u32) {
        self.start = grid.coords(start);
        self.res = grid.resolution_m;
        self.quadratics = std::array::from_fn(|k| *model.quadratic(k));
        let res = self.res;
        self.centred = self.quadratics.iter().all(|q| {
            let [_, c1, c2, c3, c4, c5] = q.c;
            // The stationary point of the quadratic, [2 c3, c4; c4, 2 c5] (x, y) = -(c1, c2).
            let det = 4.0 * c3 * c5 - c4 * c4;
            if det > 0.0 {
                let x = (c4 * c2 - 2.0 * c5 * c1) / det;
                let y = (c4 * c1 - 2.0 * c3 * c2) / det;
                x.hypot(y) <= res
            } else {
                c1 == 0.0 && c2 == 0.0
            }
        });
        let (sx, sy) = self.start;
        let (w, h) = (grid.width, grid.height);
        let (dx, dy) = (sx.max(w - 1 - sx) as f64, sy.max(h - 1 - sy) as f64);
        let max_phi = dx.max(dy) + OCTILE * dx.min(dy);
        self.levels = (max_phi.floor() as usize + 2).min(self.least_a.len());
        // Per heading: c0, |b|, lambda_min(Q).
        let shapes: [(f64, f64, f64); 8] = std::array::from_fn(|k| {
            let [c0, c1, c2, c3, c4, c5] = model.quadratic(k).c;
            let half_tr = 0.5 * (c3 + c5);
            let disc = (0.25 * (c3 - c5) * (c3 - c5) + 0.25 * c4 * c4).sqrt();
            (c0, (c1 * c1 + c2 * c2).sqrt(), (half_tr - disc).max(0.0))
        });
        for j in 0..self.levels {
            let r_s = INRADIUS * j as f64 * self.res;
            let mut m = f64::INFINITY;
            for &(c0, b, l) in &shapes {
                let g = if l > 0.0 {
                    let r = r_s.max(b / (2.0 * l));
                    c0 - b * r + l * r * r
                } else if b == 0.0 {
                    c0
                } else {
                    0.0
                };
                m = m.min(g);
            }
            self.least_a[j] = m.max(0.0);
        }
    }

    /// Fills the per-probe tables of the terrain lattice for weights bounded below by
    /// `c (alpha + beta c)` with `(alpha, beta) = coefficients(least)` over each terrain
    /// block's neighbourhood, `least` the block's least mean and variance
    /// ([`TerrainBlocks`], prepared for this plan). `coefficients` must be non-decreasing in
    /// the mean and the variance (every weighting's is). The probe's bound is then the
    /// lattice alone (see the module docs).
    pub(crate) fn prepare(
        &mut self,
        blocks: &mut TerrainBlocks,
        coefficients: impl Fn(BeliefCell) -> (f64, f64),
    ) {
        blocks.solve_lattice(self.res, coefficients, &mut self.potential, &mut self.centre);
        self.lattice_on = true;
    }

    /// Fills the per-probe tables of the ring bound alone (the terrain lattice off).
    ///
    /// For the hull's end probes: the forward hull probes read an end probe's exact
    /// weights where it settled a cell and `C - s(v)` elsewhere, so a tighter `s` both
    /// shrinks the exact region and lowers the rest. The lattice on the end probes too costs
    /// more than it saves over the whole hull search (`wheretomap bench flight` counts it).
    pub(crate) fn prepare_rings(&mut self, lower: (f64, f64)) {
        self.lattice_on = false;
        let (a, b) = lower;
        let res = self.res;
        let mut sum = 0.0;
        for j in 0..self.levels {
            let m = self.least_a[j];
            let rho = a * res * m + b * res * res * m * m;
            self.sums[j] = (SCALE * sum, SCALE * rho);
            sum += rho;
        }
    }

    /// Copies another probe's sums (no allocation: same grid, same lengths).
    pub(crate) fn copy_from(&mut self, other: &StartBound) {
        self.least_a.copy_from_slice(&other.least_a);
        self.sums.copy_from_slice(&other.sums);
        self.levels = other.levels;
        self.res = other.res;
        self.start = other.start;
        // The hull's end probes, whose bounds are kept this way, run with the rings alone:
        // then the lattice's potentials are not read, and not copied.
        if other.lattice_on {
            self.potential.copy_from_slice(&other.potential);
            self.centre.copy_from_slice(&other.centre);
        }
        self.stride = other.stride;
        self.lattice_on = other.lattice_on;
        self.quadratics = other.quadratics;
        self.centred = other.centred;
    }

    /// The bound at cell `(x, y)`: the terrain lattice's for a probe prepared with it
    /// ([`StartBound::prepare`]), else the rings' ([`StartBound::prepare_rings`]).
    #[inline(always)]
    pub(crate) fn eval(&self, x: u32, y: u32) -> f64 {
        if self.lattice_on { self.lattice(x, y) } else { self.rings(x, y) }
    }

    /// The ring bound at cell `(x, y)`.
    #[inline(always)]
    fn rings(&self, x: u32, y: u32) -> f64 {
        let dx = x.abs_diff(self.start.0);
        let dy = y.abs_diff(self.start.1);
        let (hi, lo) = if dx > dy { (dx, dy) } else { (dy, dx) };
        let phi = hi as f64 + OCTILE * lo as f64;
        // `phi < 2^32`, and f64 -> u32 is one conversion instruction on x86-64 (f64 ->
        // usize is a branchy sequence).
        let j = (phi as u32 as usize).min(self.levels - 1);
        let (prefix, slope) = self.sums[j];
        prefix + (phi - j as f64) * slope
    }

    /// The terrain lattice's bound at cell `(x, y)`: the linear interpolation, at the cell's
    /// centre, on the fan triangle of its block that holds it (see [`TerrainBlocks`]): a fixed
    /// combination ([`FAN`]) of the block's four corner potentials and its centre value.
    #[inline(always)]
    fn lattice(&self, x: u32, y: u32) -> f64 {
        let (bx, by) = ((x / BLOCK) as usize, (y / BLOCK) as usize);
        let t = &FAN[((y % BLOCK) * BLOCK + x % BLOCK) as usize];
        let w = self.stride;
        let p = by * w + bx;
        let pot = &self.potential;
        let (p00, p10) = (pot[p], pot[p + 1]);
        let (p01, p11) = (pot[p + w], pot[p + w + 1]);
        let m = self.centre[by * (w - 2) + bx];
        t[0] * p00 + t[1] * p10 + t[2] * p01 + t[3] * p11 + t[4] * m
    }

    /// The least step coefficient at octile level `phi` and beyond.
    fn least_a_at(&self, phi: f64) -> f64 {
        let j = (phi.max(0.0) as u32 as usize).min(self.levels - 1);
        self.least_a[j]
    }
}

/// Side of a terrain block, cells (a power of two, so the lattice lookup is shifts).
const BLOCK: u32 = 4;

/// An entry of the lattice search's heap: a distance's bits (order-preserving for
/// distances >= 0) and its corner, ordered (and equal) by the distance alone, least first,
/// so entries compare in one integer comparison: the order among equal distances does not
/// change the distances found (packed `u128` entries would compare in two).
#[derive(Debug, Clone, Copy)]
struct LatticeEntry {
    key: u64,
    corner: u32,
}

impl PartialEq for LatticeEntry {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}

impl Eq for LatticeEntry {}

impl Ord for LatticeEntry {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.key.cmp(&self.key)
    }
}

impl PartialOrd for LatticeEntry {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// The terrain lattice's graph for one probe, on padded arrays (`W = blocks_x + 2` wide):
/// block `(x, y)`'s density at `(y + 1) W + x + 1` of `density`, inside a border of
/// infinite density, and corner `(x, y)` at `y W + x` of an array of distances of the same
/// size. The four blocks around corner `p` are then `p`, `p + 1`, `p + W` and `p + W + 1`
/// (south-west, south-east, north-west, north-east) and its neighbours `p +- 1`, `p +- W`
/// and `p +- W +- 1`: no coordinates, no division and no range tests. Edges are those of
/// [`TerrainBlocks`] (a side `B min(kappa)` of the blocks beside it, a diagonal
/// `sqrt 2 B kappa` of the block it crosses); one beside or across the border alone is
/// infinite and never taken, so only the real corners are reached (and an index outside
/// the array, made by wrapping arithmetic at the first row, is never read).
struct Lattice<'a> {
    density: &'a [f64],
    width: usize,
    side: f64,
    diagonal: f64,
}

impl Lattice<'_> {
    /// Calls `f(q, w)` for each finite edge from corner `p` to `q`, in a fixed order.
    #[inline(always)]
    fn for_each_edge(&self, p: usize, mut f: impl FnMut(usize, f64)) {
        let (d, w) = (self.density, self.width);
        let (sw, se, nw, ne) = (d[p], d[p + 1], d[p + w], d[p + w + 1]);
        let (side, diagonal) = (self.side, self.diagonal);
        let moves = [
            // Along a block side, between the two blocks beside it ...
            (p + 1, side * se.min(ne)),
            (p.wrapping_sub(1), side * sw.min(nw)),
            (p + w, side * nw.min(ne)),
            (p.wrapping_sub(w), side * sw.min(se)),
            // ... and across a block, corner to corner.
            (p + w + 1, diagonal * ne),
            (p.wrapping_sub(w + 1), diagonal * sw),
            (p.wrapping_sub(w).wrapping_add(1), diagonal * se),
            (p + w - 1, diagonal * nw),
        ];
        for (q, w) in moves {
            if w < f64::INFINITY {
                f(q, w);
            }
        }
    }
}

/// The lattice search with `std`'s binary heap: Dijkstra from the `sources` (distance 0),
/// writing each corner's distance into `potential` (infinite where unreached). The
/// fallback of [`LatticeBuckets`] for densities it cannot bucket, and its reference in the
/// tests.
fn lattice_dijkstra_heap(
    heap: &mut std::collections::BinaryHeap<LatticeEntry>,
    lattice: &Lattice<'_>,
    sources: [usize; 4],
    potential: &mut [f64],
) {
    heap.clear();
    // An entry whose distance is not the corner's current one is stale.
    let entry = |d: f64, p: usize| LatticeEntry { key: d.to_bits(), corner: p as u32 };
    for p in sources {
        potential[p] = 0.0;
        heap.push(entry(0.0, p));
    }
    while let Some(e) = heap.pop() {
        let (p, d) = (e.corner as usize, f64::from_bits(e.key));
        if d != potential[p] {
            continue;
        }
        lattice.for_each_edge(p, |q, w| {
            let nd = d + w;
            if nd < potential[q] {
                potential[q] = nd;
                heap.push(entry(nd, q));
            }
        });
    }
}

/// Buckets of the lattice search's ring: a power of two, so the slot is a mask. It spans
/// the largest edge weight when the densities differ by less than a factor of ~720
/// (`2 sqrt 2 kappa_max / kappa_min + 3` buckets); the bench's map fits.
const LATTICE_RING: usize = 2048;

/// A node of a bucket's list: a corner and the next node.
#[derive(Debug, Clone, Copy)]
struct BucketNode {
    corner: u32,
    next: u32,
}

/// The lattice search with buckets of width `delta = kappa_min B / 2`, half the least edge
/// weight (Dial's algorithm): a corner whose distance falls in bucket `floor(D / delta)`
/// joins that bucket's list, and the buckets are emptied in order, each list in any order.
///
/// **Exact, the same distances as the heap.** When bucket `k` is reached, every corner
/// `p` of it has its final distance: any path still to improve it leaves a corner of
/// bucket `>= k` by an edge of weight `>= 2 delta`, so it arrives at `>= (k + 2) delta`,
/// above `p`'s distance `< (k + 1) delta`; so `p` is settled with the least of `D(r) + w`
/// over its neighbours `r` settled before it, and the neighbours settled after it offer
/// more. Each corner's distance is then the same `min` of the same sums as in Dijkstra,
/// bit for bit (tested against [`lattice_dijkstra_heap`]; the factor 2 leaves rounding of
/// the bucket index no room to move a sum into its own bucket). A settled corner's
/// distance is stored negated (`-0.0` for the sources), so no `nd < D` test passes for it
/// and a stale node is recognised by its sign.
///
/// **Constant time per operation** (`std`'s heap spends much of the lattice search in its
/// sift loops): a push is a list insertion, a pop a list removal, plus one step per empty
/// bucket passed, at most
/// `D_max / delta` in all. Tentative distances lie within the largest edge weight of the
/// current bucket, so the ring of [`LATTICE_RING`] buckets suffices when that weight is at
/// most `LATTICE_RING - 3` widths, which the caller checks.
///
/// The relaxation branches: a branch-free one (the node written ahead, the head and count
/// moved by selects) executes more instructions in the same time. A corner lowered within
/// its bucket gets a new node rather than keeping its old one: few are, and the test that
/// would keep it costs more than the stale nodes it saves.
#[derive(Debug, Clone)]
struct LatticeBuckets {
    heads: Vec<u32>,
    /// The nodes, appended per push (stale ones stay until their bucket is emptied).
    /// Capacity: at most eight pushes per settled corner and the four sources, as for the heap.
    nodes: Vec<BucketNode>,
}

impl LatticeBuckets {
    fn new(corners: usize) -> Self {
        Self { heads: vec![NIL_NODE; LATTICE_RING], nodes: Vec::with_capacity(8 * corners + 4) }
    }

    #[inline(always)]
    fn push(&mut self, bucket: usize, corner: usize) {
        let slot = bucket & (LATTICE_RING - 1);
        let next = std::mem::replace(&mut self.heads[slot], self.nodes.len() as u32);
        self.nodes.push(BucketNode { corner: corner as u32, next });
    }

    /// Dijkstra from `sources` with buckets of width `delta` (the caller has checked that
    /// `delta` is at most half the least edge weight and the ring spans the largest):
    /// writes each corner's distance into `potential`, which holds infinity on entry,
    /// **negated** for the corners reached (`-0.0` for the sources; see the type's docs).
    fn run(&mut self, lattice: &Lattice<'_>, delta: f64, sources: [usize; 4], potential: &mut [f64]) {
        self.heads.fill(NIL_NODE);
        self.nodes.clear();
        let inv = 1.0 / delta;
        // Bucket index of a distance; `d >= 0` and `d / delta` < 2^52 here.
        let bucket = |d: f64| (d * inv) as u64 as usize;
        for p in sources {
            potential[p] = 0.0;
            self.push(0, p);
        }
        let mut pending = sources.len();
        let mut cur = 0usize;
        while pending > 0 {
            let slot = cur & (LATTICE_RING - 1);
            let e = self.heads[slot];
            if e == NIL_NODE {
                cur += 1;
                continue;
            }
            let node = self.nodes[e as usize];
            self.heads[slot] = node.next;
            pending -= 1;
            let p = node.corner as usize;
            let d = potential[p];
            if d.is_sign_negative() {
                continue;
            }
            potential[p] = -d;
            lattice.for_each_edge(p, |q, w| {
                let nd = d + w;
                if nd < potential[q] {
                    potential[q] = nd;
                    self.push(bucket(nd), q);
                    pending += 1;
                }
            });
        }
    }
}

/// End of a bucket list.
const NIL_NODE: u32 = u32::MAX;

/// The lesser of two values by a select (no NaN branch, so loops stay branch-free; a NaN
/// only ever comes from a belief the validation refuses).
#[inline(always)]
fn lo2(a: f32, b: f32) -> f32 {
    if b < a { b } else { a }
}

/// [`lo2`] of `[mean, var]` pairs.
#[inline(always)]
fn lo_pair(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [lo2(a[0], b[0]), lo2(a[1], b[1])]
}

/// The validation's accumulators over one plan's belief, fed by
/// [`TerrainBlocks::scan_row`]: the least mean and variance over the passable cells, and
/// whether any passable value is not finite. An impassable cell counts as `fill` (the
/// start cell, passable and so checked too), which changes neither the least values nor
/// the verdict. A finite `x` gives `x - x = 0`, a NaN or an infinity gives NaN, so the
/// sums of `x - x` are 0 exactly when every passable value is finite; a least value
/// below 0 flags a negative one.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BeliefScan {
    /// Lanes `[mean, var, mean, var]`, like the two below.
    fill: f32x4,
    least: f32x4,
    nonfinite: f32x4,
    /// Four cells' `corr_sd`, with the fill's in impassable lanes: its least value and
    /// finiteness.
    fill_s: f32x4,
    least_s: f32x4,
}

impl BeliefScan {
    pub(crate) fn new(fill: BeliefCell) -> Self {
        Self {
            fill: f32x4::new([fill.mean, fill.var, fill.mean, fill.var]),
            least: f32x4::splat(f32::INFINITY),
            nonfinite: f32x4::splat(0.0),
            fill_s: f32x4::splat(fill.corr_sd),
            least_s: f32x4::splat(f32::INFINITY),
        }
    }

    /// Two cells, `[mean, var, mean, var]`.
    #[inline(always)]
    // `v - v` on purpose: it is the finiteness test (clippy's `eq_op` takes it for a typo).
    #[allow(clippy::eq_op)]
    fn fold(&mut self, v: f32x4) {
        self.least = self.least.fast_min(v);
        self.nonfinite += v - v;
    }

    /// Four cells' `corr_sd`.
    #[inline(always)]
    #[allow(clippy::eq_op)]
    fn fold_s(&mut self, v: f32x4) {
        self.least_s = self.least_s.fast_min(v);
        self.nonfinite += v - v;
    }

    /// `(least mean, least variance, least corr_sd, whether a passable value is not
    /// finite)`.
    pub(crate) fn result(&self) -> (f32, f32, f32, bool) {
        let (l, n, ls) = (self.least.to_array(), self.nonfinite.to_array(), self.least_s.to_array());
        let s = lo2(lo2(ls[0], ls[1]), lo2(ls[2], ls[3]));
        (lo2(l[0], l[2]), lo2(l[1], l[3]), s, n.iter().any(|&x| x != 0.0))
    }
}

/// The weights of the fan interpolation at each cell of a block, row-major by the cell's
/// offset in the block: `[corner (0, 0), (1, 0), (0, 1), (1, 1), centre]`. A cell centre
/// at `(fx, fy)` (in block sides) lies in the triangle of the nearest block edge (on a
/// diagonal, in either: the interpolant is continuous); on the bottom triangle, for one,
/// `f = p00 + (p10 - p00) fx + (2 m - p00 - p10) fy` (the corners at the base, the centre
/// `m` at the apex), and the other three are the same turned.
const FAN: [[f64; 5]; (BLOCK * BLOCK) as usize] = fan_weights();

/// The interval of centre values that keep a block's four fan triangles within density
/// `kappa`, for corner values `[p00, p10, p01, p11]` and `side = B kappa` (see
/// [`TerrainBlocks`]). On the triangle over side `(p, q)` the slope along the side is
/// `(q - p) / B` and across it `(2 m - p - q) / B`; every move direction sees a slope of at
/// most `kappa` exactly when the gradient lies in the octagon `|g_x|, |g_y| <= kappa`,
/// `|g_x| + |g_y| <= sqrt 2 kappa`, so per side `|2 m - p - q| <= min(side, sqrt 2 side -
/// |q - p|)`.
///
/// **Never empty** when the sides differ by at most `side` and the diagonals by at most
/// `sqrt 2 side` (as lattice distances do): by Helly's theorem in one dimension it suffices
/// that every two intervals meet. With `side = 1` and `r(t) = min(1, sqrt 2 - |t|)`:
/// - Sides meeting at corner `a`, to `b` and `c` (`x = |b - a|`, `y = |c - a|`, `x >= y`)
///   meet iff `|b - c| <= r(x) + r(y)`. With `b - a`, `c - a` of one sign, `|b - c| = x -
///   y`, and `r(x) >= x` if `x <= sqrt 2 - 1`, else `r(x) + r(y) >= x - y` as `min(1 + y,
///   sqrt 2) >= 2 x - sqrt 2`. Otherwise `|b - c| = x + y <= sqrt 2` (the diagonal), and
///   `r(x) + r(y)` is `2`, `sqrt 2 + 1 - x` or `2 sqrt 2 - x - y`, each `>= x + y`.
/// - Opposite sides `(a, b)`, `(c, d)` (`x = |a - b|`, `z = |c - d|`) meet iff
///   `S = (a + b) - (c + d) <= r(x) + r(z)` (negating all values if needed). With
///   `x, z <= sqrt 2 - 1`, `S <= 2`; with only `x` above it, `S` is a side plus a diagonal
///   less `x`, so `S <= sqrt 2 + 1 - x` (mirrored for `z`); with both above it,
///   `S = 2 (max(a, b) - min(c, d)) - x - z <= 2 sqrt 2 - x - z`.
///
/// The test `fan_centre_interval_is_never_empty` checks this, where the cases meet too.
#[inline(always)]
fn fan_centre_interval(p: [f64; 4], side: f64) -> (f64, f64) {
    let diagonal = std::f64::consts::SQRT_2 * side;
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (a, b) in [(p[0], p[1]), (p[2], p[3]), (p[0], p[2]), (p[1], p[3])] {
        let r = side.min(diagonal - (b - a).abs());
        lo = lo.max((a + b - r) * 0.5);
        hi = hi.min((a + b + r) * 0.5);
    }
    (lo, hi)
}

const fn fan_weights() -> [[f64; 5]; (BLOCK * BLOCK) as usize] {
    let mut out = [[0.0; 5]; (BLOCK * BLOCK) as usize];
    let b = BLOCK as f64;
    let mut j = 0;
    while j < BLOCK {
        let mut i = 0;
        while i < BLOCK {
            let (fx, fy) = ((i as f64 + 0.5) / b, (j as f64 + 0.5) / b);
            let (u, v) = (fx - 0.5, fy - 0.5);
            let au = if u < 0.0 { -u } else { u };
            out[(j * BLOCK + i) as usize] = if v <= -au {
                // Bottom: base (0, 0) - (1, 0).
                [1.0 - fx - fy, fx - fy, 0.0, 0.0, 2.0 * fy]
            } else if v >= au {
                // Top: base (0, 1) - (1, 1).
                let gy = 1.0 - fy;
                [0.0, 0.0, 1.0 - fx - gy, fx - gy, 2.0 * gy]
            } else if u < 0.0 {
                // Left: base (0, 0) - (0, 1).
                [1.0 - fy - fx, 0.0, fy - fx, 0.0, 2.0 * fx]
            } else {
                // Right: base (1, 0) - (1, 1).
                let gx = 1.0 - fx;
                [0.0, 1.0 - fy - gx, 0.0, fy - gx, 2.0 * gx]
            };
            i += 1;
        }
        j += 1;
    }
    out
}

/// The terrain lattice, the second start-centred bound of the backward searches. The ring
/// bound knows only the least belief value of the whole grid, so it prices every cell as
/// the cheapest bedrock; the lattice sees where the sand and rock fields are, so the
/// surrogate probe settles far fewer cells (`wheretomap bench rover` prints the count).
///
/// **Construction.** The grid is cut into `B x B` blocks (`B` = [`BLOCK`]). Block `A` gets
/// a density `kappa(A) = res m (alpha + res m beta)`: `(alpha, beta)` are the weighting's
/// coefficients of the least mean and variance over the passable cells within one cell of
/// `A`, `m` the ring table's least step coefficient beyond their distance from the start
/// (infinite if there are none: the block is never crossed). Dijkstra over the block
/// corners, 8-connected, from the start block's four: a block side weighs `B min(kappa)` of
/// the blocks beside it, a diagonal across `A` `sqrt 2 B kappa(A)`. Unreached corners and
/// their blocks' centres get 0 (a constant is consistent where no move joins the rest).
/// Each block is a fan of four triangles (centre to corners); the bound at a cell
/// interpolates, on the triangle holding its centre, the corner distances and a centre value
/// `m_A`, the largest that keeps every triangle's slope along each move direction within
/// `kappa(A)` ([`fan_centre_interval`], never empty); `m_A = 0` on the start's block.
///
/// **Consistent.** The interpolant is continuous and piecewise linear, with slope at most
/// `kappa(A)` along a move direction on block `A`. The segment between the centres of a
/// move `u -> v` crosses only blocks within one cell of `v`, whose density is at most `v`'s
/// least weight per cell of length (`a_k(t_v) >= m`, the coefficients are non-decreasing in
/// the belief, `d_k >= res`), so the bound rises by at most `w(u, v)`; it is 0 at the start.
///
/// **Why a fan, and `B = 4`.** The lattice distance grows like the octile norm, with ridges
/// along the diagonals; a bilinear interpolant has slope `sqrt 2 kappa` along them, too
/// steep, and a lattice flattened to fit would price axis-parallel travel at `1 / sqrt 2` of
/// its cost, while the fan's triangles hold a ridge along either diagonal exactly. `B = 2`
/// has four times the corners for a modest tightening; `B = 8` bounds much less tightly.
#[derive(Debug, Clone)]
pub(crate) struct TerrainBlocks {
    blocks_x: usize,
    blocks_y: usize,
    /// Per plan, per block: the least mean and variance over the passable cells within one
    /// cell of it (`INFINITY` if there are none).
    least: Vec<BeliefCell>,
    /// Per plan, per block: a lower bound of the step coefficient over those cells.
    least_a: Vec<f64>,
    /// Per plan scratch: one cell row's least `[mean, var]` per block.
    own: Vec<[f32; 2]>,
    /// Per probe: each block's density `kappa`, padded with a border of infinite density
    /// (see [`Lattice`]).
    density: Vec<f64>,
    /// The lattice search's heap ([`LatticeEntry`]). Capacity for every push it can make:
    /// each corner is expanded once (an entry is live only while its distance is the
    /// corner's), so at most eight pushes per corner, plus the four sources.
    heap: std::collections::BinaryHeap<LatticeEntry>,
    /// The lattice search's buckets ([`LatticeBuckets`]), used instead of the heap when the
    /// densities allow (on the bench's map, for one).
    buckets: LatticeBuckets,
    /// Lattice searches that fell back to the heap since construction (tests check which
    /// search ran).
    pub(crate) heap_searches: u64,
    /// Per plan: the block of the start cell.
    start_block: (usize, usize),
}

impl TerrainBlocks {
    /// Blocks per row and per column of `grid`.
    fn blocks(grid: &Grid) -> (usize, usize) {
        (grid.width.div_ceil(BLOCK) as usize, grid.height.div_ceil(BLOCK) as usize)
    }

    pub(crate) fn new(grid: &Grid) -> Self {
        let (bx, by) = Self::blocks(grid);
        let n = bx * by;
        let inf = BeliefCell { mean: f32::INFINITY, var: f32::INFINITY, corr_sd: 0.0 };
        Self {
            blocks_x: bx,
            blocks_y: by,
            least: vec![inf; n],
            least_a: vec![0.0; n],
            own: vec![[f32::INFINITY; 2]; bx],
            density: vec![f64::INFINITY; (bx + 2) * (by + 2)],
            heap: std::collections::BinaryHeap::with_capacity(8 * (bx + 1) * (by + 1) + 4),
            buckets: LatticeBuckets::new((bx + 1) * (by + 1)),
            heap_searches: 0,
            start_block: (0, 0),
        }
    }

    /// Per plan, first: forgets the last plan's least values (then [`scan_row`](Self::scan_row)
    /// for every row, then [`finish_plan`](Self::finish_plan)). The rows are fed by the
    /// planner's validation pass, so the belief is read from memory once per plan, not twice
    /// (a separate pass would cost about as much as the validation itself).
    pub(crate) fn begin_plan(&mut self) {
        self.least.fill(BeliefCell { mean: f32::INFINITY, var: f32::INFINITY, corr_sd: 0.0 });
    }

    /// Per plan: cell row `y` of the belief and the passability mask (`width` entries each),
    /// in one pass for both jobs: the validation's least values and finiteness test over
    /// the row's passable cells go into `scan`, and each block's least values over its
    /// passable cells and the one cell beside it on each side go into the blocks' table.
    /// The values may still be invalid (the caller drops the plan, and with it these
    /// tables, if one is).
    ///
    /// Four cells at a time in two `f32x4` vectors (the `wide` crate: SSE2 on x86-64,
    /// plain arrays elsewhere): blends with the mask, lane-wise minima, and the block's
    /// side cells carried from one group to the next. This executes far fewer instructions
    /// than scalar passes (a validation fold, then a per-block scan); on a fast core the pass
    /// is bound by reading the belief and mask, but a slower flight core sees the
    /// instructions.
    pub(crate) fn scan_row(&mut self, y: usize, row: &[BeliefCell], mask: &[u8], scan: &mut BeliefScan) {
        let (bx, by) = (self.blocks_x, self.blocks_y);
        let b = BLOCK as usize;
        let inf2 = [f32::INFINITY; 2];
        let inf = f32x4::splat(f32::INFINITY);
        let row_ext = &mut self.own;
        let (cells4, mask4) = (row.chunks_exact(4), mask.chunks_exact(4));
        let (tail_cells, tail_mask) = (cells4.remainder(), mask4.remainder());
        let full = row.len() / 4;
        // Carried: the least values of the last group, its last cell and the one before's.
        let (mut prev_min, mut prev_last, mut prev2_last) = (inf2, inf2, inf2);
        for (i, (c, p)) in cells4.zip(mask4).enumerate() {
            let a = f32x4::new([c[0].mean, c[0].var, c[1].mean, c[1].var]);
            let d = f32x4::new([c[2].mean, c[2].var, c[3].mean, c[3].var]);
            let (p0, p1, p2, p3) = (p[0] as i32, p[1] as i32, p[2] as i32, p[3] as i32);
            // All ones in the lanes of impassable cells.
            let off_a: f32x4 = cast(i32x4::new([p0, p0, p1, p1]).simd_eq(i32x4::ZERO));
            let off_d: f32x4 = cast(i32x4::new([p2, p2, p3, p3]).simd_eq(i32x4::ZERO));
            let off_s: f32x4 = cast(i32x4::new([p0, p1, p2, p3]).simd_eq(i32x4::ZERO));
            let s = f32x4::new([c[0].corr_sd, c[1].corr_sd, c[2].corr_sd, c[3].corr_sd]);
            scan.fold(off_a.bitselect(scan.fill, a));
            scan.fold(off_d.bitselect(scan.fill, d));
            scan.fold_s(off_s.bitselect(scan.fill_s, s));
            let (a, d) = (off_a.bitselect(inf, a).to_array(), off_d.bitselect(inf, d).to_array());
            let m = [lo2(a[0], d[0]), lo2(a[1], d[1]), lo2(a[2], d[2]), lo2(a[3], d[3])];
            if i > 0 {
                row_ext[i - 1] = lo_pair(lo_pair(prev_min, prev2_last), [a[0], a[1]]);
            }
            prev2_last = prev_last;
            prev_last = [d[2], d[3]];
            prev_min = lo_pair([m[0], m[1]], [m[2], m[3]]);
        }
        // A partial last block (width not a multiple of 4), cell by cell.
        let mut tail_min = inf2;
        let mut tail_first = inf2;
        for (j, (c, &p)) in tail_cells.iter().zip(tail_mask).enumerate() {
            scan.fold(if p != 0 { f32x4::new([c.mean, c.var, c.mean, c.var]) } else { scan.fill });
            scan.fold_s(if p != 0 { f32x4::splat(c.corr_sd) } else { scan.fill_s });
            let v = if p != 0 { [c.mean, c.var] } else { inf2 };
            tail_min = lo_pair(tail_min, v);
            if j == 0 {
                tail_first = v;
            }
        }
        if full > 0 {
            row_ext[full - 1] = lo_pair(lo_pair(prev_min, prev2_last), tail_first);
        }
        if !tail_cells.is_empty() {
            row_ext[full] = lo_pair(tail_min, prev_last);
        }
        // The row belongs to its block row, and to the one above or below if it borders it.
        let own = y / b;
        let others = [
            Some(own),
            (y.is_multiple_of(b) && own > 0).then(|| own - 1),
            (y % b == b - 1 && own + 1 < by).then_some(own + 1),
        ];
        for r in others.into_iter().flatten() {
            for (l, e) in self.least[r * bx..(r + 1) * bx].iter_mut().zip(row_ext.iter()) {
                *l = BeliefCell { mean: lo2(l.mean, e[0]), var: lo2(l.var, e[1]), corr_sd: 0.0 };
            }
        }
    }

    /// Per plan, last: the blocks' step coefficients, for a plan whose ring tables `rings`
    /// are prepared ([`StartBound::prepare_plan`]), after every row was added.
    pub(crate) fn finish_plan(&mut self, grid: &Grid, rings: &StartBound) {
        let (bx, by) = (self.blocks_x, self.blocks_y);
        // The least step coefficient over the cells within one cell of the block, from the
        // start's offset to that rectangle.
        self.start_block = ((rings.start.0 / BLOCK) as usize, (rings.start.1 / BLOCK) as usize);
        let (sx, sy) = (rings.start.0 as i64, rings.start.1 as i64);
        let (w, h) = (grid.width as i64, grid.height as i64);
        let b = BLOCK as i64;
        for y in 0..by {
            let (y0, y1) = ((y as i64 * b - 1).max(0), ((y as i64 + 1) * b).min(h - 1));
            let dy = (y0 - sy).max(sy - y1).max(0) as f64;
            for x in 0..bx {
                let (x0, x1) = ((x as i64 * b - 1).max(0), ((x as i64 + 1) * b).min(w - 1));
                let dx = (x0 - sx).max(sx - x1).max(0) as f64;
                // Every point of the rectangle is at least `r` from the start, and level `j`
                // of the ring table holds the least coefficient beyond radius `INRADIUS j`.
                let r = (dx * dx + dy * dy).sqrt();
                let mut least = rings.least_a_at(r / INRADIUS);
                if !rings.centred {
                    // Both are lower bounds of every coefficient at a cell centre of the
                    // rectangle, so their max is too.
                    let res = rings.res;
                    let (tx0, tx1) = ((x0 - sx) as f64 * res, (x1 - sx) as f64 * res);
                    let (ty0, ty1) = ((y0 - sy) as f64 * res, (y1 - sy) as f64 * res);
                    let boxed = rings
                        .quadratics
                        .iter()
                        .map(|q| box_min(q, tx0, tx1, ty0, ty1))
                        .fold(f64::INFINITY, f64::min);
                    least = least.max(boxed);
                }
                self.least_a[y * bx + x] = least;
            }
        }
    }

    /// Per plan, all at once (tests): [`begin_plan`](Self::begin_plan), every row,
    /// [`finish_plan`](Self::finish_plan).
    #[cfg(test)]
    pub(crate) fn prepare_plan(
        &mut self,
        grid: &Grid,
        cells: &[BeliefCell],
        passable: &[u8],
        rings: &StartBound,
    ) {
        self.begin_plan();
        let w = grid.width as usize;
        let mut scan = BeliefScan::new(cells[0]);
        for (y, (row, mask)) in cells.chunks_exact(w).zip(passable.chunks_exact(w)).enumerate() {
            self.scan_row(y, row, mask, &mut scan);
        }
        self.finish_plan(grid, rings);
    }

    /// Per probe: the blocks' densities, the lattice search and the blocks' centre values;
    /// writes the corner potentials (scaled by `SCALE`) into `potential`, on the padded
    /// layout (`blocks_x + 2` wide, see [`Lattice`]), and the centre values into `centre`.
    fn solve_lattice(
        &mut self,
        res: f64,
        coefficients: impl Fn(BeliefCell) -> (f64, f64),
        potential: &mut [f64],
        centre: &mut [f64],
    ) {
        let bx = self.blocks_x;
        let wp = bx + 2;
        // The densities (inside the padded array's border), and the least and largest
        // finite ones (they decide the search).
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        let rows = self.least.chunks_exact(bx).zip(self.least_a.chunks_exact(bx));
        for ((least, least_a), padded) in rows.zip(self.density.chunks_exact_mut(wp).skip(1)) {
            for ((d, &l), &a) in padded[1..=bx].iter_mut().zip(least).zip(least_a) {
                *d = if l.mean.is_finite() {
                    let (alpha, beta) = coefficients(l);
                    let k = res * a * (alpha + res * a * beta);
                    lo = lo.min(k);
                    hi = hi.max(k);
                    k
                } else {
                    f64::INFINITY
                };
            }
        }
        let (side, diagonal) = (BLOCK as f64, std::f64::consts::SQRT_2 * BLOCK as f64);
        // The search writes its distances into the bound's corner table itself.
        potential.fill(f64::INFINITY);
        let (sx, sy) = self.start_block;
        let sources = [sy * wp + sx, sy * wp + sx + 1, (sy + 1) * wp + sx, (sy + 1) * wp + sx + 1];
        let lattice = Lattice { density: &self.density, width: wp, side, diagonal };
        // Buckets of half the least edge weight (see `LatticeBuckets`) when the ring spans
        // the largest edge weight; else (a zero or a very wide range of densities) the heap.
        let width = 0.5 * side * lo;
        if width > 0.0 && width.is_finite() && diagonal * hi / width + 3.0 < LATTICE_RING as f64 {
            self.buckets.run(&lattice, width, sources, potential);
        } else {
            lattice_dijkstra_heap(&mut self.heap, &lattice, sources, potential);
            self.heap_searches += 1;
        }
        // Scaled by `SCALE` (an unreached corner stays infinite until the end; `abs` undoes
        // the buckets' negation of settled ones).
        for d in potential.iter_mut() {
            *d = SCALE * d.abs();
        }
        // Each block's centre: the largest value in the four intervals that keep its fan
        // triangles within its density (never empty, see `fan_centre_interval`), from the
        // potentials and densities both scaled by `SCALE`, so the slack that absorbs
        // rounding stays. A block whose density is infinite has no passable cell (never
        // evaluated); one whose corners the search did not reach (all or none of a finite
        // block's corners are reached, through its own sides and diagonals) holds no cell
        // the start can reach: both get 0, like their corners. So does the start's block
        // (its corners are the sources), so the bound is 0 on it, and at the start.
        let start = sy * bx + sx;
        for (i, c) in centre.iter_mut().enumerate() {
            let (x, y) = (i % bx, i / bx);
            let p = y * wp + x;
            let corners = [potential[p], potential[p + 1], potential[p + wp], potential[p + wp + 1]];
            let k = SCALE * self.density[(y + 1) * wp + x + 1];
            *c = if k < f64::INFINITY && corners[0] < f64::INFINITY && i != start {
                fan_centre_interval(corners, side * k).1
            } else {
                0.0
            };
        }
        for p in potential.iter_mut() {
            if *p == f64::INFINITY {
                *p = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod fan_tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::{BLOCK, FAN, fan_centre_interval};

    const S2: f64 = std::f64::consts::SQRT_2;

    /// Whether the fan of corners `p` and centre `m` keeps every triangle's gradient in the
    /// octagon of density `kappa` (side length 1 here), up to `tol`.
    fn fan_within(p: [f64; 4], m: f64, kappa: f64, tol: f64) -> bool {
        // Per side (p, q): slope along it q - p, across it 2 m - p - q (side length 1).
        [(p[0], p[1]), (p[2], p[3]), (p[0], p[2]), (p[1], p[3])].iter().all(|&(a, b)| {
            let (along, across) = ((b - a).abs(), (2.0 * m - a - b).abs());
            along <= kappa + tol && across <= kappa + tol && along + across <= S2 * kappa + tol
        })
    }

    /// The lemma in `fan_centre_interval`'s docs: for corners whose sides differ by at most
    /// `kappa` and diagonals by at most `sqrt 2 kappa`, the centre interval is not empty,
    /// and its top keeps all four triangles within the density. Checked on random corners,
    /// on corners pushed to the constraints' ends, and on every combination of the values
    /// where the proof's cases meet.
    #[test]
    fn fan_centre_interval_is_never_empty() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x6a09_e667_f3bc_c908);
        let mut checked = 0usize;
        let mut check = |p: [f64; 4], kappa: f64| {
            let ok = |a: f64, b: f64, lim: f64| (a - b).abs() <= lim;
            let valid = ok(p[0], p[1], kappa)
                && ok(p[2], p[3], kappa)
                && ok(p[0], p[2], kappa)
                && ok(p[1], p[3], kappa)
                && ok(p[0], p[3], S2 * kappa)
                && ok(p[1], p[2], S2 * kappa);
            if !valid {
                return;
            }
            checked += 1;
            let (lo, hi) = fan_centre_interval(p, kappa);
            let tol = 1e-12 * kappa.max(p.iter().fold(0.0f64, |m, v| m.max(v.abs())));
            assert!(lo <= hi + tol, "empty centre interval [{lo}, {hi}] for corners {p:?}, kappa {kappa}");
            assert!(fan_within(p, hi, kappa, tol), "centre {hi} leaves the density for corners {p:?}");
        };
        for _ in 0..200_000 {
            let kappa = 10f64.powf(rng.random_range(-3.0..3.0));
            let pick = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| match rng.random_range(0..4) {
                0 => lo,
                1 => hi,
                _ => rng.random_range(lo..=hi),
            };
            let base = rng.random_range(0.0..100.0) * kappa;
            let p10 = base + pick(&mut rng, -kappa, kappa);
            let p01 = base + pick(&mut rng, -kappa, kappa);
            let (lo, hi) = (
                (p10.max(p01) - kappa).max(base - S2 * kappa),
                (p10.min(p01) + kappa).min(base + S2 * kappa),
            );
            if lo > hi {
                continue;
            }
            let p11 = pick(&mut rng, lo, hi);
            check([base, p10, p01, p11], kappa);
        }
        let t = S2 - 1.0;
        let values = [0.0, t, -t, 1.0, -1.0, S2, -S2, 1.0 - t, t - 1.0, S2 - t, t - S2, 0.5, -0.5];
        for &b in &values {
            for &c in &values {
                for &d in &values {
                    check([0.0, b, c, d], 1.0);
                }
            }
        }
        assert!(checked > 50_000, "only {checked} valid corner sets");
    }

    /// The fan weights interpolate: they sum to 1, and reproduce a plane exactly (the fan
    /// of a linear function's corners and centre is that function).
    #[test]
    fn fan_weights_reproduce_planes() {
        let b = BLOCK as f64;
        for (i, w) in FAN.iter().enumerate() {
            let (fx, fy) = (((i as u32 % BLOCK) as f64 + 0.5) / b, ((i as u32 / BLOCK) as f64 + 0.5) / b);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15, "cell {i}: weights {w:?}");
            let plane = |x: f64, y: f64| 3.0 + 2.0 * x - 5.0 * y;
            let v = w[0] * plane(0.0, 0.0)
                + w[1] * plane(1.0, 0.0)
                + w[2] * plane(0.0, 1.0)
                + w[3] * plane(1.0, 1.0)
                + w[4] * plane(0.5, 0.5);
            assert!((v - plane(fx, fy)).abs() < 1e-12, "cell {i}: {v} against {}", plane(fx, fy));
            assert!(w.iter().all(|&x| x >= 0.0), "cell {i}: a negative weight {w:?}");
        }
    }
}

#[cfg(test)]
mod scan_tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use wtm_belief::{BeliefCell, Grid};

    use super::{BLOCK, BeliefScan, TerrainBlocks};

    /// The one-pass row scan gives, for every block, the least mean and variance over the
    /// passable cells within one cell of it, and over the whole grid the least passable
    /// values and the finiteness verdict, as a direct scan does: on widths with and without
    /// a partial last block, narrower than one block too, with impassable cells holding
    /// garbage (NaN, negative) that must be ignored.
    #[test]
    fn row_scan_matches_a_direct_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x1f83_d9ab_fb41_bd6b);
        for (w, h) in [(37u32, 23u32), (64, 9), (3, 11), (1, 5), (41, 1), (8, 8)] {
            let grid = Grid::new(w, h, 0.5).expect("grid");
            let n = grid.cells();
            let mut passable: Vec<u8> = (0..n).map(|_| rng.random_range(0..5u8).min(1)).collect();
            passable[0] = 1;
            let cells: Vec<BeliefCell> = (0..n)
                .map(|i| {
                    if passable[i] == 0 && rng.random_range(0..3) == 0 {
                        BeliefCell { mean: f32::NAN, var: -1.0, corr_sd: f32::NEG_INFINITY }
                    } else {
                        let var: f32 = rng.random_range(0.0..2.0);
                        BeliefCell {
                            mean: rng.random_range(0.0..3.0),
                            var,
                            corr_sd: var.sqrt() * rng.random_range(0.0..1.0f32),
                        }
                    }
                })
                .collect();
            let mut blocks = TerrainBlocks::new(&grid);
            blocks.begin_plan();
            let mut scan = BeliefScan::new(cells[0]);
            for (y, (row, mask)) in
                cells.chunks_exact(w as usize).zip(passable.chunks_exact(w as usize)).enumerate()
            {
                blocks.scan_row(y, row, mask, &mut scan);
            }
            let on = |i: usize| passable[i] != 0;
            let lm = (0..n).filter(|&i| on(i)).map(|i| cells[i].mean).fold(f32::INFINITY, f32::min);
            let lv = (0..n).filter(|&i| on(i)).map(|i| cells[i].var).fold(f32::INFINITY, f32::min);
            let ls = (0..n).filter(|&i| on(i)).map(|i| cells[i].corr_sd).fold(f32::INFINITY, f32::min);
            assert_eq!(scan.result(), (lm, lv, ls, false), "{w} x {h}: the validation's least values");
            let b = BLOCK as i64;
            for by in 0..blocks.blocks_y {
                for bx in 0..blocks.blocks_x {
                    let (mut m, mut v) = (f32::INFINITY, f32::INFINITY);
                    for y in (by as i64 * b - 1).max(0)..((by as i64 + 1) * b + 1).min(h as i64) {
                        for x in (bx as i64 * b - 1).max(0)..((bx as i64 + 1) * b + 1).min(w as i64) {
                            let i = (y * w as i64 + x) as usize;
                            if on(i) {
                                m = m.min(cells[i].mean);
                                v = v.min(cells[i].var);
                            }
                        }
                    }
                    let got = blocks.least[by * blocks.blocks_x + bx];
                    assert_eq!((got.mean, got.var), (m, v), "{w} x {h}: block ({bx}, {by})");
                }
            }
            // A passable non-finite value is flagged, in the variance and in corr_sd.
            let i = (0..n).rev().find(|&i| on(i)).expect("a passable cell");
            for field in 0..2 {
                let mut bad = cells.clone();
                if field == 0 {
                    bad[i].var = f32::INFINITY;
                } else {
                    bad[i].corr_sd = f32::NAN;
                }
                let mut scan = BeliefScan::new(bad[0]);
                blocks.begin_plan();
                for (y, (row, mask)) in
                    bad.chunks_exact(w as usize).zip(passable.chunks_exact(w as usize)).enumerate()
                {
                    blocks.scan_row(y, row, mask, &mut scan);
                }
                assert!(scan.result().3, "{w} x {h}: a non-finite field {field} at cell {i} went unseen");
            }
        }
    }
}

#[cfg(test)]
mod lattice_search_tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::{BLOCK, LATTICE_RING, Lattice, LatticeBuckets, lattice_dijkstra_heap};

    /// The bucket search finds the heap's distances bit for bit, on random densities with
    /// blocks of infinite density (walls that cut some corners off), over ranges of
    /// densities up to the ring's limit, and never grows its node buffer.
    #[test]
    fn lattice_buckets_match_the_heap() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x1a77_1ce5);
        let side = BLOCK as f64;
        let diagonal = std::f64::consts::SQRT_2 * side;
        let mut unreached = 0usize;
        for (bx, by, spread) in [(1usize, 1usize, 1.0f64), (7, 5, 3.0), (40, 33, 50.0), (64, 64, 700.0)] {
            for _ in 0..4 {
                let density: Vec<f64> = (0..bx * by)
                    .map(|_| {
                        if rng.random::<f64>() < 0.2 {
                            f64::INFINITY
                        } else {
                            0.01 * (1.0 + rng.random::<f64>() * (spread - 1.0))
                        }
                    })
                    .collect();
                let finite = density.iter().copied().filter(|d| d.is_finite());
                let lo = finite.clone().fold(f64::INFINITY, f64::min);
                let hi = finite.fold(0.0, f64::max);
                // The padded layout of `Lattice`: a border of infinite density.
                let wp = bx + 2;
                let mut padded = vec![f64::INFINITY; wp * (by + 2)];
                for (y, row) in density.chunks_exact(bx).enumerate() {
                    padded[(y + 1) * wp + 1..(y + 1) * wp + 1 + bx].copy_from_slice(row);
                }
                let (sx, sy) = (rng.random_range(0..bx), rng.random_range(0..by));
                let sources = [sy * wp + sx, sy * wp + sx + 1, (sy + 1) * wp + sx, (sy + 1) * wp + sx + 1];
                let lattice = Lattice { density: &padded, width: wp, side, diagonal };
                let corners = padded.len();
                let mut heap = std::collections::BinaryHeap::with_capacity(8 * corners + 4);
                let mut want = vec![f64::INFINITY; corners];
                lattice_dijkstra_heap(&mut heap, &lattice, sources, &mut want);
                let delta = 0.5 * side * lo;
                if !delta.is_finite() {
                    continue;
                }
                assert!(diagonal * hi / delta + 3.0 < LATTICE_RING as f64, "the case fits the ring");
                let mut buckets = LatticeBuckets::new(corners);
                let capacity = buckets.nodes.capacity();
                let mut got = vec![f64::INFINITY; corners];
                buckets.run(&lattice, delta, sources, &mut got);
                for (p, (a, b)) in want.iter().zip(&got).enumerate() {
                    // The buckets leave the reached corners negated.
                    let b = b.abs();
                    assert_eq!(a.to_bits(), b.to_bits(), "corner {p} of {bx} x {by}: heap {a}, buckets {b}");
                    // Only the real corners (x <= bx, y <= by) are ever reached.
                    if (p % wp > bx || p / wp > by) && a.is_finite() {
                        panic!("padding corner {p} of {bx} x {by} reached");
                    }
                }
                assert_eq!(buckets.nodes.capacity(), capacity, "the node buffer grew");
                unreached += want.iter().filter(|d| d.is_infinite()).count();
            }
        }
        assert!(unreached > 0, "some case should wall corners off");
    }
}
