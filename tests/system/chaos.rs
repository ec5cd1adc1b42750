//! Chaos: 500 seeded measurements are streamed into the set while its processes are killed
//! (SIGKILL) more than 100 times at random moments. Afterwards the fused belief's
//! fingerprint and the rover path on it equal those of a fault-free run of the same stream
//! (nothing lost, nothing applied twice, nothing corrupted), the injector needed fewer than 3
//! resends per kill, no process was killed as hung, and the stream's time against the
//! fault-free one is printed (bounded only generously: the target, 2x, is for the 2-core
//! machine without other load).

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use wtm_supervisor::domain_shm_files;
use wtm_system_tests::stream::*;

const MEASUREMENTS: u64 = 500;
const RATE_HZ: u64 = 25;
const KILLS: usize = 110;

struct Outcome {
    fingerprint: String,
    path: Vec<u32>,
    restarts: u64,
    kills: usize,
    map_fusion_kills: usize,
    resends: u64,
    stream: Duration,
    missed: Vec<String>,
}

fn run(tag: &str, kills: bool) -> Outcome {
    let set = Set::start(tag, tolerant_restarts);
    let first = set.status().and_then(|s| s.measurements.map(|m| m.next_seq)).expect("next seq");
    assert_eq!(first, 1, "a fresh domain starts at seq 1");
    let paths = PathWatch::start(set.domain());
    let started = Instant::now();
    let mut injector = inject_command(
        set.domain(),
        &["--scenario", &scenario(), "--count", &MEASUREMENTS.to_string(), "--rate", &RATE_HZ.to_string()],
    )
    .args(["--inject-seed", "5", "--timeout", "120"])
    .spawn()
    .expect("inject");
    let (mut killed, mut map_fusion_kills) = (0, 0);
    if kills {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let names = ["map-fusion", "rover-nav", "copter-sched"];
        // The instance killed last of each: the supervisor may list it as running until it
        // reaps it, and killing it again is not another kill.
        let mut last = [0u32; 3];
        while killed < KILLS && injector.try_wait().expect("wait").is_none() {
            std::thread::sleep(Duration::from_millis(rng.random_range(60..200)));
            let v = rng.random_range(0..names.len());
            let victim = names[v];
            if let Some(pid) = set.pid(victim).filter(|&p| p != last[v]) {
                last[v] = pid;
                // SAFETY: kill(2) of a process of our own set.
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                killed += 1;
                map_fusion_kills += usize::from(victim == "map-fusion");
            }
        }
    }
    let out = injector.wait_with_output().expect("inject ends");
    let stream = started.elapsed();
    assert!(out.status.success(), "inject failed: {}", String::from_utf8_lossy(&out.stderr));
    let (accepted, _, rejected, resends) = inject_figures(&out);
    assert_eq!((accepted, rejected), (MEASUREMENTS, 0), "{}", String::from_utf8_lossy(&out.stdout));
    let (seq, fingerprint, restarts) = settle(&set, MEASUREMENTS, Duration::from_secs(120));
    let path = paths.wait(seq, Duration::from_secs(120));
    paths.stop();
    let domain = set.domain().to_string();
    let events = set.stop();
    let shm = domain_shm_files(&domain);
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
    let left = wtm_supervisor::domain_files(&format!("{domain}_"));
    assert!(left.is_empty(), "files of the domain left: {left:?}");
    Outcome {
        fingerprint,
        path,
        restarts,
        kills: killed,
        map_fusion_kills,
        resends,
        stream,
        missed: missed_deadlines(&events),
    }
}

#[test]
fn chaos_run_ends_where_the_fault_free_run_does() {
    let clean = run("clean", false);
    let chaos = run("chaos", true);
    let ratio = chaos.stream.as_secs_f64() / clean.stream.as_secs_f64();
    eprintln!(
        "chaos: {} kills ({} of map-fusion), {} restarts, {} resends ({:.2} per kill); stream {:.1} s \
         against {:.1} s fault-free ({ratio:.2}x); fault-free resends {}",
        chaos.kills,
        chaos.map_fusion_kills,
        chaos.restarts,
        chaos.resends,
        chaos.resends as f64 / chaos.kills.max(1) as f64,
        chaos.stream.as_secs_f64(),
        clean.stream.as_secs_f64(),
        clean.resends,
    );
    assert_eq!(chaos.fingerprint, clean.fingerprint, "the fused belief differs from the fault-free run");
    assert_eq!(chaos.path, clean.path, "the rover path on the final belief differs");
    assert!(chaos.kills >= 100, "the test must kill more than 100 times ({} kills)", chaos.kills);
    assert!(chaos.restarts + 1 >= chaos.kills as u64, "every killed process is restarted");
    assert!(chaos.resends < 3 * chaos.kills as u64, "{} resends for {} kills", chaos.resends, chaos.kills);
    assert_eq!(clean.resends, 0, "no resend without a fault");
    assert!(chaos.missed.is_empty() && clean.missed.is_empty(), "killed as hung: {:?}", chaos.missed);
    // Generous: the target (2x) is for an otherwise idle 2-core machine.
    assert!(ratio < 4.0, "the chaos stream took {ratio:.2}x the fault-free one");
}
