//! The payload layouts documented in docs/ipc-layout.md, checked field by field.

use core::mem::{align_of, offset_of, size_of};

use wtm_ipc::iceoryx2::prelude::ZeroCopySend;
use wtm_ipc::*;

macro_rules! layout {
    ($t:ty, size $size:expr, align $align:expr, [$($f:ident @ $off:expr),* $(,)?]) => {{
        assert_eq!(size_of::<$t>(), $size, "size of {}", stringify!($t));
        assert_eq!(align_of::<$t>(), $align, "align of {}", stringify!($t));
        $( assert_eq!(offset_of!($t, $f), $off, "{}::{}", stringify!($t), stringify!($f)); )*
    }};
}

#[test]
fn layouts_match_the_documentation() {
    layout!(IpcCell, size 12, align 4, []);
    layout!(wtm_belief::BeliefCell, size 12, align 4, [mean @ 0, var @ 4, corr_sd @ 8]);
    assert_eq!(wtm_belief::CELL_BYTES, size_of::<IpcCell>(), "the fingerprint hashes the cell's bytes");
    layout!(BeliefHeader, size 56, align 8, [
        version @ 0, predicted @ 4, seq @ 8, source_measurement_seq @ 16, plan_seq @ 24,
        width @ 32, height @ 36, resolution_m @ 40, origin_x_m @ 44, origin_y_m @ 48, _reserved @ 52,
    ]);
    layout!(MeasuredCell, size 12, align 4, [index @ 0, reading @ 4, noise_var @ 8]);
    layout!(CopterMeasurement, size 196_648, align 8, [
        version @ 0, camera_id @ 4, seq @ 8, x_m @ 16, y_m @ 20, z_m @ 24, yaw_rad @ 28,
        noise_var @ 32, cell_count @ 36, cells @ 40,
    ]);
    layout!(MeasurementAck, size 24, align 8, [version @ 0, accepted @ 4, seq @ 8, reason @ 16, _reserved @ 20]);
    layout!(RoverPath, size 32_864, align 8, [
        version @ 0, predicted @ 4, seq @ 8, belief_seq @ 16, belief_plan_seq @ 24, mean_m @ 32,
        var @ 40, var_plan @ 48, j @ 56, j_plan @ 64, paper_j @ 72, surrogate_j @ 80, status @ 88,
        len @ 92, cells @ 96,
    ]);
    layout!(Observation, size 40, align 8, [x_m @ 0, y_m @ 8, z_m @ 16, footprint_side_m @ 24, noise_var @ 32]);
    layout!(CopterPlan, size 1136, align 8, [
        version @ 0, count @ 4, seq @ 8, rover_path_seq @ 16, belief_seq @ 24, value @ 32,
        observations @ 40, flight_len @ 680, status @ 684, flight_length_m @ 688, flight_path @ 696,
        iteration_state @ 1128, iteration @ 1132,
    ]);
    layout!(Heartbeat, size 88, align 8, [
        version @ 0, process_id @ 4, pid @ 8, state @ 12, cycle_count @ 16, worst_cycle_ns @ 24,
        last_cycle_ns @ 32, allocations_since_startup @ 40, measurements_fused @ 48,
        measurements_rejected @ 56, loans_since_startup @ 64, pool_allocations_since_startup @ 72,
        pool_high_water @ 80,
    ]);
    assert_eq!(MAX_CELLS_PER_MEASUREMENT, 16384);
    assert_eq!(MAX_PATH_CELLS, 8192);
    assert_eq!(MAX_IMAGES, 16);
    assert_eq!(MAX_FLIGHT_POINTS, 18);
}

#[test]
fn type_names_are_explicit_and_versioned() {
    let names = unsafe {
        [
            <IpcCell as ZeroCopySend>::type_name(),
            <BeliefHeader as ZeroCopySend>::type_name(),
            <MeasuredCell as ZeroCopySend>::type_name(),
            <CopterMeasurement as ZeroCopySend>::type_name(),
            <MeasurementAck as ZeroCopySend>::type_name(),
            <RoverPath as ZeroCopySend>::type_name(),
            <Observation as ZeroCopySend>::type_name(),
            <CopterPlan as ZeroCopySend>::type_name(),
            <Heartbeat as ZeroCopySend>::type_name(),
        ]
    };
    assert_eq!(names[0], format!("wheretomap::belief::Cell::v{}", IpcCell::VERSION));
    assert_eq!(names[1], format!("wheretomap::belief::BeliefHeader::v{}", BeliefHeader::VERSION));
    assert_eq!(names[5], format!("wheretomap::plan::RoverPath::v{}", RoverPath::VERSION));
    for n in names {
        let version = n.rsplit("::v").next().and_then(|v| v.parse::<u32>().ok());
        assert!(n.starts_with("wheretomap::") && version.is_some(), "{n}");
    }
    assert_eq!((IpcCell::VERSION, BeliefHeader::VERSION, RoverPath::VERSION), (2, 2, 2));
    assert_eq!(CopterPlan::VERSION, 2, "the plan's type name and version move together");
    assert!(names[6].ends_with("::v2") && names[7].ends_with("::v2"));
    assert!(!BeliefHeader::default().is_current_version(), "a zeroed header must be rejected");
}

#[test]
fn cell_views_are_zero_copy() {
    let cells = [wtm_belief::BeliefCell::prior(1.0, 2.0), wtm_belief::BeliefCell::prior(3.0, 4.0)];
    let ipc = belief_as_cells(&cells);
    assert_eq!(ipc.as_ptr() as usize, cells.as_ptr() as usize);
    assert_eq!(cells_as_belief(ipc), &cells);
    let mut dst = [core::mem::MaybeUninit::<IpcCell>::uninit(); 2];
    assert!(write_cells(&mut dst, &cells));
    assert!(!write_cells(&mut dst[..1], &cells));
}

/// `boxed_zeroed` gives an all-zero payload on the heap (a 32 KiB one, which a stack copy
/// would not need to be).
#[test]
fn boxed_zeroed_is_all_zero() {
    let p = wtm_ipc::boxed_zeroed::<wtm_ipc::RoverPath>();
    assert_eq!((p.version, p.seq, p.len, p.status), (0, 0, 0, 0));
    assert!(p.cells.iter().all(|&c| c == 0));
    assert_eq!((p.mean_m, p.j), (0.0, 0.0));
}
