//! rover-nav: plans the rover path on every new belief.
//!
//! It sleeps until map-fusion publishes a fused belief or a predicted belief, plans the rover
//! path on it (the scenario's objective; the exact p-quantile path by default) straight out
//! of shared memory, and publishes the path with its cost (M, the exact V and J, V_plan and
//! J_plan, the paper's J) and the sequence of the belief it used. A predicted belief older
//! than the newest fused one is stale and skipped (`rover_nav::Freshness`).
//!
//! The planner and every buffer are allocated before the loop starts.
//!
//! With `--campaign POLICY` (a campaign's set, docs/campaign.md) it plans only what
//! rover-drive asks for: on a plan request of `wheretomap/rover_state` it plans from the
//! rover's current cell to the goal, with the cost model continued from the rover's
//! covariance so far, on the fused belief of the request's measurements
//! (`wtm_campaign::requests`), and publishes the path as above. A request is answered
//! every time it is received (a restarted rover-drive publishes it again).

use std::process::ExitCode;

use rover_nav::{BeliefMeta, Freshness, PlannedOn, write_path};
use wtm_campaign::requests::{RequestError, RequestInputs, answer_plan};
use wtm_campaign::{CampaignArgs, CampaignSettings, CampaignState, Phase, Policy, campaign_mask};
use wtm_ipc::{
    BELIEF, BeliefSample, MAX_PATH_CELLS, PREDICTED_BELIEF, ProcessState, ROVER_PATH, RoverPath,
    cells_as_belief, process_id,
};
use wtm_mission::MissionSetup;
use wtm_planner::iteration::landing_keep_out;
use wtm_planner::rover::RoverPlanner;
use wtm_runtime::{CommonArgs, Flow, Harness, Wake, wtm_log};

wtm_runtime::install_counting_allocator!();

const NAME: &str = "rover-nav";

fn main() -> ExitCode {
    wtm_runtime::process_main(NAME, run)
}

/// Keeps only the newest valid sample of a subscriber.
fn newest(sub: &wtm_ipc::BeliefSubscriber, cells: usize) -> Option<BeliefSample> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        if wtm_ipc::check_belief(&s).is_ok() && s.payload().len() == cells {
            last = Some(s);
        } else {
            wtm_log!(NAME, "ignored a belief with a wrong version or size");
        }
    }
    last
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = CommonArgs::from_env()?;
    let (campaign, rest) = CampaignArgs::extract(&args.rest)?;
    let mut harness = Harness::new(&args, NAME, process_id::ROVER_NAV)?;
    let setup = MissionSetup::for_process(args.scenario.as_deref(), args.seed, &rest)?;
    if campaign.is_some() {
        return run_campaign(harness, setup);
    }
    let grid = *setup.grid();
    let node = harness.node();

    let belief_service = wtm_ipc::open_belief_service(node, &BELIEF)?;
    let belief_sub = wtm_ipc::belief_subscriber(&belief_service, &BELIEF)?;
    let belief_listen = wtm_ipc::create_listener(&wtm_ipc::open_event(node, BELIEF.name)?, BELIEF.name)?;
    let predicted_service = wtm_ipc::open_belief_service(node, &PREDICTED_BELIEF)?;
    let predicted_sub = wtm_ipc::belief_subscriber(&predicted_service, &PREDICTED_BELIEF)?;
    let predicted_listen =
        wtm_ipc::create_listener(&wtm_ipc::open_event(node, PREDICTED_BELIEF.name)?, PREDICTED_BELIEF.name)?;
    let path_service = wtm_ipc::open_service::<RoverPath>(node, &ROVER_PATH)?;
    let path_pub = wtm_ipc::create_publisher(&path_service, &ROVER_PATH)?;
    let path_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, ROVER_PATH.name)?, ROVER_PATH.name)?;

    let max_path = (setup.capacities.max_path_cells).min(MAX_PATH_CELLS);
    let mut planner = RoverPlanner::new(grid, max_path);
    // The same mask as the single-process iteration: passability with the landing keep-out.
    let mut mask = vec![0u8; grid.cells()];
    landing_keep_out(&grid, &setup.site.passable, &setup.constraints, &mut mask)?;
    let mut seq = 0u64;
    let mut freshness = Freshness::default();
    harness.startup_complete();

    let mut plan_on = |sample: &BeliefSample, cycle: &mut wtm_runtime::Cycle| {
        cycle.set_state(ProcessState::Busy);
        let h = *sample.user_header();
        let cells = cells_as_belief(sample.payload());
        seq += 1;
        let result = planner.plan(
            &setup.cost,
            cells,
            &mask,
            setup.rover_start,
            setup.rover_goal,
            setup.settings.objective,
        );
        if let Err(e) = &result {
            wtm_log!(NAME, "no rover path on belief {}: {e}", h.seq);
        }
        let on = PlannedOn { predicted: h.predicted, belief_seq: h.seq, belief_plan_seq: h.plan_seq };
        match wtm_ipc::loan_zeroed(&path_pub) {
            Ok(mut out) => {
                write_path(out.payload_mut(), seq, on, result.as_ref().ok());
                if let Err(e) = out.send() {
                    wtm_log!(NAME, "cannot publish rover path {seq}: {e:?}");
                }
                let _ = path_notify.notify();
            }
            Err(e) => wtm_log!(NAME, "cannot loan a rover path sample: {e}"),
        }
        cycle.set_state(ProcessState::Idle);
    };

    // Every wake-up, the heartbeat's too, looks at both inputs: a sample can arrive without a
    // notification (sent while a restarted peer was still connecting).
    let exit = harness.run(&[&belief_listen, &predicted_listen], |cycle, wake| {
        if matches!(wake, Wake::Heartbeat) {
            // Connection set-up in idle time (it allocates), and a late reader (a tool, a
            // restarted copter-sched) gets the current path now rather than at the next plan.
            wtm_ipc::update_connections(&[&belief_sub, &predicted_sub, &path_pub, &path_notify]);
        }
        // Fused beliefs first: a new one makes every older prediction stale. One solve per
        // wake-up: after one on a fused belief, a waiting predicted belief is taken up in the
        // next wake-up, right away but after the heartbeat if one is due (under a stream of
        // measurements both wait at once, and two 800 x 800 solves in a row on a loaded CPU
        // came near the heartbeat deadline).
        let meta = |s: &BeliefSample| BeliefMeta {
            seq: s.user_header().seq,
            source_measurement_seq: s.user_header().source_measurement_seq,
        };
        if let Some(s) = newest(&belief_sub, grid.cells()) {
            if freshness.on_fused(meta(&s)) {
                plan_on(&s, cycle);
            }
            return if predicted_sub.has_samples().unwrap_or(false) { Flow::Pending } else { Flow::Continue };
        }
        if let Some(s) = newest(&predicted_sub, grid.cells())
            && freshness.on_predicted(meta(&s))
        {
            plan_on(&s, cycle);
        }
        Flow::Continue
    })?;
    wtm_log!(NAME, "{exit:?} after {seq} rover paths");
    Ok(())
}

/// The campaign's rover-nav: plans only on rover-drive's plan requests (module docs).
fn run_campaign(mut harness: Harness, setup: MissionSetup) -> Result<(), Box<dyn std::error::Error>> {
    let grid = *setup.grid();
    let node = harness.node();
    let (mut inputs, listeners) = RequestInputs::open(node, Phase::Plan, grid.cells())?;
    let path_service = wtm_ipc::open_service::<RoverPath>(node, &ROVER_PATH)?;
    let path_pub = wtm_ipc::create_publisher(&path_service, &ROVER_PATH)?;
    let path_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, ROVER_PATH.name)?, ROVER_PATH.name)?;

    let mut planner = RoverPlanner::new(grid, setup.capacities.max_path_cells.min(MAX_PATH_CELLS));
    let mask = campaign_mask(&setup)?;
    // Any settings do to hold a state: only its track and sol are read here.
    let settings = CampaignSettings::new(&setup, None, None)?;
    let mut state = CampaignState::new(&setup, &settings, Policy::Never, 0);
    let mut seq = 0u64;
    harness.startup_complete();

    let exit = harness.run(&listeners.each_ref(), |cycle, wake| {
        if matches!(wake, Wake::Heartbeat) {
            inputs.update_connections();
            wtm_ipc::update_connections(&[&path_pub, &path_notify]);
        }
        let (ignored, ready) = inputs.receive();
        if ignored > 0 {
            wtm_log!(NAME, "ignored {ignored} belief(s) with a wrong version or size");
        }
        let Some((b, request)) = ready else { return Flow::Continue };
        cycle.set_state(ProcessState::Busy);
        let result =
            answer_plan(&mut planner, &setup, &mask, request, &mut state, cells_as_belief(b.payload()));
        match &result {
            // A request that does not read is not one to answer (rover-drive wrote it: a
            // fault there, logged here).
            Err(e @ RequestError::Payload(_)) => {
                wtm_log!(NAME, "ignored plan request {}: {e}", request.request);
                cycle.set_state(ProcessState::Idle);
                return Flow::Continue;
            }
            Err(e) => wtm_log!(NAME, "no rover path for plan request {}: {e}", request.request),
            Ok(_) => {}
        }
        seq += 1;
        let h = b.user_header();
        match wtm_ipc::loan_zeroed(&path_pub) {
            Ok(mut out) => {
                let on = PlannedOn { predicted: h.predicted, belief_seq: h.seq, belief_plan_seq: h.plan_seq };
                write_path(out.payload_mut(), seq, on, result.as_ref().ok());
                if let Err(e) = out.send() {
                    wtm_log!(NAME, "cannot publish rover path {seq}: {e:?}");
                }
                let _ = path_notify.notify();
            }
            Err(e) => wtm_log!(NAME, "cannot loan a rover path sample: {e}"),
        }
        cycle.set_state(ProcessState::Idle);
        Flow::Continue
    })?;
    wtm_log!(NAME, "{exit:?} after {seq} campaign rover path(s)");
    Ok(())
}
