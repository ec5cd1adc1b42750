//! Shutdown leaves no iceoryx2 resource and no file of the domain; the domain's files are
//! owner-only; the status reader sees the set.

use std::time::Duration;

use crate::common::*;
use wtm_supervisor::{SupervisedState, Supervisor, read_status_with};

#[test]
fn shutdown_leaves_nothing_and_files_are_owner_only() {
    let domain = wtm_ipc::unique_domain_name();
    let prefix = format!("{domain}_");
    let config = wtm_ipc::config_for_domain(&domain).expect("config");
    let mut sup =
        Supervisor::start(fast_opts(&domain, vec![fast_spec("alpha", &[]), fast_spec("beta", &[])]))
            .expect("start");
    let (ok, _) = run_until(&mut sup, Duration::from_secs(10), |s| s.all_running());
    assert!(ok, "{}", sup.status());

    // iceoryx2 sees the supervisor, both processes and the services the supervisor created
    let nodes = wtm_ipc::list_nodes(&config).expect("nodes");
    assert_eq!(nodes.iter().filter(|n| n.state == "alive").count(), 3, "{nodes:?}");
    let services = wtm_ipc::list_services(&config).expect("services");
    for spec in wtm_ipc::ALL_SERVICES.iter().chain([&wtm_ipc::SUPERVISOR_STATUS]) {
        assert!(services.iter().any(|(n, p)| n == spec.name && *p == "pubsub"), "{} missing", spec.name);
        assert!(services.iter().any(|(n, p)| n == spec.name && *p == "event"), "{} event missing", spec.name);
    }

    // owner-only: every file of the domain, iceoryx2 0.10's 16-byte node counter
    // (`*.global_mgmt`, which iceoryx2 creates 0666) included: the supervisor restricts it
    // (`wtm_ipc::restrict_global_mgmt`) before the processes start, and they still start.
    let files = domain_files(&prefix);
    assert!(files.iter().any(|(p, _)| p.starts_with("/dev/shm/")), "{files:?}");
    assert!(files.iter().any(|(p, _)| p.ends_with(".global_mgmt")), "no node counter: {files:?}");
    let open: Vec<_> = files.iter().filter(|(_, mode)| mode & 0o077 != 0).collect();
    assert!(open.is_empty(), "files readable or writable by others: {open:?}");

    // the status reader (what `wheretomap status` prints), on another thread while the
    // supervisor keeps stepping (a new reader gets the status at the supervisor's next publish)
    let reader = {
        let domain = domain.clone();
        std::thread::spawn(move || read_status_with(&domain, Duration::from_secs(5)))
    };
    while !reader.is_finished() {
        sup.step(Duration::from_millis(10)).expect("step");
    }
    let report = reader.join().expect("reader thread").expect("status");
    assert_eq!(report.processes.len(), 2);
    assert!(
        report.processes.iter().all(|p| p.state == SupervisedState::Running && p.heartbeat.is_some()),
        "{report}"
    );
    assert_eq!(report.supervisor_pid, std::process::id());
    assert!(report.belief.is_none(), "no map-fusion, no belief");
    let text = report.to_string();
    assert!(text.contains("alpha") && text.contains("running"), "{text}");
    let json = serde_json::to_string(&report).expect("json");
    assert!(json.contains("\"state\":\"running\""), "{json}");

    let report = sup.stop().expect("stop");
    assert_eq!(report.terminated.len(), 2, "both exit on SIGTERM: {report:?}");
    assert!(report.killed.is_empty(), "{report:?}");
    assert!(report.leftover_shm_files.is_empty(), "{:?}", report.leftover_shm_files);
    assert_domain_empty(&domain);
}

#[test]
fn start_in_a_busy_domain_is_refused() {
    let domain = wtm_ipc::unique_domain_name();
    let config = wtm_ipc::config_for_domain(&domain).expect("config");
    let node =
        wtm_ipc::create_node(&config, "squatter", wtm_ipc::iceoryx2::prelude::SignalHandlingMode::Disabled)
            .expect("node");
    let mut opts = fast_opts(&domain, vec![fast_spec("alpha", &[])]);
    opts.stale_wait = Duration::from_millis(100);
    let err = Supervisor::start(opts).expect_err("must refuse");
    assert!(err.to_string().contains("squatter"), "{err}");
    drop(node);
    wtm_ipc::remove_domain_resources(&config).expect("cleanup");
    assert_domain_empty(&domain);
}

#[test]
fn missing_binary_is_a_clear_error() {
    let domain = wtm_ipc::unique_domain_name();
    let spec = wtm_supervisor::ProcessSpec::new("ghost", "/nonexistent/ghost-process");
    let err = Supervisor::start(fast_opts(&domain, vec![spec])).expect_err("must fail");
    assert!(err.to_string().contains("not found"), "{err}");
    assert_domain_empty(&domain);
}

#[test]
fn shipped_process_set_config_parses() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/processes.toml");
    let opts = wtm_supervisor::SupervisorOptions::from_config_file(&path).expect("config");
    let names: Vec<_> = opts.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["map-fusion", "rover-nav", "copter-sched"]);
    assert!(opts.processes.iter().all(|p| p.heartbeat_deadline > p.heartbeat_period));
    assert!(wtm_supervisor::SupervisorOptions::from_toml_str("[supervisor]\nbogus = 1").is_err());
}
