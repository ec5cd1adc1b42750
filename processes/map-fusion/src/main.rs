//! map-fusion: owns the map belief.
//!
//! At start it builds the satellite prior from the scenario, announces `replaying`, rebuilds
//! the belief from its journal (the prior plus every measurement fused before a crash, byte
//! for byte), publishes it and announces itself on the acknowledgement service (READY, with
//! the seq it expects next), so a sender resends what the previous instance never answered
//! at once. It then sleeps until a copter measurement or a copter plan arrives:
//! * a measurement is decided by [`map_fusion::Fusion::handle`] (the library's docs give the
//!   rules): fused (journaled and flushed to disk first, so a `kill -9` at any moment loses
//!   nothing that was acknowledged), rejected with a reason, recognised as a resend, or sent
//!   back for a retry; every one is acknowledged, and a fused one publishes the new belief;
//! * a copter plan that continues the rover-copter iteration is answered with the predicted
//!   belief (the current belief with the plan's predictive update), flagged as predicted.
//!
//! A wake-up handles measurements until it has worked [`CYCLE_BUDGET`] or handled
//! [`MAX_PER_CYCLE`], and a journal snapshot takes a wake-up of its own; then it asks the
//! harness to come back at once for the rest. So the heartbeat goes out between any two
//! measurements once a budget is spent, however long the queue and however slow the disk.
//! Every buffer is allocated before the loop starts; the loop allocates nothing of its own.

use std::process::ExitCode;

use map_fusion::{Fusion, default_journal_location};
use wtm_belief::BeliefCell;
use wtm_ipc::{
    AckStatus, BELIEF, BeliefHeader, BeliefPublisher, COPTER_PLAN, CopterMeasurement, CopterPlan,
    MEASUREMENT_ACK, MEASUREMENTS, MeasurementAck, PREDICTED_BELIEF, ProcessState, TypedPublisher, Versioned,
    process_id,
};
use wtm_journal::JournalOptions;
use wtm_mission::MissionSetup;
use wtm_planner::copter::{Observation, predict_belief};
use wtm_runtime::{CommonArgs, Flow, Harness, Wake, wtm_log};

wtm_runtime::install_counting_allocator!();

const NAME: &str = "map-fusion";

/// Most measurements handled per wake-up (each is a journal write with `fdatasync`, a fusion
/// and a belief publish: a few milliseconds); more waiting means another cycle at once.
const MAX_PER_CYCLE: usize = 8;

/// A wake-up takes no further measurement once it has worked this long (a loaded disk can
/// make one `fdatasync` take hundreds of milliseconds).
const CYCLE_BUDGET: std::time::Duration = std::time::Duration::from_millis(50);

fn main() -> ExitCode {
    wtm_runtime::process_main(NAME, run)
}

/// The header of a belief published now.
fn header(setup: &MissionSetup, seq: u64, last_decided: u64, predicted: bool, plan_seq: u64) -> BeliefHeader {
    let g = setup.grid();
    BeliefHeader {
        version: BeliefHeader::VERSION,
        predicted: predicted as u32,
        seq,
        source_measurement_seq: last_decided,
        plan_seq,
        width: g.width,
        height: g.height,
        resolution_m: g.resolution_m as f32,
        origin_x_m: 0.0,
        origin_y_m: 0.0,
        _reserved: 0,
    }
}

fn publish(
    publisher: &BeliefPublisher,
    header: &BeliefHeader,
    cells: &[BeliefCell],
) -> Result<(), wtm_ipc::IpcError> {
    wtm_ipc::send_belief(publisher, header, cells)
}

fn send_ack(publisher: &TypedPublisher<MeasurementAck>, ack: MeasurementAck) {
    if let Ok(mut s) = wtm_ipc::loan_zeroed(publisher) {
        *s.payload_mut() = ack;
        let _ = s.send();
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = CommonArgs::from_env()?;
    let mut harness = Harness::new(&args, NAME, process_id::MAP_FUSION)?;
    // `--journal DIR` is ours (DIR is then the top of the journal's tree); the rest are
    // mission overrides.
    let mut rest = args.rest.clone();
    let (journal_top, journal_dir) = match rest.iter().position(|a| a == "--journal") {
        Some(i) if i + 1 < rest.len() => {
            let dir = std::path::PathBuf::from(rest.remove(i + 1));
            rest.remove(i);
            (dir.clone(), dir)
        }
        Some(_) => return Err("--journal needs a directory".into()),
        None => default_journal_location(harness.domain()),
    };
    // A campaign's flags (docs/campaign.md) change nothing here: map-fusion fuses what it is
    // sent, the rover's own odometry readings included.
    let (_, rest) = wtm_campaign::CampaignArgs::extract(&rest)?;
    let setup = MissionSetup::for_process(args.scenario.as_deref(), args.seed, &rest)?;
    let cells = setup.grid().cells();
    // Until the journal is replayed the counts are not known: say so rather than report 0.
    harness.announce_state(ProcessState::Replaying)?;
    let (mut f, recovery) = Fusion::open(setup, &journal_top, &journal_dir, JournalOptions::default())?;
    if recovery.records_replayed > 0 || !recovery.is_clean() || !recovery.warnings.is_empty() {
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

    let mut predicted = vec![BeliefCell::default(); cells];
    // Belief sequences keep growing across restarts (CLOCK_MONOTONIC is system-wide), so a
    // reader never mistakes a restarted map-fusion's first belief for an old one. Fused and
    // predicted beliefs share the counter.
    let mut seq = wtm_runtime::clock::monotonic_ns() / 1_000;
    let mut fused_seq = seq;
    publish(&belief_pub, &header(f.setup(), seq, f.last_decided(), false, 0), f.belief())?;
    belief_notify.notify()?;
    wtm_log!(
        NAME,
        "published belief {} ({} x {} cells, {} measurement(s) decided so far, next seq {})",
        seq,
        f.setup().grid().width,
        f.setup().grid().height,
        f.last_decided(),
        f.next_seq()
    );
    // The heartbeat reports the recovered counts from the first beat.
    harness.cycle_mut().set_measurements(f.figures());
    // Senders waiting on the previous instance resend from here at once.
    send_ack(&ack_pub, f.ready());
    ack_notify.notify()?;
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
        // A snapshot due takes this wake-up of its own.
        let cycle_start = std::time::Instant::now();
        if f.snapshot_due() {
            if let Err(e) = f.maybe_snapshot() {
                wtm_log!(NAME, "snapshot failed (the log still holds every record): {e}");
            }
            return Flow::Pending;
        }
        // Samples can arrive without a notification (a sample sent while a restarted peer was
        // still connecting), so every wake-up, the heartbeat's too, looks at both inputs. The
        // measurements of one wake-up are decided as a group: one fdatasync makes all their
        // decisions durable, then one belief is published and each is answered.
        let mut batch = [(0u64, None::<map_fusion::Answer>); MAX_PER_CYCLE];
        let mut handled = 0;
        let mut more = false;
        while handled < MAX_PER_CYCLE {
            if handled > 0 && (cycle_start.elapsed() >= CYCLE_BUDGET || f.snapshot_due()) {
                more = true;
                break;
            }
            let Ok(Some(sample)) = measurement_sub.receive() else { break };
            cycle.set_state(ProcessState::Busy);
            let m: &CopterMeasurement = sample.payload();
            let answer = f.handle_deferred(m);
            if answer.status == AckStatus::Rejected {
                let position = answer.position.map(|p| format!(", reading {p}")).unwrap_or_default();
                wtm_log!(
                    NAME,
                    "rejected measurement {}: {} ({}{position}){}",
                    m.seq,
                    answer.reason.describe(),
                    answer.reason.name(),
                    if answer.decided { "; its seq is decided" } else { "" }
                );
            }
            batch[handled] = (m.seq, Some(answer));
            handled += 1;
            if f.failure().is_some() {
                break;
            }
        }
        let decided = batch[..handled].iter().any(|(_, a)| a.is_some_and(|a| a.decided));
        let durable = !decided || f.commit();
        let fused = batch[..handled].iter().any(|(_, a)| a.is_some_and(|a| a.fused()));
        if durable && fused {
            seq += 1;
            fused_seq = seq;
            let h = header(f.setup(), seq, f.last_decided(), false, 0);
            if let Err(e) = publish(&belief_pub, &h, f.belief()) {
                wtm_log!(NAME, "cannot publish belief {seq}: {e}");
            }
            let _ = belief_notify.notify();
        }
        for (m_seq, answer) in &batch[..handled] {
            let Some(mut answer) = *answer else { continue };
            if !durable && answer.decided {
                answer = map_fusion::Answer::not_durable();
            }
            send_ack(&ack_pub, f.ack(*m_seq, &answer));
        }
        if handled > 0 {
            let _ = ack_notify.notify();
            cycle.set_measurements(f.figures());
        }
        if let Some(failure) = f.failure() {
            wtm_log!(NAME, "journal failed ({failure}); exiting so that a restart recovers");
            return Flow::Stop;
        }
        while let Ok(Some(sample)) = plan_sub.receive() {
            let plan: &CopterPlan = sample.payload();
            // Only a plan made on the current fused belief that continues the iteration gets
            // an answer; the rest are stale or final.
            if !plan.is_current_version() || plan.is_final() || plan.belief_seq != fused_seq {
                continue;
            }
            cycle.set_state(ProcessState::Busy);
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
            let s = f.setup();
            match predict_belief(
                f.belief(),
                Some(&s.site.texture),
                s.grid(),
                &s.camera,
                &obs[..n],
                &mut predicted,
            ) {
                Ok(()) => {
                    seq += 1;
                    let h = header(s, seq, f.last_decided(), true, plan.seq);
                    if let Err(e) = publish(&predicted_pub, &h, &predicted) {
                        wtm_log!(NAME, "cannot publish predicted belief {seq}: {e}");
                    }
                    let _ = predicted_notify.notify();
                }
                Err(e) => wtm_log!(NAME, "cannot predict from plan {}: {e}", plan.seq),
            }
        }
        cycle.set_state(ProcessState::Idle);
        let waiting = measurement_sub.has_samples().unwrap_or(false);
        if f.snapshot_due() || ((more || handled == MAX_PER_CYCLE) && waiting) {
            Flow::Pending
        } else {
            Flow::Continue
        }
    })?;
    let figures = f.figures();
    wtm_log!(
        NAME,
        "{exit:?}: fused {}, rejected {}, resends recognised {}, retries asked {}, refused {}",
        figures.fused,
        figures.rejected,
        figures.duplicate,
        figures.retried,
        figures.refused
    );
    if let Some(failure) = f.failure() {
        return Err(format!("journal failure: {failure}").into());
    }
    Ok(())
}
