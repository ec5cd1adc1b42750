//! `wheretomap bench rover`: our rover solve against `pathfinding::dijkstra` on the same
//! grid with identical edge costs, the exact-quantile hull search, and a scaling sweep.
//!
//! - **Belief:** a deterministic synthetic 0.2 m belief of our own (smooth terrain classes
//!   from a sum of plane waves: bedrock, regolith, rock field, sand; impassable hazard
//!   disks, ~25 per 800 x 800), the same construction as the planner's tests. It is built
//!   at any side (the scaling sweep needs 200^2 .. 1600^2 grids, which the scenario's
//!   generator does not make), so the bench does not use the default scenario.
//! - **Edge costs:** the surrogate weight of entering `v` by move `k`,
//!   `CostModel::step_coefficient(k, t_v) * (mu_v + z_p sqrt(var_v))`, in `f64`, the same
//!   function for both; pathfinding gets it as an `f64` newtype ordered by `total_cmp`.
//!   Moves: 8-connected, no corner cutting, the planner's rule.
//! - **Same cost:** our path's weight (summed with the same function, start to goal) and
//!   pathfinding's agree within a relative `1e-9` (both are exact; they differ only by the
//!   order of the f64 additions).
//! - **Timing:** the median of `reps` runs each, in the same process and run, after one
//!   warm-up. `ours` is a whole `RoverPlanner::plan` (surrogate objective: validation, per
//!   plan tables, one search, path read-back and exact cost), `pathfinding` one
//!   `dijkstra` call stopping at the goal. The fastest run of each side is printed too
//!   (`ours_best_ms`, `pathfinding_best_ms`, `ratio_best`): outside load on a shared
//!   machine only adds time, and it comes in bursts that can cover one side's runs and
//!   not the other's, so the fastest runs are the least disturbed view of both. The
//!   headline `ratio` stays the medians'.
//! - **Instructions:** counted with `perf_event_open` (user-mode instructions of the solve
//!   alone) where the kernel allows it; otherwise, with `--instructions callgrind`, each
//!   sweep size is re-run in a child `valgrind --tool=callgrind` of this same binary with
//!   collection toggled on only inside the solve.

use std::fmt;
use std::path::PathBuf;
use std::time::Instant;

use pathfinding::num_traits::Zero;
use serde::Serialize;
use wtm_belief::{BeliefCell, Grid};
use wtm_geometry::Mat6;
use wtm_planner::CostModel;
use wtm_planner::cost::MOVES;
use wtm_planner::rover::{RoverObjective, RoverPlanner};

use super::BenchError;

/// Relative tolerance of the `same_cost` check.
pub const COST_TOLERANCE: f64 = 1e-9;

/// How instruction counts are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructionSource {
    /// `perf_event_open` if the kernel allows it, else none.
    #[default]
    Auto,
    /// Re-run each sweep size under `valgrind --tool=callgrind` in a child process of this
    /// binary (`<self> bench rover --only-sweep-size N`).
    Callgrind,
    /// No instruction counts.
    Off,
}

/// Options of `wheretomap bench rover`.
#[derive(Debug, Clone, Default)]
pub struct RoverBenchOptions {
    /// Small grids and fewer repetitions (CI: a few seconds).
    pub quick: bool,
    /// Also write the report as JSON to this file.
    pub json: Option<PathBuf>,
    /// How to count instructions.
    pub instructions: InstructionSource,
    /// Child mode for callgrind: build the sweep grid of this side and run one solve only
    /// (inside [`callgrind_solve`]); the report then has just that sweep row.
    pub only_sweep_size: Option<u32>,
}

/// One row of the scaling sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// Grid side, cells.
    pub side: u32,
    /// Cells.
    pub cells: u64,
    /// Median solve time, ms.
    pub ms: f64,
    /// Time per grid cell, ns.
    pub ns_per_cell: f64,
    /// Time per *settled* cell, ns: what the search pays per cell it expands. It grows with
    /// the grid at about the same instructions per settled cell (the open frontier's rows of
    /// the per-cell arrays stop fitting in the L1 cache), so it shows the memory bound.
    pub ns_per_settled: f64,
    /// Cells the search settled.
    pub settled: u64,
    /// Instructions of one solve, if counted.
    pub instructions: Option<u64>,
    /// Instructions per grid cell, if counted.
    pub instructions_per_cell: Option<f64>,
}

/// The report of `wheretomap bench rover`.
#[derive(Debug, Clone, Serialize)]
pub struct RoverBenchReport {
    /// Quick mode.
    pub quick: bool,
    /// Where the belief came from.
    pub belief: String,
    /// Grid side of the head-to-head, cells (800 normally).
    pub side: u32,
    /// Repetitions per timing (median reported).
    pub reps: usize,
    /// Our surrogate solve, ms (median).
    pub ours_ms: f64,
    /// `pathfinding::dijkstra`, ms (median).
    pub pathfinding_ms: f64,
    /// `pathfinding_ms / ours_ms`.
    pub ratio: f64,
    /// Our surrogate solve, ms: the fastest of the runs. Outside load on a shared machine
    /// only ever adds time, so the fastest run is the least disturbed view of each side.
    pub ours_best_ms: f64,
    /// `pathfinding::dijkstra`, ms: the fastest of the runs.
    pub pathfinding_best_ms: f64,
    /// `pathfinding_best_ms / ours_best_ms`.
    pub ratio_best: f64,
    /// Both found the same least weight within [`COST_TOLERANCE`].
    pub same_cost: bool,
    /// Our path's weight.
    pub ours_cost: f64,
    /// pathfinding's weight.
    pub pathfinding_cost: f64,
    /// The relative tolerance used for `same_cost`.
    pub cost_tolerance: f64,
    /// Cells our solve settled.
    pub ours_settled: u64,
    /// The exact-quantile hull search (a whole quantile plan), ms (median).
    pub hull_ms: f64,
    /// Searches the hull plan took.
    pub hull_probes: u32,
    /// `hull_ms / ours_ms` (target <= 12).
    pub hull_over_solve: f64,
    /// J of the surrogate and of the exact-quantile path.
    pub j_surrogate: f64,
    /// J of the exact-quantile path.
    pub j_quantile: f64,
    /// Scaling sweep.
    pub sweep: Vec<SweepRow>,
    /// How instructions were counted.
    pub instruction_source: String,
}

/// The cost model of the bench: 2 cm/sqrt(m) position, 1 mrad/sqrt(m) rotation odometry
/// error, `W = I`, `P0 = 1e-3 I`, `p = 0.95`, the belief's errors correlated over 2 m (the
/// default scenario's) on the bench's 0.2 m cells.
pub fn bench_model() -> CostModel {
    let mut s = Mat6::zeros();
    for i in 0..3 {
        s[(i, i)] = 4e-4;
        s[(i + 3, i + 3)] = 1e-6;
    }
    CostModel::new(0.95, s, Mat6::identity(), Mat6::identity() * 1e-3)
        .and_then(|m| m.with_correlation(2.0, 0.2))
        .expect("valid model")
}

/// A small deterministic generator (SplitMix64), so the bench needs no RNG crate.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A synthetic belief on a `side x side`, 0.2 m grid (see the module docs), with the
/// start and goal at 1/8 and 7/8 of the diagonal ((20, 20) m and (140, 140) m on 800).
pub struct SyntheticSite {
    /// The grid.
    pub grid: Grid,
    /// The belief.
    pub cells: Vec<BeliefCell>,
    /// The passability mask.
    pub passable: Vec<u8>,
    /// Start cell.
    pub start: u32,
    /// Goal cell.
    pub goal: u32,
}

/// Builds the synthetic site of side `side` from `seed`.
pub fn synthetic_site(seed: u64, side: u32) -> Result<SyntheticSite, BenchError> {
    let res = 0.2;
    let grid = Grid::new(side, side, res).map_err(|e| BenchError::Grid(e.to_string()))?;
    let mut rng = SplitMix(seed);
    let tau = std::f64::consts::TAU;
    let waves: Vec<(f64, f64, f64, f64)> = (0..12)
        .map(|i| {
            let wavelength = 8.0 + 40.0 * (i as f64 / 11.0);
            let dir = rng.uniform(0.0, tau);
            let k = tau / wavelength;
            (k * dir.cos(), k * dir.sin(), rng.uniform(0.0, tau), 1.0 / (1.0 + i as f64 * 0.2))
        })
        .collect();
    let extent = side as f64 * res;
    let count = (25 * grid.cells() / 640_000).max(1);
    let hazards: Vec<(f64, f64, f64)> = (0..count)
        .map(|_| (rng.uniform(0.0, extent), rng.uniform(0.0, extent), rng.uniform(1.0, 6.0)))
        .collect();
    let ends = [(extent / 8.0, extent / 8.0), (extent * 7.0 / 8.0, extent * 7.0 / 8.0)];
    let mut cells = Vec::with_capacity(grid.cells());
    let mut passable = Vec::with_capacity(grid.cells());
    for iy in 0..side {
        for ix in 0..side {
            let (x, y) = grid.centre(ix, iy);
            let f: f64 =
                waves.iter().map(|&(kx, ky, ph, amp)| amp * (kx * x + ky * y + ph).cos()).sum::<f64>() / 3.0;
            let jitter = rng.uniform(0.9, 1.1) as f32;
            let (mean, var) = if f < -0.5 {
                (0.4, 0.01)
            } else if f < 0.2 {
                (1.0, 0.05)
            } else if f < 0.6 {
                (1.4, 0.3)
            } else {
                (2.2, 1.2)
            };
            cells.push(BeliefCell::prior(mean * jitter, var * jitter));
            let clear = ends.iter().any(|&(cx, cy)| (x - cx).powi(2) + (y - cy).powi(2) < 9.0);
            let hazard =
                !clear && hazards.iter().any(|&(hx, hy, r)| (x - hx).powi(2) + (y - hy).powi(2) < r * r);
            passable.push(u8::from(!hazard));
        }
    }
    let start = grid.index_at(ends[0].0, ends[0].1).map_err(|e| BenchError::Grid(e.to_string()))?;
    let goal = grid.index_at(ends[1].0, ends[1].1).map_err(|e| BenchError::Grid(e.to_string()))?;
    Ok(SyntheticSite { grid, cells, passable, start, goal })
}

/// An `f64` weight ordered by `total_cmp`, for `pathfinding` (which needs `Ord + Zero`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weight(pub f64);

impl Eq for Weight {}
impl PartialOrd for Weight {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Weight {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}
impl std::ops::Add for Weight {
    type Output = Weight;
    fn add(self, rhs: Weight) -> Weight {
        Weight(self.0 + rhs.0)
    }
}
impl Zero for Weight {
    fn zero() -> Self {
        Weight(0.0)
    }
    fn is_zero(&self) -> bool {
        self.0 == 0.0
    }
}

/// The edge costs both searches use: entering `v` by move `k` from the start `s`.
struct Edges<'a> {
    model: &'a CostModel,
    grid: Grid,
    passable: &'a [u8],
    /// `mu + z_p sqrt(var)` per cell.
    alpha: Vec<f64>,
    start: (u32, u32),
}

impl<'a> Edges<'a> {
    fn new(model: &'a CostModel, site: &'a SyntheticSite) -> Self {
        let z = model.z_p();
        let alpha = site.cells.iter().map(|c| c.mean as f64 + z * (c.var as f64).sqrt()).collect();
        Self { model, grid: site.grid, passable: &site.passable, alpha, start: site.grid.coords(site.start) }
    }

    #[inline]
    fn weight(&self, k: usize, v: u32) -> f64 {
        let (vx, vy) = self.grid.coords(v);
        let res = self.grid.resolution_m;
        let tx = (vx as f64 - self.start.0 as f64) * res;
        let ty = (vy as f64 - self.start.1 as f64) * res;
        self.model.step_coefficient(k, tx, ty, res) * self.alpha[v as usize]
    }

    fn open(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && x < self.grid.width as i64
            && y < self.grid.height as i64
            && self.passable[(y * self.grid.width as i64 + x) as usize] != 0
    }

    /// Legal successors of `u` with their weights (no allocation: a fixed array).
    fn successors(&self, u: u32) -> impl Iterator<Item = (u32, Weight)> + use<'_> {
        let (x, y) = self.grid.coords(u);
        let (x, y) = (x as i64, y as i64);
        let mut out = [(0u32, Weight(0.0)); 8];
        let mut n = 0;
        for (k, &(dx, dy)) in MOVES.iter().enumerate() {
            let (nx, ny) = (x + dx as i64, y + dy as i64);
            if !self.open(nx, ny) || (dx != 0 && dy != 0 && !(self.open(nx, y) && self.open(x, ny))) {
                continue;
            }
            let v = (ny * self.grid.width as i64 + nx) as u32;
            out[n] = (v, Weight(self.weight(k, v)));
            n += 1;
        }
        out.into_iter().take(n)
    }

    /// The weight of a path, start to goal.
    fn path_weight(&self, path: &[u32]) -> f64 {
        let w = self.grid.width as i64;
        path.windows(2)
            .map(|p| {
                let d = p[1] as i64 - p[0] as i64;
                let k =
                    MOVES.iter().position(|&(dx, dy)| dx as i64 + dy as i64 * w == d).expect("8-neighbours");
                self.weight(k, p[1])
            })
            .sum()
    }
}

/// The median and the fastest of some run times, ms.
#[derive(Debug, Clone, Copy)]
struct Timing {
    median: f64,
    best: f64,
}

/// Times `f` `reps` times (at least once) after one warm-up.
fn time_ms(reps: usize, mut f: impl FnMut()) -> Timing {
    f();
    let mut xs: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    xs.sort_by(f64::total_cmp);
    Timing { median: xs[xs.len() / 2], best: xs[0] }
}

/// One surrogate solve, alone, for callgrind's `--toggle-collect`.
#[inline(never)]
pub fn callgrind_solve(planner: &mut RoverPlanner, model: &CostModel, site: &SyntheticSite) -> u64 {
    let sol = planner
        .plan(model, &site.cells, &site.passable, site.start, site.goal, RoverObjective::Surrogate)
        .expect("reachable");
    sol.settled_cells
}

/// User-mode instruction counter via `perf_event_open`, if the kernel allows it.
struct PerfCounter {
    fd: i32,
}

impl PerfCounter {
    fn new() -> Option<Self> {
        // struct perf_event_attr (PERF_ATTR_SIZE_VER5 = 112 bytes): type, size, config,
        // ..., flags at byte 40: disabled (bit 0), exclude_kernel (5), exclude_hv (6).
        let mut attr = [0u64; 14];
        // Low half: type PERF_TYPE_HARDWARE (0); high half: the size.
        attr[0] = 112u64 << 32;
        attr[1] = 1; // PERF_COUNT_HW_INSTRUCTIONS
        attr[5] = 1 | (1 << 5) | (1 << 6);
        // SAFETY: a valid, fully initialised perf_event_attr of the declared size; the
        // call only reads it.
        let fd = unsafe {
            libc::syscall(libc::SYS_perf_event_open, attr.as_ptr(), 0 as libc::pid_t, -1i32, -1i32, 0u64)
        };
        if fd < 0 {
            return None;
        }
        let c = Self { fd: fd as i32 };
        // A counter that never counts (no PMU in the VM) is as good as none.
        let n = c.count(|| {
            std::hint::black_box((0..1000u64).sum::<u64>());
        })?;
        (n > 0).then_some(c)
    }

    fn count(&self, f: impl FnOnce()) -> Option<u64> {
        const RESET: libc::c_ulong = 0x2403;
        const ENABLE: libc::c_ulong = 0x2400;
        const DISABLE: libc::c_ulong = 0x2401;
        // SAFETY: ioctls on our own perf fd; read of 8 bytes into a u64.
        unsafe {
            libc::ioctl(self.fd, RESET, 0);
            libc::ioctl(self.fd, ENABLE, 0);
        }
        f();
        let mut v = 0u64;
        // SAFETY: as above.
        let n = unsafe {
            libc::ioctl(self.fd, DISABLE, 0);
            libc::read(self.fd, (&mut v as *mut u64).cast(), 8)
        };
        (n == 8).then_some(v)
    }
}

impl Drop for PerfCounter {
    fn drop(&mut self) {
        // SAFETY: closing our own fd once.
        unsafe {
            libc::close(self.fd);
        }
    }
}

/// Runs `<self> bench rover --only-sweep-size side` under callgrind, collecting only
/// inside [`callgrind_solve`]; returns its instruction total.
fn callgrind_instructions(side: u32) -> Result<u64, BenchError> {
    let exe = std::env::current_exe().map_err(|e| BenchError::Callgrind(e.to_string()))?;
    let out = std::env::temp_dir().join(format!("wtm-bench-rover-{}-{side}.callgrind", std::process::id()));
    let status = std::process::Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg("--toggle-collect=*callgrind_solve*")
        .arg(&exe)
        .args(["bench", "rover", "--only-sweep-size", &side.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .map_err(|e| BenchError::Callgrind(format!("spawning valgrind: {e}")))?;
    if !status.success() {
        return Err(BenchError::Callgrind(format!("child exited with {status}")));
    }
    let text = std::fs::read_to_string(&out).map_err(|e| BenchError::Callgrind(e.to_string()))?;
    let _ = std::fs::remove_file(&out);
    text.lines()
        .find_map(|l| l.strip_prefix("summary:").or_else(|| l.strip_prefix("totals:")))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .ok_or_else(|| BenchError::Callgrind("no summary line".into()))
}

fn sweep_row(side: u32, reps: usize, perf: Option<&PerfCounter>) -> Result<SweepRow, BenchError> {
    let model = bench_model();
    let site = synthetic_site(2024, side)?;
    let mut planner = RoverPlanner::new(site.grid, 8 * side as usize);
    let mut settled = 0;
    let ms = time_ms(reps, || settled = callgrind_solve(&mut planner, &model, &site)).median;
    let instructions = perf.and_then(|p| {
        p.count(|| {
            callgrind_solve(&mut planner, &model, &site);
        })
    });
    let cells = site.grid.cells() as u64;
    Ok(SweepRow {
        side,
        cells,
        ms,
        ns_per_cell: ms * 1e6 / cells as f64,
        ns_per_settled: ms * 1e6 / settled.max(1) as f64,
        settled,
        instructions,
        instructions_per_cell: instructions.map(|i| i as f64 / cells as f64),
    })
}

/// Runs the rover bench (see the module docs).
pub fn run_rover_bench(opts: &RoverBenchOptions) -> Result<RoverBenchReport, BenchError> {
    if let Some(side) = opts.only_sweep_size {
        // Callgrind child: one solve inside callgrind_solve, nothing else timed.
        let model = bench_model();
        let site = synthetic_site(2024, side)?;
        let mut planner = RoverPlanner::new(site.grid, 8 * side as usize);
        let settled = callgrind_solve(&mut planner, &model, &site);
        let cells = site.grid.cells() as u64;
        let row = SweepRow {
            side,
            cells,
            ms: 0.0,
            ns_per_cell: 0.0,
            ns_per_settled: 0.0,
            settled,
            instructions: None,
            instructions_per_cell: None,
        };
        return Ok(empty_report(opts, row));
    }
    let (side, reps, sweep_sides): (u32, usize, &[u32]) =
        if opts.quick { (160, 3, &[50, 100, 200]) } else { (800, 7, &[200, 400, 800, 1600]) };
    let model = bench_model();
    let site = synthetic_site(2024, side)?;
    let edges = Edges::new(&model, &site);
    let mut planner = RoverPlanner::new(site.grid, 8 * side as usize);

    // Head to head.
    let mut ours_settled = 0;
    let ours_ms = time_ms(reps, || {
        ours_settled = callgrind_solve(&mut planner, &model, &site);
    });
    let ours = planner.plan(
        &model,
        &site.cells,
        &site.passable,
        site.start,
        site.goal,
        RoverObjective::Surrogate,
    )?;
    let ours_cost = edges.path_weight(ours.path);
    let j_surrogate = ours.cost.j;
    let goal = site.goal;
    let mut reference = None;
    let pathfinding_ms = time_ms(reps, || {
        reference =
            pathfinding::directed::dijkstra::dijkstra(&site.start, |&u| edges.successors(u), |&u| u == goal);
    });
    let (ref_path, ref_cost) = reference.ok_or(BenchError::NoReferencePath)?;
    debug_assert_eq!(ref_path.last(), Some(&goal));
    let same_cost =
        (ours_cost - ref_cost.0).abs() <= COST_TOLERANCE * ref_cost.0.abs().max(f64::MIN_POSITIVE);

    // The exact-quantile hull search.
    let mut hull_probes = 0;
    let mut j_quantile = f64::NAN;
    let hull_ms = time_ms(reps.min(5), || {
        let sol = planner
            .plan(&model, &site.cells, &site.passable, site.start, site.goal, RoverObjective::Quantile)
            .expect("reachable");
        hull_probes = sol.probes;
        j_quantile = sol.cost.j;
    });

    // Scaling sweep.
    let perf = match opts.instructions {
        InstructionSource::Auto => PerfCounter::new(),
        _ => None,
    };
    let mut sweep = Vec::with_capacity(sweep_sides.len());
    for &s in sweep_sides {
        let mut row = sweep_row(s, if s >= 1600 { reps.min(3) } else { reps }, perf.as_ref())?;
        if opts.instructions == InstructionSource::Callgrind {
            let n = callgrind_instructions(s)?;
            row.instructions = Some(n);
            row.instructions_per_cell = Some(n as f64 / row.cells as f64);
        }
        sweep.push(row);
    }
    let instruction_source = match (opts.instructions, &perf) {
        (InstructionSource::Callgrind, _) => {
            "callgrind (child process, collection inside the solve only)".to_string()
        }
        (InstructionSource::Auto, Some(_)) => {
            "perf_event_open (user-mode instructions of the solve)".to_string()
        }
        (InstructionSource::Auto, None) => {
            "none: perf_event_open unavailable here; use --instructions callgrind".to_string()
        }
        (InstructionSource::Off, _) => "off".to_string(),
    };

    let report = RoverBenchReport {
        quick: opts.quick,
        belief: format!("synthetic (seed 2024, {side} x {side} at 0.2 m, start/goal at 1/8 and 7/8)"),
        side,
        reps,
        ours_ms: ours_ms.median,
        pathfinding_ms: pathfinding_ms.median,
        ratio: pathfinding_ms.median / ours_ms.median,
        ours_best_ms: ours_ms.best,
        pathfinding_best_ms: pathfinding_ms.best,
        ratio_best: pathfinding_ms.best / ours_ms.best,
        same_cost,
        ours_cost,
        pathfinding_cost: ref_cost.0,
        cost_tolerance: COST_TOLERANCE,
        ours_settled,
        hull_ms: hull_ms.median,
        hull_probes,
        hull_over_solve: hull_ms.median / ours_ms.median,
        j_surrogate,
        j_quantile,
        sweep,
        instruction_source,
    };
    if let Some(path) = &opts.json {
        super::write_report(path, &report)?;
    }
    Ok(report)
}

fn empty_report(opts: &RoverBenchOptions, row: SweepRow) -> RoverBenchReport {
    RoverBenchReport {
        quick: opts.quick,
        belief: "synthetic (callgrind child)".into(),
        side: row.side,
        reps: 1,
        ours_ms: 0.0,
        pathfinding_ms: 0.0,
        ratio: 0.0,
        ours_best_ms: 0.0,
        pathfinding_best_ms: 0.0,
        ratio_best: 0.0,
        same_cost: true,
        ours_cost: 0.0,
        pathfinding_cost: 0.0,
        cost_tolerance: COST_TOLERANCE,
        ours_settled: row.settled,
        hull_ms: 0.0,
        hull_probes: 0,
        hull_over_solve: 0.0,
        j_surrogate: 0.0,
        j_quantile: 0.0,
        sweep: vec![row],
        instruction_source: "callgrind child".into(),
    }
}

impl fmt::Display for RoverBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "rover bench{}: {}", if self.quick { " (quick)" } else { "" }, self.belief)?;
        writeln!(
            f,
            "  ours_ms {:.2}  pathfinding_ms {:.2}  ratio {:.1}x  same_cost {} (ours {:.9}, pathfinding {:.9}, rel tol {:e})",
            self.ours_ms,
            self.pathfinding_ms,
            self.ratio,
            self.same_cost,
            self.ours_cost,
            self.pathfinding_cost,
            self.cost_tolerance
        )?;
        writeln!(
            f,
            "  ours settled {} of {} cells; median of {} runs (fastest: ours_best_ms {:.2}  pathfinding_best_ms {:.2}  ratio_best {:.1}x)",
            self.ours_settled,
            self.side as u64 * self.side as u64,
            self.reps,
            self.ours_best_ms,
            self.pathfinding_best_ms,
            self.ratio_best
        )?;
        writeln!(
            f,
            "  hull_ms {:.2} ({} searches)  hull/solve {:.1} (target <= 12)  J surrogate {:.6}  J quantile {:.6}",
            self.hull_ms, self.hull_probes, self.hull_over_solve, self.j_surrogate, self.j_quantile
        )?;
        writeln!(f, "  scaling (instructions: {}):", self.instruction_source)?;
        writeln!(
            f,
            "    {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>14} {:>10}",
            "side", "cells", "ms", "ns/cell", "settled", "ns/settled", "instructions", "instr/cell"
        )?;
        for r in &self.sweep {
            let (i, ipc) = match (r.instructions, r.instructions_per_cell) {
                (Some(i), Some(p)) => (i.to_string(), format!("{p:.1}")),
                _ => ("-".into(), "-".into()),
            };
            writeln!(
                f,
                "    {:>6} {:>10} {:>10.3} {:>10.2} {:>10} {:>12.1} {:>14} {:>10}",
                r.side, r.cells, r.ms, r.ns_per_cell, r.settled, r.ns_per_settled, i, ipc
            )?;
        }
        Ok(())
    }
}
