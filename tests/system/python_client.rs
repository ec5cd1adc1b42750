//! The Python client (`tools/belief_client.py`, iceoryx2's Python bindings 0.10.0) reads what
//! the processes publish: the same belief fingerprint and the same rover path a Rust
//! subscriber sees.
//!
//! The test makes (or reuses) a virtual environment at `<target dir>/python-venv` and
//! `pip install`s `iceoryx2==0.10.0` into it. If that fails the test fails, saying why,
//! unless `WTM_SKIP_PYTHON=1` is set (then it is skipped with a note on stderr).
//!
//! Flow: `wheretomap launch --serve` on config/small.toml in a unique domain; once it serves,
//! the client is started and, when it has subscribed, one measurement is injected, so
//! map-fusion publishes a new belief and rover-nav a new path while the client listens
//! (rover-nav refreshes its history sample only when it publishes, so a path published
//! before the client subscribed would never reach it). The client prints the newest belief
//! and path once the set is quiet; then a Rust subscriber reads the same and the two are
//! compared. Finally the launcher gets SIGTERM and must exit 0 leaving no shared memory.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use wheretomap::inject::{ImageRequest, camera_id, synthesize};
use wtm_ipc::{
    BELIEF, BeliefHeader, CopterMeasurement, IpcCell, MEASUREMENT_ACK, MEASUREMENTS, MeasuredCell,
    MeasurementAck, ROVER_PATH, RoverPath, ServiceSpec,
};
use wtm_mission::{MissionSetup, Overrides};
use wtm_supervisor::domain_shm_files;
use wtm_system_tests::common::*;

/// The iceoryx2 Python package the client needs.
const PYPI_PACKAGE: &str = "iceoryx2==0.10.0";

/// `<target dir>` (the wheretomap binary is `<target dir>/<profile>/wheretomap`).
fn target_dir() -> PathBuf {
    bin_dir().parent().map(Path::to_path_buf).unwrap_or_else(|| root().join("target"))
}

fn run_quiet(cmd: &mut Command) -> Result<(), String> {
    let out = cmd.output().map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{cmd:?} failed ({}):\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The venv's python with `iceoryx2==0.10.0` importable, creating or completing the venv
/// once per test binary (both tests want it, and two `venv` runs on one directory collide).
fn venv_python() -> Result<PathBuf, String> {
    static VENV: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    VENV.get_or_init(make_venv).clone()
}

fn make_venv() -> Result<PathBuf, String> {
    let venv = target_dir().join("python-venv");
    let python = venv.join("bin/python");
    let has_package = |py: &Path| {
        Command::new(py)
            .args([
                "-c",
                "import importlib.metadata as m, iceoryx2; assert m.version('iceoryx2') == '0.10.0'",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if python.is_file() && has_package(&python) {
        return Ok(python);
    }
    if !python.is_file() {
        let base = std::env::var("WTM_PYTHON").unwrap_or_else(|_| "python3".to_string());
        run_quiet(Command::new(&base).arg("-m").arg("venv").arg(&venv))?;
    }
    run_quiet(Command::new(&python).args([
        "-m",
        "pip",
        "install",
        "--disable-pip-version-check",
        "--quiet",
        PYPI_PACKAGE,
    ]))?;
    if has_package(&python) {
        Ok(python)
    } else {
        Err(format!("{PYPI_PACKAGE} installed but `import iceoryx2` fails in {}", python.display()))
    }
}

/// The newest rover path of `sub` (by sequence) among what it has buffered.
fn newest_path(sub: &wtm_ipc::TypedSubscriber<RoverPath>, newest: &mut Option<RoverPath>) {
    while let Ok(Some(s)) = sub.receive() {
        let p: &RoverPath = s.payload();
        if newest.as_ref().is_none_or(|n| p.seq > n.seq) {
            *newest = Some(*p);
        }
    }
}

/// (seq, source measurement seq, width, height, fingerprint hex) of the belief a fresh
/// subscriber gets from the service's history.
fn rust_belief(node: &wtm_ipc::IpcNode, timeout: Duration) -> (u64, u64, u32, u32, String) {
    let service = wtm_ipc::open_belief_service(node, &BELIEF).expect("belief service");
    let sub = wtm_ipc::belief_subscriber(&service, &BELIEF).expect("belief subscriber (a free slot)");
    let until = Instant::now() + timeout;
    let mut newest = None;
    // The history sample arrives at map-fusion's next heartbeat (it updates its connections).
    while Instant::now() < until {
        while let Ok(Some(s)) = sub.receive() {
            wtm_ipc::check_belief(&s).expect("a valid belief");
            let h = *s.user_header();
            let digest = wtm_belief::fingerprint(wtm_ipc::cells_as_belief(s.payload()));
            newest = Some((
                h.seq,
                h.source_measurement_seq,
                h.width,
                h.height,
                wtm_belief::fingerprint_hex(&digest),
            ));
        }
        if newest.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    newest.expect("no belief from the service's history within the timeout")
}

macro_rules! rust_layout {
    ($t:ty, $fields:ty, $value:expr; $($f:ident),* $(,)?) => {{
        let v = $value;
        serde_json::json!({
            // SAFETY: type_name has no preconditions.
            "type_name": unsafe { <$t as iceoryx2::prelude::ZeroCopySend>::type_name() },
            "size": core::mem::size_of::<$t>(),
            "align": core::mem::align_of::<$t>(),
            "fields": [$([stringify!($f), core::mem::offset_of!($fields, $f), core::mem::size_of_val(&v.$f)]),*],
        })
    }};
}

fn qos_json(spec: &ServiceSpec) -> serde_json::Value {
    let q = spec.qos;
    serde_json::json!({
        "name": spec.name,
        "history_size": q.history_size,
        "subscriber_max_buffer_size": q.subscriber_max_buffer_size,
        "subscriber_max_borrowed_samples": q.subscriber_max_borrowed_samples,
        "max_publishers": q.max_publishers,
        "max_subscribers": q.max_subscribers,
        "max_nodes": q.max_nodes,
        "enable_safe_overflow": q.enable_safe_overflow,
    })
}

/// The client's ctypes layouts and QoS (`--describe`) are the Rust ones: type names, sizes,
/// alignments, every field's offset and size, every QoS number.
#[test]
fn python_client_layouts_and_qos_are_the_codes() {
    if std::env::var("WTM_SKIP_PYTHON").is_ok_and(|v| v == "1") {
        eprintln!("python_client: skipped (WTM_SKIP_PYTHON=1)");
        return;
    }
    let python = venv_python().unwrap_or_else(|e| panic!("cannot provide {PYPI_PACKAGE}: {e}"));
    let out = Command::new(&python)
        .arg(root().join("tools/belief_client.py"))
        .arg("--describe")
        .output()
        .expect("the client runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let rust = serde_json::json!({
        "Cell": rust_layout!(IpcCell, wtm_belief::BeliefCell, wtm_belief::BeliefCell::default(); mean, var, corr_sd),
        "BeliefHeader": rust_layout!(BeliefHeader, BeliefHeader, BeliefHeader::default(); version, predicted, seq,
            source_measurement_seq, plan_seq, width, height, resolution_m, origin_x_m, origin_y_m, _reserved),
        "RoverPath": rust_layout!(RoverPath, RoverPath, wtm_ipc::boxed_zeroed::<RoverPath>(); version, predicted, seq,
            belief_seq, belief_plan_seq, mean_m, var, var_plan, j, j_plan, paper_j, surrogate_j, status, len, cells),
        "MeasuredCell": rust_layout!(MeasuredCell, MeasuredCell, MeasuredCell::default(); index, reading, noise_var),
        "CopterMeasurement": rust_layout!(CopterMeasurement, CopterMeasurement,
            wtm_ipc::boxed_zeroed::<CopterMeasurement>(); version, camera_id, seq, x_m, y_m, z_m, yaw_rad, noise_var,
            cell_count, cells),
        "MeasurementAck": rust_layout!(MeasurementAck, MeasurementAck, MeasurementAck::default(); version, status, seq,
            reason, _reserved, next_seq),
    });
    for (name, layout) in rust.as_object().expect("object") {
        assert_eq!(&py["types"][name], layout, "the Python client's {name}");
    }
    for spec in [BELIEF, ROVER_PATH, MEASUREMENTS, MEASUREMENT_ACK] {
        assert_eq!(py["qos"][spec.name], qos_json(&spec), "the Python client's QoS of {}", spec.name);
    }
    let e = wtm_ipc::EVENT_QOS;
    assert_eq!(
        py["event_qos"],
        serde_json::json!({"max_notifiers": e.max_notifiers, "max_listeners": e.max_listeners, "max_nodes": e.max_nodes})
    );
}

#[test]
fn python_client_reads_the_belief_and_rover_path() {
    if std::env::var("WTM_SKIP_PYTHON").is_ok_and(|v| v == "1") {
        eprintln!("python_client: skipped (WTM_SKIP_PYTHON=1)");
        return;
    }
    let started = Instant::now();
    let python = venv_python().unwrap_or_else(|e| {
        panic!(
            "cannot provide {PYPI_PACKAGE} in {}: {e}\n(set WTM_SKIP_PYTHON=1 to skip this test)",
            target_dir().join("python-venv").display()
        )
    });
    ensure_process_binaries();
    let d = domain("py");
    let png = std::env::temp_dir().join(format!("wtm-py-{d}.png"));

    // 1. The set, serving after its mission day.
    let mut child = Command::new(wheretomap())
        .current_dir(root())
        .args([
            "launch",
            "--serve",
            "--domain",
            &d,
            "--scenario",
            "config/small.toml",
            // Each phase of the small day takes well under a second; a short phase timeout
            // keeps a stuck day (or a phase that waits its whole timeout) from eating the
            // test's time.
            "--timeout",
            "10",
        ])
        .arg("--png")
        .arg(&png)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("launcher spawns");
    let launcher_log = lines_of(child.stderr.take().expect("stderr piped"));
    let mut launcher = Launcher::new(child, &d);
    let mut log = Vec::new();
    // Our node may exist only after the supervisor's start-up cleanup of the domain (which
    // refuses a live foreign node): wait until it has spawned the processes.
    assert!(
        wait_line(&launcher_log, "rover-nav[", Duration::from_secs(20), &mut log, || {}),
        "the set did not start:\n{}",
        log.join("\n")
    );
    let config = wtm_ipc::config_for_domain(&d).expect("domain");
    let node =
        wtm_ipc::create_node(&config, "python-client-test", SignalHandlingMode::Disabled).expect("node");
    // rover-nav plans only when notified of a belief; if map-fusion published the prior
    // before rover-nav subscribed, the sample arrives without a notification and the day
    // never starts. Notify the belief event until the day is over (a spare notification
    // only makes rover-nav look for a new belief and find none).
    let belief_event = wtm_ipc::open_event(&node, BELIEF.name).expect("belief event");
    let nudge = wtm_ipc::create_notifier(&belief_event, BELIEF.name).expect("notifier");
    assert!(
        wait_line(&launcher_log, "serving in domain", Duration::from_secs(30), &mut log, || {
            let _ = nudge.notify();
        }),
        "the mission day did not finish:\n{}",
        log.join("\n")
    );
    drop(nudge);
    drop(belief_event);

    // 2. What the set holds now, and our rover-path subscriber (kept to the end).
    let (_, fused_before, ..) = rust_belief(&node, Duration::from_secs(5));
    let path_service = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH).expect("rover path service");
    let path_sub = wtm_ipc::create_subscriber(&path_service, &ROVER_PATH).expect("rover path subscriber");

    // 3. The client; once it has subscribed, one more measurement.
    let script = root().join("tools/belief_client.py");
    let mut client = Command::new(&python)
        .arg(&script)
        .args(["--domain", &d, "--timeout", "30", "--settle", "1.5", "--ready", "--next-seq"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python client spawns");
    let client_out = lines_of(client.stdout.take().expect("stdout piped"));
    let client_err = lines_of(client.stderr.take().expect("stderr piped"));
    let mut err_log = Vec::new();
    if !wait_line(&client_err, "ready", Duration::from_secs(20), &mut err_log, || {}) {
        let _ = client.kill();
        let _ = client.wait();
        panic!("the Python client did not subscribe:\n{}", err_log.join("\n"));
    }
    let setup =
        MissionSetup::load(&root().join("config/small.toml"), &Overrides::default()).expect("small scenario");
    let m_service = wtm_ipc::open_service::<CopterMeasurement>(&node, &MEASUREMENTS).expect("measurements");
    let m_pub = wtm_ipc::create_publisher(&m_service, &MEASUREMENTS).expect("measurement publisher");
    let m_notify = wtm_ipc::create_notifier(
        &wtm_ipc::open_event(&node, MEASUREMENTS.name).expect("measurement event"),
        MEASUREMENTS.name,
    )
    .expect("notifier");
    let req = ImageRequest { seq: fused_before + 1, x: 20.0, y: 20.0, z: 5.0 };
    let mut sample = wtm_ipc::loan_zeroed(&m_pub).expect("loan");
    synthesize(&setup, camera_id(&setup), &req, 7, sample.payload_mut()).expect("synthetic measurement");
    sample.send().expect("send");
    m_notify.notify().expect("notify");

    // 4. The client's answer.
    let until = Instant::now() + Duration::from_secs(40);
    let status = loop {
        if let Some(st) = client.try_wait().expect("wait") {
            break st;
        }
        if Instant::now() >= until {
            let _ = client.kill();
            let _ = client.wait();
            panic!("the Python client did not finish within 40 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    err_log.extend(client_err.try_iter());
    let stdout: Vec<String> = client_out.try_iter().collect();
    assert!(status.success(), "the Python client failed ({status}):\n{}", err_log.join("\n"));
    let json_line = stdout.last().unwrap_or_else(|| panic!("no output; stderr:\n{}", err_log.join("\n")));
    let py: serde_json::Value = serde_json::from_str(json_line).expect("the client prints JSON");
    eprintln!("python client: {json_line}");

    // 5. The same as seen from Rust.
    let mut path = None;
    newest_path(&path_sub, &mut path);
    let path = path.expect("rover-nav published a path after the injection");
    let (seq, fused, width, height, fingerprint) = rust_belief(&node, Duration::from_secs(5));
    assert_eq!(fused, req.seq, "the injected measurement was fused");
    assert_eq!(py["next_seq"].as_u64(), Some(req.seq), "the client asked map-fusion for the next seq");
    assert_eq!(py["belief_seq"], seq, "belief seq");
    assert_eq!(py["source_measurement_seq"], fused, "source measurement seq");
    assert_eq!((py["width"].as_u64(), py["height"].as_u64()), (Some(width.into()), Some(height.into())));
    assert_eq!(py["fingerprint"].as_str(), Some(fingerprint.as_str()), "belief fingerprint");
    assert_eq!(py["rover_path_seq"], path.seq, "rover path seq");
    assert_eq!(py["rover_path_len"], path.len, "rover path length");
    for (key, value) in [
        ("mean_m", path.mean_m),
        ("var", path.var),
        ("var_plan", path.var_plan),
        ("j", path.j),
        ("j_plan", path.j_plan),
        ("paper_j", path.paper_j),
        ("surrogate_j", path.surrogate_j),
    ] {
        assert_eq!(py["rover_cost_bits"][key].as_u64(), Some(value.to_bits()), "rover {key}, bit for bit");
    }
    assert!(path.var > 0.0 && path.var_plan > 0.0 && path.paper_j > 0.0, "rover-nav fills every cost field");
    assert_eq!(py["rover_path_belief_seq"], path.belief_seq, "belief the path was planned on");
    assert_eq!(py["rover_path_start"], path.path().first().copied().unwrap_or_default());
    assert_eq!(py["rover_path_goal"], path.path().last().copied().unwrap_or_default());

    // 6. Shutdown: SIGTERM, exit 0, nothing left behind.
    drop((m_notify, m_pub, m_service, path_sub, path_service, node));
    assert!(launcher.stop(), "the launcher did not exit 0 on SIGTERM");
    assert!(domain_shm_files(&d).is_empty(), "shared memory left: {:?}", domain_shm_files(&d));
    let _ = std::fs::remove_file(&png);
    eprintln!("python_client: {:.1} s", started.elapsed().as_secs_f64());
}
