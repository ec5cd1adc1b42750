//! Chaos: a few hundred seeded measurements are streamed into the set while random processes
//! of it are killed (SIGKILL) many times at random moments. Afterwards the fused belief's
//! fingerprint and the rover path on it equal those of a fault-free run with the same
//! measurements: nothing was lost, nothing applied twice, nothing corrupted.

mod common;
mod supervisor_common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use rand::{Rng, SeedableRng};
use wheretomap::supervisor::{StatusReport, domain_shm_files, read_status_with};
use wtm_ipc::{ROVER_PATH, RoverPath};

const MEASUREMENTS: usize = 240;

struct Outcome {
    fingerprint: String,
    path: Vec<u32>,
    restarts: u64,
    kills: usize,
    resends: String,
}

/// Records every rover path planned on a fused belief, from a thread that polls the rover
/// path service (its buffer is small: a reader that looks only at the end would miss it).
/// Rover paths planned on fused beliefs: (belief seq, cells).
type SeenPaths = std::sync::Arc<std::sync::Mutex<Vec<(u64, Vec<u32>)>>>;

struct PathWatcher {
    paths: SeenPaths,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PathWatcher {
    fn start(domain: &str) -> Self {
        let paths = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (p, s, d) = (paths.clone(), stop.clone(), domain.to_string());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let config = wtm_ipc::config_for_domain(&d).expect("domain");
            let node = wtm_ipc::create_node(
                &config,
                "chaos-reader",
                iceoryx2::prelude::SignalHandlingMode::Disabled,
            )
            .expect("node");
            let service = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH).expect("service");
            let sub = wtm_ipc::create_subscriber(&service, &ROVER_PATH).expect("subscriber");
            let _ = ready_tx.send(());
            while !s.load(std::sync::atomic::Ordering::Relaxed) {
                while let Ok(Some(sample)) = sub.receive() {
                    let r: &RoverPath = sample.payload();
                    if let (0, Ok(mut v)) = (r.predicted, p.lock()) {
                        v.push((r.belief_seq, r.path().to_vec()));
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        let _ = ready_rx.recv_timeout(Duration::from_secs(10));
        Self { paths, stop, thread: Some(thread) }
    }

    /// The last path planned on fused belief `seq`.
    fn find(&self, seq: u64) -> Option<Vec<u32>> {
        self.paths.lock().ok()?.iter().rev().find(|(s, _)| *s == seq).map(|(_, p)| p.clone())
    }

    fn stop(mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn status(domain: &str) -> Option<StatusReport> {
    read_status_with(domain, Duration::from_secs(1)).ok()
}

/// The newest fused belief `(seq, last measurement, fingerprint, restarts)` while every
/// process is running.
fn settled(domain: &str) -> Option<(u64, u64, String, u64)> {
    let s = status(domain)?;
    let b = s.belief.as_ref().filter(|b| !b.predicted)?;
    s.processes
        .iter()
        .all(|p| p.state.as_str() == "running")
        .then(|| (b.seq, b.source_measurement_seq, b.fingerprint.clone(), s.total_restarts))
}

fn run(tag: &str, kills: bool) -> Outcome {
    ensure_process_binaries();
    let domain = domain(tag);
    let mut child = Command::new(wheretomap())
        .args(["launch", "--serve", "--scenario", &small(), "--domain", &domain, "--png", "/dev/null"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("launch --serve");
    let lines = lines_of(child.stderr.take().expect("stderr piped"));
    let mut set = Launcher::new(child, &domain);
    // `launch --serve` runs the mission day first (its images are fused), then serves. The
    // stream starts only once the day is over: the day waits for rover-nav's path on the
    // belief its own images made, and a process killed before planning on it comes back
    // planning on a newer one (of the stream), so a day still running when the stream started
    // waited until the final SIGTERM and failed there.
    let mut log = Vec::new();
    let served = wait_line(&lines, "serving in domain", Duration::from_secs(60), &mut log, || {});
    assert!(served, "the mission day did not finish:\n{}", log.join("\n"));
    let until = Instant::now() + Duration::from_secs(60);
    let already = loop {
        if let Some((_, fused, _, _)) = settled(&domain).filter(|s| s.1 > 0) {
            break fused;
        }
        assert!(Instant::now() < until, "the set did not start");
        std::thread::sleep(Duration::from_millis(100));
    };
    let last = already + MEASUREMENTS as u64;
    let watcher = PathWatcher::start(&domain);
    let injector = Command::new(wheretomap())
        .args(["inject", "--domain", &domain, "--scenario", &small(), "--count", &MEASUREMENTS.to_string()])
        .args(["--rate", "60", "--inject-seed", "5", "--timeout", "240"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("inject");
    let mut killed = 0;
    if kills {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let names = ["map-fusion", "rover-nav", "copter-sched"];
        for _ in 0..16 {
            std::thread::sleep(Duration::from_millis(rng.random_range(150..700)));
            let victim = names[rng.random_range(0..names.len())];
            if let Some(pid) = status(&domain)
                .and_then(|s| s.processes.iter().find(|p| p.name == victim).and_then(|p| p.pid))
            {
                // SAFETY: kill(2) of a process of our own set.
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                killed += 1;
            }
        }
    }
    let out = injector.wait_with_output().expect("inject ends");
    let inject_text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "inject failed: {inject_text}");
    assert!(inject_text.contains(&format!("accepted {MEASUREMENTS} ")), "{inject_text}");

    // Wait for the fused belief with every measurement, and rover-nav's path on it.
    let until = Instant::now() + Duration::from_secs(120);
    let (fingerprint, seq, restarts) = loop {
        if let Some((seq, _, fingerprint, restarts)) = settled(&domain).filter(|s| s.1 == last) {
            break (fingerprint, seq, restarts);
        }
        assert!(
            Instant::now() < until,
            "the set never fused all {last} measurements; status: {}",
            status(&domain).map_or("unavailable".to_string(), |s| s.to_string())
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let until = Instant::now() + Duration::from_secs(120);
    let path = loop {
        if let Some(p) = watcher.find(seq) {
            break p;
        }
        assert!(
            Instant::now() < until,
            "no rover path on the final belief {seq}; paths seen on fused beliefs {:?}",
            watcher.paths.lock().map(|v| v.iter().map(|(s, _)| *s).collect::<Vec<_>>()).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    watcher.stop();
    assert!(set.stop(), "the launcher did not exit 0 on SIGTERM");
    assert!(domain_shm_files(&domain).is_empty());
    // A process killed while creating its node leaves node files iceoryx2 cannot clean;
    // the launcher's shutdown removes them (`wtm_ipc::remove_domain_resources`, step 4).
    let left = supervisor_common::domain_files(&format!("{domain}_"));
    assert!(left.is_empty(), "files of the domain left: {left:?}");
    drop(set); // removes the journal
    Outcome { fingerprint, path, restarts, kills: killed, resends: inject_text }
}

#[test]
fn chaos_run_ends_where_the_fault_free_run_does() {
    let clean = run("clean", false);
    let chaos = run("chaos", true);
    eprintln!(
        "chaos: {} kills, {} restarts; injector: {}",
        chaos.kills,
        chaos.restarts,
        chaos.resends.trim()
    );
    assert_eq!(chaos.fingerprint, clean.fingerprint, "the fused belief differs from the fault-free run");
    assert_eq!(chaos.path, clean.path, "the rover path on the final belief differs");
    assert!(chaos.kills >= 8, "the test must actually kill processes ({} kills)", chaos.kills);
    assert!(chaos.restarts + 1 >= chaos.kills as u64, "every killed process is restarted");
}
