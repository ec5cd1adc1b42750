//! map-fusion: owns the map belief.
//!
//! At start it builds the satellite prior from the scenario, rebuilds the belief from its
//! journal (the prior plus every measurement accepted before a crash, byte for byte) and
//! publishes it. It then sleeps until a copter measurement or a copter plan arrives:
//! * a measurement is validated (payload version, sequence, pose, every reading) and, if
//!   good, written to the journal and flushed to disk, then fused into the belief exactly once
//!   and in sequence order (the Gaussian update of MODEL.md); the new belief is published and
//!   the measurement acknowledged. Only what is durable is acknowledged, so a `kill -9` at any
//!   moment loses nothing the injector was told is safe. A bad measurement is rejected with a
//!   reason and never touches the belief; a resent one is recognised and not fused twice.
//! * a copter plan that continues the rover-copter iteration is answered with the predicted
//!   belief (the current belief with the plan's predictive update), flagged as predicted.
//!
//! Every buffer is allocated before the loop starts; the loop allocates nothing of its own.

use std::process::ExitCode;

use wtm_belief::{BeliefCell, CellReading, validate_readings};
use wtm_ipc::{
    BELIEF, BeliefHeader, BeliefPublisher, COPTER_PLAN, CopterMeasurement, CopterPlan,
    MAX_CELLS_PER_MEASUREMENT, MEASUREMENT_ACK, MEASUREMENTS, MeasurementAck, PREDICTED_BELIEF, Versioned,
    ack_reason, iteration_state, process_id, process_state,
};
use wtm_journal::{Journal, JournalMeasurement, JournalOptions};
use wtm_mission::MissionSetup;
use wtm_planner::copter::{Observation, predict_belief};
use wtm_runtime::{CommonArgs, Flow, Harness, Wake, wtm_log};

wtm_runtime::install_counting_allocator!();

const NAME: &str = "map-fusion";

/// Internal reason: the journal could not make the measurement durable, so it is neither
/// fused nor acknowledged (the injector resends it).
const NOT_DURABLE: u32 = u32::MAX;

/// Where the journal lives when `--journal DIR` is not given: per domain, in the temp dir.
fn default_journal_dir(domain: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("wheretomap-{domain}")).join("journal")
}

fn main() -> ExitCode {
    wtm_runtime::process_main(NAME, run)
}

/// The belief and the bookkeeping of what has been fused.
struct Fusion {
    setup: MissionSetup,
    /// Every accepted measurement, durable before it is acknowledged.
    journal: Journal,
    /// The fused belief (prior plus every accepted measurement, in order).
    belief: Vec<BeliefCell>,
    /// Scratch for predicted beliefs.
    predicted: Vec<BeliefCell>,
    /// Scratch for the readings of one measurement.
    readings: Vec<CellReading>,
    /// Last belief sequence published (fused and predicted beliefs share the counter).
    seq: u64,
    /// Sequence of the current fused belief.
    fused_seq: u64,
    /// Sequence of the last measurement fused.
    last_measurement: u64,
    fused: u64,
    rejected: u64,
}

impl Fusion {
    fn header(&self, seq: u64, predicted: bool, plan_seq: u64) -> BeliefHeader {
        let g = self.setup.grid();
        BeliefHeader {
            version: BeliefHeader::VERSION,
            predicted: predicted as u32,
            seq,
            source_measurement_seq: self.last_measurement,
            plan_seq,
            width: g.width,
            height: g.height,
            resolution_m: g.resolution_m as f32,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            _reserved: 0,
        }
    }

    /// Checks a measurement and fuses it; returns the ack reason.
    fn fuse(&mut self, m: &CopterMeasurement) -> u32 {
        if !m.is_current_version() {
            return ack_reason::BAD_VERSION;
        }
        if m.seq <= self.last_measurement {
            return ack_reason::DUPLICATE;
        }
        if m.seq != self.last_measurement + 1 {
            return ack_reason::OUT_OF_ORDER;
        }
        let (w, h) = self.setup.grid().extent_m();
        let c = &self.setup.constraints;
        let (x, y, z) = (m.x_m as f64, m.y_m as f64, m.z_m as f64);
        let in_map = x.is_finite() && y.is_finite() && (0.0..=w).contains(&x) && (0.0..=h).contains(&y);
        let in_altitude_range = (c.altitude_min_m..=c.altitude_max_m).contains(&z);
        if !(in_map && in_altitude_range && m.yaw_rad.is_finite()) {
            return ack_reason::BAD_POSE;
        }
        if m.cell_count == 0 || m.cell_count as usize > MAX_CELLS_PER_MEASUREMENT {
            return ack_reason::EMPTY;
        }
        self.readings.clear();
        self.readings.extend(m.valid_cells().iter().map(|c| CellReading {
            index: c.index,
            value: c.reading,
            noise_var: c.noise_var,
        }));
        match validate_readings(&self.readings, self.belief.len()) {
            Ok(()) => {}
            Err(wtm_belief::BeliefError::CellOutOfMap { .. }) => return ack_reason::OUT_OF_BOUNDS,
            Err(wtm_belief::BeliefError::NonFiniteReading { .. }) => return ack_reason::BAD_READING,
            Err(wtm_belief::BeliefError::BadNoiseVariance { .. }) => return ack_reason::BAD_NOISE,
            Err(_) => return ack_reason::EMPTY,
        }
        let record = JournalMeasurement {
            seq: m.seq,
            camera_id: m.camera_id,
            x_m: m.x_m,
            y_m: m.y_m,
            z_m: m.z_m,
            yaw_rad: m.yaw_rad,
            readings: &self.readings,
        };
        // Durable first, then fused: an acknowledged measurement survives any crash.
        match self.journal.append_and_fuse(&record, &mut self.belief) {
            Ok(()) => {
                self.last_measurement = m.seq;
                if let Err(e) = self.journal.maybe_snapshot(&self.belief) {
                    wtm_log!(NAME, "snapshot failed (the log still holds every record): {e}");
                }
                ack_reason::OK
            }
            Err(e) => {
                wtm_log!(
                    NAME,
                    "journal refused measurement {}: {e}; not acknowledged, the injector resends",
                    m.seq
                );
                NOT_DURABLE
            }
        }
    }
}

fn publish(
    publisher: &BeliefPublisher,
    header: &BeliefHeader,
    cells: &[BeliefCell],
) -> Result<(), wtm_ipc::IpcError> {
    wtm_ipc::send_belief(publisher, header, cells)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = CommonArgs::from_env()?;
    let mut harness = Harness::new(&args, NAME, process_id::MAP_FUSION)?;
    // `--journal DIR` is ours; the rest are mission overrides.
    let mut rest = args.rest.clone();
    let journal_dir = match rest.iter().position(|a| a == "--journal") {
        Some(i) if i + 1 < rest.len() => {
            let dir = std::path::PathBuf::from(rest.remove(i + 1));
            rest.remove(i);
            dir
        }
        Some(_) => return Err("--journal needs a directory".into()),
        None => default_journal_dir(harness.domain()),
    };
    let setup = MissionSetup::for_process(args.scenario.as_deref(), args.seed, &rest)?;
    let cells = setup.grid().cells();
    if let Some(parent) = journal_dir.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let (journal, recovery) =
        Journal::open(&journal_dir, setup.site.prior.cells(), JournalOptions::default())?;
    if recovery.records_replayed > 0 || !recovery.is_clean() {
        wtm_log!(NAME, "recovered from {}: {recovery}", journal_dir.display());
    }
    let node = harness.node();

    let belief_service = wtm_ipc::open_belief_service(node, &BELIEF)?;
    let belief_pub = wtm_ipc::belief_publisher(&belief_service, &BELIEF, cells)?;
    let belief_notify = wtm_ipc::create_notifier(&wtm_ipc::open_event(node, BELIEF.name)?, BELIEF.name)?;
    let predicted_service = wtm_ipc::open_belief_service(node, &PREDICTED_BELIEF)?;
    let predicted_pub = wtm_ipc::belief_publisher(&predicted_service, &PREDICTED_BELIEF, cells)?;
    let predicted_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, PREDICTED_BELIEF.name)?, PREDICTED_BELIEF.name)?;
    let measurement_service = wtm_ipc::open_service::<CopterMeasurement>(node, &MEASUREMENTS)?;
    let measurement_sub = wtm_ipc::create_subscriber(&measurement_service, &MEASUREMENTS)?;
    let measurement_listen =
        wtm_ipc::create_listener(&wtm_ipc::open_event(node, MEASUREMENTS.name)?, MEASUREMENTS.name)?;
    let ack_service = wtm_ipc::open_service::<MeasurementAck>(node, &MEASUREMENT_ACK)?;
    let ack_pub = wtm_ipc::create_publisher(&ack_service, &MEASUREMENT_ACK)?;
    let ack_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, MEASUREMENT_ACK.name)?, MEASUREMENT_ACK.name)?;
    let plan_service = wtm_ipc::open_service::<CopterPlan>(node, &COPTER_PLAN)?;
    let plan_sub = wtm_ipc::create_subscriber(&plan_service, &COPTER_PLAN)?;
    let plan_listen =
        wtm_ipc::create_listener(&wtm_ipc::open_event(node, COPTER_PLAN.name)?, COPTER_PLAN.name)?;

    let last_measurement = recovery.last_seq;
    // Both counts survive a restart: the fused one is the journal's last seq, the rejected
    // one its durable counter.
    let rejected = journal.rejected();
    let mut f = Fusion {
        journal,
        belief: recovery.cells,
        predicted: vec![BeliefCell::default(); cells],
        readings: Vec::with_capacity(MAX_CELLS_PER_MEASUREMENT),
        setup,
        seq: 0,
        fused_seq: 0,
        last_measurement,
        fused: last_measurement,
        rejected,
    };
    // Sequences keep growing across restarts (CLOCK_MONOTONIC is system-wide), so a reader
    // never mistakes a restarted map-fusion's first belief for an old one.
    f.seq = wtm_runtime::clock::monotonic_ns() / 1_000;
    f.fused_seq = f.seq;
    publish(&belief_pub, &f.header(f.seq, false, 0), &f.belief)?;
    belief_notify.notify()?;
    wtm_log!(
        NAME,
        "published belief {} ({} x {} cells, {} measurement(s) fused so far)",
        f.seq,
        f.setup.grid().width,
        f.setup.grid().height,
        f.last_measurement
    );
    // The heartbeat reports the recovered counts from the first beat, not 0 until the next
    // measurement.
    harness.cycle_mut().set_measurements(f.fused, f.rejected);
    harness.startup_complete();

    let exit = harness.run(&[&measurement_listen, &plan_listen], |cycle, wake| {
        if matches!(wake, Wake::Heartbeat) {
            // Connection set-up in idle time (it allocates), and a (re)started reader gets
            // the history sample now rather than at the next fusion.
            wtm_ipc::update_connections(&[
                &belief_pub,
                &belief_notify,
                &predicted_pub,
                &predicted_notify,
                &measurement_sub,
                &ack_pub,
                &ack_notify,
                &plan_sub,
            ]);
        }
        // Samples can arrive without a notification (a sample sent while a restarted peer was
        // still connecting), so every wake-up, the heartbeat's too, looks at both inputs.
        while let Ok(Some(sample)) = measurement_sub.receive() {
            cycle.set_state(process_state::BUSY);
            let m: &CopterMeasurement = sample.payload();
            let reason = f.fuse(m);
            if reason == NOT_DURABLE {
                continue;
            }
            let accepted = matches!(reason, ack_reason::OK | ack_reason::DUPLICATE);
            if reason == ack_reason::OK {
                f.fused += 1;
                f.seq += 1;
                f.fused_seq = f.seq;
                if let Err(e) = publish(&belief_pub, &f.header(f.seq, false, 0), &f.belief) {
                    wtm_log!(NAME, "cannot publish belief {}: {e}", f.seq);
                }
                let _ = belief_notify.notify();
            } else if reason != ack_reason::DUPLICATE {
                f.rejected = match f.journal.count_rejection() {
                    Ok(n) => n.max(f.rejected + 1),
                    Err(e) => {
                        // The count is a statistic: keep counting in memory, say why.
                        wtm_log!(NAME, "cannot store the rejected count: {e}");
                        f.rejected + 1
                    }
                };
                wtm_log!(NAME, "rejected measurement {}: {}", m.seq, ack_reason::name(reason));
            }
            let ack = MeasurementAck {
                version: MeasurementAck::VERSION,
                accepted: accepted as u32,
                seq: m.seq,
                reason,
                _reserved: 0,
            };
            if let Ok(mut s) = wtm_ipc::loan_zeroed(&ack_pub) {
                *s.payload_mut() = ack;
                let _ = s.send();
            }
            let _ = ack_notify.notify();
            cycle.set_measurements(f.fused, f.rejected);
        }
        while let Ok(Some(sample)) = plan_sub.receive() {
            let plan: &CopterPlan = sample.payload();
            // Only a plan made on the current fused belief that continues the iteration gets
            // an answer; the rest are stale or final.
            if !plan.is_current_version()
                || plan.iteration_state != iteration_state::CONTINUE
                || plan.belief_seq != f.fused_seq
            {
                continue;
            }
            cycle.set_state(process_state::BUSY);
            let mut obs = [Observation { x: 0.0, y: 0.0, z: 0.0, footprint_side_m: 0.0, noise_var: 0.0 };
                wtm_ipc::MAX_IMAGES];
            let n = plan.planned().len();
            for (o, p) in obs.iter_mut().zip(plan.planned()) {
                *o = Observation {
                    x: p.x_m,
                    y: p.y_m,
                    z: p.z_m,
                    footprint_side_m: p.footprint_side_m,
                    noise_var: p.noise_var,
                };
            }
            let s = &f.setup;
            match predict_belief(
                &f.belief,
                Some(&s.site.texture),
                s.grid(),
                &s.camera,
                &obs[..n],
                &mut f.predicted,
            ) {
                Ok(()) => {
                    f.seq += 1;
                    let header = f.header(f.seq, true, plan.seq);
                    if let Err(e) = publish(&predicted_pub, &header, &f.predicted) {
                        wtm_log!(NAME, "cannot publish predicted belief {}: {e}", f.seq);
                    }
                    let _ = predicted_notify.notify();
                }
                Err(e) => wtm_log!(NAME, "cannot predict from plan {}: {e}", plan.seq),
            }
        }
        cycle.set_state(process_state::IDLE);
        Flow::Continue
    })?;
    wtm_log!(NAME, "{exit:?}: fused {}, rejected {}", f.fused, f.rejected);
    Ok(())
}
