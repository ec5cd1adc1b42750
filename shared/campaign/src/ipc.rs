//! The campaign's state and decisions in the process set's payloads (feature `ipc`;
//! layouts in docs/ipc-layout.md): [`write_rover_state`] and [`read_state`] carry a
//! [`Progress`]'s [`CampaignState`] in a [`RoverState`] exactly (every float bit for bit, so a
//! reader plans and decides on the very state rover-drive holds), [`write_decision`] and
//! [`read_decision`] a decision in a [`SortieDecision`]. Readers fill buffers they own
//! (no allocation within their capacity).

use wtm_ipc::{
    CampaignPolicy, MAX_CAMPAIGN_SOLS, MAX_FLIGHT_POINTS, MAX_IMAGES, MAX_PATH_CELLS,
    Observation as IpcObservation, RoverPhase, RoverState, SolSummary, SortieDecision, UnknownValue,
    Versioned,
};
use wtm_mission::MissionSetup;
use wtm_planner::copter::Observation;

use crate::campaign::{CampaignSettings, CampaignState, Decision, SolRecord, SortieRecord};
use crate::driver::{DecidedSortie, Phase, Progress};
use crate::energy::Energy;
use crate::policy::Policy;

/// Why a campaign payload could not be written or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PayloadError {
    /// More of something than the payload holds.
    #[error("{what}: {got}, the payload holds {max}")]
    TooMany {
        /// What.
        what: &'static str,
        /// How many.
        got: usize,
        /// The payload's capacity.
        max: usize,
    },
    /// A payload of another layout version.
    #[error("{what} of layout version {got}, this build reads {expected}")]
    Version {
        /// Which payload.
        what: &'static str,
        /// Its version.
        got: u32,
        /// This build's.
        expected: u32,
    },
    /// A value the payload may not hold.
    #[error("{what} {value} is not valid")]
    Invalid {
        /// Which field.
        what: &'static str,
        /// Its value.
        value: u64,
    },
}

impl From<Phase> for RoverPhase {
    fn from(phase: Phase) -> Self {
        match phase {
            Phase::Plan => RoverPhase::Plan,
            Phase::Decide => RoverPhase::Decide,
            Phase::Fly => RoverPhase::Fly,
            Phase::Drive => RoverPhase::Drive,
            Phase::Odometry => RoverPhase::Odometry,
            Phase::Done => RoverPhase::Done,
        }
    }
}

impl From<RoverPhase> for Phase {
    fn from(phase: RoverPhase) -> Self {
        match phase {
            RoverPhase::Plan => Phase::Plan,
            RoverPhase::Decide => Phase::Decide,
            RoverPhase::Fly => Phase::Fly,
            RoverPhase::Drive => Phase::Drive,
            RoverPhase::Odometry => Phase::Odometry,
            RoverPhase::Done => Phase::Done,
        }
    }
}

impl From<Policy> for CampaignPolicy {
    fn from(policy: Policy) -> Self {
        match policy {
            Policy::Never => CampaignPolicy::Never,
            Policy::OneShot => CampaignPolicy::OneShot,
            Policy::Greedy => CampaignPolicy::Greedy,
            Policy::WhenToMap => CampaignPolicy::WhenToMap,
        }
    }
}

impl From<CampaignPolicy> for Policy {
    fn from(policy: CampaignPolicy) -> Self {
        match policy {
            CampaignPolicy::Never => Policy::Never,
            CampaignPolicy::OneShot => Policy::OneShot,
            CampaignPolicy::Greedy => Policy::Greedy,
            CampaignPolicy::WhenToMap => Policy::WhenToMap,
        }
    }
}

/// A wire value no enum variant has, as the payload error naming its field.
fn invalid(what: &'static str) -> impl FnOnce(UnknownValue) -> PayloadError {
    move |e| PayloadError::Invalid { what, value: e.value as u64 }
}

fn check(what: &'static str, got: usize, max: usize) -> Result<(), PayloadError> {
    if got > max { Err(PayloadError::TooMany { what, got, max }) } else { Ok(()) }
}

fn to_ipc(o: &Observation) -> IpcObservation {
    IpcObservation {
        x_m: o.x,
        y_m: o.y,
        z_m: o.z,
        footprint_side_m: o.footprint_side_m,
        noise_var: o.noise_var,
    }
}

fn from_ipc(o: &IpcObservation) -> Observation {
    Observation { x: o.x_m, y: o.y_m, z: o.z_m, footprint_side_m: o.footprint_side_m, noise_var: o.noise_var }
}

/// Whether a campaign of `settings` fits the payloads: its sols, the cells it can drive in
/// them (at most `drive_per_sol_m / resolution` a sol) and its sorties' images. (A plan
/// longer than a payload holds is refused when it is written.)
pub fn check_capacity(setup: &MissionSetup, settings: &CampaignSettings) -> Result<(), PayloadError> {
    check("sols", settings.max_sols as usize, MAX_CAMPAIGN_SOLS)?;
    let per_sol = (settings.config.drive_per_sol_m / setup.grid().resolution_m).floor().max(0.0) as usize;
    check("cells a campaign can drive", settings.max_sols as usize * per_sol + 1, MAX_PATH_CELLS)?;
    check("images per sortie", settings.config.images_per_sortie, MAX_IMAGES)
}

fn write_sortie_fields(s: &SortieRecord, out: &mut SolSummary) -> Result<(), PayloadError> {
    check("images of a sortie", s.observations.len(), MAX_IMAGES)?;
    check("points of a flight path", s.flight_path.len(), MAX_FLIGHT_POINTS)?;
    out.flew = 1;
    out.budget_s = s.budget_s;
    out.duration_s = s.duration_s;
    out.energy_wh = s.energy_wh;
    out.value = s.value;
    out.flight_length_m = s.flight_length_m;
    out.image_count = s.observations.len() as u32;
    for (d, o) in out.observations.iter_mut().zip(&s.observations) {
        *d = to_ipc(o);
    }
    out.flight_len = s.flight_path.len() as u32;
    out.flight_path[..s.flight_path.len()].copy_from_slice(&s.flight_path);
    Ok(())
}

fn write_sol(r: &SolRecord, out: &mut SolSummary) -> Result<(), PayloadError> {
    // Every field is written: a slot may hold an earlier sol's values.
    out.sol = r.sol;
    out.start_cell = r.start_cell;
    out.rover_cell = r.rover_cell;
    out.cells_entered = r.cells_entered;
    out.driven_m = r.driven_m;
    out.battery_wh = r.battery_wh;
    out.battery_end_wh = r.battery_end_wh;
    out.j_planned = r.j_planned;
    out.omega_true_so_far = r.omega_true_so_far;
    out.rover_plans = r.rover_plans;
    out.has_schedule_value = u32::from(r.schedule_value.is_some());
    out.schedule_value = r.schedule_value.unwrap_or(0.0);
    out.flew = 0;
    out.budget_s = 0.0;
    out.duration_s = 0.0;
    out.energy_wh = 0.0;
    out.value = 0.0;
    out.flight_length_m = 0.0;
    out.image_count = 0;
    out.flight_len = 0;
    out._reserved = 0;
    match &r.sortie {
        Some(s) if r.flew => write_sortie_fields(s, out),
        _ => Ok(()),
    }
}

/// Writes `p` (its state, phase and request) into `out`; `failed` marks a campaign stopped
/// on an error. Only the valid parts of the arrays are written.
pub fn write_rover_state(p: &Progress, failed: bool, out: &mut RoverState) -> Result<(), PayloadError> {
    let s = &p.state;
    check("driven cells", s.track.driven.len(), MAX_PATH_CELLS)?;
    check("plan cells", s.plan.len(), MAX_PATH_CELLS)?;
    check("sols", s.records.len(), MAX_CAMPAIGN_SOLS)?;
    out.version = RoverState::VERSION;
    out.phase = RoverPhase::from(p.phase).wire();
    out.request = p.request;
    out.sol = s.sol;
    out.policy = CampaignPolicy::from(s.policy).wire();
    out.draw = s.draw;
    out.belief_version = s.belief_version;
    out.plan_version = s.plan_version;
    out.battery_quanta = s.battery.0;
    out.flown = u32::from(s.flown);
    out.done = u32::from(s.done);
    out.origin = s.track.origin;
    out.flights = s.flights;
    out.driven_m = s.track.driven_m;
    out.energy_wh = s.energy_wh;
    out.j_initial = s.j_initial.unwrap_or(0.0);
    out.has_j_initial = u32::from(s.j_initial.is_some());
    out.failed = u32::from(failed);
    out._reserved = 0;
    for (r, row) in s.track.p.iter().enumerate() {
        out.p[6 * r..6 * r + 6].copy_from_slice(row);
    }
    out.driven_len = s.track.driven.len() as u32;
    out.driven[..s.track.driven.len()].copy_from_slice(&s.track.driven);
    out.plan_len = s.plan.len() as u32;
    out.plan[..s.plan.len()].copy_from_slice(&s.plan);
    for (slot, r) in out.sols.iter_mut().zip(&s.records) {
        write_sol(r, slot)?;
    }
    out.sols_len = s.records.len() as u32;
    Ok(())
}

fn read_sol(s: &SolSummary, out: &mut SolRecord) -> Result<(), PayloadError> {
    check("images of a sortie", s.image_count as usize, MAX_IMAGES)?;
    check("points of a flight path", s.flight_len as usize, MAX_FLIGHT_POINTS)?;
    out.sol = s.sol;
    out.start_cell = s.start_cell;
    out.rover_cell = s.rover_cell;
    out.driven_m = s.driven_m;
    out.cells_entered = s.cells_entered;
    out.battery_wh = s.battery_wh;
    out.battery_end_wh = s.battery_end_wh;
    out.flew = s.flew == 1;
    out.schedule_value = (s.has_schedule_value == 1).then_some(s.schedule_value);
    out.rover_plans = s.rover_plans;
    out.j_planned = s.j_planned;
    out.omega_true_so_far = s.omega_true_so_far;
    out.sortie = out.flew.then(|| SortieRecord {
        budget_s: s.budget_s,
        duration_s: s.duration_s,
        energy_wh: s.energy_wh,
        value: s.value,
        observations: s.images().iter().map(from_ipc).collect(),
        flight_path: s.flight().to_vec(),
        flight_length_m: s.flight_length_m,
    });
    Ok(())
}

/// Reads a [`RoverState`] into `out` (the state [`write_rover_state`] wrote, exactly),
/// checking its version, lengths, cells and policy; returns its phase.
pub fn read_state(
    rs: &RoverState,
    setup: &MissionSetup,
    out: &mut CampaignState,
) -> Result<Phase, PayloadError> {
    if !rs.is_current_version() {
        return Err(PayloadError::Version {
            what: "RoverState",
            got: rs.version,
            expected: RoverState::VERSION,
        });
    }
    let phase = Phase::from(rs.rover_phase().map_err(invalid("phase"))?);
    let policy = Policy::from(rs.campaign_policy().map_err(invalid("policy"))?);
    check("driven cells", rs.driven_len as usize, MAX_PATH_CELLS)?;
    check("plan cells", rs.plan_len as usize, MAX_PATH_CELLS)?;
    check("sols", rs.sols_len as usize, MAX_CAMPAIGN_SOLS)?;
    let cells = setup.grid().cells();
    if rs.driven_len == 0 {
        return Err(PayloadError::Invalid { what: "driven_len", value: 0 });
    }
    for &c in rs.driven_cells().iter().chain(rs.plan_cells()).chain([&rs.origin]) {
        if c as usize >= cells {
            return Err(PayloadError::Invalid { what: "cell", value: c as u64 });
        }
    }
    out.policy = policy;
    out.draw = rs.draw;
    out.sol = rs.sol;
    out.track.origin = rs.origin;
    out.track.driven.clear();
    out.track.driven.extend_from_slice(rs.driven_cells());
    out.track.driven_m = rs.driven_m;
    for (r, row) in out.track.p.iter_mut().enumerate() {
        row.copy_from_slice(&rs.p[6 * r..6 * r + 6]);
    }
    out.battery = Energy(rs.battery_quanta);
    out.flown = rs.flown == 1;
    out.plan.clear();
    out.plan.extend_from_slice(rs.plan_cells());
    out.plan_version = rs.plan_version;
    out.belief_version = rs.belief_version;
    out.j_initial = (rs.has_j_initial == 1).then_some(rs.j_initial);
    out.flights = rs.flights;
    out.energy_wh = rs.energy_wh;
    let n = rs.sols_len as usize;
    out.records.truncate(n);
    for (k, s) in rs.sol_summaries().iter().enumerate() {
        match out.records.get_mut(k) {
            Some(r) => read_sol(s, r)?,
            None => {
                let mut r = empty_record();
                read_sol(s, &mut r)?;
                out.records.push(r);
            }
        }
    }
    out.done = rs.done == 1;
    Ok(phase)
}

fn empty_record() -> SolRecord {
    SolRecord {
        sol: 0,
        start_cell: 0,
        rover_cell: 0,
        driven_m: 0.0,
        cells_entered: 0,
        battery_wh: 0.0,
        battery_end_wh: 0.0,
        flew: false,
        sortie: None,
        schedule_value: None,
        rover_plans: 0,
        j_planned: 0.0,
        omega_true_so_far: 0.0,
    }
}

/// Writes the decision `d` for request `request` of sol `sol` into `out`.
pub fn write_decision(
    request: u64,
    sol: u32,
    d: &Decision,
    out: &mut SortieDecision,
) -> Result<(), PayloadError> {
    *out = SortieDecision { version: SortieDecision::VERSION, request, sol, ..zero_decision() };
    out.has_schedule_value = u32::from(d.dp.is_some());
    out.schedule_value = d.dp.map_or(0.0, |c| c.value);
    if let Some(s) = &d.sortie {
        let obs = s.plan.observations();
        let flight = s.plan.flight_path();
        check("images of a sortie", obs.len(), MAX_IMAGES)?;
        check("points of a flight path", flight.len(), MAX_FLIGHT_POINTS)?;
        out.fly = 1;
        out.energy_quanta = s.energy.0;
        out.budget_s = s.budget_s;
        out.duration_s = s.duration_s;
        out.value = s.plan.value;
        out.flight_length_m = s.plan.flight_length_m;
        out.image_count = obs.len() as u32;
        for (dst, o) in out.observations.iter_mut().zip(obs) {
            *dst = to_ipc(o);
        }
        out.flight_len = flight.len() as u32;
        out.flight_path[..flight.len()].copy_from_slice(flight);
    }
    Ok(())
}

fn zero_decision() -> SortieDecision {
    SortieDecision {
        version: 0,
        fly: 0,
        request: 0,
        sol: 0,
        image_count: 0,
        energy_quanta: 0,
        budget_s: 0.0,
        duration_s: 0.0,
        value: 0.0,
        flight_length_m: 0.0,
        has_schedule_value: 0,
        flight_len: 0,
        schedule_value: 0.0,
        observations: [IpcObservation::default(); MAX_IMAGES],
        flight_path: [[0.0; 3]; MAX_FLIGHT_POINTS],
    }
}

/// The sortie of a decision (`None`: the copter stays on the ground) and the when-to-map
/// programme's value, as [`Progress::on_decision`] takes them.
pub fn read_decision(d: &SortieDecision) -> Result<(Option<DecidedSortie>, Option<f64>), PayloadError> {
    if !d.is_current_version() {
        return Err(PayloadError::Version {
            what: "SortieDecision",
            got: d.version,
            expected: SortieDecision::VERSION,
        });
    }
    check("images of a sortie", d.image_count as usize, MAX_IMAGES)?;
    check("points of a flight path", d.flight_len as usize, MAX_FLIGHT_POINTS)?;
    let sortie = (d.fly == 1).then(|| DecidedSortie {
        record: SortieRecord {
            budget_s: d.budget_s,
            duration_s: d.duration_s,
            energy_wh: Energy(d.energy_quanta).wh(),
            value: d.value,
            observations: d.images().iter().map(from_ipc).collect(),
            flight_path: d.flight().to_vec(),
            flight_length_m: d.flight_length_m,
        },
        energy: Energy(d.energy_quanta),
    });
    Ok((sortie, (d.has_schedule_value == 1).then_some(d.schedule_value)))
}
