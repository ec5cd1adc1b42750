//! The multi-sol campaign's payloads and services (docs/campaign.md, "Across the process
//! set"; layouts in docs/ipc-layout.md): rover-drive's [`RoverState`] (the campaign's state
//! and its current request to the planners) and copter-sched's [`SortieDecision`] (its answer
//! to a request to decide). The rover's own odometry readings travel on the measurement
//! service as a [`crate::CopterMeasurement`] whose `camera_id` is [`ROVER_ODOMETRY_CAMERA`].
//!
//! Like every payload: `#[repr(C)]`, no implicit padding, versioned type names, a `version`
//! field, all-zero is a valid (and never current) value.

use core::mem::{align_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use crate::payload::{
    MAX_FLIGHT_POINTS, MAX_IMAGES, MAX_PATH_CELLS, Observation, UnknownValue, Versioned, ZeroInit, wire_enum,
};
use crate::services::{PubSubQos, ServiceSpec};

/// `CopterMeasurement::camera_id` of the rover's own odometry readings of the cells it
/// drove: map-fusion fuses them like an image's cells, checked against the scenario's
/// `campaign.rover_noise_var` instead of a camera.
pub const ROVER_ODOMETRY_CAMERA: u32 = u32::MAX;

/// Capacity of [`RoverState::sols`]: the most sols a campaign on the process set runs.
pub const MAX_CAMPAIGN_SOLS: usize = 32;

wire_enum! {
    /// What rover-drive waits for ([`RoverState::phase`]).
    RoverPhase, "rover phase" {
        /// A rover plan from the rover's cell on the belief of `belief_version` measurements
        /// (rover-nav answers with a `RoverPath`).
        Plan = 1, "PLAN", "plan";
        /// The policy's decision for the sol (copter-sched answers with a `SortieDecision`).
        Decide = 2, "DECIDE", "decide";
        /// The sortie's images being fused (map-fusion answers each).
        Fly = 3, "FLY", "fly";
        /// The belief of `belief_version` measurements, to drive on.
        Drive = 4, "DRIVE", "drive";
        /// The rover's own readings of the cells it drove being fused (map-fusion answers).
        Odometry = 5, "ODOMETRY", "odometry";
        /// The campaign is over; `sols` holds every sol.
        Done = 6, "DONE", "done";
    }
}

wire_enum! {
    /// The campaign's when-to-map policy ([`RoverState::policy`]).
    CampaignPolicy, "campaign policy" {
        /// The copter never flies.
        Never = 0, "NEVER", "never";
        /// One sortie on sol 1.
        OneShot = 1, "ONE_SHOT", "one-shot";
        /// Whenever charged.
        Greedy = 2, "GREEDY", "greedy";
        /// The sorties planned over the remaining sols and the battery.
        WhenToMap = 3, "WHEN_TO_MAP", "when-to-map";
    }
}

/// One finished sol, as [`RoverState::sols`] carries it (the fields of
/// `wtm_campaign::SolRecord`).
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
    /// Metres driven this sol.
    pub driven_m: f64,
    /// Charge on the morning, Wh.
    pub battery_wh: f64,
    /// Charge the next morning, Wh.
    pub battery_end_wh: f64,
    /// `J` of the rest as planned when the rover set off.
    pub j_planned: f64,
    /// `tr(W P)` at the end of the sol.
    pub omega_true_so_far: f64,
    /// 1 if the copter flew (the sortie fields below are valid).
    pub flew: u32,
    /// Rover plans made this sol.
    pub rover_plans: u32,
    /// 1 if `schedule_value` is given (the when-to-map policy decided).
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

impl SolSummary {
    /// The valid images.
    pub fn images(&self) -> &[Observation] {
        &self.observations[..(self.image_count as usize).min(MAX_IMAGES)]
    }

    /// The valid flight path points.
    pub fn flight(&self) -> &[[f64; 3]] {
        &self.flight_path[..(self.flight_len as usize).min(MAX_FLIGHT_POINTS)]
    }
}

/// The campaign's state as rover-drive holds it, and its current request (service
/// `wheretomap/rover_state`).
///
/// With `phase` [`RoverPhase::Plan`], rover-nav plans from the rover's cell on a fused
/// belief whose `source_measurement_seq` is `belief_version`, with the cost model continued
/// from `p` (docs/campaign.md), and publishes the path as a `RoverPath`; with
/// [`RoverPhase::Decide`], copter-sched decides on such a belief and answers with a
/// [`SortieDecision`] naming `request`.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("wheretomap::campaign::RoverState::v1")]
pub struct RoverState {
    /// Must equal [`RoverState::VERSION`].
    pub version: u32,
    /// A [`RoverPhase`] (read with [`RoverState::rover_phase`]).
    pub phase: u32,
    /// The current request's number; it grows by one with each plan or decision asked for,
    /// over the whole campaign and across restarts.
    pub request: u64,
    /// The current sol, from 1.
    pub sol: u32,
    /// A [`CampaignPolicy`] (read with [`RoverState::campaign_policy`]).
    pub policy: u32,
    /// The truth draw (0: the scenario's own hidden truth).
    pub draw: u64,
    /// Measurements fused so far (the belief's version; the seq of the last one).
    pub belief_version: u64,
    /// The belief version the rover's plan was made on.
    pub plan_version: u64,
    /// The copter's charge, in 10 mWh quanta.
    pub battery_quanta: u64,
    /// 1 once the copter has flown.
    pub flown: u32,
    /// 1 when the campaign is over (goal reached or sols exhausted).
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
    /// Valid `driven` cells (the start first, the current cell last).
    pub driven_len: u32,
    /// Valid `plan` cells (from the current cell to the goal).
    pub plan_len: u32,
    /// Valid `sols`.
    pub sols_len: u32,
    /// 1 when the campaign stopped on an error (rover-drive's log says which).
    pub failed: u32,
    /// Always 0.
    pub _reserved: u32,
    /// Pose covariance `P`, 6x6 row-major, in the original start's frame.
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

    /// What rover-drive waits for (`phase`).
    pub fn rover_phase(&self) -> Result<RoverPhase, UnknownValue> {
        RoverPhase::try_from(self.phase)
    }

    /// The campaign's policy (`policy`).
    pub fn campaign_policy(&self) -> Result<CampaignPolicy, UnknownValue> {
        CampaignPolicy::try_from(self.policy)
    }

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

    /// The rover's cell (the last driven one), if any.
    pub fn rover_cell(&self) -> Option<u32> {
        self.driven_cells().last().copied()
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
    /// 1 if the copter flies the sortie below, 0 if it stays on the ground.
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
    /// Its predicted value (decrease of `J`).
    pub value: f64,
    /// Its flight path's length, m.
    pub flight_length_m: f64,
    /// 1 if `schedule_value` is given (the when-to-map policy decided).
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

    /// The valid images.
    pub fn images(&self) -> &[Observation] {
        &self.observations[..(self.image_count as usize).min(MAX_IMAGES)]
    }

    /// The valid flight path points.
    pub fn flight(&self) -> &[[f64; 3]] {
        &self.flight_path[..(self.flight_len as usize).min(MAX_FLIGHT_POINTS)]
    }
}

impl Versioned for SortieDecision {
    const VERSION: u32 = 1;
    fn payload_version(&self) -> u32 {
        self.version
    }
}

/// The campaign's state: rover-drive -> rover-nav, copter-sched, tools. History 1, so a
/// (re)started reader gets the current request at once; a reader acts on the newest.
pub const ROVER_STATE: ServiceSpec = ServiceSpec {
    name: "wheretomap/rover_state",
    qos: PubSubQos {
        history_size: 1,
        subscriber_max_buffer_size: 2,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        // rover-nav, copter-sched, the launcher, a tool, and one slot for a crashed reader.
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
        subscriber_max_buffer_size: 2,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 2,
        max_subscribers: 4,
        max_nodes: 16,
        enable_safe_overflow: true,
    },
};

/// The campaign's services (each with an event service of the same name). Not in
/// [`crate::ALL_SERVICES`]: only a campaign's process set opens them.
pub const CAMPAIGN_SERVICES: [ServiceSpec; 2] = [ROVER_STATE, SORTIE];

const _: () = assert!(size_of::<SolSummary>() == 1200 && align_of::<SolSummary>() == 8);
const _: () = assert!(
    size_of::<RoverState>() == 408 + 8 * MAX_PATH_CELLS + 1200 * MAX_CAMPAIGN_SOLS
        && align_of::<RoverState>() == 8
);
const _: () = assert!(size_of::<SortieDecision>() == 1152 && align_of::<SortieDecision>() == 8);
