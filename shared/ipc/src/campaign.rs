//! The multi-sol campaign's payloads and services (docs/campaign.md, "Across the process
//! set"): rover-drive's [`RoverState`] (the campaign's state and its request to the
//! planners) and copter-sched's [`SortieDecision`] (its answer to a request to decide).
//! The rover's own odometry readings travel on the measurement service as a
//! [`crate::CopterMeasurement`] whose `camera_id` is [`ROVER_ODOMETRY_CAMERA`].
//!
//! Like every payload: `#[repr(C)]`, no implicit padding, versioned type names, a `version`
//! field, all-zero is a valid (and never current) value.

use core::mem::{align_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use crate::payload::{MAX_FLIGHT_POINTS, MAX_IMAGES, MAX_PATH_CELLS, Observation, Versioned, ZeroInit};
use crate::services::{PubSubQos, ServiceSpec};

/// `CopterMeasurement::camera_id` of the rover's own odometry readings of the cells it
/// drove: map-fusion fuses them like an image's cells, with no camera pose to check.
pub const ROVER_ODOMETRY_CAMERA: u32 = u32::MAX;

/// Capacity of [`RoverState::sols`]: the most sols a campaign on the process set runs.
pub const MAX_CAMPAIGN_SOLS: usize = 32;

/// Values of [`RoverState::phase`]: what rover-drive waits for.
pub mod rover_phase {
    /// A rover plan from the rover's cell on the belief that holds `belief_version`
    /// measurements (rover-nav answers with a `RoverPath`).
    pub const PLAN: u32 = 1;
    /// The policy's decision for the sol (copter-sched answers with a `SortieDecision`).
    pub const DECIDE: u32 = 2;
    /// The sortie's images being fused (nothing to answer).
    pub const FLY: u32 = 3;
    /// The drive and the rover's own readings being fused (nothing to answer).
    pub const DRIVE: u32 = 4;
    /// The campaign is over; `sols` holds every sol.
    pub const DONE: u32 = 5;
}

/// One sol of a campaign as [`RoverState::sols`] carries it (the fields of
/// `wtm_campaign::SolRecord`). 1200 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("wheretomap::campaign::SolSummary::v1")]
pub struct SolSummary {
    /// The sol, from 1.
    pub sol: u32,
    /// The rover's cell on the morning.
    pub start_cell: u32,
    /// Its cell at the end of the drive.
    pub rover_cell: u32,
    /// Cells entered this sol.
    pub cells_entered: u32,
    /// Metres driven.
    pub driven_m: f64,
    /// Charge on the morning, Wh.
    pub battery_wh: f64,
    /// Charge the next morning, Wh.
    pub battery_end_wh: f64,
    /// `J` of the rest as planned when the rover set off.
    pub j_planned: f64,
    /// `tr(W P)` at the end of the sol.
    pub omega_true_so_far: f64,
    /// 1 if the copter flew.
    pub flew: u32,
    /// Rover plans made this sol.
    pub rover_plans: u32,
    /// 1 if `schedule_value` is given (the when-to-map policy's).
    pub has_schedule_value: u32,
    /// Valid `observations` (0 without a sortie).
    pub image_count: u32,
    /// The when-to-map programme's value.
    pub schedule_value: f64,
    /// The sortie's budget, s.
    pub budget_s: f64,
    /// Its flight time, s.
    pub duration_s: f64,
    /// Its energy, Wh.
    pub energy_wh: f64,
    /// Its predicted value (decrease of `J`).
    pub value: f64,
    /// Its flight path's length, m.
    pub flight_length_m: f64,
    /// Valid `flight_path` points.
    pub flight_len: u32,
    /// Always 0.
    pub _reserved: u32,
    /// The images, in flight order.
    pub observations: [Observation; MAX_IMAGES],
    /// Take-off, images, landing, metres.
    pub flight_path: [[f64; 3]; MAX_FLIGHT_POINTS],
}
// SAFETY: integers and floats only.
unsafe impl ZeroInit for SolSummary {}

/// The campaign's state as rover-drive holds it, and its request to the planners (service
/// `wheretomap/rover_state`). About 104 KiB.
///
/// A reader answers a request (`phase` [`rover_phase::PLAN`] or [`rover_phase::DECIDE`])
/// only on a fused belief whose `source_measurement_seq` is `belief_version`, and names the
/// request it answers by `request` (a [`SortieDecision`]) or by the rover cell and belief
/// it planned from (a `RoverPath`).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("wheretomap::campaign::RoverState::v1")]
pub struct RoverState {
    /// Must equal [`RoverState::VERSION`].
    pub version: u32,
    /// One of [`rover_phase`].
    pub phase: u32,
    /// Request number, strictly increasing over the campaign (it survives restarts).
    pub request: u64,
    /// The current sol, from 1.
    pub sol: u32,
    /// The policy: 0 never, 1 one-shot, 2 greedy, 3 when-to-map.
    pub policy: u32,
    /// The truth draw.
    pub draw: u64,
    /// Measurements fused so far (the belief's version).
    pub belief_version: u64,
    /// The belief version the plan was made on.
    pub plan_version: u64,
    /// The copter's charge, in 10 mWh quanta.
    pub battery_quanta: u64,
    /// 1 once the copter has flown.
    pub flown: u32,
    /// 1 when the campaign is over.
    pub done: u32,
    /// The traverse's original start cell.
    pub origin: u32,
    /// Sorties flown.
    pub flights: u32,
    /// Metres driven.
    pub driven_m: f64,
    /// Energy of every sortie, Wh.
    pub energy_wh: f64,
    /// `J` of the first plan (valid when `has_j_initial` is 1).
    pub j_initial: f64,
    /// 1 once the first plan is made.
    pub has_j_initial: u32,
    /// Valid `driven` cells (start first, the current cell last).
    pub driven_len: u32,
    /// Valid `plan` cells (from the current cell to the goal).
    pub plan_len: u32,
    /// Valid `sols`.
    pub sols_len: u32,
    /// Pose covariance `P`, 6x6 row-major, original start frame.
    pub p: [f64; 36],
    /// The cells driven.
    pub driven: [u32; MAX_PATH_CELLS],
    /// The rover's plan.
    pub plan: [u32; MAX_PATH_CELLS],
    /// The sols done.
    pub sols: [SolSummary; MAX_CAMPAIGN_SOLS],
}
// SAFETY: integers and floats only.
unsafe impl ZeroInit for RoverState {}

impl RoverState {
    /// The layout version this build writes and accepts.
    pub const VERSION: u32 = 1;

    /// The valid driven cells.
    pub fn driven_cells(&self) -> &[u32] {
        &self.driven[..(self.driven_len as usize).min(MAX_PATH_CELLS)]
    }

    /// The valid plan cells.
    pub fn plan_cells(&self) -> &[u32] {
        &self.plan[..(self.plan_len as usize).min(MAX_PATH_CELLS)]
    }

    /// The valid sols.
    pub fn sol_summaries(&self) -> &[SolSummary] {
        &self.sols[..(self.sols_len as usize).min(MAX_CAMPAIGN_SOLS)]
    }
}

impl Versioned for RoverState {
    const VERSION: u32 = 1;
    fn payload_version(&self) -> u32 {
        self.version
    }
}

/// copter-sched's decision for one request of rover-drive (service `wheretomap/sortie`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("wheretomap::campaign::SortieDecision::v1")]
pub struct SortieDecision {
    /// Must equal [`SortieDecision::VERSION`].
    pub version: u32,
    /// 1 if the copter flies the sortie below.
    pub fly: u32,
    /// The [`RoverState::request`] it answers.
    pub request: u64,
    /// The sol.
    pub sol: u32,
    /// Valid `observations`.
    pub image_count: u32,
    /// The sortie's energy, in 10 mWh quanta.
    pub energy_quanta: u64,
    /// Its flight budget, s.
    pub budget_s: f64,
    /// Its flight time, s.
    pub duration_s: f64,
    /// Its predicted value.
    pub value: f64,
    /// Its flight path's length, m.
    pub flight_length_m: f64,
    /// 1 if `schedule_value` is given.
    pub has_schedule_value: u32,
    /// Valid `flight_path` points.
    pub flight_len: u32,
    /// The when-to-map programme's value.
    pub schedule_value: f64,
    /// The images, in flight order.
    pub observations: [Observation; MAX_IMAGES],
    /// Take-off, images, landing, metres.
    pub flight_path: [[f64; 3]; MAX_FLIGHT_POINTS],
}
// SAFETY: integers and floats only.
unsafe impl ZeroInit for SortieDecision {}

impl SortieDecision {
    /// The layout version this build writes and accepts.
    pub const VERSION: u32 = 1;
}

impl Versioned for SortieDecision {
    const VERSION: u32 = 1;
    fn payload_version(&self) -> u32 {
        self.version
    }
}

/// The campaign's state: rover-drive -> rover-nav, copter-sched, tools. History 1, so a
/// (re)started reader gets the current request at once. Each subscriber buffers 4 (a
/// reader acts on the newest).
pub const ROVER_STATE: ServiceSpec = ServiceSpec {
    name: "wheretomap/rover_state",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 4,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 5,
        max_nodes: 16,
        enable_safe_overflow: true,
    },
};

/// The sortie decisions: copter-sched -> rover-drive, tools. History 1.
pub const SORTIE: ServiceSpec = ServiceSpec {
    name: "wheretomap/sortie",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 4,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: 16,
        enable_safe_overflow: true,
    },
};

const _: () = assert!(size_of::<SolSummary>() == 1200 && align_of::<SolSummary>() == 8);
const _: () = assert!(
    size_of::<RoverState>() == 400 + 8 * MAX_PATH_CELLS + 1200 * MAX_CAMPAIGN_SOLS
        && align_of::<RoverState>() == 8
);
const _: () = assert!(size_of::<SortieDecision>() == 1152 && align_of::<SortieDecision>() == 8);
