//! The onboard process set end to end, each test in its own iceoryx2 domain: the result
//! across processes equals the single-process `wheretomap plan`; two launches with the same
//! seeds give the same belief and paths; a killed process is restarted and the set carries
//! on; a launcher stalled while the set runs its iteration misses nothing; shutdown leaves
//! no shared memory behind.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use wtm_supervisor::{SupervisedState, domain_shm_files, read_status_with};
use wtm_system_tests::common::*;

fn launch_json(tag: &str, extra: &[&str]) -> serde_json::Value {
    ensure_process_binaries();
    let json = std::env::temp_dir().join(format!("wtm-day-{tag}-{}.json", std::process::id()));
    let png = std::env::temp_dir().join(format!("wtm-day-{tag}-{}.png", std::process::id()));
    let d = domain(tag);
    let scenario = small();
    let mut args = vec!["launch", "--scenario", scenario.as_str(), "--domain", d.as_str(), "--json"];
    let (j, p) = (json.display().to_string(), png.display().to_string());
    args.push(&j);
    args.extend_from_slice(&["--png", &p]);
    args.extend_from_slice(extra);
    let out = Command::new(wheretomap()).args(&args).output().expect("launch runs");
    assert!(out.status.success(), "launch failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(domain_shm_files(&d).is_empty(), "shared memory left: {:?}", domain_shm_files(&d));
    remove_journal(&d);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid");
    assert!(std::fs::metadata(&png).is_ok_and(|m| m.len() > 1000), "picture written");
    let _ = std::fs::remove_file(&json);
    let _ = std::fs::remove_file(&png);
    v
}

fn plan_json(extra: &[&str]) -> serde_json::Value {
    let json = std::env::temp_dir().join(format!("wtm-plan-{}-{}.json", std::process::id(), extra.len()));
    let scenario = small();
    let j = json.display().to_string();
    let mut args = vec!["plan", "--scenario", scenario.as_str(), "--json", &j];
    args.extend_from_slice(extra);
    let out = Command::new(wheretomap()).args(&args).output().expect("plan runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid")
}

#[test]
fn process_set_equals_single_process_and_is_repeatable() {
    for images in ["1", "3"] {
        let day = launch_json(&format!("eq{images}"), &["--images", images]);
        let single = plan_json(&["--images", images]);
        let (p, f) = (&day["plan"], &single["final"]);
        // Byte-identical: the same numbers, printed the same way.
        assert_eq!(p["rover_path"], f["rover_path"], "final rover path, n = {images}");
        assert_eq!(p["cost"], f["cost"], "final cost, n = {images}");
        for key in ["observations", "flight_path", "flight_length_m", "value", "status"] {
            assert_eq!(p["copter"][key], f["copter"][key], "copter.{key}, n = {images}");
        }
        assert_eq!(day["initial"]["rover_path"], single["initial"]["rover_path"]);
        assert_eq!(day["iterations"], single["iterations"], "copter plans made");
        assert_eq!(day["converged"], single["converged"]);
        let n = p["copter"]["observations"].as_array().map_or(0, Vec::len);
        assert_eq!(day["fused_measurements"].as_u64(), Some(n as u64));
        assert_eq!(day["belief_sha256"].as_str().map(str::len), Some(64));
        // A second launch with the same seeds: the same fused belief and paths.
        let again = launch_json(&format!("again{images}"), &["--images", images]);
        for key in ["belief_sha256", "plan", "replanned", "initial"] {
            assert_eq!(day[key], again[key], "{key} differs between two launches");
        }
    }
    // Another injection seed: another fused belief.
    let other = launch_json("seed2", &["--inject-seed", "2"]);
    let first = launch_json("seed1", &["--inject-seed", "1"]);
    assert_ne!(other["belief_sha256"], first["belief_sha256"]);
}

/// A launcher that is not scheduled while the set runs the whole iteration (a loaded
/// machine): stopped (SIGSTOP) from map-fusion's first belief, before rover-nav's first path,
/// until well after the small scenario's iteration is over, it still records every path and
/// finishes the same day as the single-process plan. Its rover-path subscriber exists before
/// any process starts and buffers more paths than the iteration publishes (with a buffer of
/// 2 the path on the prior would be dropped here).
#[test]
fn a_stalled_launcher_misses_no_rover_path() {
    ensure_process_binaries();
    let d = domain("stall");
    let json = std::env::temp_dir().join(format!("wtm-day-stall-{}.json", std::process::id()));
    let png = std::env::temp_dir().join(format!("wtm-day-stall-{}.png", std::process::id()));
    let (j, p) = (json.display().to_string(), png.display().to_string());
    let scenario = small();
    let mut child = Command::new(wheretomap())
        .args(["launch", "--scenario", &scenario, "--domain", &d, "--json", &j, "--png", &p, "--images", "3"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("launch starts");
    let lines = lines_of(child.stderr.take().expect("stderr piped"));
    let pid = child.id() as libc::pid_t;
    let mut launcher = Launcher::new(child, &d);
    let mut log = Vec::new();
    let until = Instant::now() + Duration::from_secs(60);
    // The processes inherit the launcher's stderr, so map-fusion's own line comes through.
    while !log.last().is_some_and(|l: &String| l.contains("map-fusion") && l.contains("published belief")) {
        assert!(Instant::now() < until, "no first belief within 60 s:\n{}", log.join("\n"));
        if let Ok(line) = lines.recv_timeout(Duration::from_millis(200)) {
            log.push(line);
        }
    }
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    // The small scenario's iteration is far shorter than the stop; the heartbeat deadlines
    // are 2 s.
    std::thread::sleep(Duration::from_millis(800));
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let until = Instant::now() + Duration::from_secs(120);
    let succeeded = loop {
        if let Some(ok) = launcher.exited() {
            break ok;
        }
        assert!(Instant::now() < until, "the day did not finish within 120 s:\n{}", log.join("\n"));
        log.extend(lines.try_iter());
        std::thread::sleep(Duration::from_millis(50));
    };
    // The rest of the log, until every writer of the pipe has exited.
    while let Ok(line) = lines.recv_timeout(Duration::from_secs(5)) {
        log.push(line);
    }
    assert!(succeeded, "the stalled launch failed:\n{}", log.join("\n"));
    let day: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid");
    let _ = std::fs::remove_file(&json);
    let _ = std::fs::remove_file(&png);
    let single = plan_json(&["--images", "3"]);
    assert_eq!(day["initial"]["rover_path"], single["initial"]["rover_path"], "path on the prior");
    assert_eq!(day["plan"]["rover_path"], single["final"]["rover_path"], "converged rover path");
    assert_eq!(day["plan"]["cost"], single["final"]["cost"]);
    assert!(domain_shm_files(&d).is_empty(), "shared memory left: {:?}", domain_shm_files(&d));
}

struct Served {
    launcher: Launcher,
}

impl Served {
    fn start(tag: &str) -> Self {
        Self::start_with(tag, wheretomap(), &["launch", "--serve", "--png", "/dev/null"])
    }

    /// `program args... --scenario small --domain <new>`.
    fn start_with(tag: &str, program: std::path::PathBuf, args: &[&str]) -> Self {
        ensure_process_binaries();
        let domain = domain(tag);
        let child = Command::new(program)
            .args(args)
            .args(["--scenario", &small(), "--domain", &domain])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("launch --serve starts");
        Self { launcher: Launcher::new(child, &domain) }
    }

    fn wait_status(
        &self,
        what: &str,
        timeout: Duration,
        mut ok: impl FnMut(&wtm_supervisor::StatusReport) -> bool,
    ) {
        let until = Instant::now() + timeout;
        loop {
            let last = match read_status_with(self.launcher.domain(), Duration::from_secs(1)) {
                Ok(s) if ok(&s) => return,
                Ok(s) => s.to_string(),
                Err(e) => e.to_string(),
            };
            assert!(Instant::now() < until, "timed out waiting for {what}; last status:\n{last}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn stop(mut self) {
        assert!(self.launcher.stop(), "the launcher did not exit 0 on SIGTERM");
        let left = domain_shm_files(self.launcher.domain());
        assert!(left.is_empty(), "left: {left:?}");
        // dropping the launcher removes the journal
    }
}

fn inject(domain: &str, args: &[&str]) -> String {
    let scenario = small();
    let mut full = vec!["inject", "--domain", domain, "--scenario", scenario.as_str()];
    full.extend_from_slice(args);
    let out = Command::new(wheretomap()).args(&full).output().expect("inject runs");
    assert!(out.status.success(), "inject failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).to_string()
}

#[test]
fn killed_process_is_restarted_and_the_set_carries_on() {
    let set = Served::start("kill");
    let all_running = |s: &wtm_supervisor::StatusReport| {
        s.processes.len() == 3 && s.processes.iter().all(|p| p.state == SupervisedState::Running)
    };
    set.wait_status("the set to run", Duration::from_secs(60), |s| all_running(s) && s.belief.is_some());
    for victim in ["rover-nav", "map-fusion", "copter-sched"] {
        let mut found = None;
        set.wait_status(&format!("{victim}'s pid"), Duration::from_secs(30), |s| {
            found = s.processes.iter().find(|p| p.name == victim).and_then(|p| Some((p.pid?, p.restarts)));
            found.is_some()
        });
        let Some((pid, restarts)) = found else { panic!("{victim} not listed") };
        // SAFETY: kill(2) of a process of our set.
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        set.wait_status(&format!("{victim} to be restarted"), Duration::from_secs(60), |s| {
            s.processes.iter().any(|q| q.name == victim && q.restarts > restarts && q.pid != Some(pid))
                && all_running(s)
        });
    }
    // It still fuses and replans: one image, then the belief moves on.
    let out = inject(set.launcher.domain(), &["--at", "20,20,4"]);
    assert!(out.contains("accepted 1"), "{out}");
    set.wait_status("the measurement to be fused", Duration::from_secs(30), |s| {
        s.measurements_fused.is_some_and(|n| n >= 1)
            && s.belief.as_ref().is_some_and(|b| b.source_measurement_seq >= 1)
    });
    // A bad image (altitude out of range) is rejected and counted, never fused.
    let out = inject(set.launcher.domain(), &["--at", "20,20,6"]); // above altitude_max_m = 5
    assert!(out.contains("rejected 1"), "{out}");
    set.wait_status("the rejection to be counted", Duration::from_secs(30), |s| {
        s.measurements_rejected.is_some_and(|n| n >= 1)
    });
    // Both counts survive a crash of map-fusion: the fused one from the journal's last seq,
    // the rejected one from the journal's durable counter. The figures are the new
    // instance's (the supervisor marks it running only on a heartbeat from its pid).
    let mut found = None;
    set.wait_status("map-fusion's pid and counts", Duration::from_secs(30), |s| {
        let pid =
            s.processes.iter().find(|p| p.name == "map-fusion").and_then(|p| Some((p.pid?, p.restarts)));
        found = pid.zip(s.measurements_fused.zip(s.measurements_rejected));
        found.is_some()
    });
    let Some(((pid, restarts), counts)) = found else { panic!("map-fusion not listed") };
    assert!(counts.0 >= 1 && counts.1 >= 1, "{counts:?}");
    // SAFETY: kill(2) of a process of our set.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    set.wait_status("map-fusion to be restarted", Duration::from_secs(60), |s| {
        s.processes.iter().any(|q| q.name == "map-fusion" && q.restarts > restarts && q.pid != Some(pid))
            && all_running(s)
    });
    set.wait_status(
        &format!("the restarted map-fusion to report (fused, rejected) = {counts:?} again"),
        Duration::from_secs(30),
        |s| s.measurements_fused.zip(s.measurements_rejected) == Some(counts),
    );
    set.stop();
}

/// The bare set, started by `wheretomap serve` and by `wtm-supervisor` (no mission day, no
/// copter plan injected): it publishes the prior and plans on it, `inject` and `status` work
/// against it, and SIGTERM stops it cleanly.
#[test]
fn bare_set_serves_inject_and_status() {
    let starts: [(&str, std::path::PathBuf, &[&str]); 2] =
        [("serve", wheretomap(), &["serve"]), ("wtmsup", wtm_supervisor(), &["--quiet"])];
    for (tag, program, args) in starts {
        let set = Served::start_with(tag, program, args);
        set.wait_status(&format!("{tag}: the bare set to run"), Duration::from_secs(60), |s| {
            s.processes.len() == 3
                && s.processes.iter().all(|p| p.state == SupervisedState::Running)
                && s.belief.is_some()
        });
        let out = inject(set.launcher.domain(), &["--at", "20,20,4"]);
        assert!(out.contains("accepted 1"), "{tag}: {out}");
        set.wait_status(&format!("{tag}: the measurement to be fused"), Duration::from_secs(30), |s| {
            s.measurements_fused == Some(1)
                && s.belief.as_ref().is_some_and(|b| b.source_measurement_seq == 1)
        });
        set.stop();
    }
}
