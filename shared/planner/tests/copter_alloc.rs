//! No allocation after construction: a counting global allocator around `plan` and
//! `predict_belief`, for every solver. One test function, so no other test thread
//! allocates while it counts.

#[path = "copter_common.rs"]
mod common;

use common::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use wtm_planner::copter::{CopterPlanner, CopterSolverKind, predict_belief};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn planning_allocates_nothing_after_construction() {
    let problems: Vec<Owned> = (0..4).map(|s| small_problem(s, 1 + s as usize * 2)).collect();
    let mut planner = CopterPlanner::new(problems[0].grid, caps()).expect("planner");
    let mut out = problems[0].belief.clone();
    for o in &problems {
        let p = o.problem();
        for solver in [
            CopterSolverKind::Exact,
            CopterSolverKind::Greedy,
            CopterSolverKind::Sampling,
            CopterSolverKind::Random,
        ] {
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            let plan = planner.plan(&p, solver, 7).expect("plan");
            let obs = plan.observations();
            predict_belief(&o.belief, o.texture.as_deref(), &o.grid, &o.camera, obs, &mut out)
                .expect("predict");
            let after = ALLOCATIONS.load(Ordering::Relaxed);
            assert_eq!(after - before, 0, "{solver:?} allocated {} times", after - before);
        }
    }
}
