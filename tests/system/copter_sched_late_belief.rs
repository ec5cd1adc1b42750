//! copter-sched keeps a rover path that arrives before its belief. A (re)started
//! copter-sched gets each publisher's history only when that publisher next updates its
//! connections, so the newest rover path can reach it before the fused belief it was planned
//! on. It must plan once the belief arrives, without another path: rover-nav plans only on a
//! new belief, so a dropped path stalls the iteration (the process set hangs). The test
//! plays map-fusion and rover-nav itself, so the order is forced: the path
//! first, the belief 600 ms later.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use wtm_ipc::{
    BELIEF, BeliefHeader, COPTER_PLAN, CopterPlan, IterationState, PlanOutcome, ROVER_PATH, RoverPath,
};
use wtm_mission::MissionSetup;
use wtm_planner::iteration::landing_keep_out;
use wtm_planner::rover::{RoverObjective, RoverPlanner};
use wtm_system_tests::common::*;

/// SIGTERM and reap on drop.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        // SAFETY: kill(2) of our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

#[test]
fn a_path_that_arrives_before_its_belief_is_planned_on_when_the_belief_comes() {
    ensure_process_binaries();
    let domain = domain("late");
    let config = wtm_ipc::config_for_domain(&domain).expect("domain config");
    let node = wtm_ipc::create_node(&config, "late_belief_test", SignalHandlingMode::Disabled).expect("node");

    // The rover path the set would plan first: the small scenario's prior, its mask.
    let small = small();
    let setup = MissionSetup::for_process(Some(std::path::Path::new(&small)), None, &[]).expect("setup");
    let grid = *setup.grid();
    let prior = setup.site.prior.cells().to_vec();
    let mut mask = vec![0u8; grid.cells()];
    landing_keep_out(&grid, &setup.site.passable, &setup.constraints, &mut mask).expect("mask");
    let mut planner = RoverPlanner::new(grid, grid.cells());
    let sol = planner
        .plan(&setup.cost, &prior, &mask, setup.rover_start, setup.rover_goal, RoverObjective::Quantile)
        .expect("rover path");
    let path_cells = sol.path.to_vec();

    let belief_service = wtm_ipc::open_belief_service(&node, &BELIEF).expect("belief service");
    let belief_pub = wtm_ipc::belief_publisher(&belief_service, &BELIEF, grid.cells()).expect("belief pub");
    let path_service = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH).expect("path service");
    let path_pub = wtm_ipc::create_publisher(&path_service, &ROVER_PATH).expect("path pub");
    let path_notify = wtm_ipc::create_notifier(
        &wtm_ipc::open_event(&node, ROVER_PATH.name).expect("event"),
        ROVER_PATH.name,
    )
    .expect("notifier");
    let plan_service = wtm_ipc::open_service::<CopterPlan>(&node, &COPTER_PLAN).expect("plan service");
    let plan_sub = wtm_ipc::create_subscriber(&plan_service, &COPTER_PLAN).expect("plan sub");

    let bin = wheretomap().with_file_name("copter-sched");
    let child = Command::new(&bin)
        .current_dir(root())
        .args(["--domain", &domain, "--heartbeat-ms", "50", "--scenario", &small])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("copter-sched starts");
    let _copter = Process(child);

    // Wait until copter-sched's path subscriber is connected to our publisher.
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        wtm_ipc::update_connections(&[&path_pub, &belief_pub, &plan_sub]);
        if path_service.dynamic_config().number_of_subscribers() >= 1 {
            break;
        }
        assert!(Instant::now() < until, "copter-sched never subscribed to the rover path");
        std::thread::sleep(Duration::from_millis(20));
    }

    const BELIEF_SEQ: u64 = 7;
    // The path first, planned on a belief copter-sched has not seen.
    {
        let mut out = wtm_ipc::loan_zeroed(&path_pub).expect("loan path");
        let p: &mut RoverPath = out.payload_mut();
        p.version = RoverPath::VERSION;
        p.predicted = 0;
        p.seq = 1;
        p.belief_seq = BELIEF_SEQ;
        p.status = PlanOutcome::Ok.wire();
        p.mean_m = sol.cost.mean;
        p.var = sol.cost.var;
        p.var_plan = sol.cost.var_plan;
        p.j = sol.cost.j;
        p.j_plan = sol.cost.j_plan;
        p.paper_j = sol.cost.paper_j;
        p.surrogate_j = sol.cost.j;
        p.len = path_cells.len() as u32;
        p.cells[..path_cells.len()].copy_from_slice(&path_cells);
        out.send().expect("send path");
        path_notify.notify().expect("notify");
    }
    // Long enough for copter-sched to take the path (its listener wakes it at once) and for
    // several of its heartbeats.
    std::thread::sleep(Duration::from_millis(600));
    let header = BeliefHeader {
        version: BeliefHeader::VERSION,
        predicted: 0,
        seq: BELIEF_SEQ,
        source_measurement_seq: 0,
        plan_seq: 0,
        width: grid.width,
        height: grid.height,
        resolution_m: grid.resolution_m as f32,
        origin_x_m: 0.0,
        origin_y_m: 0.0,
        _reserved: 0,
    };
    wtm_ipc::send_belief(&belief_pub, &header, &prior).expect("send belief");

    // No other path comes: the copter plan must answer path 1 on belief 7.
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        wtm_ipc::update_connections(&[&path_pub, &belief_pub, &plan_sub]);
        if let Ok(Some(s)) = plan_sub.receive() {
            let plan: &CopterPlan = s.payload();
            assert_eq!(plan.rover_path_seq, 1, "the plan answers the kept path");
            assert_eq!(plan.belief_seq, BELIEF_SEQ, "on the belief that came late");
            assert_eq!(plan.iteration_state, IterationState::Continue.wire());
            assert_eq!(plan.iteration, 1);
            break;
        }
        assert!(
            Instant::now() < until,
            "copter-sched dropped the path that came before its belief: no copter plan"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Stop copter-sched (reaped by the drop), drop this test's ports and node, then remove
    // the domain: nothing of it may stay in /dev/shm (while the test's own node lives, the
    // cleanup refuses, and the domain's node-counter segment would stay behind).
    drop(_copter);
    drop((plan_sub, plan_service, path_notify, path_pub, path_service, belief_pub, belief_service));
    drop(node);
    wtm_ipc::remove_domain_resources(&config).expect("the domain is free once the test's node is gone");
    let left = wtm_supervisor::domain_shm_files(&domain);
    assert!(left.is_empty(), "files of the test's domain left in /dev/shm: {left:?}");
}
