//! `#[repr(C)]` payload types shared by every process (and by foreign-language clients).
//!
//! Every type:
//! * is `#[repr(C)]` (or `#[repr(transparent)]` over a `#[repr(C)]` type), has no implicit
//!   padding (explicit `_reserved` fields instead) and a compile-time size check;
//! * implements [`ZeroCopySend`] with an explicit, versioned `type_name` (`wheretomap::...::vN`),
//!   which iceoryx2 stores in the service's static config and compares when a port opens
//!   the service, so a client with a different layout cannot connect;
//! * carries a `version` field equal to its `VERSION` constant (except [`IpcCell`]) so a reader
//!   can reject a sample written by a different build, and a zero version (the all-zero
//!   pattern a freshly zeroed sample has) is never valid.
//!
//! The byte-by-byte layouts, and the rules of the measurement sequence, are documented in
//! `docs/ipc-layout.md`; `tests/layout_doc.rs` parses that document and checks every number
//! in it against this code (`offset_of!`, `size_of`, the type names, versions, enum values
//! and the services' QoS).

use core::mem::{MaybeUninit, align_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use wtm_belief::BeliefCell;

// The capacities of [`CopterMeasurement::cells`], [`RoverPath::cells`] and
// [`CopterPlan::observations`], shared with the planners and the scenario reader.
pub use wtm_common::{MAX_CELLS_PER_MEASUREMENT, MAX_IMAGES, MAX_PATH_CELLS};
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

impl IpcCell {
    /// The layout version of the cell: the `::vN` of its type name (the cell has no version
    /// field of its own; [`BeliefHeader::VERSION`] moves with it).
    pub const VERSION: u32 = 2;
}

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
/// row-major with `iy` as the row (`index = iy * width + ix`), row 0 the southern edge; cell
/// `(ix, iy)` has its centre at `origin + ((ix + 0.5) res, (iy + 0.5) res)` in the map frame
/// (x east, y north).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::belief::BeliefHeader::v2")]
pub struct BeliefHeader {
    /// Must equal [`BeliefHeader::VERSION`].
    pub version: u32,
    /// 1 when this is a predicted belief (answer to a copter plan), 0 for a fused belief.
    pub predicted: u32,
    /// Sequence number of this belief. Fused and predicted beliefs share one counter, which
    /// only grows, across map-fusion restarts too: an instance starts at `CLOCK_MONOTONIC` in
    /// microseconds (so above any earlier instance's) and adds 1 per belief published. Not
    /// from 1; compare, do not count.
    pub seq: u64,
    /// The last measurement seq decided when this belief was published: every seq up to it is
    /// decided (fused or rejected) and the fused ones are in this belief (0: none, the
    /// prior). A rejection publishes no belief, so the seq map-fusion expects next is this + 1
    /// or more: [`MeasurementAck::next_seq`] and map-fusion's
    /// [`Heartbeat::next_measurement_seq`] are always current.
    pub source_measurement_seq: u64,
    /// Sequence of the copter plan it was predicted from (0 if not predicted).
    pub plan_seq: u64,
    /// Grid width in cells (columns).
    pub width: u32,
    /// Grid height in cells (rows).
    pub height: u32,
    /// Cell side in metres.
    pub resolution_m: f32,
    /// Map-frame x of the grid's south-west (bottom-left) corner, the outer corner of cell 0,
    /// in metres (0 for a scenario's own map).
    pub origin_x_m: f32,
    /// Map-frame y of that corner, in metres.
    pub origin_y_m: f32,
    /// Always 0; keeps the size a multiple of 8 without implicit padding.
    pub _reserved: u32,
}
versioned!(BeliefHeader, 2);
// SAFETY: integers and floats only.
unsafe impl ZeroInit for BeliefHeader {}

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
    /// Row-major grid index of the cell (`iy * width + ix`, row 0 the southern edge).
    pub index: u32,
    /// Measured localizability index of the cell.
    pub reading: f32,
    /// Noise variance of this reading: the image's `noise_var` times the cell's texture
    /// factor, or more (a reading may be less confident than the camera model, never more).
    pub noise_var: f32,
}
// SAFETY: integers and floats only.
unsafe impl ZeroInit for MeasuredCell {}

/// One copter image reduced to per-cell readings (service `wheretomap/measurements`).
/// About 192 KiB: loan it uninitialised ([`crate::loan_zeroed`]) and write it in place.
///
/// The sequence rules (docs/ipc-layout.md, "Measurement sequence"): one sequence for the
/// whole set, shared by every sender; map-fusion decides each `seq` once, in order, starting
/// at 1; `seq` 0 asks for the next one.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("wheretomap::measurement::CopterMeasurement::v1")]
pub struct CopterMeasurement {
    /// Must equal [`CopterMeasurement::VERSION`].
    pub version: u32,
    /// The camera preset: its position in the scenario's `[[cameras]]` list, from 0.
    pub camera_id: u32,
    /// Measurement sequence number (see the type's docs); 0 is a query for the next one.
    pub seq: u64,
    /// Camera position x in metres (map frame: x east from the south-west corner).
    pub x_m: f32,
    /// Camera position y in metres (map frame: y north from the south-west corner).
    pub y_m: f32,
    /// Camera altitude z in metres above the ground.
    pub z_m: f32,
    /// Heading of the footprint's edges in radians (0: axis-aligned).
    pub yaw_rad: f32,
    /// The camera model's noise variance `w` at this image's altitude `z_m`
    /// (`w = w_ref (gsd(z) / gsd_ref)^2`), before per-cell texture factors.
    pub noise_var: f32,
    /// Number of valid entries in `cells` (`1..=MAX_CELLS_PER_MEASUREMENT`).
    pub cell_count: u32,
    /// Per-cell readings in strictly increasing index order, each cell's centre inside the
    /// footprint of the stated pose; only the first `cell_count` are meaningful.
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

/// A `u32` on the wire that is not one of an enum's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{value} is not a valid {what}")]
pub struct UnknownValue {
    /// The enum.
    pub what: &'static str,
    /// The value found.
    pub value: u32,
}

macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        $name:ident, $what:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal, $wire_name:literal, $text:literal; )*
        }
    ) => {
        $(#[$meta])*
        #[repr(u32)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $value, )*
        }

        impl $name {
            /// Every value, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$variant),*];

            /// The value on the wire.
            pub const fn wire(self) -> u32 {
                self as u32
            }

            /// The upper-case name used in docs/ipc-layout.md.
            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $wire_name, )*
                }
            }

            /// A short human description.
            pub const fn describe(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )*
                }
            }
        }

        impl TryFrom<u32> for $name {
            type Error = UnknownValue;
            fn try_from(value: u32) -> Result<Self, UnknownValue> {
                match value {
                    $( $value => Ok($name::$variant), )*
                    _ => Err(UnknownValue { what: $what, value }),
                }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.describe())
            }
        }
    };
}
pub(crate) use wire_enum;

wire_enum! {
    /// What map-fusion did with a measurement ([`MeasurementAck::status`]).
    AckStatus, "ack status" {
        /// Fused now; the seq is decided.
        Fused = 1, "FUSED", "fused";
        /// A resend of the measurement already fused with this seq (same contents): not fused
        /// again.
        AlreadyFused = 2, "ALREADY_FUSED", "already fused (a resend)";
        /// Refused for good, with a reason; never fused. If its seq was `next_seq` and its
        /// version was right, that seq is decided (used up): the next measurement takes the
        /// following one.
        Rejected = 3, "REJECTED", "rejected";
        /// Not decided: send it again (a sequence gap: resend from `next_seq`; or the journal
        /// could not make it durable and map-fusion restarts).
        Retry = 4, "RETRY", "not decided, send again";
        /// Not an answer to a measurement: map-fusion has (re)started and expects `next_seq`,
        /// or answers a query (seq 0).
        Ready = 5, "READY", "ready";
    }
}

wire_enum! {
    /// Why ([`MeasurementAck::reason`]); every refusal has its own.
    AckReason, "ack reason" {
        /// Nothing wrong (FUSED, ALREADY_FUSED, READY).
        Ok = 0, "OK", "ok";
        /// The payload's `version` is not the one this build reads (nothing else was read).
        BadVersion = 1, "BAD_VERSION", "payload version not understood";
        /// `seq` is beyond `next_seq` (a gap): resend from `next_seq`, in order.
        SeqGap = 2, "SEQ_GAP", "sequence gap: resend from next_seq";
        /// A cell index outside the grid.
        CellOutsideMap = 3, "CELL_OUTSIDE_MAP", "cell index outside the map";
        /// The image's or a reading's noise variance is not positive, finite and normal.
        BadNoise = 4, "BAD_NOISE", "noise variance not positive, finite and normal";
        /// A reading that is not finite.
        BadReading = 5, "BAD_READING", "reading not finite";
        /// The camera position (x, y) is not finite or outside the map.
        PoseOutsideMap = 6, "POSE_OUTSIDE_MAP", "camera position outside the map";
        /// `seq` is below `next_seq` but its measurement had other contents (or is too old to
        /// compare): take `next_seq`.
        SeqReused = 7, "SEQ_REUSED", "sequence number already used by another measurement";
        /// `cell_count` is 0.
        Empty = 8, "EMPTY", "no readings";
        /// `cell_count` is above `MAX_CELLS_PER_MEASUREMENT`.
        TooManyCells = 9, "TOO_MANY_CELLS", "cell_count above the capacity";
        /// `camera_id` is not a camera of the scenario.
        UnknownCamera = 10, "UNKNOWN_CAMERA", "unknown camera_id";
        /// The image's `noise_var` is not the camera model's at its altitude.
        ImageNoiseMismatch = 11, "IMAGE_NOISE_MISMATCH", "noise_var differs from the camera model at this altitude";
        /// A reading claims less noise than the image's `noise_var` times the cell's texture.
        CellNoiseTooLow = 12, "CELL_NOISE_TOO_LOW", "a reading is more confident than the camera model allows";
        /// A cell whose centre lies outside the footprint of the stated pose.
        CellOutsideFootprint = 13, "CELL_OUTSIDE_FOOTPRINT", "cell outside the image footprint";
        /// Cells not in strictly increasing index order (or one twice).
        CellsNotAscending = 14, "CELLS_NOT_ASCENDING", "cells not in strictly increasing index order";
        /// The altitude is outside the copter's range.
        AltitudeOutOfRange = 15, "ALTITUDE_OUT_OF_RANGE", "altitude outside the copter's range";
        /// The yaw is not finite.
        BadYaw = 16, "BAD_YAW", "yaw not finite";
        /// The journal could not make the measurement durable; map-fusion restarts.
        NotDurable = 17, "NOT_DURABLE", "journal failure: not made durable";
    }
}

/// Answer of map-fusion to one measurement (service `wheretomap/measurement_ack`), and its
/// start-up announcement (`status` READY, `seq` 0).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::measurement::MeasurementAck::v2")]
pub struct MeasurementAck {
    /// Must equal [`MeasurementAck::VERSION`].
    pub version: u32,
    /// One of [`AckStatus`].
    pub status: u32,
    /// Sequence of the measurement answered (0 for READY).
    pub seq: u64,
    /// One of [`AckReason`].
    pub reason: u32,
    /// Always 0.
    pub _reserved: u32,
    /// The seq map-fusion expects next: every seq below it is decided.
    pub next_seq: u64,
}
versioned!(MeasurementAck, 2);
// SAFETY: integer fields only; all-zero is a valid (if not current-version) ack.
unsafe impl ZeroInit for MeasurementAck {}

impl MeasurementAck {
    /// An ack of the current version.
    pub fn new(status: AckStatus, seq: u64, reason: AckReason, next_seq: u64) -> Self {
        Self {
            version: Self::VERSION,
            status: status.wire(),
            seq,
            reason: reason.wire(),
            _reserved: 0,
            next_seq,
        }
    }
    /// The status, if it is a known one.
    pub fn status(&self) -> Result<AckStatus, UnknownValue> {
        AckStatus::try_from(self.status)
    }
    /// The reason, if it is a known one.
    pub fn reason(&self) -> Result<AckReason, UnknownValue> {
        AckReason::try_from(self.reason)
    }
}

// ---------------------------------------------------------------------------------------------
// plans
// ---------------------------------------------------------------------------------------------

wire_enum! {
    /// What came of a plan ([`RoverPath::status`], [`CopterPlan::status`]).
    PlanOutcome, "plan status" {
        /// A valid plan.
        Ok = 0, "OK", "planned";
        /// No feasible path / plan exists.
        Infeasible = 1, "INFEASIBLE", "no feasible plan";
        /// The result exceeded the fixed capacity and was truncated.
        Truncated = 2, "TRUNCATED", "truncated to the capacity";
        /// The planner failed (bad input).
        Error = 3, "ERROR", "planner error";
    }
}

/// The rover path planned on one belief (service `wheretomap/rover_path`). About 32 KiB.
///
/// The cost figures are those of `wtm_planner::PathCost` for the path on the belief it was
/// planned on: `var` and `j` are the exact ones, `var_plan` and `j_plan` the additive
/// approximation the searches optimise, `paper_j` the paper's measure.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("wheretomap::plan::RoverPath::v2")]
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
    /// V: the exact variance of the path cost (the correlated quadratic form).
    pub var: f64,
    /// V_plan: the additive approximation of V the planners search with.
    pub var_plan: f64,
    /// J = M + z_p sqrt(V): the calibrated p-quantile of the path cost.
    pub j: f64,
    /// J_plan = M + z_p sqrt(V_plan): what the rover search minimises.
    pub j_plan: f64,
    /// J_paper: the paper's measure (per-cell quantiles summed).
    pub paper_j: f64,
    /// J of the paper's surrogate path on the same belief (equal to `j` when the surrogate
    /// objective planned this path).
    pub surrogate_j: f64,
    /// A [`PlanOutcome`] (read with `outcome()`).
    pub status: u32,
    /// Number of valid entries in `cells`.
    pub len: u32,
    /// Row-major grid indices from start to goal; only `cells[..len]` is meaningful.
    pub cells: [u32; MAX_PATH_CELLS],
}
versioned!(RoverPath, 2);
// SAFETY: integers and floats only.
unsafe impl ZeroInit for RoverPath {}

impl RoverPath {
    /// The valid path cells (`cells[..len]`, clamped to the capacity).
    pub fn path(&self) -> &[u32] {
        &self.cells[..(self.len as usize).min(MAX_PATH_CELLS)]
    }
    /// What came of the plan (`status`).
    pub fn outcome(&self) -> Result<PlanOutcome, UnknownValue> {
        PlanOutcome::try_from(self.status)
    }
    /// Whether it holds a valid path (`status` is [`PlanOutcome::Ok`]).
    pub fn is_planned(&self) -> bool {
        self.outcome() == Ok(PlanOutcome::Ok)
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
    /// A [`PlanOutcome`] (read with `outcome()`).
    pub status: u32,
    /// Length of the flight path in metres.
    pub flight_length_m: f64,
    /// Flight path waypoints `[x, y, z]` in metres; only `flight_path[..flight_len]`.
    pub flight_path: [[f64; 3]; MAX_FLIGHT_POINTS],
    /// An [`IterationState`] (read with [`CopterPlan::step`]): whether the rover-copter
    /// iteration goes on after this plan.
    pub iteration_state: u32,
    /// Plans made in this iteration, this one included.
    pub iteration: u32,
}
versioned!(CopterPlan, 2);

wire_enum! {
    /// Where the rover-copter iteration stands with a plan ([`CopterPlan::iteration_state`]).
    IterationState, "iteration state" {
        /// The plan changed: map-fusion answers it with a predicted belief, rover-nav replans.
        Continue = 0, "CONTINUE", "continue";
        /// The plan equals the previous one: the iteration has converged; nothing answers it.
        Converged = 1, "CONVERGED", "converged";
        /// The iteration cap was reached: this (re-announced) plan is final.
        CapReached = 2, "CAP_REACHED", "iteration cap reached";
    }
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
    /// What came of the plan (`status`).
    pub fn outcome(&self) -> Result<PlanOutcome, UnknownValue> {
        PlanOutcome::try_from(self.status)
    }
    /// Whether it holds a valid plan (`status` is [`PlanOutcome::Ok`]).
    pub fn is_planned(&self) -> bool {
        self.outcome() == Ok(PlanOutcome::Ok)
    }
    /// Where the iteration stands with this plan (`iteration_state`).
    pub fn step(&self) -> Result<IterationState, UnknownValue> {
        IterationState::try_from(self.iteration_state)
    }
    /// Whether the iteration ends with this plan (converged or capped): no predicted belief
    /// answers it. An unknown value counts as final too, so that nothing answers a plan it
    /// cannot read.
    pub fn is_final(&self) -> bool {
        self.step() != Ok(IterationState::Continue)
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

wire_enum! {
    /// What a process is doing ([`Heartbeat::state`]).
    ProcessState, "process state" {
        /// Initialising (building buffers, opening services).
        Starting = 0, "STARTING", "starting";
        /// Waiting for input.
        Idle = 1, "IDLE", "idle";
        /// Working on a cycle.
        Busy = 2, "BUSY", "busy";
        /// Shutting down.
        Stopping = 3, "STOPPING", "stopping";
        /// An unrecoverable error; about to exit.
        Fault = 4, "FAULT", "fault";
        /// Rebuilding its state (map-fusion: replaying the journal); the figures are not
        /// meaningful yet.
        Replaying = 5, "REPLAYING", "replaying";
    }
}

/// A process starts out starting.
impl Default for ProcessState {
    fn default() -> Self {
        Self::Starting
    }
}

/// Liveness and load figures of one process (service `wheretomap/heartbeat`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::health::Heartbeat::v4")]
pub struct Heartbeat {
    /// Must equal [`Heartbeat::VERSION`].
    pub version: u32,
    /// One of [`process_id`].
    pub process_id: u32,
    /// OS process id.
    pub pid: u32,
    /// A [`ProcessState`] (read with [`Heartbeat::process_state`]).
    pub state: u32,
    /// Completed work cycles since start.
    pub cycle_count: u64,
    /// Longest cycle since start, nanoseconds.
    pub worst_cycle_ns: u64,
    /// Last cycle, nanoseconds.
    pub last_cycle_ns: u64,
    /// System-heap allocations since start-up finished, the harness's own heartbeat sends
    /// excluded: 0 in working cycles. (iceoryx2 0.10's one `Rc` per loaned sample is served by
    /// the fixed block pool of `wtm_runtime::alloc` after start-up; see
    /// `pool_allocations_since_startup`.)
    pub allocations_since_startup: u64,
    /// map-fusion: seqs decided as fused, over the journal's life (0 elsewhere).
    pub measurements_fused: u64,
    /// map-fusion: seqs decided as rejected (invalid contents), over the journal's life.
    pub measurements_rejected: u64,
    /// Samples the process loaned from its publishers since start-up finished (through
    /// [`crate::send_belief_with`], [`crate::loan_zeroed`]; heartbeats excluded).
    pub loans_since_startup: u64,
    /// Allocations the fixed block pool served since start-up finished, heartbeats
    /// excluded: with iceoryx2 0.10 it equals `loans_since_startup` over working cycles.
    pub pool_allocations_since_startup: u64,
    /// The most pool blocks the process ever held at once (the pool has
    /// `wtm_runtime::alloc::POOL_BLOCKS`).
    pub pool_high_water: u64,
    /// map-fusion: RETRY answers since this instance started (sequence gaps, journal
    /// failures): measurements to be sent again, not decided.
    pub measurements_retried: u64,
    /// map-fusion: ALREADY_FUSED answers since this instance started (resends).
    pub measurements_duplicate: u64,
    /// map-fusion: REJECTED answers since this instance started that decided no seq (a wrong
    /// version, a reused seq, a resend of a rejected measurement).
    pub measurements_refused: u64,
    /// map-fusion: the seq it expects next (0 elsewhere and while replaying).
    pub next_measurement_seq: u64,
}
versioned!(Heartbeat, 4);
// SAFETY: integers only.
unsafe impl ZeroInit for Heartbeat {}

impl Heartbeat {
    /// What the process is doing (`state`).
    pub fn process_state(&self) -> Result<ProcessState, UnknownValue> {
        ProcessState::try_from(self.state)
    }
}

// ---------------------------------------------------------------------------------------------
// supervisor status
// ---------------------------------------------------------------------------------------------

/// Capacity of [`SupervisorStatus::processes`].
pub const MAX_SUPERVISED: usize = 8;
/// Capacity of [`SupervisedProcess::name`] (bytes, UTF-8, not NUL-terminated).
pub const MAX_PROCESS_NAME: usize = 32;

wire_enum! {
    /// A supervised process as the supervisor sees it ([`SupervisedProcess::state`]).
    SupervisedState, "supervised state" {
        /// Not running and not to be restarted (stopped by the supervisor).
        Stopped = 0, "STOPPED", "stopped";
        /// Spawned, no heartbeat yet.
        Starting = 1, "STARTING", "starting";
        /// Heartbeating within its deadline.
        Running = 2, "RUNNING", "running";
        /// Died (crash, hang, exit); waiting for its restart backoff.
        Backoff = 3, "BACKOFF", "backoff";
        /// Restart limit reached; given up.
        Failed = 4, "FAILED", "failed";
        /// Being stopped (SIGTERM sent).
        Stopping = 5, "STOPPING", "stopping";
    }
}

/// One supervised process in [`SupervisorStatus`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::health::SupervisedProcess::v4")]
pub struct SupervisedProcess {
    /// Index in the configured process list.
    pub index: u32,
    /// A [`SupervisedState`] (read with [`SupervisedProcess::supervised_state`]).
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

// SAFETY: integers, a byte array and a ZeroInit struct only.
unsafe impl ZeroInit for SupervisedProcess {}

impl SupervisedProcess {
    /// The process as the supervisor sees it (`state`).
    pub fn supervised_state(&self) -> Result<SupervisedState, UnknownValue> {
        SupervisedState::try_from(self.state)
    }
}

/// The supervisor's view of the set (service `wheretomap/supervisor_status`), published
/// periodically and on every state change.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("wheretomap::health::SupervisorStatus::v4")]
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
versioned!(SupervisorStatus, 4);
// SAFETY: integers, arrays of bytes and of ZeroInit structs only.
unsafe impl ZeroInit for SupervisorStatus {}

// ---------------------------------------------------------------------------------------------
// layout checks
// ---------------------------------------------------------------------------------------------

const _: () = assert!(size_of::<IpcCell>() == 12 && align_of::<IpcCell>() == 4);
const _: () = assert!(size_of::<BeliefCell>() == size_of::<IpcCell>());
const _: () = assert!(size_of::<BeliefHeader>() == 56 && align_of::<BeliefHeader>() == 8);
const _: () = assert!(size_of::<MeasuredCell>() == 12 && align_of::<MeasuredCell>() == 4);
const _: () = assert!(size_of::<CopterMeasurement>() == 196_648 && align_of::<CopterMeasurement>() == 8);
const _: () = assert!(size_of::<MeasurementAck>() == 32 && align_of::<MeasurementAck>() == 8);
const _: () = assert!(size_of::<RoverPath>() == 32_864 && align_of::<RoverPath>() == 8);
const _: () = assert!(size_of::<Observation>() == 40 && align_of::<Observation>() == 8);
const _: () = assert!(size_of::<CopterPlan>() == 1136 && align_of::<CopterPlan>() == 8);
const _: () = assert!(size_of::<Heartbeat>() == 120 && align_of::<Heartbeat>() == 8);
const _: () = assert!(size_of::<SupervisedProcess>() == 200 && align_of::<SupervisedProcess>() == 8);
const _: () = assert!(
    size_of::<SupervisorStatus>() == 40 + 200 * MAX_SUPERVISED && align_of::<SupervisorStatus>() == 8
);
