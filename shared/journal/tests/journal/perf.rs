//! Timings for the README (printed; run with `--nocapture`): append latency including
//! fdatasync, and snapshot / recovery time for an 800 x 800 belief.

use std::time::Instant;

use crate::common::{TempDir, measurement, prior};
use wtm_journal::{Journal, JournalOptions};

#[test]
fn append_latency_and_800x800_snapshot_time() {
    let cells = 800 * 800;
    let tmp = TempDir::new("perf");
    let p = prior(cells);
    let opts = JournalOptions { snapshot_every: 1_000_000, max_readings: 16384 };
    let (mut j, rec) = Journal::open(tmp.journal(), &p, opts).expect("open");
    let mut live = rec.cells;
    for (readings, n) in [(1000usize, 100u64), (16384, 20)] {
        let ms: Vec<_> =
            (0..n).map(|k| measurement(readings as u64, j.last_seq() + 1 + k, cells, readings)).collect();
        let mut lat = Vec::new();
        for m in &ms {
            let t = Instant::now();
            j.append(&m.as_journal()).expect("append");
            lat.push(t.elapsed().as_secs_f64() * 1e3);
            wtm_belief::fuse_readings(&mut live, &m.readings).expect("fuse");
        }
        lat.sort_by(f64::total_cmp);
        println!(
            "append (<= {readings} readings, <= {} bytes, incl. fdatasync): median {:.3} ms, p90 {:.3} ms, max {:.3} ms over {n}",
            wtm_journal::format::record_len(readings),
            lat[lat.len() / 2],
            lat[lat.len() * 9 / 10],
            lat[lat.len() - 1]
        );
    }
    let mut times = Vec::new();
    for _ in 0..3 {
        let m = measurement(7, j.last_seq() + 1, cells, 100);
        j.append_and_fuse(&m.as_journal(), &mut live).expect("append");
        let t = Instant::now();
        let info = j.snapshot(&live).expect("snapshot");
        times.push((t.elapsed().as_secs_f64() * 1e3, info.elapsed.as_secs_f64() * 1e3, info.bytes));
    }
    for (total, core, bytes) in &times {
        println!(
            "snapshot 800x800 ({bytes} bytes): {core:.1} ms write+fsync+rename+new segment, {total:.1} ms with clean-up"
        );
    }
    drop(j);
    let t = Instant::now();
    let (_j, rec) = Journal::open(tmp.journal(), &p, opts).expect("reopen");
    println!("recovery: {:.1} ms ({rec})", t.elapsed().as_secs_f64() * 1e3);
    assert!(rec.is_clean());
    assert_eq!(wtm_belief::fingerprint(&rec.cells), wtm_belief::fingerprint(&live));
}
