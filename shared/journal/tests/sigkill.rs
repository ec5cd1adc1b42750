//! `kill -9` at random moments: a worker process (this test binary re-executed) appends in a
//! loop and reports each seq on a pipe once `append` has returned; after SIGKILL, recovery
//! must hold every reported seq, and the belief must equal the replay of the recovered prefix.
//!
//! A test binary of its own: spawning a process copies every open file descriptor into the
//! child until it execs, a journal's lock among them, so a sibling test that closed and
//! reopened its journal in that moment would find it still locked.

#[path = "common/mod.rs"]
mod common;

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{Meas, Rng, TempDir, measurement, prior, replay, same_bits};
use wtm_journal::{Journal, JournalOptions, RecordProblem};

const ENV_DIR: &str = "WTM_JOURNAL_SIGKILL_WORKER_DIR";
const CELLS: usize = 160 * 120;
const SEED: u64 = 0x5eed;
const OPTIONS: JournalOptions = JournalOptions { snapshot_every: 9, max_readings: 2000 };

/// The stream: every seventh seq is never journaled (a rejected measurement).
fn journaled(seq: u64) -> bool {
    !seq.is_multiple_of(7)
}

fn meas(seq: u64) -> Meas {
    measurement(SEED, seq, CELLS, 1500)
}

/// The worker: not a test of its own; it only runs when re-executed with `ENV_DIR` set.
#[test]
fn sigkill_worker() {
    let Ok(dir) = std::env::var(ENV_DIR) else { return };
    let p = prior(CELLS);
    let (mut j, rec) = Journal::open(&dir, &p, OPTIONS).expect("worker open");
    let mut belief = rec.cells;
    let stdout = std::io::stdout();
    for seq in rec.last_seq + 1.. {
        if !journaled(seq) {
            continue;
        }
        let m = meas(seq);
        j.append_and_fuse(&m.as_journal(), &mut belief).expect("worker append");
        // Only now is seq acknowledged.
        let mut out = stdout.lock();
        writeln!(out, "ACK {seq}").and_then(|()| out.flush()).expect("report");
        drop(out);
        j.maybe_snapshot(&belief).expect("worker snapshot");
    }
}

#[test]
fn sigkill_at_random_moments_loses_no_acknowledged_record() {
    let tmp = TempDir::new("sigkill");
    let exe = std::env::current_exe().expect("test binary");
    let p = prior(CELLS);
    let mut rng = Rng(42);
    let mut max_acked = 0u64;
    let mut truncated_tails = 0;
    let rounds = 16;
    for round in 0..rounds {
        let mut child = Command::new(&exe)
            .args(["sigkill_worker", "--exact", "--nocapture", "--test-threads=1"])
            .env(ENV_DIR, tmp.journal())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn worker");
        let stdout = child.stdout.take().expect("pipe");
        let (tx, rx) = mpsc::channel();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(seq) = line.strip_prefix("ACK ").and_then(|s| s.parse::<u64>().ok()) {
                    let _ = tx.send(seq);
                }
            }
        });
        // Wait for the first acknowledgement of this round, then kill at a random moment.
        let first = rx.recv_timeout(Duration::from_secs(60)).expect("worker acknowledges");
        let delay = Duration::from_millis(rng.below(250));
        let t = Instant::now();
        std::thread::sleep(delay);
        child.kill().expect("SIGKILL"); // SIGKILL on Unix
        let status = child.wait().expect("reap");
        reader.join().expect("reader");
        let acked: Vec<u64> = std::iter::once(first).chain(rx.try_iter()).collect();
        let round_max = *acked.iter().max().expect("one ack");
        assert!(round_max >= max_acked);
        max_acked = round_max;

        let (j, rec) = Journal::open(tmp.journal(), &p, OPTIONS).expect("recover");
        println!(
            "round {round}: killed after {:?} ({status}), {} acks this round, max acked {max_acked}; {rec}",
            t.elapsed(),
            acked.len()
        );
        assert!(rec.last_seq >= max_acked, "acknowledged seq {max_acked} lost: {rec}");
        // Only the record being written when the kill landed may be cut short.
        assert!(rec.dropped.len() <= 1, "{rec}");
        for d in &rec.dropped {
            assert!(matches!(d.problem, RecordProblem::Truncated { .. }), "{d}");
            truncated_tails += 1;
        }
        assert!(rec.snapshots_rejected.is_empty(), "{rec}");
        let applied: Vec<Meas> = (1..=rec.last_seq).filter(|&s| journaled(s)).map(meas).collect();
        assert!(same_bits(&rec.cells, &replay(&p, &applied)), "round {round}: belief differs");
        drop(j);
    }
    println!("{rounds} kills, {max_acked} seqs acknowledged, {truncated_tails} torn tail records dropped");
}
