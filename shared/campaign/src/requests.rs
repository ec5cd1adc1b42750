//! rover-drive's requests as the processes that answer them take them (feature `ipc`):
//! rover-nav answers the plan requests, copter-sched the decision requests.
//!
//! rover-drive publishes its whole state in a [`RoverState`] each time its phase changes; a
//! state in the answering process's phase is a request. The rule for taking one is the same
//! in both processes and lives here, once:
//! - the newest state of the current layout version counts; one of another phase withdraws
//!   a waiting request (the rover has moved on), one of another version is ignored;
//! - a request is answered once, on the fused belief of exactly the measurements it names
//!   (`RoverState::belief_version` = the belief's `source_measurement_seq`): until that
//!   belief is held it waits; a restarted rover-drive publishes it again and it is answered
//!   again.
//!
//! [`PendingRequest`] is that rule on plain payloads (a unit test drives it with no IPC),
//! [`answer_plan`] and [`answer_decision`] what each process computes for a request, and
//! [`RequestInputs`] the two subscriptions the rule reads, for the processes.

use wtm_belief::BeliefCell;
use wtm_ipc::iceoryx2::port::listener::Listener;
use wtm_ipc::{
    BELIEF, BeliefSample, BeliefSubscriber, IpcError, IpcNode, IpcService, ROVER_STATE, RoverPhase,
    RoverState, TypedSubscriber, Versioned,
};
use wtm_mission::MissionSetup;
use wtm_planner::rover::{RoverPlanner, RoverSolution};

use crate::campaign::{Campaign, CampaignError, CampaignSettings, CampaignState, Decision, plan_rover};
use crate::driver::Phase;
use crate::ipc::{PayloadError, read_state};
use crate::policy::Policy;

/// Why a request was not answered.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// The request's state does not read (version, lengths, cells, policy code).
    #[error("request state: {0}")]
    Payload(#[from] PayloadError),
    /// A decision request of another policy than the one this copter-sched runs.
    #[error("a request of policy {request}, this copter-sched runs {runs}")]
    Policy {
        /// The request's policy.
        request: &'static str,
        /// The process's.
        runs: &'static str,
    },
    /// The campaign step itself failed (no rover plan, no decision).
    #[error(transparent)]
    Campaign(#[from] CampaignError),
}

/// The request of one phase waiting to be answered (module docs).
#[derive(Debug, Clone)]
pub struct PendingRequest {
    phase: RoverPhase,
    // Boxed: a `RoverState` carries the whole track (tens of kilobytes).
    request: Box<RoverState>,
    pending: bool,
}

impl PendingRequest {
    /// Waits for requests of `phase`.
    pub fn new(phase: Phase) -> Self {
        Self { phase: phase.into(), request: wtm_ipc::boxed_zeroed(), pending: false }
    }

    /// Takes a state rover-drive published: one of the current version in this phase
    /// becomes the request (replacing a waiting one), one in another phase withdraws it,
    /// one of another version is ignored.
    pub fn offer(&mut self, state: &RoverState) {
        if !state.is_current_version() {
            return;
        }
        self.pending = state.rover_phase() == Ok(self.phase);
        if self.pending {
            *self.request = *state;
        }
    }

    /// Whether a request waits.
    pub fn is_pending(&self) -> bool {
        self.pending
    }

    /// The request to answer now, given the held fused belief's `source_measurement_seq`:
    /// the waiting request if it was made on that belief. It is then no longer pending.
    pub fn take_if_on(&mut self, belief_version: u64) -> Option<&RoverState> {
        if !self.pending || self.request.belief_version != belief_version {
            return None;
        }
        self.pending = false;
        Some(&self.request)
    }
}

/// rover-nav's answer to a plan request: reads the request into `state` and plans from the
/// rover's cell to the goal on `belief` ([`plan_rover`]).
pub fn answer_plan<'p>(
    planner: &'p mut RoverPlanner,
    setup: &MissionSetup,
    mask: &[u8],
    request: &RoverState,
    state: &mut CampaignState,
    belief: &[BeliefCell],
) -> Result<RoverSolution<'p>, RequestError> {
    read_state(request, setup, state)?;
    Ok(plan_rover(planner, setup, mask, belief, &state.track, state.sol)?)
}

/// copter-sched's answer to a decision request: reads the request into `state`, checks that
/// it is of `policy` (the one this process runs), and makes the policy's decision on
/// `belief` ([`Campaign::decide`], with no sorties of earlier requests kept: each request
/// is decided afresh, as the single-process campaign decides each sol).
pub fn answer_decision(
    campaign: &mut Campaign,
    setup: &MissionSetup,
    settings: &CampaignSettings,
    policy: Policy,
    request: &RoverState,
    state: &mut CampaignState,
    belief: &[BeliefCell],
) -> Result<Decision, RequestError> {
    read_state(request, setup, state)?;
    if state.policy != policy {
        return Err(RequestError::Policy { request: state.policy.name(), runs: policy.name() });
    }
    campaign.forget_sorties();
    Ok(campaign.decide(setup, settings, state, belief)?)
}

/// The inputs of a process that answers requests: the fused belief (the newest valid one
/// held) and rover-drive's state, with the [`PendingRequest`] rule between them.
pub struct RequestInputs {
    belief_sub: BeliefSubscriber,
    state_sub: TypedSubscriber<RoverState>,
    belief: Option<BeliefSample>,
    request: PendingRequest,
    cells: usize,
}

/// The listeners that wake a process for [`RequestInputs`]: the fused belief's and the rover
/// state's events.
pub type RequestListeners = [Listener<IpcService>; 2];

impl RequestInputs {
    /// Subscribes on `node` to the fused belief (of `cells` cells) and to rover-drive's
    /// state, waiting for requests of `phase`.
    pub fn open(node: &IpcNode, phase: Phase, cells: usize) -> Result<(Self, RequestListeners), IpcError> {
        let belief_service = wtm_ipc::open_belief_service(node, &BELIEF)?;
        let belief_sub = wtm_ipc::belief_subscriber(&belief_service, &BELIEF)?;
        let belief_listen = wtm_ipc::create_listener(&wtm_ipc::open_event(node, BELIEF.name)?, BELIEF.name)?;
        let state_service = wtm_ipc::open_service::<RoverState>(node, &ROVER_STATE)?;
        let state_sub = wtm_ipc::create_subscriber(&state_service, &ROVER_STATE)?;
        let state_listen =
            wtm_ipc::create_listener(&wtm_ipc::open_event(node, ROVER_STATE.name)?, ROVER_STATE.name)?;
        let inputs = Self { belief_sub, state_sub, belief: None, request: PendingRequest::new(phase), cells };
        Ok((inputs, [belief_listen, state_listen]))
    }

    /// Lets both subscribers see publishers that appeared or went (idle time: it allocates).
    pub fn update_connections(&self) {
        wtm_ipc::update_connections(&[&self.belief_sub, &self.state_sub]);
    }

    /// Takes everything waiting (beliefs, then rover states) and returns the request to
    /// answer now with the belief it was made on, if there is one; the `usize` counts the
    /// beliefs ignored for a wrong version or size, for the caller to log.
    pub fn receive(&mut self) -> (usize, Option<(&BeliefSample, &RoverState)>) {
        let ignored = wtm_ipc::hold_newest_belief(&self.belief_sub, &mut self.belief, self.cells, |_| {});
        while let Ok(Some(s)) = self.state_sub.receive() {
            self.request.offer(s.payload());
        }
        let ready = match &self.belief {
            Some(b) => self.request.take_if_on(b.user_header().source_measurement_seq).map(|r| (b, r)),
            None => None,
        };
        (ignored, ready)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(phase: RoverPhase, belief_version: u64, request: u64) -> Box<RoverState> {
        let mut s: Box<RoverState> = wtm_ipc::boxed_zeroed();
        s.version = RoverState::VERSION;
        s.phase = phase.wire();
        s.belief_version = belief_version;
        s.request = request;
        s
    }

    #[test]
    fn a_request_waits_for_its_belief_and_is_answered_once() {
        let mut p = PendingRequest::new(Phase::Plan);
        assert!(p.take_if_on(0).is_none(), "nothing offered yet");
        p.offer(&state(RoverPhase::Plan, 3, 7));
        assert!(p.is_pending());
        assert!(p.take_if_on(2).is_none(), "the belief of other measurements");
        assert!(p.is_pending(), "still waiting for its own");
        assert_eq!(p.take_if_on(3).map(|r| r.request), Some(7));
        assert!(p.take_if_on(3).is_none(), "answered once");
        // rover-drive, restarted, publishes it again: answered again.
        p.offer(&state(RoverPhase::Plan, 3, 7));
        assert_eq!(p.take_if_on(3).map(|r| r.request), Some(7));
    }

    #[test]
    fn a_newer_request_replaces_a_waiting_one() {
        let mut p = PendingRequest::new(Phase::Decide);
        p.offer(&state(RoverPhase::Decide, 3, 7));
        p.offer(&state(RoverPhase::Decide, 4, 8));
        assert!(p.take_if_on(3).is_none());
        assert_eq!(p.take_if_on(4).map(|r| r.request), Some(8));
    }

    #[test]
    fn another_phase_withdraws_and_another_version_is_ignored() {
        let mut p = PendingRequest::new(Phase::Decide);
        p.offer(&state(RoverPhase::Decide, 3, 7));
        p.offer(&state(RoverPhase::Fly, 3, 7));
        assert!(!p.is_pending(), "the rover moved on");
        assert!(p.take_if_on(3).is_none());

        p.offer(&state(RoverPhase::Decide, 3, 9));
        let mut old = state(RoverPhase::Fly, 3, 10);
        old.version = RoverState::VERSION + 1;
        p.offer(&old);
        assert_eq!(p.take_if_on(3).map(|r| r.request), Some(9), "a state of another layout is not read");
    }

    #[test]
    fn a_plan_process_ignores_decision_requests() {
        let mut p = PendingRequest::new(Phase::Plan);
        p.offer(&state(RoverPhase::Decide, 3, 7));
        assert!(!p.is_pending());
    }
}
