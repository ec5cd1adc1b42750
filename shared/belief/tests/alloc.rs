//! Fusing a measurement (`fuse_readings`) allocates nothing after one warm-up call, counted
//! by wtm_runtime's counting global allocator (thread probe). Debug and release.

wtm_runtime::install_counting_allocator!();

use wtm_belief::{BeliefCell, CellReading, Grid, fuse_readings};
use wtm_runtime::alloc::{AllocationProbe, counting_installed};

#[test]
fn fusing_a_measurement_allocates_nothing() {
    assert!(counting_installed(), "the counting allocator is not the global allocator");
    let grid = Grid::new(800, 800, 0.2).expect("grid");
    let mut cells = vec![BeliefCell::prior(1.0, 1.0); grid.cells()];
    // The largest measurement the measurement payload holds: 16384 cells (a 128 x 128 block).
    let readings: Vec<CellReading> = (0..16_384u32)
        .map(|k| CellReading {
            index: grid.index(300 + k % 128, 300 + k / 128),
            value: 0.5 + (k % 7) as f32 * 0.1,
            noise_var: 0.1,
        })
        .collect();
    fuse_readings(&mut cells, &readings).expect("warm-up");
    let probe = AllocationProbe::thread();
    let fused = fuse_readings(&mut cells, &readings).expect("fuse");
    let n = probe.allocations();
    assert_eq!(fused, readings.len());
    assert_eq!(n, 0, "fuse_readings allocated {n} times");
    // A refused measurement leaves the belief untouched and allocates nothing either.
    let mut bad = readings.clone();
    bad[100].index = u32::MAX;
    let probe = AllocationProbe::thread();
    assert!(fuse_readings(&mut cells, &bad).is_err());
    assert_eq!(probe.allocations(), 0, "a refused measurement allocated");
}
