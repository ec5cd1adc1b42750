//! copter-sched: plans where the copter maps, for every new rover path.
//!
//! It holds the newest fused belief (zero-copy, out of shared memory) and sleeps until
//! rover-nav publishes a path. This is the paper's Algorithm 2 spread over the set:
//! * a path planned on a fused belief starts an iteration: plan the copter's images for it on
//!   that belief and publish the plan (`CONTINUE`); map-fusion answers with the predicted
//!   belief and rover-nav replans on it;
//! * a path planned on the predicted belief of this process's latest plan continues it: plan
//!   again; an unchanged plan ends the iteration (`CONVERGED`), and after `iteration_cap`
//!   plans the last one is re-announced as final (`CAP_REACHED`).
//!
//! The decisions are `copter_sched::Schedule`'s, which applies the iteration rule of
//! `wtm_planner::iteration` (the one `Mission::run` follows), so the final rover path and
//! copter plan are the ones `wheretomap plan` finds.
//!
//! A path can arrive before the belief it was planned on: both are published with history,
//! but each subscriber gets a publisher's history only when that publisher next updates its
//! connections, so at start-up copter-sched's path subscriber may be served before its
//! belief subscriber. Such a path is kept (copied into a slot allocated at start-up) and
//! taken up again at every wake-up, the heartbeat's included, until its belief is here or
//! a newer path replaces it (rover-nav plans only on a new belief, so a dropped path would
//! stall the iteration).
//!
//! With `--campaign POLICY` (a campaign's set, docs/campaign.md) it is the copter of a
//! multi-sol campaign instead: on a decision request of `wheretomap/rover_state` it reads the
//! campaign's state (the battery, the rover's cell and plan, the sol) and, on the fused belief
//! of the request's measurements, makes the policy's decision with the library's own
//! [`wtm_campaign::Campaign::decide`] (the sortie's rover-copter iteration runs here, in one
//! process, as in the single-process campaign), and publishes it as a `SortieDecision` naming
//! the request. A request is answered every time it is received.

use std::process::ExitCode;

use copter_sched::{OnPath, PathMeta, Schedule};
use wtm_campaign::ipc::write_decision;
use wtm_campaign::requests::{RequestInputs, answer_decision};
use wtm_campaign::{Campaign, CampaignArgs, CampaignSettings, CampaignState, Phase, Policy};
use wtm_ipc::{
    BELIEF, BeliefSample, COPTER_PLAN, CopterPlan, IterationState, MAX_FLIGHT_POINTS, MAX_IMAGES,
    PlanOutcome, ProcessState, ROVER_PATH, RoverPath, Versioned, cells_as_belief, process_id,
};
use wtm_ipc::{SORTIE, SortieDecision};
use wtm_mission::MissionSetup;
use wtm_planner::copter::{CopterPlan as Plan, CopterPlanner, CopterProblem, PlanStatus};
use wtm_planner::iteration::IterationStep;
use wtm_runtime::{CommonArgs, Flow, Harness, Wake, wtm_log};

wtm_runtime::install_counting_allocator!();

const NAME: &str = "copter-sched";

fn main() -> ExitCode {
    wtm_runtime::process_main(NAME, run)
}

/// What became of a rover path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Handled {
    /// Planned on, or ignored for good.
    Done,
    /// Planned on a fused belief this process has not received yet: keep it.
    WaitForBelief,
}

fn write_plan(out: &mut CopterPlan, plan: &Plan) {
    out.version = CopterPlan::VERSION;
    out.value = plan.value;
    out.status = match plan.status {
        PlanStatus::Planned | PlanStatus::NoImagesRequested => PlanOutcome::Ok.wire(),
        PlanStatus::NoCandidates | PlanStatus::NoFeasiblePlan => PlanOutcome::Infeasible.wire(),
    };
    let obs = plan.observations();
    out.count = obs.len().min(MAX_IMAGES) as u32;
    for (dst, o) in out.observations.iter_mut().zip(obs) {
        *dst = wtm_ipc::Observation {
            x_m: o.x,
            y_m: o.y,
            z_m: o.z,
            footprint_side_m: o.footprint_side_m,
            noise_var: o.noise_var,
        };
    }
    let flight = plan.flight_path();
    out.flight_len = flight.len().min(MAX_FLIGHT_POINTS) as u32;
    out.flight_path[..out.flight_len as usize].copy_from_slice(&flight[..out.flight_len as usize]);
    out.flight_length_m = plan.flight_length_m;
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = CommonArgs::from_env()?;
    let (campaign, rest) = CampaignArgs::extract(&args.rest)?;
    let mut harness = Harness::new(&args, NAME, process_id::COPTER_SCHED)?;
    let setup = MissionSetup::for_process(args.scenario.as_deref(), args.seed, &rest)?;
    if let Some(c) = campaign {
        let images = wtm_mission::Overrides::from_args(&rest)?.images;
        let settings = CampaignSettings::new(&setup, c.sols, images)?;
        return run_campaign(harness, setup, settings, c.policy);
    }
    let grid = *setup.grid();
    let node = harness.node();

    let belief_service = wtm_ipc::open_belief_service(node, &BELIEF)?;
    let belief_sub = wtm_ipc::belief_subscriber(&belief_service, &BELIEF)?;
    let path_service = wtm_ipc::open_service::<RoverPath>(node, &ROVER_PATH)?;
    let path_sub = wtm_ipc::create_subscriber(&path_service, &ROVER_PATH)?;
    let path_listen =
        wtm_ipc::create_listener(&wtm_ipc::open_event(node, ROVER_PATH.name)?, ROVER_PATH.name)?;
    let plan_service = wtm_ipc::open_service::<CopterPlan>(node, &COPTER_PLAN)?;
    let plan_pub = wtm_ipc::create_publisher(&plan_service, &COPTER_PLAN)?;
    let plan_notify =
        wtm_ipc::create_notifier(&wtm_ipc::open_event(node, COPTER_PLAN.name)?, COPTER_PLAN.name)?;

    let mut planner = CopterPlanner::new(grid, setup.capacities.copter)?;
    let mut schedule = Schedule::new(setup.settings.iteration_cap);
    let mut belief: Option<BeliefSample> = None;
    let mut seq = 0u64;
    // A path waiting for its belief (see the module docs).
    let mut pending = wtm_ipc::boxed_zeroed::<RoverPath>();
    let mut has_pending = false;
    harness.startup_complete();

    // Every wake-up, the heartbeat's too, looks at the input: a sample can arrive without a
    // notification (sent while a restarted peer was still connecting).
    let exit = harness.run(&[&path_listen], |cycle, wake| {
        if matches!(wake, Wake::Heartbeat) {
            // Connection set-up in idle time (it allocates), not inside a planning cycle.
            wtm_ipc::update_connections(&[&belief_sub, &path_sub, &plan_pub, &plan_notify]);
        }
        // Hold the newest fused belief. One sample may be borrowed at a time, so the held one
        // is released only when a newer one is waiting.
        let ignored = wtm_ipc::hold_newest_belief(&belief_sub, &mut belief, grid.cells(), |_| {});
        if ignored > 0 {
            wtm_log!(NAME, "ignored {ignored} belief(s) with a wrong version or size");
        }
        let mut on_path = |path: &RoverPath, cycle: &mut wtm_runtime::Cycle| -> Handled {
            cycle.set_state(ProcessState::Busy);
            // Schedule::on_path ignores an unusable path (another version, or no path).
            let meta = PathMeta {
                predicted: path.predicted != 0,
                belief_seq: path.belief_seq,
                belief_plan_seq: path.belief_plan_seq,
                usable: path.is_current_version() && path.is_planned(),
            };
            let held = belief.as_ref().map(|b| b.user_header().seq);
            let (plan, state, made) = match schedule.on_path(&meta, held) {
                OnPath::WaitForBelief => return Handled::WaitForBelief,
                OnPath::Ignore => return Handled::Done,
                OnPath::Final { iteration } => {
                    let Some(plan) = schedule.last_plan().copied() else { return Handled::Done };
                    seq += 1;
                    (plan, IterationState::CapReached.wire(), iteration)
                }
                OnPath::Plan(made_for) => {
                    let Some(b) = &belief else { return Handled::WaitForBelief };
                    let problem = CopterProblem {
                        grid: &grid,
                        belief: cells_as_belief(b.payload()),
                        texture: Some(&setup.site.texture),
                        rover_path: path.path(),
                        cost: &setup.cost,
                        camera: &setup.camera,
                        constraints: &setup.constraints,
                        lattice: &setup.lattice,
                        options: setup.options,
                    };
                    match planner.plan(&problem, setup.settings.solver, setup.settings.seed) {
                        Ok(p) => {
                            seq += 1;
                            let announce = schedule.record(made_for, *p, seq);
                            let state = match announce.step {
                                IterationStep::Continue => IterationState::Continue.wire(),
                                IterationStep::Converged => IterationState::Converged.wire(),
                                IterationStep::CapReached => IterationState::CapReached.wire(),
                            };
                            (*p, state, announce.iteration)
                        }
                        Err(e) => {
                            wtm_log!(NAME, "no copter plan for rover path {}: {e}", path.seq);
                            return Handled::Done;
                        }
                    }
                }
            };
            // The fused belief the iteration runs on (held: a plan is made only then).
            let Some(base) = held else { return Handled::Done };
            match wtm_ipc::loan_zeroed(&plan_pub) {
                Ok(mut out) => {
                    let p: &mut CopterPlan = out.payload_mut();
                    write_plan(p, &plan);
                    p.seq = seq;
                    p.rover_path_seq = path.seq;
                    p.belief_seq = base;
                    p.iteration_state = state;
                    p.iteration = made;
                    if let Err(e) = out.send() {
                        wtm_log!(NAME, "cannot publish copter plan {seq}: {e:?}");
                    }
                    let _ = plan_notify.notify();
                }
                Err(e) => wtm_log!(NAME, "cannot loan a copter plan sample: {e}"),
            }
            Handled::Done
        };
        // A kept path first, then the new ones; a new path supersedes a kept one.
        if has_pending && on_path(&pending, cycle) == Handled::Done {
            has_pending = false;
        }
        while let Ok(Some(path_sample)) = path_sub.receive() {
            let path: &RoverPath = path_sample.payload();
            has_pending = on_path(path, cycle) == Handled::WaitForBelief;
            if has_pending {
                *pending = *path;
            }
        }
        cycle.set_state(ProcessState::Idle);
        Flow::Continue
    })?;
    wtm_log!(NAME, "{exit:?} after {seq} copter plans");
    Ok(())
}

/// The campaign's copter-sched: decides on rover-drive's decision requests (module docs).
fn run_campaign(
    mut harness: Harness,
    setup: MissionSetup,
    settings: CampaignSettings,
    policy: Policy,
) -> Result<(), Box<dyn std::error::Error>> {
    let grid = *setup.grid();
    let node = harness.node();
    let (mut inputs, listeners) = RequestInputs::open(node, Phase::Decide, grid.cells())?;
    let sortie_service = wtm_ipc::open_service::<SortieDecision>(node, &SORTIE)?;
    let sortie_pub = wtm_ipc::create_publisher(&sortie_service, &SORTIE)?;
    let sortie_notify = wtm_ipc::create_notifier(&wtm_ipc::open_event(node, SORTIE.name)?, SORTIE.name)?;

    let mut campaign = Campaign::new(&setup, &settings)?;
    let mut state = CampaignState::new(&setup, &settings, policy, 0);
    let mut decisions = 0u64;
    harness.startup_complete();

    let exit = harness.run(&listeners.each_ref(), |cycle, wake| {
        if matches!(wake, Wake::Heartbeat) {
            inputs.update_connections();
            wtm_ipc::update_connections(&[&sortie_pub, &sortie_notify]);
        }
        let (ignored, ready) = inputs.receive();
        if ignored > 0 {
            wtm_log!(NAME, "ignored {ignored} belief(s) with a wrong version or size");
        }
        let Some((b, request)) = ready else { return Flow::Continue };
        cycle.set_state(ProcessState::Busy);
        let belief = cells_as_belief(b.payload());
        let decided = answer_decision(&mut campaign, &setup, &settings, policy, request, &mut state, belief);
        match decided {
            Ok(d) => match wtm_ipc::loan_zeroed(&sortie_pub) {
                Ok(mut out) => match write_decision(request.request, state.sol, &d, out.payload_mut()) {
                    Ok(()) => {
                        decisions += 1;
                        if let Err(e) = out.send() {
                            wtm_log!(NAME, "cannot publish decision {}: {e:?}", request.request);
                        }
                        let _ = sortie_notify.notify();
                    }
                    Err(e) => wtm_log!(NAME, "cannot write decision {}: {e}", request.request),
                },
                Err(e) => wtm_log!(NAME, "cannot loan a decision sample: {e}"),
            },
            Err(e) => {
                wtm_log!(NAME, "no decision for request {} (sol {}): {e}", request.request, request.sol)
            }
        }
        cycle.set_state(ProcessState::Idle);
        Flow::Continue
    })?;
    wtm_log!(NAME, "{exit:?} after {decisions} campaign decision(s)");
    Ok(())
}
