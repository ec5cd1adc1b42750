//! rover-drive: the campaign's rover (docs/campaign.md, "Across the process set").
//!
//! It simulates the rover's drive and localization on the scenario's hidden truth (or a
//! truth draw), and runs the campaign's conversation ([`wtm_campaign::Progress`]) with the
//! rest of the set:
//! * it publishes the campaign's state and current request on `wheretomap/rover_state`
//!   (sol, cell, covariance, driven cells, plan, battery, every finished sol);
//! * a plan request is answered by rover-nav's `RoverPath` from the rover's cell on the
//!   fused belief of the request's measurements ([`rover_drive::BeliefLog`] tells which);
//! * a decision request by copter-sched's `SortieDecision` naming the request;
//! * it sends the sortie's images (read from the truth) and the rover's own odometry
//!   readings of the cells it drove as measurements, one at a time, and goes on when
//!   map-fusion answers ([`rover_drive::Sender`]);
//! * it drives on the fused belief of all the measurements so far.
//!
//! Crash-only: the progress is saved (atomically, flushed) after every step and before
//! anything is published or sent, so a restart carries on from the last step with the same
//! request numbers, seqs and readings; every peer answers the current request again when it
//! restarts (the services keep their last sample for late readers).

use std::process::ExitCode;
use std::time::Instant;

use wtm_belief::CellReading;
use wtm_campaign::ipc::{check_capacity, read_decision, write_rover_state};
use wtm_campaign::{CampaignArgs, CampaignSettings, Phase, Progress, truth_for};
use wtm_ipc::{
    BELIEF, BeliefSample, CopterMeasurement, MEASUREMENT_ACK, MEASUREMENTS, MeasurementAck, ProcessState,
    ROVER_PATH, ROVER_STATE, RoverPath, RoverState, SORTIE, SortieDecision, Versioned, cells_as_belief,
    process_id,
};
use wtm_mission::{MissionSetup, Overrides};
use wtm_runtime::{CommonArgs, Flow, Harness, Wake, wtm_log};

use rover_drive::{AckEvent, BeliefLog, SavedProgress, Sender, default_state_dir, write_measurement};

wtm_runtime::install_counting_allocator!();

const NAME: &str = "rover-drive";

fn main() -> ExitCode {
    wtm_runtime::process_main(NAME, run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = CommonArgs::from_env()?;
    let (campaign, rest) = CampaignArgs::extract(&args.rest)?;
    let Some(campaign) = campaign else {
        return Err(
            "rover-drive runs a campaign: give --campaign POLICY (never, one-shot, greedy, when-to-map)"
                .into(),
        );
    };
    let mut harness = Harness::new(&args, NAME, process_id::ROVER_DRIVE)?;
    let setup = MissionSetup::for_process(args.scenario.as_deref(), args.seed, &rest)?;
    let images = Overrides::from_args(&rest)?.images;
    let settings = CampaignSettings::new(&setup, campaign.sols, images)?;
    check_capacity(&setup, &settings)?;
    let cells = setup.grid().cells();
    let mut truth = vec![0.0f32; cells];
    truth_for(&setup, &mut None, campaign.draw, &mut truth)?;

    let fresh = Progress::new(&setup, &settings, campaign.policy, campaign.draw);
    let dir = campaign.state_dir.clone().unwrap_or_else(|| default_state_dir(harness.domain()));
    let saved = SavedProgress::new(&dir, SavedProgress::key_of(&setup, &settings, &fresh))?;
    let mut progress = match saved.load()? {
        Some(p) => {
            wtm_log!(
                NAME,
                "carrying on from {}: sol {}, phase {}, request {}, {} measurement(s) fused",
                saved.path().display(),
                p.state.sol,
                p.phase.name(),
                p.request,
                p.state.belief_version
            );
            p
        }
        None => {
            saved.save(&fresh)?;
            wtm_log!(NAME, "campaign {} on truth draw {}", campaign.policy.name(), campaign.draw);
            fresh
        }
    };

    let node = harness.node();
    let state_service = wtm_ipc::open_service::<RoverState>(node, &ROVER_STATE)?;
    let state_pub = wtm_ipc::create_publisher(&state_service, &ROVER_STATE)?;
    let state_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, ROVER_STATE.name)?, ROVER_STATE.name)?;
    let sortie_service = wtm_ipc::open_service::<SortieDecision>(node, &SORTIE)?;
    let sortie_sub = wtm_ipc::create_subscriber(&sortie_service, &SORTIE)?;
    let sortie_listen = wtm_ipc::create_listener(&wtm_ipc::open_event(node, SORTIE.name)?, SORTIE.name)?;
    let path_service = wtm_ipc::open_service::<RoverPath>(node, &ROVER_PATH)?;
    let path_sub = wtm_ipc::create_subscriber(&path_service, &ROVER_PATH)?;
    let path_listen =
        wtm_ipc::create_listener(&wtm_ipc::open_event(node, ROVER_PATH.name)?, ROVER_PATH.name)?;
    let belief_service = wtm_ipc::open_belief_service(node, &BELIEF)?;
    let belief_sub = wtm_ipc::belief_subscriber(&belief_service, &BELIEF)?;
    let belief_listen = wtm_ipc::create_listener(&wtm_ipc::open_event(node, BELIEF.name)?, BELIEF.name)?;
    let measurement_service = wtm_ipc::open_service::<CopterMeasurement>(node, &MEASUREMENTS)?;
    let measurement_pub = wtm_ipc::create_publisher(&measurement_service, &MEASUREMENTS)?;
    let measurement_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, MEASUREMENTS.name)?, MEASUREMENTS.name)?;
    let ack_service = wtm_ipc::open_service::<MeasurementAck>(node, &MEASUREMENT_ACK)?;
    let ack_sub = wtm_ipc::create_subscriber(&ack_service, &MEASUREMENT_ACK)?;
    let ack_listen =
        wtm_ipc::create_listener(&wtm_ipc::open_event(node, MEASUREMENT_ACK.name)?, MEASUREMENT_ACK.name)?;

    let mut belief: Option<BeliefSample> = None;
    let mut log = BeliefLog::default();
    let mut sender = Sender::default();
    let mut readings: Vec<CellReading> = Vec::with_capacity(wtm_ipc::MAX_CELLS_PER_MEASUREMENT);
    // A path that names a belief not received yet (both are published with history, and a
    // subscriber may be served by one publisher before the other): kept until it is.
    let mut kept_path = wtm_ipc::boxed_zeroed::<RoverPath>();
    let mut has_kept_path = false;
    let mut failed: Option<String> = None;
    let publish = |progress: &Progress, failed: bool| match wtm_ipc::loan_zeroed(&state_pub) {
        Ok(mut out) => {
            if let Err(e) = write_rover_state(progress, failed, out.payload_mut()) {
                wtm_log!(NAME, "cannot write the campaign state: {e}");
                return;
            }
            if let Err(e) = out.send() {
                wtm_log!(NAME, "cannot publish the campaign state: {e:?}");
            }
            let _ = state_notify.notify();
        }
        Err(e) => wtm_log!(NAME, "cannot loan a campaign state sample: {e}"),
    };
    publish(&progress, false);
    harness.startup_complete();

    let exit = harness.run(&[&belief_listen, &path_listen, &sortie_listen, &ack_listen], |cycle, wake| {
        if matches!(wake, Wake::Heartbeat) {
            wtm_ipc::update_connections(&[
                &state_pub,
                &state_notify,
                &sortie_sub,
                &path_sub,
                &belief_sub,
                &measurement_pub,
                &measurement_notify,
                &ack_sub,
            ]);
        }
        // The newest fused belief; one sample may be borrowed at a time.
        let ignored = wtm_ipc::hold_newest_belief(&belief_sub, &mut belief, cells, |s| {
            let h = s.user_header();
            log.record(h.seq, h.source_measurement_seq);
        });
        if ignored > 0 {
            wtm_log!(NAME, "ignored {ignored} belief(s) with a wrong version or size");
        }
        if failed.is_some() {
            // Drain the inputs and wait for the launcher to stop the set.
            while let Ok(Some(_)) = ack_sub.receive() {}
            while let Ok(Some(_)) = path_sub.receive() {}
            while let Ok(Some(_)) = sortie_sub.receive() {}
            return Flow::Continue;
        }
        let before = (progress.request, progress.phase, progress.state.belief_version, progress.images_fused);
        let result = step(
            &setup,
            &settings,
            &truth,
            &mut progress,
            belief.as_ref(),
            &log,
            &mut sender,
            &ack_sub,
            &path_sub,
            &sortie_sub,
            (&mut kept_path, &mut has_kept_path),
        );
        if let Err(e) = result {
            wtm_log!(NAME, "the campaign stops: {e}");
            failed = Some(e);
            publish(&progress, true);
            cycle.set_state(ProcessState::Fault);
            return Flow::Continue;
        }
        let after = (progress.request, progress.phase, progress.state.belief_version, progress.images_fused);
        if after != before {
            cycle.set_state(ProcessState::Busy);
            // Durable before anyone sees it.
            if let Err(e) = saved.save(&progress) {
                wtm_log!(NAME, "cannot save the progress ({e}); exiting so that a restart carries on");
                return Flow::Stop;
            }
            publish(&progress, false);
            if progress.is_done() {
                wtm_log!(
                    NAME,
                    "campaign over after {} sol(s): Omega_true {:.6}, {} flight(s)",
                    progress.state.records.len(),
                    progress.state.track.omega(setup.cost.weight()),
                    progress.state.flights
                );
            }
        }
        // The pending measurement.
        let now = Instant::now();
        if sender.want_send(progress.pending_seq(), now) {
            match progress.measurement(&setup, &settings, &truth, &mut readings) {
                Ok(Some(m)) => match wtm_ipc::loan_zeroed(&measurement_pub) {
                    Ok(mut out) => {
                        match write_measurement(
                            &setup,
                            &settings,
                            &progress,
                            &m,
                            &mut readings,
                            out.payload_mut(),
                        ) {
                            Ok(()) => {
                                if let Err(e) = out.send() {
                                    wtm_log!(NAME, "cannot send measurement {}: {e:?}", m.seq);
                                }
                                let _ = measurement_notify.notify();
                                sender.on_sent(m.seq, now);
                            }
                            Err(e) => {
                                wtm_log!(NAME, "the campaign stops: measurement {}: {e}", m.seq);
                                failed = Some(e.to_string());
                                publish(&progress, true);
                            }
                        }
                    }
                    Err(e) => wtm_log!(NAME, "cannot loan a measurement sample: {e}"),
                },
                Ok(None) => {}
                Err(e) => {
                    wtm_log!(NAME, "the campaign stops: {e}");
                    failed = Some(e.to_string());
                    publish(&progress, true);
                }
            }
        }
        cycle.set_state(ProcessState::Idle);
        if after != before { Flow::Pending } else { Flow::Continue }
    })?;
    wtm_log!(
        NAME,
        "{exit:?} in sol {}, phase {}, {} send(s)",
        progress.state.sol,
        progress.phase.name(),
        sender.sends()
    );
    Ok(())
}

/// Takes in what arrived and makes the steps it allows. Errors stop the campaign.
#[allow(clippy::too_many_arguments)]
fn step(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    truth: &[f32],
    progress: &mut Progress,
    belief: Option<&BeliefSample>,
    log: &BeliefLog,
    sender: &mut Sender,
    ack_sub: &wtm_ipc::TypedSubscriber<MeasurementAck>,
    path_sub: &wtm_ipc::TypedSubscriber<RoverPath>,
    sortie_sub: &wtm_ipc::TypedSubscriber<SortieDecision>,
    (kept_path, has_kept_path): (&mut RoverPath, &mut bool),
) -> Result<(), String> {
    // map-fusion must hold exactly the measurements this campaign sent.
    if let Some(b) = belief {
        let v = b.user_header().source_measurement_seq;
        let most = progress.pending_seq().unwrap_or(progress.state.belief_version);
        if v > most {
            return Err(format!(
                "map-fusion's belief holds {v} measurement(s), this campaign sent at most {most} \
                 (the domain's journal was used before: use a fresh domain)"
            ));
        }
    }
    while let Ok(Some(sample)) = ack_sub.receive() {
        match sender.on_ack(sample.payload()) {
            AckEvent::Fused(seq) => progress.on_fused(setup, settings, seq).map_err(|e| e.to_string())?,
            AckEvent::Refused(seq, reason) => {
                return Err(format!(
                    "map-fusion refused measurement {seq}: {} ({})",
                    reason.describe(),
                    reason.name()
                ));
            }
            AckEvent::Mismatch { next_seq, pending } => {
                return Err(format!(
                    "map-fusion expects measurement {next_seq}, the campaign's next is {pending} \
                     (its journal does not hold this campaign's measurements)"
                ));
            }
            AckEvent::Nothing => {}
        }
    }
    // Plans: the kept one first, then the new ones.
    let on_path = |p: &RoverPath, progress: &mut Progress| -> Result<bool, String> {
        if progress.phase != Phase::Plan || !p.is_current_version() || p.predicted != 0 {
            return Ok(false);
        }
        let Some(version) = log.version_of(p.belief_seq) else { return Ok(true) };
        if version != progress.state.belief_version {
            return Ok(false);
        }
        if !p.is_planned() {
            return Err(format!(
                "rover-nav found no path from cell {} on the belief of {version} measurement(s)",
                progress.state.track.cell()
            ));
        }
        if p.path().first() != Some(&progress.state.track.cell()) {
            return Ok(false); // a path of another request on the same belief
        }
        progress.on_plan(setup, p.path(), p.j).map_err(|e| e.to_string())?;
        Ok(false)
    };
    if *has_kept_path {
        *has_kept_path = on_path(kept_path, progress)?;
    }
    while let Ok(Some(sample)) = path_sub.receive() {
        if on_path(sample.payload(), progress)? {
            *kept_path = *sample.payload();
            *has_kept_path = true;
        }
    }
    while let Ok(Some(sample)) = sortie_sub.receive() {
        let d: &SortieDecision = sample.payload();
        if progress.phase == Phase::Decide && d.is_current_version() && d.request == progress.request {
            let (sortie, value) = read_decision(d).map_err(|e| e.to_string())?;
            progress.on_decision(settings, sortie, value).map_err(|e| e.to_string())?;
        }
    }
    if progress.phase == Phase::Drive
        && let Some(b) = belief
        && b.user_header().source_measurement_seq == progress.state.belief_version
    {
        progress.drive(setup, settings, cells_as_belief(b.payload()), truth).map_err(|e| e.to_string())?;
    }
    Ok(())
}
