//! Allocations of the three onboard processes after start-up, as their heartbeats report
//! them (`allocations_since_startup`, read with `wtm_supervisor::read_status`), on
//! config/small.toml with a few injected measurements.
//!
//! iceoryx2 0.10 allocates once per *loan*, and the processes serve that from the fixed
//! block pool of `wtm_runtime::alloc` once start-up is over, so the system heap sees
//! nothing: `Publisher::loan_uninit` / `loan_slice_uninit`
//! (and `send_copy`, which loans) build a `SampleMutUninit` whose
//! `ChunkMutSharedState::new` (src/port/details/chunk_mut_shared_state.rs) wraps the chunk's
//! bookkeeping in `Service::ArcThreadSafetyPolicy::new`, which for `ipc::Service` is
//! iceoryx2-cal's `SingleThreaded` = `Rc::new` (a 48-byte heap block, freed when the sample
//! is sent or dropped); the thread-safe variants use `MutexProtected` (`Arc::new`), so no
//! service variant and no publisher or service setting avoids it. The harness subtracts its
//! own heartbeat sends, and the heartbeat also reports `loans_since_startup` (samples loaned
//! through wtm_ipc's helpers) and `pool_allocations_since_startup`. The processes bring
//! every port's connections up to date on each heartbeat (connection set-up allocates), so
//! a working cycle's only allocations are the loans' control blocks: this test checks, between
//! two quiet points with every reader already connected, that no process made a single
//! heap allocation and that pool allocations grew by exactly the loans.
//!
//! The processes are those of the test binary's own profile (`common::bin_dir`), built with
//! the settings of `WTM_PROCESS_BUILD_ENV` when it is set: `tools/test.sh` runs this test on
//! the dev processes, then on optimised ones that way (the test binary staying a dev one).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::SignalHandlingMode;
use wheretomap::inject::{ImageRequest, Injector, Pacing};
use wtm_ipc::{
    BELIEF, COPTER_PLAN, CopterPlan, HEARTBEAT, Heartbeat, PREDICTED_BELIEF, ROVER_PATH, RoverPath,
    process_id,
};
use wtm_mission::{MissionSetup, Overrides};
use wtm_supervisor::{StatusReport, SupervisedState, Supervisor, SupervisorOptions, read_status_with};
use wtm_system_tests::common::*;

/// Runs the supervisor on its own thread (its iceoryx2 ports stay on that thread) until
/// `stop` is set; returns once it has started (nothing else may open the domain before: the
/// supervisor refuses a domain with live nodes).
fn supervise(opts: SupervisorOptions, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    let (started, wait) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let mut sup = match Supervisor::start(opts) {
            Ok(s) => s,
            Err(e) => {
                let _ = started.send(Err(e.to_string()));
                return;
            }
        };
        let _ = started.send(Ok(()));
        while !stop.load(Ordering::Relaxed) {
            sup.step(Duration::from_millis(20)).expect("step");
        }
        sup.stop().expect("clean stop");
    });
    match wait.recv() {
        Ok(Ok(())) => handle,
        Ok(Err(e)) => panic!("supervisor did not start: {e}"),
        Err(_) => panic!("supervisor thread ended before starting"),
    }
}

fn wait_status(
    domain: &str,
    what: &str,
    timeout: Duration,
    ok: impl Fn(&StatusReport) -> bool,
) -> StatusReport {
    let until = Instant::now() + timeout;
    loop {
        if let Ok(s) = read_status_with(domain, Duration::from_secs(1))
            && ok(&s)
        {
            return s;
        }
        assert!(Instant::now() < until, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Latest sequence numbers seen on the set's outputs.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
struct Seen {
    rover_path: u64,
    copter_plan: u64,
    predicted_belief: u64,
}

#[test]
fn process_allocations_after_startup_are_exactly_the_iceoryx2_loans() {
    ensure_flight_binaries();
    let bin_dir = bin_dir();
    eprintln!("processes from {}", bin_dir.display());
    let domain = domain("alloc");
    let mut opts =
        SupervisorOptions::from_config_file(&root().join("config/processes.toml")).expect("processes.toml");
    opts.domain = Some(domain.clone());
    opts.scenario = Some(small().into());
    opts.bin_dir = Some(bin_dir);
    opts.handle_signals = false;
    opts.quiet_children = true;
    opts.log = false;
    let stop = Arc::new(AtomicBool::new(false));
    let supervisor = supervise(opts, stop.clone());

    let running = |s: &StatusReport| {
        s.processes.len() == 3
            && s.processes.iter().all(|p| p.state == SupervisedState::Running && p.heartbeat.is_some())
            && s.belief.is_some()
    };
    wait_status(&domain, "the set to run", Duration::from_secs(60), running);

    // An observer of the outputs (history 1 on the path and plan; the predicted belief from now).
    let config = wtm_ipc::config_for_domain(&domain).expect("config");
    let node = wtm_ipc::create_node(&config, "alloc-observer", SignalHandlingMode::Disabled).expect("node");
    let paths = wtm_ipc::create_subscriber(
        &wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH).expect("svc"),
        &ROVER_PATH,
    )
    .expect("sub");
    let plans = wtm_ipc::create_subscriber(
        &wtm_ipc::open_service::<CopterPlan>(&node, &COPTER_PLAN).expect("svc"),
        &COPTER_PLAN,
    )
    .expect("sub");
    let predicted = wtm_ipc::belief_subscriber(
        &wtm_ipc::open_belief_service(&node, &PREDICTED_BELIEF).expect("svc"),
        &PREDICTED_BELIEF,
    )
    .expect("sub");
    let mut seen = Seen::default();
    let poll = |seen: &mut Seen| {
        while let Ok(Some(s)) = paths.receive() {
            seen.rover_path = seen.rover_path.max(s.payload().seq);
        }
        while let Ok(Some(s)) = plans.receive() {
            seen.copter_plan = seen.copter_plan.max(s.payload().seq);
        }
        while let Ok(Some(s)) = predicted.receive() {
            seen.predicted_belief = seen.predicted_belief.max(s.user_header().seq);
        }
    };

    let heartbeats = wtm_ipc::create_subscriber(
        &wtm_ipc::open_service::<Heartbeat>(&node, &HEARTBEAT).expect("svc"),
        &HEARTBEAT,
    )
    .expect("sub");
    let beliefs =
        wtm_ipc::belief_subscriber(&wtm_ipc::open_belief_service(&node, &BELIEF).expect("svc"), &BELIEF)
            .expect("sub");
    let mut injector = Injector::connect(&domain).expect("injector");
    // Newest figures per process: [map-fusion, rover-nav, copter-sched].
    let mut figures = [(0u64, 0u64, 0u64); 3];
    let mut fused_seq = 0u64;
    let observe = |seen: &mut Seen, figures: &mut [(u64, u64, u64); 3], fused_seq: &mut u64| {
        poll(seen);
        while let Ok(Some(s)) = heartbeats.receive() {
            let h = *s.payload();
            let slot = match h.process_id {
                process_id::MAP_FUSION => 0,
                process_id::ROVER_NAV => 1,
                process_id::COPTER_SCHED => 2,
                _ => continue,
            };
            figures[slot] =
                (h.allocations_since_startup, h.loans_since_startup, h.pool_allocations_since_startup);
        }
        while let Ok(Some(s)) = beliefs.receive() {
            *fused_seq = (*fused_seq).max(s.user_header().seq);
        }
    };
    // Quiescence: no new output and no new figure for 2 s (every reader is connected now, so
    // what follows is the loop's own work).
    let quiesce = |seen: &mut Seen, figures: &mut [(u64, u64, u64); 3], fused_seq: &mut u64| {
        let mut last_change = Instant::now();
        let until = Instant::now() + Duration::from_secs(60);
        while last_change.elapsed() < Duration::from_secs(2) {
            assert!(Instant::now() < until, "the set never went quiet");
            let before = (*seen, *figures, *fused_seq);
            observe(seen, figures, fused_seq);
            if (*seen, *figures, *fused_seq) != before {
                last_change = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    quiesce(&mut seen, &mut figures, &mut fused_seq);
    let (seen0, figures0, fused0) = (seen, figures, fused_seq);
    let at_baseline = figures;

    // Inject three measurements along the rover's way.
    let setup = MissionSetup::load(Path::new(&small()), &Overrides::default()).expect("small.toml");
    let requests: Vec<ImageRequest> = [(10.0, 10.0), (20.0, 20.0), (28.0, 28.0)]
        .iter()
        .enumerate()
        .map(|(k, &(x, y))| ImageRequest { seq: k as u64 + 1, x, y, z: 5.0 })
        .collect();
    let report = injector
        .send_all(
            &setup,
            &requests,
            1,
            Pacing {
                interval: Duration::from_millis(300),
                resend_after: Duration::from_secs(5),
                timeout: Duration::from_secs(60),
            },
            |_| {},
        )
        .expect("measurements acknowledged");
    assert_eq!(report.accepted, vec![1, 2, 3], "{report:?}");
    let acks = injector.received_acks.len() as u64;
    quiesce(&mut seen, &mut figures, &mut fused_seq);

    let after_work = figures;
    // Idle: nothing comes or goes for 3 s. Nothing may be allocated or loaned.
    let observe_for =
        |d: Duration, seen: &mut Seen, figures: &mut [(u64, u64, u64); 3], fused_seq: &mut u64| {
            let until = Instant::now() + d;
            while Instant::now() < until {
                observe(seen, figures, fused_seq);
                std::thread::sleep(Duration::from_millis(20));
            }
        };
    let before_idle = figures;
    observe_for(Duration::from_secs(3), &mut seen, &mut figures, &mut fused_seq);
    let after_idle = figures;
    // `wheretomap status`, twice: its node subscribes to map-fusion's belief (and listens to
    // its event) and goes again. map-fusion sets the connection up at its next heartbeat and
    // tears it down at the one after the reader left, in idle time: that allocates.
    let mut per_call = Vec::new();
    for _ in 0..2 {
        let before = figures;
        read_status_with(&domain, Duration::from_secs(2)).expect("status");
        quiesce(&mut seen, &mut figures, &mut fused_seq);
        per_call.push(
            (0..3)
                .map(|k| (figures[k].0 - before[k].0, figures[k].2 - before[k].2, figures[k].1 - before[k].1))
                .collect::<Vec<_>>(),
        );
    }
    let before_idle_again = figures;
    observe_for(Duration::from_secs(3), &mut seen, &mut figures, &mut fused_seq);
    let idle_delta = |a: &[(u64, u64, u64); 3], b: &[(u64, u64, u64); 3]| -> Vec<(u64, u64, u64)> {
        (0..3).map(|k| (b[k].0 - a[k].0, b[k].2 - a[k].2, b[k].1 - a[k].1)).collect()
    };
    let idle = idle_delta(&before_idle, &after_idle);
    let idle_again = idle_delta(&before_idle_again, &figures);
    eprintln!(
        "(heap, pool, loans) per process [map-fusion, rover-nav, copter-sched]: 3 s idle {idle:?}; \
         per status call {per_call:?}; 3 s idle after {idle_again:?}"
    );
    for (k, name) in ["map-fusion", "rover-nav", "copter-sched"].iter().enumerate() {
        assert_eq!(idle[k], (0, 0, 0), "{name} allocated or loaned while idle");
        assert_eq!(idle_again[k], (0, 0, 0), "{name} allocated or loaned while idle after the status calls");
        for call in &per_call {
            assert_eq!(call[k].2, 0, "{name} loaned a sample for a status call");
            if k > 0 {
                assert_eq!(call[k], (0, 0, 0), "{name}: a status call does not connect to it");
            }
        }
    }
    // A bounded one-off per reader, not a leak: the figure varies a little from call to call
    // (iceoryx2 reuses some of what an earlier connection left), and idle time after it is 0.
    for call in &per_call {
        assert!(
            call[0].0 + call[0].1 <= 400,
            "map-fusion's connection set-up and tear-down for one reader: {:?}",
            call[0]
        );
    }
    // The working cycles' figures, for the checks below.
    let figures = after_work;

    // The heartbeats as `wheretomap status` reads them (its own node connects now, so this
    // reading is taken after the delta's figures; the belief service has room for its
    // reader once ours are gone).
    drop(injector);
    drop((heartbeats, beliefs));
    let status = wait_status(&domain, "heartbeats", Duration::from_secs(10), running);
    assert_eq!(status.measurements_fused, Some(3));
    let reported = |name: &str| {
        status
            .processes
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.heartbeat)
            .map(|h| (h.allocations_since_startup, h.pool_allocations_since_startup, h.pool_high_water))
    };
    let belief_sends = seen.predicted_belief.max(fused_seq) - seen0.predicted_belief.max(fused0);
    let expected = [
        ("map-fusion", belief_sends + acks),
        ("rover-nav", seen.rover_path - seen0.rover_path),
        ("copter-sched", seen.copter_plan - seen0.copter_plan),
    ];
    let mut lines = Vec::new();
    for (k, (name, sends)) in expected.iter().enumerate() {
        lines.push(format!(
            "{name}: heap allocations/loans/pool allocations since start-up {:?} at the baseline, \
             {:?} after 3 measurements (+{} heap, +{} loans, +{} pool), {sends} own sends seen in \
             between; read_status reports (heap, pool, pool high water) {:?}",
            at_baseline[k],
            figures[k],
            figures[k].0 - figures0[k].0,
            figures[k].1 - figures0[k].1,
            figures[k].2 - figures0[k].2,
            reported(name)
        ));
    }
    eprintln!("{}\n(beliefs published {belief_sends}, acks {acks})", lines.join("\n"));
    drop((paths, plans, predicted, node));
    stop.store(true, Ordering::Relaxed);
    supervisor.join().expect("supervisor thread");
    // iceoryx2 0.10 allocates exactly once per loaned sample (an `Rc` in
    // `ChunkMutSharedState::new`); with every port's connections kept current on the
    // heartbeat (connection set-up allocates too), that is the only allocation of a working
    // cycle, and the block pool serves it. So over the quiet-to-quiet interval no process
    // may touch the heap, and each one's pool allocations must grow by exactly its loans:
    // one more is an allocation of our own in the loop.
    for (k, (name, sends)) in expected.into_iter().enumerate() {
        let heap = figures[k].0 - figures0[k].0;
        let loaned = figures[k].1 - figures0[k].1;
        let pool = figures[k].2 - figures0[k].2;
        assert_eq!(heap, 0, "{name}: {heap} heap allocations in the working cycles:\n{}", lines.join("\n"));
        assert_eq!(pool, loaned, "{name}: {pool} pool allocations for {loaned} loans:\n{}", lines.join("\n"));
        assert!(
            loaned <= sends + 1 && sends <= loaned + 1,
            "{name}: {loaned} loans for {sends} sends seen:\n{}",
            lines.join("\n")
        );
    }
    assert!(
        expected[0].1 > 0 && expected[1].1 > 0,
        "map-fusion and rover-nav must have worked:\n{}",
        lines.join("\n")
    );
}
