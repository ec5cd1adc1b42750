//! The campaign on the supervised process set (`wheretomap launch --campaign`, rover-drive
//! with map-fusion, rover-nav and copter-sched), on config/small.toml, against the campaign
//! in one process (`wheretomap campaign`): the same JSON, byte for byte (every sol, the
//! realized cost, the final belief's fingerprint), for two policies and truth draws; and the
//! same bytes again while every process of the set is killed with SIGKILL at random moments
//! of the campaign (crash-only: nothing lost, nothing applied twice), with no shared memory
//! left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use wtm_supervisor::domain_shm_files;
use wtm_system_tests::common::{Launcher, domain, ensure_process_binaries, root, small, wheretomap};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wtm-campaign-set-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `wheretomap campaign` in one process: its JSON's bytes.
fn single(policy: &str, draw: u64, json: &Path) -> Vec<u8> {
    let out = Command::new(wheretomap())
        .args(["campaign", "--scenario", &small(), "--policy", policy, "--truth-seed", &draw.to_string()])
        .args(["--json", json.to_str().expect("utf-8")])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(json).expect("json written")
}

/// `wheretomap launch --campaign` in `domain`, as a child (stdout and stderr to files).
fn launch(domain: &str, policy: &str, draw: u64, dir: &Path, processes: Option<&Path>) -> Launcher {
    ensure_process_binaries();
    let mut cmd = Command::new(wheretomap());
    cmd.args(["launch", "--campaign", "--scenario", &small(), "--policy", policy])
        .args(["--truth-seed", &draw.to_string(), "--domain", domain, "--timeout", "60"])
        .args(["--json", dir.join("set.json").to_str().expect("utf-8")])
        .args(["--png", dir.join("set.png").to_str().expect("utf-8")]);
    if let Some(p) = processes {
        cmd.args(["--processes", p.to_str().expect("utf-8")]);
    }
    let out = std::fs::File::create(dir.join("set.out")).expect("out");
    let err = std::fs::File::create(dir.join("set.err")).expect("err");
    cmd.stdout(Stdio::from(out)).stderr(Stdio::from(err));
    Launcher::new(cmd.spawn().expect("launch"), domain)
}

/// Waits for the launcher to exit; returns whether it exited 0.
fn wait(launcher: &mut Launcher, timeout: Duration) -> bool {
    let until = Instant::now() + timeout;
    loop {
        if let Some(ok) = launcher.exited() {
            return ok;
        }
        assert!(Instant::now() < until, "the campaign did not end within {timeout:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn logs(dir: &Path) -> String {
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
    format!("stdout:\n{}\nstderr (last 4000 bytes):\n{}", read("set.out"), {
        let e = read("set.err");
        e[e.len().saturating_sub(4000)..].to_string()
    })
}

#[test]
fn the_process_set_gives_the_bytes_of_one_process() {
    for (policy, draw) in [("when-to-map", 0), ("greedy", 2)] {
        let dir = temp_dir(&format!("same-{policy}"));
        let alone = single(policy, draw, &dir.join("single.json"));
        let d = domain("campaign_same");
        let mut launcher = launch(&d, policy, draw, &dir, None);
        assert!(wait(&mut launcher, Duration::from_secs(300)), "launch failed\n{}", logs(&dir));
        let set = std::fs::read(dir.join("set.json")).expect("set.json");
        assert!(
            set == alone,
            "{policy}, draw {draw}: the set's JSON differs from one process's\n{}",
            logs(&dir)
        );
        assert!(dir.join("set.png").is_file(), "the picture");
        let out = std::fs::read_to_string(dir.join("set.out")).expect("stdout");
        assert!(out.contains("sol  1:") && out.contains("Omega_true"), "{out}");
        let left = domain_shm_files(&d);
        assert!(left.is_empty(), "shared memory left: {left:?}\n{}", logs(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The campaign's process set with a restart policy for a set killed many times on purpose:
/// restart after 50 ms, without growing backoff and without giving up.
fn tolerant_processes(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/processes-campaign.toml")).expect("config");
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        out.push_str(match key {
            "initial_backoff_ms" => "initial_backoff_ms = 50",
            "multiplier" => "multiplier = 1.0",
            "max_restarts" => "max_restarts = 100000",
            _ => line,
        });
        out.push('\n');
    }
    let path = dir.join("processes.toml");
    std::fs::write(&path, out).expect("write");
    path
}

/// The pid of the child of `parent` whose command is `name`, from /proc (the test opens no
/// iceoryx2 node of its own: one still open when the launcher stops the set would keep the
/// domain from being cleaned).
fn child(parent: u32, name: &str) -> Option<u32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else { continue };
        // pid (comm) state ppid ...
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        let comm = &stat[open + 1..close];
        let mut rest = stat[close + 1..].split_whitespace();
        let (Some(state), Some(ppid)) = (rest.next(), rest.next()) else { continue };
        if comm == name && state != "Z" && ppid.parse::<u32>().ok() == Some(parent) {
            return Some(pid);
        }
    }
    None
}

#[test]
fn sigkill_of_any_process_mid_campaign_loses_nothing() {
    let (policy, draw) = ("when-to-map", 1);
    let dir = temp_dir("kill");
    let alone = single(policy, draw, &dir.join("single.json"));
    let d = domain("campaign_kill");
    let processes = tolerant_processes(&dir);
    let mut launcher = launch(&d, policy, draw, &dir, Some(&processes));
    let names = ["map-fusion", "rover-nav", "copter-sched", "rover-drive"];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    let mut last = [0u32; 4];
    let mut kills = [0usize; 4];
    let until = Instant::now() + Duration::from_secs(600);
    let mut exited = None;
    while exited.is_none() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(rng.random_range(40..250)));
        exited = launcher.exited();
        if exited.is_some() || kills.iter().sum::<usize>() >= 60 {
            break;
        }
        let v = rng.random_range(0..names.len());
        let Some(pid) = child(launcher.id(), names[v]).filter(|&p| p != last[v]) else { continue };
        last[v] = pid;
        // SAFETY: kill(2) of a process of the set this test launched.
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        kills[v] += 1;
    }
    let ok = match exited {
        Some(ok) => ok,
        None => wait(&mut launcher, Duration::from_secs(600)),
    };
    assert!(ok, "launch failed after kills {kills:?}\n{}", logs(&dir));
    let out = std::fs::read_to_string(dir.join("set.out")).expect("stdout");
    eprintln!("kills (map-fusion, rover-nav, copter-sched, rover-drive): {kills:?}\n{out}");
    assert!(kills.iter().all(|&k| k >= 1), "every process was killed at least once: {kills:?}");
    let set = std::fs::read(dir.join("set.json")).expect("set.json");
    assert!(set == alone, "after kills {kills:?} the set's JSON differs from one process's\n{}", logs(&dir));
    let left = domain_shm_files(&d);
    assert!(left.is_empty(), "shared memory left: {left:?}\n{}", logs(&dir));
    let _ = std::fs::remove_dir_all(&dir);
}
