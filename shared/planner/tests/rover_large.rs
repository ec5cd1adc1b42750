//! (7) The rover planner on an 800 x 800 map with a realistic belief, and the no-allocation
//! promise of `plan`, checked with a counting global allocator.

mod rover_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rover_support::{model, move_allowed, realistic_map};
use wtm_planner::rover::{RoverObjective, RoverPlanner};

/// Counts every allocation of this test binary.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn full_map_solve_is_a_legal_path_and_allocates_nothing() {
    let (grid, cells, passable) = realistic_map(2024, 800);
    let m = model(0.95);
    let start = grid.index_at(20.0, 20.0).expect("in map");
    let goal = grid.index_at(140.0, 140.0).expect("in map");
    let mut planner = RoverPlanner::new(grid, 4 * 800);
    let mut surrogate_j = f64::NAN;
    for objective in [RoverObjective::Surrogate, RoverObjective::Quantile] {
        // Other test threads may allocate concurrently; this is the only test in the
        // binary, so the count is this thread's.
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let sol = planner.plan(&m, &cells, &passable, start, goal, objective).expect("reachable");
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after, before, "{objective:?}: plan allocated {} times", after - before);
        assert_eq!(sol.path.first(), Some(&start));
        assert_eq!(sol.path.last(), Some(&goal));
        for w in sol.path.windows(2) {
            let (a, b) = (grid.coords(w[0]), grid.coords(w[1]));
            let step = (b.0 as i32 - a.0 as i32, b.1 as i32 - a.1 as i32);
            assert!(move_allowed(&grid, &passable, a.0, a.1, step).is_some(), "illegal step {a:?} -> {b:?}");
        }
        // At least the Chebyshev distance, at most a generous detour.
        assert!(sol.path.len() > 600 && sol.path.len() < 2000, "{} cells", sol.path.len());
        assert!(sol.proven_optimal);
        match objective {
            RoverObjective::Surrogate => surrogate_j = sol.cost.j,
            RoverObjective::Quantile => {
                let s = sol.surrogate_cost.expect("reported");
                assert_eq!(s.j, surrogate_j);
                assert!(sol.cost.j <= s.j);
                eprintln!(
                    "800x800: J surrogate {:.6}, J quantile {:.6} ({:.3} % lower), {} probes",
                    s.j,
                    sol.cost.j,
                    100.0 * (s.j - sol.cost.j) / s.j,
                    sol.probes
                );
            }
        }
    }
}
