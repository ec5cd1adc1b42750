//! Belief slice round trip, typed payloads, WaitSet notification and deadline.

mod common;

use std::time::{Duration, Instant};

use wtm_belief::BeliefCell;
use wtm_ipc::iceoryx2::port::update_connections::UpdateConnections;
use wtm_ipc::iceoryx2::prelude::*;
use wtm_ipc::*;

const W: u32 = 800;
const H: u32 = 800;

fn cell(i: usize) -> BeliefCell {
    BeliefCell::prior(1.0 + (i % 977) as f32 * 0.5, 0.25 + (i % 13) as f32)
}

#[test]
fn belief_800x800_slice_with_header_round_trip() {
    let domain = unique_domain_name();
    let config = config_for_domain(&domain).expect("config");
    let prefix = format!("{domain}_");
    {
        let node = create_node(&config, "belief-test", SignalHandlingMode::Disabled).expect("node");
        let service = open_belief_service(&node, &BELIEF).expect("service");
        let n = (W * H) as usize;
        let publisher = belief_publisher(&service, &BELIEF, n).expect("publisher");
        let subscriber = belief_subscriber(&service, &BELIEF).expect("subscriber");
        let (notifier, listener) = event_pair(&node, BELIEF.name).expect("event");

        let header = BeliefHeader {
            version: BeliefHeader::VERSION,
            predicted: 0,
            seq: 7,
            source_measurement_seq: 3,
            plan_seq: 0,
            width: W,
            height: H,
            resolution_m: 0.2,
            origin_x_m: -80.0,
            origin_y_m: 10.5,
            _reserved: 0,
        };
        let t0 = Instant::now();
        let sent = send_belief_with(&publisher, &header, |dst| {
            fill_cells(dst, cell);
            true
        })
        .expect("send");
        assert!(sent);
        notifier.notify().expect("notify");
        let publish_time = t0.elapsed();

        let waitset = create_waitset(SignalHandlingMode::Disabled).expect("waitset");
        let guard = waitset.attach_notification(&listener).expect("attach");
        let mut woke = false;
        waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        woke = true;
                        drain_listener(&listener).expect("drain");
                    }
                    CallbackProgression::Stop
                },
                Duration::from_secs(5),
            )
            .expect("wait");
        assert!(woke, "listener was not woken");

        let sample = subscriber.receive().expect("receive").expect("a sample");
        check_belief(&sample).expect("valid");
        assert_eq!(*sample.user_header(), header);
        let cells = cells_as_belief(sample.payload());
        assert_eq!(cells.len(), n);
        for i in [0, 1, 12345, n / 2, n - 1] {
            assert_eq!(cells[i], cell(i));
        }
        assert!(cells.iter().enumerate().all(|(i, c)| *c == cell(i)));

        let shm = common::shm_bytes(&prefix);
        eprintln!(
            "belief 800x800: published in {publish_time:?}; /dev/shm used by the domain: {} bytes ({:.1} MiB), {} samples/publisher",
            shm,
            shm as f64 / 1048576.0,
            BELIEF.qos.samples_per_publisher()
        );
        // 10 samples * 7.68 MB plus management segments
        assert!(shm >= (BELIEF.qos.samples_per_publisher() * n * core::mem::size_of::<IpcCell>()) as u64);
        assert!(shm < 96 << 20, "belief service uses {shm} bytes");

        // a second publish of a wrong length is refused without sending
        let bad = BeliefHeader { width: W + 1, ..header };
        assert!(send_belief_with(&publisher, &bad, |_| true).is_err());
    }
    let report = remove_domain_resources(&config).expect("cleanup");
    assert_eq!(report.services_removed, 0, "clean shutdown leaves no services");
    assert!(report.global_mgmt_removed);
    let left = common::domain_files(&prefix);
    assert!(left.is_empty(), "segments left behind: {left:?}");
}

#[test]
fn large_typed_payloads_written_in_place() {
    let guard = DomainGuard::unique().expect("domain");
    let config = guard.config().clone();
    let node = create_node(&config, "typed-test", SignalHandlingMode::Disabled).expect("node");
    let service = open_service::<CopterMeasurement>(&node, &MEASUREMENTS).expect("service");
    let publisher = create_publisher(&service, &MEASUREMENTS).expect("pub");
    let subscriber = create_subscriber(&service, &MEASUREMENTS).expect("sub");

    let mut sample = loan_zeroed(&publisher).expect("loan");
    {
        let m = sample.payload_mut();
        m.version = CopterMeasurement::VERSION;
        m.seq = 42;
        m.z_m = 30.0;
        m.noise_var = 0.01;
        m.cell_count = 10_000;
        for (i, c) in m.cells[..10_000].iter_mut().enumerate() {
            *c = MeasuredCell { index: i as u32 * 3, reading: i as f32, noise_var: 0.02 };
        }
    }
    sample.send().expect("send");

    let got = subscriber.receive().expect("recv").expect("sample");
    let m = got.payload();
    assert!(m.is_current_version());
    assert_eq!(m.seq, 42);
    assert_eq!(m.valid_cells().len(), 10_000);
    assert_eq!(m.valid_cells()[9_999], MeasuredCell { index: 29_997, reading: 9_999.0, noise_var: 0.02 });
    assert_eq!(m.cells[10_000], MeasuredCell::default());

    // rover path and plan, via the same helpers
    let rp_service = open_service::<RoverPath>(&node, &ROVER_PATH).expect("service");
    let rp_pub = create_publisher(&rp_service, &ROVER_PATH).expect("pub");
    let mut s = loan_zeroed(&rp_pub).expect("loan");
    s.payload_mut().version = RoverPath::VERSION;
    s.payload_mut().len = 3;
    s.payload_mut().cells[..3].copy_from_slice(&[5, 6, 7]);
    s.send().expect("send");
    // history 1: a late subscriber still gets the last path
    let rp_sub = create_subscriber(&rp_service, &ROVER_PATH).expect("sub");
    // history is delivered by the publisher when it next updates its connections (on send or
    // explicitly), not when the subscriber is created
    assert!(rp_sub.receive().expect("recv").is_none());
    rp_pub.update_connections().expect("update");
    let got = rp_sub.receive().expect("recv").expect("history sample");
    assert_eq!(got.payload().path(), &[5, 6, 7]);
}

#[test]
fn notifier_in_another_thread_wakes_waitset() {
    let domain = DomainGuard::unique().expect("domain");
    let config = domain.config().clone();
    let node = create_node(&config, "listener", SignalHandlingMode::Disabled).expect("node");
    let event = open_event(&node, ROVER_PATH.name).expect("event");
    let listener = create_listener(&event, ROVER_PATH.name).expect("listener");

    let cfg = config.clone();
    let t = std::thread::spawn(move || {
        let node = create_node(&cfg, "notifier", SignalHandlingMode::Disabled).expect("node");
        let event = open_event(&node, ROVER_PATH.name).expect("event");
        let notifier = create_notifier(&event, ROVER_PATH.name).expect("notifier");
        std::thread::sleep(Duration::from_millis(50));
        notifier.notify_with_custom_event_id(EventId::new(5)).expect("notify");
    });

    let waitset = create_waitset(SignalHandlingMode::Disabled).expect("waitset");
    let guard = waitset.attach_notification(&listener).expect("attach");
    let start = Instant::now();
    let mut ids = Vec::new();
    let result = waitset
        .wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&guard) {
                    listener.try_wait(|a| ids.push(a.id.as_value())).expect("try_wait");
                }
                CallbackProgression::Continue
            },
            Duration::from_secs(5),
        )
        .expect("wait");
    t.join().expect("thread");
    assert_eq!(ids, vec![5], "result {result:?}");
    assert!(start.elapsed() >= Duration::from_millis(40));
}

#[test]
fn deadline_and_interval_fire_on_waitset() {
    let domain = DomainGuard::unique().expect("domain");
    let config = domain.config().clone();
    let node = create_node(&config, "deadline", SignalHandlingMode::Disabled).expect("node");
    let event = open_event(&node, HEARTBEAT.name).expect("event");
    let listener = create_listener(&event, HEARTBEAT.name).expect("listener");
    let waitset = create_waitset(SignalHandlingMode::Disabled).expect("waitset");
    let deadline = waitset.attach_deadline(&listener, Duration::from_millis(30)).expect("deadline");
    let start = Instant::now();
    let mut missed = false;
    waitset
        .wait_and_process_once_with_timeout(
            |id| {
                missed |= id.has_missed_deadline(&deadline);
                CallbackProgression::Continue
            },
            Duration::from_secs(5),
        )
        .expect("wait");
    assert!(missed, "deadline did not fire");
    assert!(start.elapsed() >= Duration::from_millis(25));
    drop(deadline);

    let tick = waitset.attach_interval(Duration::from_millis(10)).expect("interval");
    let mut ticks = 0;
    let start = Instant::now();
    while ticks < 3 {
        waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&tick) {
                        ticks += 1;
                    }
                    CallbackProgression::Continue
                },
                Duration::from_secs(5),
            )
            .expect("wait");
    }
    assert!(start.elapsed() >= Duration::from_millis(25));
}

#[test]
fn domains_are_isolated() {
    let ga = DomainGuard::unique().expect("a");
    let gb = DomainGuard::unique().expect("b");
    let (a, b) = (ga.config().clone(), gb.config().clone());
    let na = create_node(&a, "a", SignalHandlingMode::Disabled).expect("node a");
    let _nb = create_node(&b, "b", SignalHandlingMode::Disabled).expect("node b");
    let _s = open_service::<Heartbeat>(&na, &HEARTBEAT).expect("service");
    assert_eq!(list_nodes(&a).expect("list").len(), 1);
    assert_eq!(list_nodes(&b).expect("list").len(), 1);
    assert!(list_services(&a).expect("list").iter().any(|(n, p)| n == HEARTBEAT.name && *p == "pubsub"));
    assert!(list_services(&b).expect("list").is_empty());
    assert!(config_for_domain("bad/name").is_err());
    assert!(config_for_domain("").is_err());
}

#[test]
fn whole_set_shared_memory_footprint() {
    let domain = DomainGuard::unique().expect("domain");
    let prefix = domain.prefix();
    {
        let node = create_node(domain.config(), "footprint", SignalHandlingMode::Disabled).expect("node");
        let n = (W * H) as usize;
        let b = open_belief_service(&node, &BELIEF).expect("belief");
        let _bp = belief_publisher(&b, &BELIEF, n).expect("pub");
        let p = open_belief_service(&node, &PREDICTED_BELIEF).expect("predicted");
        let _pp = belief_publisher(&p, &PREDICTED_BELIEF, n).expect("pub");
        let m = open_service::<CopterMeasurement>(&node, &MEASUREMENTS).expect("m");
        let _mp = create_publisher(&m, &MEASUREMENTS).expect("pub");
        let a = open_service::<MeasurementAck>(&node, &MEASUREMENT_ACK).expect("a");
        let _ap = create_publisher(&a, &MEASUREMENT_ACK).expect("pub");
        let r = open_service::<RoverPath>(&node, &ROVER_PATH).expect("r");
        let _rp = create_publisher(&r, &ROVER_PATH).expect("pub");
        let c = open_service::<CopterPlan>(&node, &COPTER_PLAN).expect("c");
        let _cp = create_publisher(&c, &COPTER_PLAN).expect("pub");
        let h = open_service::<Heartbeat>(&node, &HEARTBEAT).expect("h");
        let hps: Vec<_> = (0..4).map(|_| create_publisher(&h, &HEARTBEAT).expect("pub")).collect();
        let events: Vec<_> = ALL_SERVICES.iter().map(|s| open_event(&node, s.name).expect("event")).collect();
        let total = common::shm_bytes(&prefix);
        let mut per: Vec<_> =
            common::domain_files(&prefix).into_iter().filter(|(p, _)| p.starts_with("/dev/shm")).collect();
        per.sort_by_key(|(_, s)| std::cmp::Reverse(*s));
        for (p, s) in per.iter().take(8) {
            eprintln!("  {s:>10}  {p}");
        }
        eprintln!(
            "whole set, one publisher each (+4 heartbeat publishers): {total} bytes = {:.1} MiB in /dev/shm",
            total as f64 / 1048576.0
        );
        assert!(total < 144 << 20, "the whole set uses {total} bytes");
        // docs/ipc-layout.md states this figure.
        let doc = include_str!("../../../docs/ipc-layout.md");
        let stated = doc
            .split("**")
            .filter_map(|p| p.split_once(" B ").map(|(n, _)| n))
            .filter_map(|n| n.replace(',', "").parse::<u64>().ok())
            .next()
            .expect("docs/ipc-layout.md states the measured footprint as **N B = ...**");
        let off = (total as f64 - stated as f64).abs() / stated as f64;
        assert!(off < 0.01, "measured {total} B, docs/ipc-layout.md says {stated} B");
        drop((hps, events));
    }
}

/// iceoryx2 creates the domain's node counter (`*.global_mgmt`) 0666; `restrict_global_mgmt`
/// makes it 0600, only that file of this domain, and nodes still open the domain after it.
#[test]
fn node_counter_segment_made_owner_only() {
    use std::os::unix::fs::PermissionsExt;
    let domain = wtm_ipc::DomainGuard::unique().expect("domain");
    let counter = || -> Vec<(String, u32)> {
        std::fs::read_dir("/dev/shm")
            .expect("/dev/shm")
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_str()?.to_string();
                let mode = e.metadata().ok()?.permissions().mode() & 0o777;
                (name.starts_with(&domain.prefix()) && name.ends_with(".global_mgmt")).then_some((name, mode))
            })
            .collect()
    };
    let node =
        wtm_ipc::create_node(domain.config(), "counter-a", SignalHandlingMode::Disabled).expect("node");
    let before = counter();
    assert_eq!(before.len(), 1, "{before:?}");
    assert_eq!(before[0].1, 0o666, "iceoryx2 0.10 creates it world-writable; if that changed, revisit");
    assert_eq!(wtm_ipc::restrict_global_mgmt(domain.config()).expect("restrict"), 1);
    assert_eq!(counter()[0].1, 0o600);
    assert_eq!(wtm_ipc::restrict_global_mgmt(domain.config()).expect("again"), 0, "idempotent");
    // the domain still works: a second node opens the segment
    let second = wtm_ipc::create_node(domain.config(), "counter-b", SignalHandlingMode::Disabled)
        .expect("second node");
    drop((second, node));
}
