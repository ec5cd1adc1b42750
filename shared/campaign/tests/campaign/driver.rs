//! The campaign as a conversation ([`Progress`]) against the campaign in one call
//! ([`Campaign::run`]), on the small scenario: the library's own planners answer in place of
//! rover-nav and copter-sched, `fuse_readings` in place of map-fusion. The same final state
//! and belief, bit for bit, for every policy, also when every answer comes from freshly
//! made planners and the progress is saved and read back between every two calls (what a
//! crash and a restart of any process amounts to). With the `ipc` feature the readers see
//! the state, and rover-drive the decisions, through the process set's payloads. Refused
//! calls change nothing.

use std::path::Path;

use wtm_belief::{BeliefCell, CellReading, fuse_readings};
use wtm_campaign::{
    Campaign, CampaignSettings, CampaignState, DecidedSortie, DriverError, Phase, Policy, Progress,
    campaign_mask, plan_rover,
};
use wtm_mission::{MissionSetup, Overrides};
use wtm_planner::rover::RoverPlanner;

fn small() -> MissionSetup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml");
    MissionSetup::load(&path, &Overrides::default()).expect("small scenario")
}

fn run(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    policy: Policy,
) -> (CampaignState, Vec<BeliefCell>) {
    let mut campaign = Campaign::new(setup, settings).expect("planners");
    let mut state = CampaignState::new(setup, settings, policy, 0);
    let mut belief = setup.site.prior.cells().to_vec();
    campaign
        .run(setup, settings, &mut state, &mut belief, &setup.site.truth, None, |_, _| {})
        .expect("campaign");
    (state, belief)
}

/// The stand-ins of the three other processes.
struct Peers {
    rover: RoverPlanner,
    mask: Vec<u8>,
    campaign: Campaign,
}

impl Peers {
    fn new(setup: &MissionSetup, settings: &CampaignSettings) -> Self {
        Self {
            rover: RoverPlanner::new(*setup.grid(), setup.capacities.max_path_cells),
            mask: campaign_mask(setup).expect("mask"),
            campaign: Campaign::new(setup, settings).expect("planners"),
        }
    }
}

/// The state as a reader of the process set sees it: through the `RoverState` payload
/// with the `ipc` feature, else as it is.
#[cfg(feature = "ipc")]
fn seen(setup: &MissionSetup, settings: &CampaignSettings, p: &Progress) -> CampaignState {
    let mut payload = wtm_ipc::boxed_zeroed::<wtm_ipc::RoverState>();
    wtm_campaign::ipc::write_rover_state(p, false, &mut payload).expect("fits");
    let mut state = CampaignState::new(setup, settings, Policy::Never, 99);
    let phase = wtm_campaign::ipc::read_state(&payload, setup, &mut state).expect("reads");
    assert_eq!(phase, p.phase);
    assert_eq!(state, p.state, "the payload carries the state exactly");
    state
}

#[cfg(not(feature = "ipc"))]
fn seen(_: &MissionSetup, _: &CampaignSettings, p: &Progress) -> CampaignState {
    p.state.clone()
}

/// A decision as rover-drive receives it: through the `SortieDecision` payload with the
/// `ipc` feature.
#[cfg(feature = "ipc")]
fn received(p: &Progress, d: &wtm_campaign::Decision) -> (Option<DecidedSortie>, Option<f64>) {
    let mut payload = wtm_ipc::boxed_zeroed::<wtm_ipc::SortieDecision>();
    wtm_campaign::ipc::write_decision(p.request, p.state.sol, d, &mut payload).expect("fits");
    assert_eq!(payload.request, p.request);
    wtm_campaign::ipc::read_decision(&payload).expect("reads")
}

#[cfg(not(feature = "ipc"))]
fn received(_: &Progress, d: &wtm_campaign::Decision) -> (Option<DecidedSortie>, Option<f64>) {
    (d.sortie.map(|s| DecidedSortie { record: s.record(), energy: s.energy }), d.dp.map(|c| c.value))
}

/// Answers `p`'s current request once, as the processes do.
fn step(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    peers: &mut Peers,
    p: &mut Progress,
    belief: &mut [BeliefCell],
    readings: &mut Vec<CellReading>,
) {
    let truth = &setup.site.truth;
    match p.phase {
        Phase::Plan => {
            let state = seen(setup, settings, p);
            let sol = plan_rover(&mut peers.rover, setup, &peers.mask, belief, &state.track, state.sol)
                .expect("plan");
            let (path, j) = (sol.path.to_vec(), sol.cost.j);
            p.on_plan(setup, &path, j).expect("plan taken");
        }
        Phase::Decide => {
            let state = seen(setup, settings, p);
            peers.campaign.forget_sorties();
            let d = peers.campaign.decide(setup, settings, &state, belief).expect("decision");
            let (sortie, value) = received(p, &d);
            p.on_decision(settings, sortie, value).expect("decision taken");
        }
        Phase::Fly | Phase::Odometry => {
            let m = p.measurement(setup, settings, truth, readings).expect("readings").expect("pending");
            assert_eq!(Some(m.seq), p.pending_seq());
            fuse_readings(belief, readings).expect("fused");
            p.on_fused(setup, settings, m.seq).expect("answer taken");
        }
        Phase::Drive => p.drive(setup, settings, belief, truth).expect("drive"),
        Phase::Done => {}
    }
}

fn converse(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    policy: Policy,
    restart: bool,
) -> (Progress, Vec<BeliefCell>) {
    let mut peers = Peers::new(setup, settings);
    let mut p = Progress::new(setup, settings, policy, 0);
    let mut belief = setup.site.prior.cells().to_vec();
    let mut readings = Vec::new();
    let mut requests = 0;
    while !p.is_done() {
        let before = p.request;
        step(setup, settings, &mut peers, &mut p, &mut belief, &mut readings);
        assert!(p.request >= before, "requests only grow");
        requests += 1;
        assert!(requests < 1000, "the campaign does not end");
        if restart {
            p = Progress::from_json(&p.to_json()).expect("saved progress reads back");
            peers = Peers::new(setup, settings);
        }
    }
    (p, belief)
}

#[test]
fn the_conversation_ends_where_the_campaign_ends() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    for policy in Policy::ALL {
        let (state, belief) = run(&setup, &settings, policy);
        for restart in [false, true] {
            let (p, b) = converse(&setup, &settings, policy, restart);
            assert_eq!(
                serde_json::to_string(&p.state).expect("json"),
                serde_json::to_string(&state).expect("json"),
                "{policy:?}, restarts {restart}"
            );
            assert_eq!(p.state, state);
            assert_eq!(wtm_belief::fingerprint(&b), wtm_belief::fingerprint(&belief), "{policy:?}");
        }
    }
}

#[test]
fn refused_calls_change_nothing() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let mut p = Progress::new(&setup, &settings, Policy::Greedy, 0);
    assert_eq!(p.phase, Phase::Plan);
    assert_eq!(p.request, 1);
    let before = p.clone();
    // Out of phase, from the wrong cell, to the wrong goal, or empty.
    assert!(matches!(p.on_decision(&settings, None, None), Err(DriverError::WrongPhase { .. })));
    assert!(matches!(
        p.drive(&setup, &settings, setup.site.prior.cells(), &setup.site.truth),
        Err(DriverError::WrongPhase { .. })
    ));
    assert!(matches!(p.on_fused(&setup, &settings, 1), Err(DriverError::UnexpectedSeq { .. })));
    let goal = setup.rover_goal;
    assert!(matches!(p.on_plan(&setup, &[goal], 1.0), Err(DriverError::BadPlan { .. })));
    assert!(matches!(p.on_plan(&setup, &[], 1.0), Err(DriverError::BadPlan { .. })));
    assert!(matches!(p.on_plan(&setup, &[p.state.track.cell()], 1.0), Err(DriverError::BadPlan { .. })));
    assert_eq!(p, before);
    assert!(Progress::from_json("{\"state\": 3}").is_err());

    // A sortie the battery cannot pay is refused.
    let mut peers = Peers::new(&setup, &settings);
    let (mut belief, mut readings) = (setup.site.prior.cells().to_vec(), Vec::new());
    step(&setup, &settings, &mut peers, &mut p, &mut belief, &mut readings);
    assert_eq!(p.phase, Phase::Decide);
    let d = peers.campaign.decide(&setup, &settings, &p.state, &belief).expect("decision");
    let s = d.sortie.expect("greedy flies on sol 1");
    let before = p.clone();
    let too_much = DecidedSortie { record: s.record(), energy: p.state.battery };
    assert!(matches!(p.on_decision(&settings, Some(too_much), None), Err(DriverError::BadSortie { .. })));
    let mut none = s.record();
    none.observations.clear();
    let empty = DecidedSortie { record: none, energy: s.energy };
    assert!(matches!(p.on_decision(&settings, Some(empty), None), Err(DriverError::BadSortie { .. })));
    assert_eq!(p, before);
    // The right one is taken, and only its first image is answerable.
    p.on_decision(&settings, Some(DecidedSortie { record: s.record(), energy: s.energy }), None)
        .expect("taken");
    assert_eq!(p.pending_seq(), Some(1));
    assert!(matches!(
        p.on_fused(&setup, &settings, 2),
        Err(DriverError::UnexpectedSeq { expected: 1, got: 2 })
    ));
}
