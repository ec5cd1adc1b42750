//! `#[repr(C)]` payload types shared by every process (and by foreign-language clients).
//!
//! Every type:
//! * is `#[repr(C)]` (or `#[repr(transparent)]` over a `#[repr(C)]` type), has no implicit
//!   padding (explicit `_reserved` fields instead) and a compile-time size check;
//! * implements [`ZeroCopySend`] with an explicit, versioned `type_name` (`wheretomap::...::v1`),
//!   which iceoryx2 stores in the service's static config and compares when a port opens
//!   the service, so a client with a different layout cannot connect;
//! * carries a `version` field equal to its `VERSION` constant (except [`IpcCell`]) so a reader
//!   can reject a sample written by a different build, and a zero version (the all-zero
//!   pattern a freshly zeroed sample has) is never valid.
//!
//! The byte-by-byte layouts are documented in `docs/ipc-layout.md`; `tests/layout.rs` checks
//! that documentation against `offset_of!`.

use core::mem::{MaybeUninit, align_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use wtm_belief::BeliefCell;

/// Capacity of [`CopterMeasurement::cells`]: a 20 m x 20 m footprint at 0.2 m resolution is
/// 10,000 cells; rounded up to the next power of two.
pub const MAX_CELLS_PER_MEASUREMENT: usize = 16384;
/// Capacity of [`RoverPath::cells`] (grid cell indices along the path).
pub const MAX_PATH_CELLS: usize = 8192;
/// Capacity of [`CopterPlan::observations`].
pub const MAX_IMAGES: usize = 16;
/// Capacity of [`CopterPlan::flight_path`]: take-off, one waypoint per image, landing.
pub const MAX_FLIGHT_POINTS: usize = MAX_IMAGES + 2;

/// Marker for payloads whose all-zero bit pattern is a valid value (only integers, floats and
/// arrays of them). Used to initialise large loaned samples in place without building them on
/// the stack (see [`crate::loan_zeroed`]).
///
/// # Safety
/// Implement only for `#[repr(C)]` types made exclusively of integer and float fields (or
/// arrays / `#[repr(C)]` structs of those), for which all-zero bytes are a valid value.
pub unsafe trait ZeroInit: Sized {}

/// A heap copy of a payload, all zero: a process's own slot for a large payload it keeps
/// across wake-ups (allocated once at start-up, written by copy afterwards), built on the
/// heap directly rather than on the stack.
pub fn boxed_zeroed<T: ZeroInit>() -> Box<T> {
    // (`Box::new_zeroed` would do this, but it is newer than the workspace's MSRV.)
    let layout = std::alloc::Layout::new::<T>();
    if layout.size() == 0 {
        // SAFETY: `T: ZeroInit`: all-zero bytes (here, none) are a valid `T`.
        return Box::new(unsafe { std::mem::zeroed() });
    }
    // SAFETY: the layout has a non-zero size.
    let ptr = unsafe { std::alloc::alloc_zeroed(layout) }.cast::<T>();
    if ptr.is_null() {
        std::alloc::handle_alloc_error(layout);
    }
    // SAFETY: `ptr` comes from the global allocator with `T`'s layout, as `Box` requires, and
    // its all-zero bytes are a valid `T` (`T: ZeroInit`).
    unsafe { Box::from_raw(ptr) }
}

/// A versioned payload: the reader checks [`Versioned::payload_version`] against
/// [`Versioned::VERSION`] before trusting the rest of the payload.
pub trait Versioned {
    /// The layout version this build writes and accepts.
    const VERSION: u32;
    /// The version stored in this instance.
    fn payload_version(&self) -> u32;
    /// True when the stored version is the one this build understands.
    fn is_current_version(&self) -> bool {
        self.payload_version() == Self::VERSION
    }
}

macro_rules! versioned {
    ($t:ty, $v:expr) => {
        impl $t {
            /// The layout version of this type; bumped (together with the `type_name`) on any
            /// layout change.
            pub const VERSION: u32 = $v;
        }
        impl Versioned for $t {
            const VERSION: u32 = $v;
            fn payload_version(&self) -> u32 {
                self.version
            }
        }
    };
}

// ---------------------------------------------------------------------------------------------
// belief
// ---------------------------------------------------------------------------------------------

/// One belief grid cell as it travels in shared memory: `#[repr(transparent)]` over
/// [`wtm_belief::BeliefCell`] (`{ mean: f32, var: f32, corr_sd: f32 }`, 12 bytes, align 4),
/// interleaved per cell, so a received
/// `&[IpcCell]` can be viewed as `&[BeliefCell]` without copying ([`cells_as_belief`]).
#[repr(transparent)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IpcCell(pub BeliefCell);

// SAFETY: `IpcCell` is `#[repr(transparent)]` over `BeliefCell`, which is `#[repr(C)]` with three
// `f32` fields: no pointers, no padding, valid for any bit pattern that is three f32s. The derive
// macro cannot be used because it insists on `#[repr(C)]` and on `BeliefCell: ZeroCopySend`
// (wtm-belief does not depend on iceoryx2).
unsafe impl ZeroCopySend for IpcCell {
    unsafe fn type_name() -> &'static str {
        "wheretomap::belief::Cell::v2"
    }
}
// SAFETY: three f32 fields; all-zero is (0.0, 0.0, 0.0).
unsafe impl ZeroInit for IpcCell {}

/// Views received cells as the belief crate's cell type (zero-copy).
pub fn cells_as_belief(cells: &[IpcCell]) -> &[BeliefCell] {
    // SAFETY: IpcCell is #[repr(transparent)] over BeliefCell: same size, alignment and
    // validity, so a slice of one is a slice of the other with the same length.
    unsafe { core::slice::from_raw_parts(cells.as_ptr().cast::<BeliefCell>(), cells.len()) }
}

/// Views belief cells as IPC cells (zero-copy), e.g. to `write_from_slice` them into a sample.
pub fn belief_as_cells(cells: &[BeliefCell]) -> &[IpcCell] {
    // SAFETY: see `cells_as_belief`.
    unsafe { core::slice::from_raw_parts(cells.as_ptr().cast::<IpcCell>(), cells.len()) }
}

/// Writes `src` into a loaned, uninitialised cell slice in place. Returns `false` (writing
/// nothing) when the lengths differ; on `true` every element of `dst` is initialised.
pub fn write_cells(dst: &mut [MaybeUninit<IpcCell>], src: &[BeliefCell]) -> bool {
    if dst.len() != src.len() {
        return false;
    }
    for (d, s) in dst.iter_mut().zip(src) {
        d.write(IpcCell(*s));
    }
    true
}

/// Fills a loaned, uninitialised cell slice in place from `f(index)`; afterwards every element
/// of `dst` is initialised.
pub fn fill_cells(dst: &mut [MaybeUninit<IpcCell>], mut f: impl FnMut(usize) -> BeliefCell) {
    for (i, d) in dst.iter_mut().enumerate() {
        d.write(IpcCell(f(i)));
    }
}

/// User header of the belief slice services (`wheretomap/belief`,
/// `wheretomap/predicted_belief`). The payload is `[IpcCell]` of `width * height` cells,
/// row-major (`index = row * width + col`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::belief::BeliefHeader::v1")]
pub struct BeliefHeader {
    /// Must equal [`BeliefHeader::VERSION`].
    pub version: u32,
    /// 1 when this is a predicted belief (answer to a copter plan), 0 for a fused belief.
    pub predicted: u32,
    /// Sequence number of this belief, strictly increasing per publisher, starting at 1.
    pub seq: u64,
    /// Sequence of the last copter measurement fused into it (0: prior only).
    pub source_measurement_seq: u64,
    /// Sequence of the copter plan it was predicted from (0 if not predicted).
    pub plan_seq: u64,
    /// Grid width in cells (columns).
    pub width: u32,
    /// Grid height in cells (rows).
    pub height: u32,
    /// Cell side in metres.
    pub resolution_m: f32,
    /// World x of the grid origin (corner of cell 0) in metres.
    pub origin_x_m: f32,
    /// World y of the grid origin in metres.
    pub origin_y_m: f32,
    /// Always 0; keeps the size a multiple of 8 without implicit padding.
    pub _reserved: u32,
}
versioned!(BeliefHeader, 1);

impl BeliefHeader {
    /// Number of cells the payload slice must have.
    pub fn cell_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

// ---------------------------------------------------------------------------------------------
// measurements
// ---------------------------------------------------------------------------------------------

/// One measured grid cell of a copter image.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::measurement::MeasuredCell::v1")]
pub struct MeasuredCell {
    /// Row-major grid index of the cell.
    pub index: u32,
    /// Measured localizability index of the cell.
    pub reading: f32,
    /// Measurement noise variance of this reading.
    pub noise_var: f32,
}
// SAFETY: integers and floats only.
unsafe impl ZeroInit for MeasuredCell {}

/// One copter image reduced to per-cell readings (service `wheretomap/measurements`).
/// About 192 KiB: loan it uninitialised ([`crate::loan_zeroed`]) and write it in place.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("wheretomap::measurement::CopterMeasurement::v1")]
pub struct CopterMeasurement {
    /// Must equal [`CopterMeasurement::VERSION`].
    pub version: u32,
    /// Camera preset identifier.
    pub camera_id: u32,
    /// Measurement sequence, strictly increasing per injector, starting at 1.
    pub seq: u64,
    /// Camera position x in metres.
    pub x_m: f32,
    /// Camera position y in metres.
    pub y_m: f32,
    /// Camera altitude z in metres.
    pub z_m: f32,
    /// Camera yaw in radians.
    pub yaw_rad: f32,
    /// Noise variance `w` at the reference altitude.
    pub noise_var: f32,
    /// Number of valid entries in `cells` (`<= MAX_CELLS_PER_MEASUREMENT`).
    pub cell_count: u32,
    /// Per-cell readings; only the first `cell_count` are meaningful.
    pub cells: [MeasuredCell; MAX_CELLS_PER_MEASUREMENT],
}
versioned!(CopterMeasurement, 1);
// SAFETY: integers, floats and an array of a ZeroInit struct.
unsafe impl ZeroInit for CopterMeasurement {}

impl CopterMeasurement {
    /// The valid cells (`cells[..cell_count]`, clamped to the capacity).
    pub fn valid_cells(&self) -> &[MeasuredCell] {
        let n = (self.cell_count as usize).min(MAX_CELLS_PER_MEASUREMENT);
        &self.cells[..n]
    }
}

/// Reasons in [`MeasurementAck::reason`].
pub mod ack_reason {
    /// Fused.
    pub const OK: u32 = 0;
    /// Wrong payload version.
    pub const BAD_VERSION: u32 = 1;
    /// Sequence not newer than the last fused one (duplicate or out of order).
    pub const OUT_OF_ORDER: u32 = 2;
    /// A cell index outside the grid or `cell_count` above the capacity.
    pub const OUT_OF_BOUNDS: u32 = 3;
    /// Non-finite or non-positive noise.
    pub const BAD_NOISE: u32 = 4;
    /// A non-finite reading.
    pub const BAD_READING: u32 = 5;
    /// The camera pose is outside the map or its altitude outside the copter's range.
    pub const BAD_POSE: u32 = 6;
    /// Already fused (a resend): acknowledged as accepted, not fused again.
    pub const DUPLICATE: u32 = 7;
    /// No readings, or an unknown camera.
    pub const EMPTY: u32 = 8;

    /// A short name of a reason, for logs and status.
    pub fn name(reason: u32) -> &'static str {
        match reason {
            OK => "ok",
            BAD_VERSION => "bad payload version",
            OUT_OF_ORDER => "sequence gap (out of order)",
            OUT_OF_BOUNDS => "cell outside the map",
            BAD_NOISE => "noise variance not positive and finite",
            BAD_READING => "reading not finite",
            BAD_POSE => "camera pose outside the map or altitude range",
            DUPLICATE => "duplicate (already fused)",
            EMPTY => "no readings or unknown camera",
            _ => "unknown reason",
        }
    }
}

/// Answer of map-fusion to one measurement (service `wheretomap/measurement_ack`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::measurement::MeasurementAck::v1")]
pub struct MeasurementAck {
    /// Must equal [`MeasurementAck::VERSION`].
    pub version: u32,
    /// 1 when fused, 0 when rejected.
    pub accepted: u32,
    /// Sequence of the acknowledged measurement.
    pub seq: u64,
    /// One of [`ack_reason`].
    pub reason: u32,
    /// Always 0.
    pub _reserved: u32,
}
versioned!(MeasurementAck, 1);
// SAFETY: integer fields only; all-zero is a valid (if not current-version) ack.
unsafe impl ZeroInit for MeasurementAck {}

// ---------------------------------------------------------------------------------------------
// plans
// ---------------------------------------------------------------------------------------------

/// Values of [`RoverPath::status`] and [`CopterPlan::status`].
pub mod plan_status {
    /// A valid plan.
    pub const OK: u32 = 0;
    /// No feasible path / plan exists.
    pub const INFEASIBLE: u32 = 1;
    /// The result exceeded the fixed capacity and was truncated.
    pub const TRUNCATED: u32 = 2;
    /// The planner failed (bad input).
    pub const ERROR: u32 = 3;
}

/// The rover path planned on one belief (service `wheretomap/rover_path`). About 32 KiB.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("wheretomap::plan::RoverPath::v1")]
pub struct RoverPath {
    /// Must equal [`RoverPath::VERSION`].
    pub version: u32,
    /// 1 when planned on a predicted belief.
    pub predicted: u32,
    /// Path sequence, strictly increasing per publisher.
    pub seq: u64,
    /// `seq` of the belief it was planned on.
    pub belief_seq: u64,
    /// `plan_seq` of that belief (copter plan of the predicted belief, 0 if none).
    pub belief_plan_seq: u64,
    /// M: mean cost of the path.
    pub mean_m: f64,
    /// V: variance of the path cost.
    pub var: f64,
    /// J: the hyper-belief cost that was minimised.
    pub j: f64,
    /// Planner surrogate objective if one is used (else equal to `j`).
    pub surrogate_j: f64,
    /// Always 0; room for one more 8-byte figure.
    pub _reserved: u64,
    /// One of [`plan_status`].
    pub status: u32,
    /// Number of valid entries in `cells`.
    pub len: u32,
    /// Row-major grid indices from start to goal; only `cells[..len]` is meaningful.
    pub cells: [u32; MAX_PATH_CELLS],
}
versioned!(RoverPath, 1);
// SAFETY: integers and floats only.
unsafe impl ZeroInit for RoverPath {}

impl RoverPath {
    /// The valid path cells (`cells[..len]`, clamped to the capacity).
    pub fn path(&self) -> &[u32] {
        &self.cells[..(self.len as usize).min(MAX_PATH_CELLS)]
    }
}

/// One planned copter image. `f64` like the planner's, so a predicted belief made from a
/// received plan is bit-identical to one made in a single process.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::plan::Observation::v2")]
pub struct Observation {
    /// Camera x in metres.
    pub x_m: f64,
    /// Camera y in metres.
    pub y_m: f64,
    /// Camera altitude in metres.
    pub z_m: f64,
    /// Side of the square ground footprint in metres.
    pub footprint_side_m: f64,
    /// Noise variance of the image at this altitude.
    pub noise_var: f64,
}
// SAFETY: floats only.
unsafe impl ZeroInit for Observation {}

/// The copter's observation plan for one rover path (service `wheretomap/copter_plan`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("wheretomap::plan::CopterPlan::v2")]
pub struct CopterPlan {
    /// Must equal [`CopterPlan::VERSION`].
    pub version: u32,
    /// Number of valid `observations`.
    pub count: u32,
    /// Plan sequence, strictly increasing per publisher.
    pub seq: u64,
    /// `seq` of the rover path it was planned for.
    pub rover_path_seq: u64,
    /// `seq` of the belief that rover path used.
    pub belief_seq: u64,
    /// Value of the plan (expected reduction of J).
    pub value: f64,
    /// Planned images; only `observations[..count]` is meaningful.
    pub observations: [Observation; MAX_IMAGES],
    /// Number of valid `flight_path` points.
    pub flight_len: u32,
    /// One of [`plan_status`].
    pub status: u32,
    /// Length of the flight path in metres.
    pub flight_length_m: f64,
    /// Flight path waypoints `[x, y, z]` in metres; only `flight_path[..flight_len]`.
    pub flight_path: [[f64; 3]; MAX_FLIGHT_POINTS],
    /// One of [`iteration_state`]: whether the rover-copter iteration goes on after this plan.
    pub iteration_state: u32,
    /// Plans made in this iteration, this one included.
    pub iteration: u32,
}
versioned!(CopterPlan, 2);

/// Values of [`CopterPlan::iteration_state`].
pub mod iteration_state {
    /// The plan changed: map-fusion answers it with a predicted belief, rover-nav replans.
    pub const CONTINUE: u32 = 0;
    /// The plan equals the previous one: the iteration has converged; nothing answers it.
    pub const CONVERGED: u32 = 1;
    /// The iteration cap was reached: this (re-announced) plan is final.
    pub const CAP_REACHED: u32 = 2;
}
// SAFETY: integers and floats only.
unsafe impl ZeroInit for CopterPlan {}

impl CopterPlan {
    /// The valid observations.
    pub fn planned(&self) -> &[Observation] {
        &self.observations[..(self.count as usize).min(MAX_IMAGES)]
    }
    /// The valid flight path points.
    pub fn flight(&self) -> &[[f64; 3]] {
        &self.flight_path[..(self.flight_len as usize).min(MAX_FLIGHT_POINTS)]
    }
}

// ---------------------------------------------------------------------------------------------
// heartbeat
// ---------------------------------------------------------------------------------------------

/// Values of [`Heartbeat::process_id`].
pub mod process_id {
    /// The supervisor.
    pub const SUPERVISOR: u32 = 0;
    /// map-fusion.
    pub const MAP_FUSION: u32 = 1;
    /// rover-nav.
    pub const ROVER_NAV: u32 = 2;
    /// copter-sched.
    pub const COPTER_SCHED: u32 = 3;
    /// rover-drive (the campaign's rover).
    pub const ROVER_DRIVE: u32 = 4;
}

/// Values of [`Heartbeat::state`].
pub mod process_state {
    /// Initialising (building buffers, opening services).
    pub const STARTING: u32 = 0;
    /// Waiting for input.
    pub const IDLE: u32 = 1;
    /// Working on a cycle.
    pub const BUSY: u32 = 2;
    /// Shutting down.
    pub const STOPPING: u32 = 3;
    /// An unrecoverable error; about to exit.
    pub const FAULT: u32 = 4;
}

/// Liveness and load figures of one process (service `wheretomap/heartbeat`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::health::Heartbeat::v3")]
pub struct Heartbeat {
    /// Must equal [`Heartbeat::VERSION`].
    pub version: u32,
    /// One of [`process_id`].
    pub process_id: u32,
    /// OS process id.
    pub pid: u32,
    /// One of [`process_state`].
    pub state: u32,
    /// Completed work cycles since start.
    pub cycle_count: u64,
    /// Longest cycle since start, nanoseconds.
    pub worst_cycle_ns: u64,
    /// Last cycle, nanoseconds.
    pub last_cycle_ns: u64,
    /// System-heap allocations since start-up finished, the harness's own heartbeat sends
    /// excluded: 0 in steady state. (iceoryx2 0.10's one `Rc` per loaned sample is served by
    /// the fixed block pool of `wtm_runtime::alloc` after start-up; see
    /// `pool_allocations_since_startup`.)
    pub allocations_since_startup: u64,
    /// Measurements fused (map-fusion; 0 elsewhere).
    pub measurements_fused: u64,
    /// Measurements rejected (map-fusion; 0 elsewhere).
    pub measurements_rejected: u64,
    /// Samples the process loaned from its publishers since start-up finished (through
    /// [`crate::send_belief_with`], [`crate::loan_zeroed`]; heartbeats excluded).
    pub loans_since_startup: u64,
    /// Allocations the fixed block pool served since start-up finished, heartbeats
    /// excluded: with iceoryx2 0.10 it equals `loans_since_startup` in steady state.
    pub pool_allocations_since_startup: u64,
    /// The most pool blocks the process ever held at once (the pool has
    /// `wtm_runtime::alloc::POOL_BLOCKS`).
    pub pool_high_water: u64,
}
versioned!(Heartbeat, 3);

// ---------------------------------------------------------------------------------------------
// supervisor status
// ---------------------------------------------------------------------------------------------

/// Capacity of [`SupervisorStatus::processes`].
pub const MAX_SUPERVISED: usize = 8;
/// Capacity of [`SupervisedProcess::name`] (bytes, UTF-8, not NUL-terminated).
pub const MAX_PROCESS_NAME: usize = 32;

/// Values of [`SupervisedProcess::state`].
pub mod supervised_state {
    /// Not running and not to be restarted (stopped by the supervisor).
    pub const STOPPED: u32 = 0;
    /// Spawned, no heartbeat yet.
    pub const STARTING: u32 = 1;
    /// Heartbeating within its deadline.
    pub const RUNNING: u32 = 2;
    /// Died (crash, hang, exit); waiting for its restart backoff.
    pub const BACKOFF: u32 = 3;
    /// Restart limit reached; given up.
    pub const FAILED: u32 = 4;
    /// Being stopped (SIGTERM sent).
    pub const STOPPING: u32 = 5;
}

/// One supervised process in [`SupervisorStatus`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::health::SupervisedProcess::v3")]
pub struct SupervisedProcess {
    /// Index in the configured process list.
    pub index: u32,
    /// One of [`supervised_state`].
    pub state: u32,
    /// OS pid of the current instance (0 when none).
    pub pid: u32,
    /// Restarts so far.
    pub restarts: u32,
    /// Exit code of the last death (-1 when none or killed by a signal).
    pub last_exit_code: i32,
    /// Signal that ended the last instance (0 when none).
    pub last_exit_signal: i32,
    /// Time since the last heartbeat, ns (`u64::MAX` when none received yet).
    pub since_heartbeat_ns: u64,
    /// Time until the pending restart, ns (0 unless `BACKOFF`).
    pub restart_in_ns: u64,
    /// 1 when `heartbeat` holds a received heartbeat.
    pub has_heartbeat: u32,
    /// Valid bytes of `name`.
    pub name_len: u32,
    /// Process name, UTF-8, first `name_len` bytes valid.
    pub name: [u8; MAX_PROCESS_NAME],
    /// The last heartbeat of the current or last instance.
    pub heartbeat: Heartbeat,
}

/// The supervisor's view of the set (service `wheretomap/supervisor_status`), published
/// periodically and on every state change.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::health::SupervisorStatus::v3")]
pub struct SupervisorStatus {
    /// Must equal [`SupervisorStatus::VERSION`].
    pub version: u32,
    /// Valid entries of `processes`.
    pub count: u32,
    /// Status sequence (from 1).
    pub seq: u64,
    /// Time since the supervisor started, ns.
    pub uptime_ns: u64,
    /// OS pid of the supervisor.
    pub supervisor_pid: u32,
    /// 1 while the supervisor is shutting the set down.
    pub stopping: u32,
    /// Restarts of all processes.
    pub total_restarts: u64,
    /// First `count` entries valid.
    pub processes: [SupervisedProcess; MAX_SUPERVISED],
}
versioned!(SupervisorStatus, 3);

// ---------------------------------------------------------------------------------------------
// layout checks
// ---------------------------------------------------------------------------------------------

const _: () = assert!(size_of::<IpcCell>() == 12 && align_of::<IpcCell>() == 4);
const _: () = assert!(size_of::<BeliefCell>() == size_of::<IpcCell>());
const _: () = assert!(size_of::<BeliefHeader>() == 56 && align_of::<BeliefHeader>() == 8);
const _: () = assert!(size_of::<MeasuredCell>() == 12 && align_of::<MeasuredCell>() == 4);
const _: () = assert!(size_of::<CopterMeasurement>() == 196_648 && align_of::<CopterMeasurement>() == 8);
const _: () = assert!(size_of::<MeasurementAck>() == 24 && align_of::<MeasurementAck>() == 8);
const _: () = assert!(size_of::<RoverPath>() == 32_848 && align_of::<RoverPath>() == 8);
const _: () = assert!(size_of::<Observation>() == 40 && align_of::<Observation>() == 8);
const _: () = assert!(size_of::<CopterPlan>() == 1136 && align_of::<CopterPlan>() == 8);
const _: () = assert!(size_of::<Heartbeat>() == 88 && align_of::<Heartbeat>() == 8);
const _: () = assert!(size_of::<SupervisedProcess>() == 168 && align_of::<SupervisedProcess>() == 8);
const _: () = assert!(
    size_of::<SupervisorStatus>() == 40 + 168 * MAX_SUPERVISED && align_of::<SupervisorStatus>() == 8
);
