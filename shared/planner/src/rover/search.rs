//! One probe of the rover planner: an exact A* search on the 8-connected grid for the
//! additive weight `w(k, v) = c (alpha_v + beta_v c)`, `c = d_v a_v` of the cell `v` entered
//! by move `k`, either **backward** (from the goal towards the start, guided by a bound
//! centred on the start: rings, and for the surrogate probe a terrain lattice, see
//! `bound::StartBound`) or **forward** (from the start, guided by exact distances to the
//! goal from earlier backward probes).
//!
//! Why backward: the step coefficient `a` grows with the distance from the start (about
//! `|t|^2`), so the cheap part of every path is near the start. A* settles the cells whose
//! detour is below the heuristic's error at them; a bound towards the *start* errs only by
//! a fraction of the cheap part, while a bound towards the goal errs by a fraction of the
//! expensive part and lets the search flood the cheap region around the start (a forward
//! search settles most of the map, a backward one a small part of it).
//!
//! **Queue:** an exact circular bucket queue with intrusive lists through the per-cell
//! records (see [`BucketQueue`]): push and decrease-key are O(1), capacity is exactly the
//! grid, and it pops the least key, equal keys in list order (deterministic). A consistent bound
//! makes the popped keys non-decreasing; a key that f64 rounding puts an ulp below the
//! last popped key is taken at once, which changes only the order of keys equal up to
//! rounding.
//!
//! **Per-cell state:** one 32-byte [`CellRecord`] per cell, aligned to its half cache line,
//! holds everything a probe reads or writes about the cell: its weight, queue key and list
//! links, its legal moves (rebuilt only when the passability map changes), those still open
//! in this probe, and the move recorded with its weight. A probe is memory-bound (the open
//! frontier's rows outgrow L1), so what counts is how many cache lines a settled cell
//! touches: with the weight, the queue record and the move table in three arrays, settling
//! a cell and relaxing its neighbours would touch three lines per cell; with one record, it
//! touches one.
//!
//! **Per-cell work:** the bound at a cell is evaluated once, when the cell is first
//! reached (a decrease-key moves the key by the weight's change); the surrogate
//! coefficient is computed when a cell is settled, together with the weights of all eight
//! moves into it ([`StepTable`]); a settled cell tests only its neighbours not yet settled
//! (its open moves, see [`Frontier::touch`]), each with one load of its weight, guarded by
//! the probe stamp, and one compare.
//!
//! Everything here works in preallocated arrays sized to the grid when the planner is
//! built. A probe starts by bumping a stamp, not by resetting the grid: a record whose
//! stamp is not the probe's reads as unreached.

use wtm_belief::{BeliefCell, Grid};

use super::bound::StartBound;
use crate::cost::{CostModel, MOVES};

/// The additive weight of one probe. `c` is the step coefficient `d_i a_i` (>= 0) and every
/// belief on a passable cell was checked finite with mean, var and corr_sd >= 0, so every
/// weight is finite and >= 0, which Dijkstra needs.
///
/// The variance part is the planning variance of the cell entered by move `k`,
/// `var + s^2 (kappa(d_k) - 1)` ([`CostModel::plan_var`]): it depends on whether the move is
/// diagonal, so a cell has one `beta` per kind of move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Weighting {
    /// The paper's surrogate: `c (mu + z_p sqrt(var))`.
    Surrogate {
        /// `z_p >= 0`.
        z: f64,
    },
    /// `c mu + lambda c^2 var_plan`: the supporting line of slope `lambda` of the
    /// `(M, V_plan)` hull.
    Lambda(f64),
    /// `c^2 var_plan`: the variance alone (the `lambda = infinity` end of the hull).
    VarianceOnly,
}

impl Weighting {
    /// `(alpha, [beta_orthogonal, beta_diagonal])` of a cell: the weight of entering it by
    /// move `k` is `c (alpha + beta[k % 2] c)`. `extra` is `kappa - 1` for the two kinds of
    /// move ([`crate::cost::Correlation::kappa_extras`]). The surrogate's `mu + z_p
    /// sqrt(var)` is computed here, once per settled cell, rather than tabulated for the
    /// whole grid per plan (a probe settles a fraction of it).
    #[inline(always)]
    pub(crate) fn coefficients(self, cell: BeliefCell, extra: [f64; 2]) -> (f64, [f64; 2]) {
        let (mu, var) = (cell.mean as f64, cell.var as f64);
        let s2 = cell.corr_sd as f64 * cell.corr_sd as f64;
        let plan = [var + s2 * extra[0], var + s2 * extra[1]];
        match self {
            Weighting::Surrogate { z } => (mu + z * var.sqrt(), [0.0; 2]),
            Weighting::Lambda(lambda) => (mu, [lambda * plan[0], lambda * plan[1]]),
            Weighting::VarianceOnly => (0.0, plan),
        }
    }

    /// `(alpha, beta)` of a cell, lower bounds of [`coefficients`](Self::coefficients) for
    /// every move: the terrain lattice's density (`kappa - 1 >= 0`, so leaving the
    /// correlated excess out only lowers `beta`).
    #[inline(always)]
    pub(crate) fn lower_cell_coefficients(self, cell: BeliefCell) -> (f64, f64) {
        let (alpha, beta) = self.coefficients(cell, [0.0; 2]);
        (alpha, beta[0])
    }

    /// `(A, B)` such that every weight is at least `A c + B c^2`, from the least belief
    /// values over the passable cells (`var_plan >= var`).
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
    pub start: u32,
    pub goal: u32,
}

/// `next` of the last node of a list.
const NIL: u32 = u32::MAX;
/// `prev` flag: the node is the first of its list; the low bits name the list (a ring slot,
/// or [`OVERFLOW_LIST`] for the overflow list).
const HEAD: u32 = 1 << 31;
/// `prev` flag of the overflow list's first node (with [`HEAD`]).
const OVERFLOW_LIST: u32 = 1 << 30;
/// `prev`'s cell-index bits.
const LINK: u32 = OVERFLOW_LIST - 1;
/// The most cells a search can hold: the queue links keep two flag bits above the index.
pub(crate) const MAX_SEARCH_CELLS: usize = LINK as usize + 1;
/// [`CellRecord::moves`]: the legal moves (per map) in the low byte ...
const LEGAL: u16 = 0xff;
/// ... and the recorded move (per probe) above them.
const MOVE_SHIFT: u16 = 8;
/// Buckets per cell of the surrogate probe's queue: its width is `span / (4 cells)`. Fewer
/// cells per scanned bucket outweigh the more frequent bucket moves of decrease-keys
/// against 2 per cell; much narrower buckets overrun the ring.
const SURROGATE_BUCKETS_PER_CELL: f64 = 4.0;
/// Buckets per cell of the hull's probes (end probes and forward probes): 2. The
/// surrogate probe's 4 cost the hull search more than they save (`wheretomap bench
/// flight` counts the hull search).
const HULL_BUCKETS_PER_CELL: f64 = 2.0;

/// The search state of one cell, 32 bytes, two to a cache line (see the module docs).
///
/// Three things are derived rather than stored:
/// - **the bound `h`**, which a decrease-key needs for the new key `g' + h`: it is
///   `key + (g' - g)`. That differs from `g' + h` by a few ulps of the key, far inside the
///   bounds' own slack (every bound is scaled down by at least `1e-9`, so along any path
///   the keys grow by at least `1e-9` of each step's weight, about 1e-12 here, against
///   rounding of about 1e-15), so the pop order, and the search's exactness, are unchanged;
/// - **the bucket slot**, which unlinking a list's first node needs: that node's `prev`
///   holds [`HEAD`] and the slot (or [`OVERFLOW_LIST`]);
/// - **whether the probe reached the cell**: `stamp` is the probe's stamp from the first
///   time a settled neighbour touched the cell on, so no per-probe reset of the grid is
///   needed.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(32))]
struct CellRecord {
    /// Queue key `g + h`, valid while the cell is open.
    key: f64,
    /// The least weight from the probe's source found so far, **negated** once the cell is
    /// settled; valid if `stamp` is the probe's ([`UNREACHED`] otherwise). Weights are
    /// `>= 0`, so a settled cell fails every `candidate < weight` test by sign alone.
    weight: f64,
    /// The stamp of the last probe that touched the cell.
    stamp: u32,
    /// Low byte ([`LEGAL`]): bit `n` set if the move to neighbour `cell + MOVES[n]` is
    /// legal (see [`Search::prepare_moves`]), so the hot loops test one byte instead of up
    /// to eight passability reads with edge checks. Above it ([`MOVE_SHIFT`]): the move
    /// recorded with the cell's weight by the last probe that lowered it: for a forward
    /// probe the move that entered the cell, for a backward one the move that leaves it
    /// towards the goal (read back by [`Search::cell_move`]).
    moves: u16,
    /// The legal moves towards neighbours the probe has not settled, valid if `stamp` is
    /// the probe's (see [`Frontier::touch`]): settling the cell tests only these.
    open: u8,
    /// The next node of the list, or [`NIL`].
    next: u32,
    /// The previous node, or [`HEAD`] and the list's name (its ring slot, or
    /// [`OVERFLOW_LIST`]) for its first node.
    prev: u32,
}

const _: () = assert!(std::mem::size_of::<CellRecord>() == 32);

impl Default for CellRecord {
    fn default() -> Self {
        Self { key: 0.0, weight: UNREACHED, stamp: 0, moves: 0, open: 0, next: NIL, prev: HEAD }
    }
}

/// Weight of a cell not reached by the current probe.
const UNREACHED: f64 = f64::INFINITY;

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
    pub sums_mean: &'a StartBound,
    pub sums_var: &'a StartBound,
    pub start_mean: f64,
    pub start_var: f64,
}

const HULL_SCALE: f64 = 1.0 - 1e-9;

/// The [`HullBound`] at cell `(x, y)` with table entry `t`.
#[inline(always)]
fn hull_h(t: ToGoal, plan_stamp: u32, hb: &HullBound<'_>, lambda: f64, x: u32, y: u32) -> f64 {
    let hm =
        if t.stamp_mean == plan_stamp { t.mean } else { (hb.start_mean - hb.sums_mean.eval(x, y)).max(0.0) };
    let hv = if t.stamp_var == plan_stamp { t.var } else { (hb.start_var - hb.sums_var.eval(x, y)).max(0.0) };
    HULL_SCALE * (hm + lambda * hv)
}

/// The eight step coefficients' quadratics in structure-of-arrays form, so the weights of
/// all eight moves into a cell are computed together (the loop vectorises). Each lane is
/// the same expression as [`CostModel::step_coefficient`], so the values are identical.
///
/// **Symmetric models.** When the quadratic of every orthogonal heading equals that of
/// heading 0 and every diagonal one that of heading 1 (bit for bit; an isotropic
/// `Sigma`, as in the paper, gives that), the eight weights take two evaluations instead
/// of eight: the same expression on the same values, so the weights are identical.
#[derive(Debug, Clone, Copy)]
struct StepTable {
    d: [f64; 8],
    c: [[f64; 8]; 6],
    symmetric: bool,
}

impl StepTable {
    fn new(model: &CostModel, res: f64) -> Self {
        let d = std::array::from_fn(|k| {
            if crate::cost::is_diagonal(k) { res * std::f64::consts::SQRT_2 } else { res }
        });
        let c: [[f64; 8]; 6] = std::array::from_fn(|j| std::array::from_fn(|k| model.quadratic(k).c[j]));
        let symmetric = c.iter().all(|row| (2..8).all(|k| row[k].to_bits() == row[k % 2].to_bits()));
        Self { d, c, symmetric }
    }

    /// `c_k = d_k a_k(tx, ty)` of move `k`.
    #[inline(always)]
    fn coefficient(&self, k: usize, tx: f64, ty: f64) -> f64 {
        let c = &self.c;
        let a = c[0][k] + tx * (c[1][k] + c[3][k] * tx + c[4][k] * ty) + ty * (c[2][k] + c[5][k] * ty);
        self.d[k] * a
    }

    /// `c_k (alpha + beta[k % 2] c_k)` with `c_k = d_k a_k(tx, ty)`, for every move `k`.
    #[inline(always)]
    fn weights(&self, tx: f64, ty: f64, alpha: f64, beta: [f64; 2]) -> [f64; 8] {
        let weight = |k: usize| {
            let ck = self.coefficient(k, tx, ty);
            ck * (alpha + beta[k & 1] * ck)
        };
        if self.symmetric {
            let (orthogonal, diagonal) = (weight(0), weight(1));
            return [orthogonal, diagonal, orthogonal, diagonal, orthogonal, diagonal, orthogonal, diagonal];
        }
        let mut out = [0.0; 8];
        for (k, o) in out.iter_mut().enumerate() {
            *o = weight(k);
        }
        out
    }
}

/// The exact circular bucket queue ("Dial" with real keys) of a probe, over the per-cell
/// [`CellRecord`]s it links through.
///
/// Bucket `a = floor((key - origin) / width)`, `B` buckets in a ring (a bitmap finds the
/// next non-empty one), an overflow list for keys `B` or more buckets ahead, and intrusive
/// doubly-linked lists through the records, so push and decrease-key are O(1) and the
/// capacity is exactly the grid. It is **exact**: a pop scans the first non-empty bucket
/// for its least key (the bucket map is monotone in the key, so that is the global least),
/// taking at once a key not above the last popped one (nothing open can be smaller);
/// equal keys go in list order, so the order is deterministic. The width only sets the
/// speed: it is chosen per probe so a bucket holds about one open cell.
///
/// Kept apart from the record array (its methods borrow the records) so the hot loops hold
/// the records and the queue as disjoint borrows: the compiler then keeps their pointers in
/// registers instead of reloading them after every store.
#[derive(Debug, Clone)]
struct BucketQueue {
    heads: Vec<u32>,
    bits: Vec<u64>,
    /// Absolute index of the current bucket.
    cur: u64,
    origin: f64,
    inv_width: f64,
    overflow: u32,
    overflow_min: u64,
    last_key: f64,
    /// Overflow re-bucketing passes in this probe (tests check the path is exercised).
    drains: u32,
}

impl BucketQueue {
    fn new(cells: usize) -> Self {
        let ring = cells.next_power_of_two().clamp(64, 1 << 16);
        Self {
            heads: vec![NIL; ring],
            bits: vec![0; ring / 64],
            cur: 0,
            origin: 0.0,
            inv_width: 1.0,
            overflow: NIL,
            overflow_min: u64::MAX,
            last_key: 0.0,
            drains: 0,
        }
    }

    /// Empties the queue and sets its origin and width for a probe whose keys start at
    /// `origin` and whose answer is expected near `estimate` (any positive width keeps it
    /// exact; the width only sets the speed).
    ///
    /// The width is `span / (per_cell cells)`, so a bucket holds about one open cell and a
    /// pop scans a list of a few. Keys more than the ring's `B` buckets ahead wait in the
    /// overflow list, which is re-bucketed only when the ring runs dry up to its least
    /// entry: at most once per `B` buckets of progress, each pass as long as that list.
    /// (A ring spanning the largest possible step weight would leave the overflow idle, but
    /// the buckets of the `V`-weighted and high-`lambda` probes would then hold hundreds of
    /// cells each, and their scans would dominate the hull search.)
    fn start(&mut self, cells: usize, origin: f64, estimate: f64, per_cell: f64) {
        self.heads.fill(NIL);
        self.bits.fill(0);
        self.cur = 0;
        self.overflow = NIL;
        self.overflow_min = u64::MAX;
        self.drains = 0;
        let span = if estimate.is_finite() && estimate > origin { estimate - origin } else { 1.0 };
        let mut width = span / (per_cell * cells as f64);
        if width.is_nan() || width <= 0.0 {
            width = 1.0;
        }
        self.origin = origin;
        self.inv_width = (1.0 / width).min(1e300);
        self.last_key = origin;
    }

    #[inline(always)]
    fn abs_bucket(&self, key: f64) -> u64 {
        // Monotone in the key; negative (rounding) and huge values saturate. Clamped into
        // i64's range, so the signed conversion (one instruction on x86-64, where f64 ->
        // u64 is a branchy sequence) is exact.
        let a = ((key - self.origin) * self.inv_width).clamp(0.0, 4.0e18) as i64 as u64;
        a.max(self.cur)
    }

    #[inline(always)]
    fn push(&mut self, records: &mut [CellRecord], v: u32, key: f64) {
        let a = self.abs_bucket(key);
        self.push_at(records, v, key, a);
    }

    /// [`push`](Self::push) with the key's bucket `a = abs_bucket(key)` already computed.
    #[inline(always)]
    fn push_at(&mut self, records: &mut [CellRecord], v: u32, key: f64, a: u64) {
        let ring = self.heads.len() as u64;
        let (first, head) = if a - self.cur < ring {
            let slot = (a & (ring - 1)) as usize;
            self.bits[slot >> 6] |= 1u64 << (slot & 63);
            (HEAD | slot as u32, std::mem::replace(&mut self.heads[slot], v))
        } else {
            self.overflow_min = self.overflow_min.min(a);
            (HEAD | OVERFLOW_LIST, std::mem::replace(&mut self.overflow, v))
        };
        let n = &mut records[v as usize];
        n.key = key;
        n.next = head;
        n.prev = first;
        if head != NIL {
            records[head as usize].prev = v;
        }
    }

    #[inline(always)]
    fn unlink(&mut self, records: &mut [CellRecord], v: u32) {
        let n = records[v as usize];
        self.unlink_node(records, n);
    }

    /// [`unlink`](Self::unlink) with the node's record `n` already read.
    #[inline(always)]
    fn unlink_node(&mut self, records: &mut [CellRecord], n: CellRecord) {
        if n.prev & HEAD == 0 {
            records[(n.prev & LINK) as usize].next = n.next;
        } else if n.prev & OVERFLOW_LIST != 0 {
            self.overflow = n.next;
        } else {
            let slot = (n.prev & LINK) as usize;
            self.heads[slot] = n.next;
            if n.next == NIL {
                self.bits[slot >> 6] &= !(1u64 << (slot & 63));
            }
        }
        if n.next != NIL {
            // The next node takes over `prev` as it is: the flags and the list's name if
            // `v` was the first.
            records[n.next as usize].prev = n.prev;
        }
    }

    /// Lowers an open cell's key: moves it to the new key's bucket.
    ///
    /// Moving the node always (rather than only when the bucket changes) avoids a second
    /// bucket computation per call, and [`push_at`](Self::push_at) reuses the bucket
    /// computed here; with buckets this narrow a same-bucket decrease-key is rare.
    #[inline(always)]
    fn decrease(&mut self, records: &mut [CellRecord], v: u32, key: f64) {
        let n = records[v as usize];
        let a = self.abs_bucket(key);
        self.unlink_node(records, n);
        self.push_at(records, v, key, a);
    }

    /// The absolute index of the first non-empty ring bucket at or after `cur`.
    #[inline(always)]
    fn next_bucket(&self) -> Option<u64> {
        let ring = self.heads.len();
        let mask = ring - 1;
        let slot0 = (self.cur as usize) & mask;
        let words = self.bits.len();
        let w0 = slot0 >> 6;
        let mut wi = w0;
        let mut word = self.bits[wi] & (!0u64 << (slot0 & 63));
        for _ in 0..=words {
            if word != 0 {
                let slot = (wi << 6) | word.trailing_zeros() as usize;
                return Some(self.cur + ((slot + ring - slot0) & mask) as u64);
            }
            wi = (wi + 1) % words;
            word = self.bits[wi];
            if wi == w0 {
                // Back at the first word: only the bits below slot0 remain.
                word &= !(!0u64 << (slot0 & 63));
            }
        }
        None
    }

    /// Moves the overflow list back into the ring, with bucket `from` as the current one.
    fn drain(&mut self, records: &mut [CellRecord], from: u64) {
        self.drains += 1;
        self.cur = from;
        let mut e = std::mem::replace(&mut self.overflow, NIL);
        self.overflow_min = u64::MAX;
        while e != NIL {
            let n = records[e as usize];
            self.push(records, e, n.key);
            e = n.next;
        }
    }

    /// Removes and returns an open cell of least key, or `None` when the queue is empty.
    #[inline(always)]
    fn pop(&mut self, records: &mut [CellRecord]) -> Option<u32> {
        loop {
            let p = self.next_bucket();
            if self.overflow != NIL && p.is_none_or(|p| self.overflow_min <= p) {
                let from = p.map_or(self.overflow_min, |p| p.min(self.overflow_min));
                self.drain(records, from.max(self.cur));
                continue;
            }
            let p = p?;
            self.cur = p;
            let slot = (p as usize) & (self.heads.len() - 1);
            let mut e = self.heads[slot];
            let mut best = e;
            let mut best_key = records[e as usize].key;
            while best_key > self.last_key {
                e = records[e as usize].next;
                if e == NIL {
                    break;
                }
                let k = records[e as usize].key;
                if k < best_key {
                    best = e;
                    best_key = k;
                }
            }
            self.unlink(records, best);
            self.last_key = best_key;
            return Some(best);
        }
    }
}

/// The per-probe view of the search state a hot loop works on: the cell records and the
/// queue, as disjoint borrows (so the loop keeps their pointers in registers instead of
/// reloading them after every store), and the probe's stamp.
struct Frontier<'a> {
    records: &'a mut [CellRecord],
    queue: &'a mut BucketQueue,
    stamp: u32,
}

impl Frontier<'_> {
    /// Cell `u`, a neighbour of the cell being settled, which lies in direction `back`
    /// from `u`: returns `u`'s weight ([`UNREACHED`] if the probe had not reached it) and
    /// takes `back` out of `u`'s open moves, since that neighbour is settled now. A cell the
    /// probe touches for the first time gets the probe's stamp and all its legal moves but
    /// `back`. So when a cell is settled, its open moves are exactly its legal moves
    /// towards unsettled neighbours: a neighbour settled earlier iterated its own open
    /// moves, which held this cell (it was not settled yet), and took its bit out here. The
    /// legal moves are symmetric, so this holds in both search directions. Settling a cell
    /// then tests about half of its eight neighbours (the others are behind the frontier),
    /// fewer instructions and cache misses than testing all eight for a negated weight.
    #[inline(always)]
    fn touch(&mut self, u: usize, back: usize) -> f64 {
        let stamp = self.stamp;
        let r = &mut self.records[u];
        if r.stamp == stamp {
            r.open &= !(1u8 << back);
            r.weight
        } else {
            r.stamp = stamp;
            r.weight = UNREACHED;
            r.open = (r.moves & LEGAL) as u8 & !(1u8 << back);
            UNREACHED
        }
    }

    /// Opens the probe's source cell with bound `h` (the queue was started at key `h`).
    fn open_source(&mut self, cell: u32, h: f64) {
        let r = &mut self.records[cell as usize];
        r.weight = 0.0;
        r.open = (r.moves & LEGAL) as u8;
        r.stamp = self.stamp;
        self.queue.push(self.records, cell, h);
    }

    /// Pops an open cell of least key and settles it: returns it with its weight, now
    /// stored negated (see [`CellRecord::weight`]; -0.0 for the source, which no candidate
    /// `>= 0` is below either).
    #[inline(always)]
    fn settle_next(&mut self) -> Option<(u32, f64)> {
        let v = self.queue.pop(self.records)?;
        let g = self.records[v as usize].weight;
        self.records[v as usize].weight = -g;
        Some((v, g))
    }

    /// Offers weight `ng` to cell `u`, entered (forward) or left (backward) by move `k`;
    /// `old` is its current weight. Taken only if strictly lower, which settled cells
    /// (negative weight) never are; a cell reached for the first time gets its bound from
    /// `bound`, evaluated only then (a lowered key is the old one moved by the weight's
    /// change, see [`CellRecord`]).
    #[inline(always)]
    fn relax(&mut self, u: usize, k: usize, ng: f64, old: f64, bound: impl FnOnce() -> f64) {
        if ng < old {
            let n = &mut self.records[u];
            n.weight = ng;
            n.moves = (n.moves & LEGAL) | (k as u16) << MOVE_SHIFT;
            if old == UNREACHED {
                self.queue.push(self.records, u as u32, ng + bound());
            } else {
                let key = self.records[u].key + (ng - old);
                self.queue.decrease(self.records, u as u32, key);
            }
        }
    }
}

/// What both probe directions read from the planner before their loop: the grid, its width
/// and resolution, the start's coordinates (the step coefficients are relative to it), the
/// move offsets, the plan's stamp and the step table.
struct ProbeFrame {
    grid: Grid,
    res: f64,
    start: (u32, u32),
    offsets: [i64; 8],
    plan_stamp: u32,
    steps: StepTable,
    rows: RowDivider,
}

/// Cell index to `(x, y)` for a grid of width `w`, by one multiplication instead of a
/// division (a 32-bit `div` takes some 26 cycles, once per settled cell). A wide
/// out-of-order core hides the division behind the rest of the loop; this is for cores
/// that cannot.
///
/// Exact for every `u32` index and every width `w >= 2` with `M = floor(2^64 / w) + 1`
/// and `v / w = floor(M v / 2^64)` (Lemire, Kaser and Kurz, "Faster remainder by direct
/// computation", 2019, Theorem 1 with N = 32, F = 64); width 1 is the identity.
#[derive(Debug, Clone, Copy)]
struct RowDivider {
    w: u32,
    /// `M`, or 0 for width 1.
    magic: u64,
}

impl RowDivider {
    fn new(w: u32) -> Self {
        Self { w, magic: if w >= 2 { u64::MAX / w as u64 + 1 } else { 0 } }
    }

    /// `(v % w, v / w)`.
    #[inline(always)]
    fn coords(self, v: u32) -> (u32, u32) {
        if self.magic == 0 {
            return (0, v);
        }
        let y = ((self.magic as u128 * v as u128) >> 64) as u32;
        (v - y * self.w, y)
    }
}

/// Asks the cache for `slice[i]` ahead of its use (a no-op off x86-64). `i` may be out of
/// range (a neighbour row beyond the grid's edge): the address is then only hinted, never
/// read, so there is no bounds check to pay for.
#[inline(always)]
fn prefetch<T>(slice: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        let p = slice.as_ptr().wrapping_add(i).cast::<i8>();
        // SAFETY: a prefetch is a hint: it never faults, reads nothing into the program and
        // changes no memory, whatever the address; `wrapping_add` forms the pointer without
        // any out-of-bounds arithmetic being undefined.
        unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (slice, i);
}

/// Called when a probe reaches cell `u` for the first time: asks the cache for the
/// records that settling `u` will read, some hundreds of pops later while `u` waits in the
/// queue: its neighbours in the rows above and below (three 32-byte records a row, so two
/// cache lines; the row of `u` itself is mostly cached, since `u`'s record was just read).
/// An 800 x 800 grid's records are 20 MB, so without this the first read of each row
/// neighbour would wait for memory.
#[inline(always)]
fn prefetch_rows(records: &[CellRecord], u: usize, row: usize) {
    prefetch(records, u.wrapping_sub(row + 1));
    prefetch(records, u.wrapping_sub(row - 1));
    prefetch(records, u.wrapping_add(row - 1));
    prefetch(records, u.wrapping_add(row + 1));
}

/// Index offsets of the eight moves on a grid of width `w` (row-major).
fn move_offsets(w: u32) -> [i64; 8] {
    std::array::from_fn(|k| MOVES[k].0 as i64 + MOVES[k].1 as i64 * w as i64)
}

/// The search buffers, allocated once for a grid.
#[derive(Debug, Clone)]
pub(crate) struct Search {
    grid: Grid,
    /// Per cell: its search state (see [`CellRecord`]).
    records: Vec<CellRecord>,
    queue: BucketQueue,
    /// Cells settled by the last probe.
    pub settled: u64,
    /// The current probe's stamp (see [`CellRecord`]).
    stamp: u32,
    /// The passability map the legal moves were built from (rebuilt only when it changes, which
    /// onboard is rare: hazards and the landing keep-out move seldom).
    moves_from: Vec<u8>,
    moves_valid: bool,
    /// `passable` as 0/1 with a one-cell zero border, `(width + 2) x (height + 2)`.
    padded: Vec<u8>,
    /// Per plan: the end probes' exact weights to the goal.
    to_goal: Vec<ToGoal>,
    plan_stamp: u32,
}

impl Search {
    pub(crate) fn new(grid: Grid) -> Self {
        let n = grid.cells();
        Self {
            grid,
            records: vec![CellRecord::default(); n],
            queue: BucketQueue::new(n),
            settled: 0,
            stamp: 0,
            moves_from: vec![0; n],
            moves_valid: false,
            padded: vec![0; (grid.width as usize + 2) * (grid.height as usize + 2)],
            to_goal: vec![ToGoal::default(); n],
            plan_stamp: 0,
        }
    }

    /// Per plan: makes the legal-move table match `passable` (same length as the grid,
    /// checked by the caller). Compares first and rebuilds only if the map changed.
    pub(crate) fn prepare_moves(&mut self, passable: &[u8]) {
        if self.moves_valid && self.moves_from.as_slice() == passable {
            return;
        }
        self.moves_from.copy_from_slice(passable);
        // A copy with a one-cell impassable border, as 0/1 bytes, so every neighbour read
        // below is in bounds without edge tests and the row loop vectorises.
        let w = self.grid.width as usize;
        let pw = w + 2;
        for (y, row) in passable.chunks_exact(w).enumerate() {
            let out = &mut self.padded[(y + 1) * pw + 1..(y + 1) * pw + 1 + w];
            for (o, &p) in out.iter_mut().zip(row) {
                *o = (p != 0) as u8;
            }
        }
        let pad = &self.padded;
        for (y, out) in self.records.chunks_exact_mut(w).enumerate() {
            let c = (y + 1) * pw + 1;
            let row = |dy: isize, dx: isize| {
                let o = (c as isize + dy * pw as isize + dx) as usize;
                &pad[o..o + w]
            };
            let (ce, e, wst) = (row(0, 0), row(0, 1), row(0, -1));
            let (n, ne, nw) = (row(1, 0), row(1, 1), row(1, -1));
            let (s, se, sw) = (row(-1, 0), row(-1, 1), row(-1, -1));
            for x in 0..w {
                // The planner's rule: in the map, passable, and for a diagonal both
                // orthogonals it passes beside passable (symmetric, so it serves both
                // search directions). Bit order = MOVES order.
                let (e, n, wst, s) = (e[x], n[x], wst[x], s[x]);
                let m = e
                    | (e & n & ne[x]) << 1
                    | n << 2
                    | (n & wst & nw[x]) << 3
                    | wst << 4
                    | (wst & s & sw[x]) << 5
                    | s << 6
                    | (s & e & se[x]) << 7;
                out[x].moves = (m * ce[x]) as u16;
            }
        }
        self.moves_valid = true;
    }

    /// Test hook: sets the probe and plan stamps, so a test can run plans across their
    /// wrap-around without 2^32 probes first.
    #[cfg(test)]
    pub(crate) fn set_stamps(&mut self, probe: u32, plan: u32) {
        self.stamp = probe;
        self.plan_stamp = plan;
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

    /// Starts a probe: a new stamp, so every cell reads as unreached (on the stamp's wrap,
    /// once in 2^32 probes, every record's stamp is cleared); returns the probe's
    /// [`ProbeFrame`].
    fn begin_probe(&mut self, q: &Query<'_>) -> ProbeFrame {
        if self.stamp == u32::MAX {
            for n in &mut self.records {
                n.stamp = 0;
            }
            self.stamp = 0;
        }
        self.stamp += 1;
        self.settled = 0;
        let grid = self.grid;
        let res = grid.resolution_m;
        ProbeFrame {
            grid,
            res,
            start: grid.coords(q.start),
            offsets: move_offsets(grid.width),
            plan_stamp: self.plan_stamp,
            steps: StepTable::new(q.model, res),
            rows: RowDivider::new(grid.width),
        }
    }

    /// The move recorded for `cell` by the last probe (entering for a forward probe,
    /// leaving towards the goal for a backward one; valid for cells on the found path).
    #[inline]
    pub(crate) fn cell_move(&self, cell: u32) -> usize {
        ((self.records[cell as usize].moves >> MOVE_SHIFT) & 7) as usize
    }

    /// Test hook: the legal moves out of `cell` (bit `k` for `MOVES[k]`).
    #[cfg(test)]
    pub(crate) fn legal_moves(&self, cell: u32) -> u8 {
        (self.records[cell as usize].moves & LEGAL) as u8
    }

    // ---- searches ---------------------------------------------------------------------

    /// A backward probe: A* from the goal to the start on the reversed grid, guided by the
    /// start-centred bound `towards_start`. Returns the least weight from the start to
    /// the goal, or `None` if the start is unreachable. The path is read from the start
    /// through [`Search::cell_move`]. With `record`, every settled cell's exact weight to
    /// the goal is kept for the hull bound. Needs [`Search::prepare_moves`] for this plan.
    pub(crate) fn backward(
        &mut self,
        q: &Query<'_>,
        weighting: Weighting,
        towards_start: &StartBound,
        record: Record,
    ) -> Option<f64> {
        // Monomorphise the hot loop per weighting, so the weight is inlined branch-free.
        let x = q.model.correlation().kappa_extras();
        match (weighting, record) {
            (Weighting::Surrogate { z }, Record::Nothing) => {
                self.backward_with::<0>(q, towards_start, move |c| {
                    Weighting::Surrogate { z }.coefficients(c, x)
                })
            }
            (Weighting::Lambda(l), Record::Mean) => {
                self.backward_with::<1>(q, towards_start, move |c| Weighting::Lambda(l).coefficients(c, x))
            }
            (Weighting::VarianceOnly, Record::Var) => {
                self.backward_with::<2>(q, towards_start, |c| Weighting::VarianceOnly.coefficients(c, x))
            }
            (w, Record::Nothing) => self.backward_with::<0>(q, towards_start, move |c| w.coefficients(c, x)),
            (w, Record::Mean) => self.backward_with::<1>(q, towards_start, move |c| w.coefficients(c, x)),
            (w, Record::Var) => self.backward_with::<2>(q, towards_start, move |c| w.coefficients(c, x)),
        }
    }

    #[inline(always)]
    fn backward_with<const REC: u8>(
        &mut self,
        q: &Query<'_>,
        bound: &StartBound,
        coefficients: impl Fn(BeliefCell) -> (f64, [f64; 2]),
    ) -> Option<f64> {
        let ProbeFrame { grid, res, start: (sx, sy), offsets, plan_stamp, steps, rows } = self.begin_probe(q);
        let Search { records, queue, to_goal, stamp, .. } = self;
        let mut f = Frontier { records, queue, stamp: *stamp };
        let (to_goal, cells) = (to_goal.as_mut_slice(), q.cells);

        let (gx, gy) = grid.coords(q.goal);
        let k0 = bound.eval(gx, gy);
        let per_cell = if REC == 0 { SURROGATE_BUCKETS_PER_CELL } else { HULL_BUCKETS_PER_CELL };
        f.queue.start(grid.cells(), k0, k0 * 1.5, per_cell);
        f.open_source(q.goal, k0);

        let row = grid.width as usize;
        let mut settled = 0u64;
        let mut found = None;
        while let Some((v, gv)) = f.settle_next() {
            let vi = v as usize;
            settled += 1;
            if REC == 1 {
                to_goal[vi].mean = gv;
                to_goal[vi].stamp_mean = plan_stamp;
            } else if REC == 2 {
                to_goal[vi].var = gv;
                to_goal[vi].stamp_var = plan_stamp;
            }
            if v == q.start {
                found = Some(gv);
                break;
            }
            let (vx, vy) = rows.coords(v);
            let (alpha, beta) = coefficients(cells[vi]);
            // Same expression as CostModel::for_each_step, so the coefficient is the one
            // the exact evaluation uses.
            let tx = (vx as f64 - sx as f64) * res;
            let ty = (vy as f64 - sy as f64) * res;
            let steps_in = steps.weights(tx, ty, alpha, beta);
            let mut legal = f.records[vi].open;
            while legal != 0 {
                let n = legal.trailing_zeros() as usize;
                legal &= legal - 1;
                let u = (vi as i64 + offsets[n]) as usize;
                // The move from u into v is the opposite of n.
                let k = (n + 4) & 7;
                let old = f.touch(u, k);
                if old == UNREACHED {
                    // Settling `u` reads its belief (the weights of the moves into it).
                    prefetch_rows(f.records, u, row);
                    prefetch(cells, u);
                }
                f.relax(u, k, gv + steps_in[k], old, || {
                    bound.eval((vx as i32 + MOVES[n].0) as u32, (vy as i32 + MOVES[n].1) as u32)
                });
            }
        }
        self.settled = settled;
        found
    }

    /// A forward hull probe for weight `c mu + lambda c^2 var_plan`, guided by the end
    /// probes' [`HullBound`]. Returns whether the goal was reached; the path is read back from the
    /// goal through [`Search::cell_move`]. Needs [`Search::prepare_moves`] for this plan.
    pub(crate) fn forward_hull(&mut self, q: &Query<'_>, lambda: f64, hb: &HullBound<'_>) -> bool {
        let ProbeFrame { grid, res, start: (sx, sy), offsets, plan_stamp, steps, rows } = self.begin_probe(q);
        let Search { records, queue, to_goal, stamp, .. } = self;
        let mut f = Frontier { records, queue, stamp: *stamp };
        let (to_goal, cells) = (to_goal.as_slice(), q.cells);
        let extra = q.model.correlation().kappa_extras();
        let k0 = hull_h(to_goal[q.start as usize], plan_stamp, hb, lambda, sx, sy);
        f.queue.start(grid.cells(), k0, k0 * 1.05, HULL_BUCKETS_PER_CELL);
        f.open_source(q.start, k0);

        let row = grid.width as usize;
        let mut settled = 0u64;
        let mut found = false;
        while let Some((u, gu)) = f.settle_next() {
            let ui = u as usize;
            settled += 1;
            if u == q.goal {
                found = true;
                break;
            }
            let (ux, uy) = rows.coords(u);
            let mut legal = f.records[ui].open;
            while legal != 0 {
                let k = legal.trailing_zeros() as usize;
                legal &= legal - 1;
                let v = (ui as i64 + offsets[k]) as usize;
                let old = f.touch(v, (k + 4) & 7);
                if old == UNREACHED {
                    // Settling `v` reads the beliefs of the cells it enters, in those rows too.
                    prefetch_rows(f.records, v, row);
                    prefetch(cells, v.wrapping_sub(row));
                    prefetch(cells, v.wrapping_add(row));
                }
                let vx = (ux as i32 + MOVES[k].0) as u32;
                let vy = (uy as i32 + MOVES[k].1) as u32;
                let tx = (vx as f64 - sx as f64) * res;
                let ty = (vy as f64 - sy as f64) * res;
                let c = steps.coefficient(k, tx, ty);
                let cell = cells[v];
                // The planning variance, as CostModel::plan_var: `var` exactly when the
                // cells are independent (`extra` = 0).
                let s = cell.corr_sd as f64;
                let var_plan = cell.var as f64 + s * s * extra[k & 1];
                let ng = gu + c * (cell.mean as f64 + lambda * c * var_plan);
                f.relax(v, k, ng, old, || hull_h(to_goal[v], plan_stamp, hb, lambda, vx, vy));
            }
        }
        self.settled = settled;
        found
    }
}

#[cfg(test)]
mod queue_tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// The queue pops every key in non-decreasing order, through decrease-keys and with
    /// keys spread over many ring spans (so the overflow list is filled and re-bucketed
    /// again and again), ties included, each cell exactly once.
    #[test]
    fn pops_in_key_order_across_the_overflow() {
        let n = 3000usize;
        let mut records = vec![CellRecord::default(); n];
        let mut queue = BucketQueue::new(n);
        // Width from a tiny span: the ring of 4096 buckets covers ~0.7 key units, the keys
        // run to 100.
        queue.start(n, 0.0, 1.0, HULL_BUCKETS_PER_CELL);
        let mut rng = ChaCha8Rng::seed_from_u64(0x2545_f491_4f6c_dd1d);
        let mut keys = vec![0.0; n];
        for (v, key) in keys.iter_mut().enumerate() {
            *key = 100.0 * rng.random::<f64>();
            // Every 7th key is a duplicate of the previous one: ties.
            if v % 7 == 6 {
                *key = (v as f64 / 7.0).floor();
            }
            queue.push(&mut records, v as u32, *key);
        }
        for v in (0..n).step_by(3) {
            keys[v] *= 0.5;
            queue.decrease(&mut records, v as u32, keys[v]);
        }
        let mut popped = Vec::with_capacity(n);
        while let Some(v) = queue.pop(&mut records) {
            assert_eq!(records[v as usize].key, keys[v as usize]);
            popped.push(v);
        }
        assert_eq!(popped.len(), n, "every cell comes out once");
        assert!(popped.windows(2).all(|w| keys[w[0] as usize] <= keys[w[1] as usize]), "out of key order");
        assert!(queue.drains > 10, "the overflow path was exercised only {} times", queue.drains);
        let mut seen = vec![false; n];
        for &v in &popped {
            assert!(!std::mem::replace(&mut seen[v as usize], true), "cell {v} popped twice");
        }
    }
}

#[cfg(test)]
mod divider_tests {
    use super::RowDivider;

    /// `RowDivider::coords` is `(v % w, v / w)` for every width class: small widths
    /// exhaustively over the first indices, and every width at the indices around the
    /// multiples of it where a multiply-shift divider would first go wrong, up to
    /// `u32::MAX`.
    #[test]
    fn row_divider_matches_division() {
        let mut widths: Vec<u32> = (1..=1100).collect();
        widths.extend([
            1 << 12,
            4093,
            65_535,
            65_536,
            65_537,
            1 << 20,
            999_983,
            u32::MAX / 3,
            u32::MAX - 1,
            u32::MAX,
        ]);
        for &w in &widths {
            let d = RowDivider::new(w);
            let check = |v: u32| assert_eq!(d.coords(v), (v % w, v / w), "width {w}, index {v}");
            for v in 0..5000 {
                check(v);
            }
            // Around multiples of w spread over the whole u32 range, and the top.
            for k in (0..=u32::MAX / w).step_by(((u32::MAX / w) as usize / 4000).max(1)) {
                let m = k as u64 * w as u64;
                for v in [m.saturating_sub(1), m, m + 1, m + w as u64 - 1] {
                    if v <= u32::MAX as u64 {
                        check(v as u32);
                    }
                }
            }
            check(u32::MAX);
        }
    }
}

#[cfg(test)]
mod step_table_tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use wtm_geometry::Mat6;

    use super::StepTable;
    use crate::cost::CostModel;

    /// The step table's weights are, bit for bit, `c (alpha + beta c)` with the cost model's
    /// own step coefficient `c`, for an isotropic `Sigma` (which takes the two-evaluation
    /// path) and for a random one (which must not).
    #[test]
    fn weights_match_the_cost_model_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x3c6e_f372_fe94_f82b);
        let mut isotropic = Mat6::zeros();
        for i in 0..3 {
            isotropic[(i, i)] = 4e-4;
            isotropic[(i + 3, i + 3)] = 1e-6;
        }
        let a = Mat6::from_fn(|_, _| rng.random_range(-1e-2..1e-2));
        let anisotropic = a * a.transpose() + Mat6::identity() * 1e-6;
        for (sigma, symmetric) in [(isotropic, true), (anisotropic, false)] {
            let model = CostModel::new(0.9, sigma, Mat6::identity(), Mat6::identity() * 1e-3).expect("model");
            let res = 0.25;
            let table = StepTable::new(&model, res);
            assert_eq!(table.symmetric, symmetric, "symmetry detected wrongly");
            for _ in 0..2000 {
                let (tx, ty) = (rng.random_range(-200.0..200.0), rng.random_range(-200.0..200.0));
                let alpha = rng.random_range(0.0..3.0);
                let beta = [rng.random_range(0.0..2.0), rng.random_range(0.0..2.0)];
                let w = table.weights(tx, ty, alpha, beta);
                for (k, &wk) in w.iter().enumerate() {
                    let c = model.step_coefficient(k, tx, ty, res);
                    assert_eq!(
                        wk.to_bits(),
                        (c * (alpha + beta[k % 2] * c)).to_bits(),
                        "heading {k} at ({tx}, {ty})"
                    );
                    assert_eq!(table.coefficient(k, tx, ty).to_bits(), c.to_bits(), "heading {k}");
                }
            }
        }
    }
}
