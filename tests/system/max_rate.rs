//! 10,000 measurements at the maximum rate (`inject --rate inf`: as fast as map-fusion
//! answers): every one is fused, none is resent, no process misses its heartbeat deadline
//! (map-fusion works through its queue a bounded share per cycle and heartbeats in between)
//! and nothing restarts. The rate reached and map-fusion's longest cycle are printed.

use std::time::Duration;

use wtm_system_tests::stream::*;

const COUNT: u64 = 10_000;

#[test]
fn ten_thousand_at_the_maximum_rate_without_a_false_hang() {
    let set = Set::start("maxrate", |_| {});
    let (out, took) =
        inject(set.domain(), &["--scenario", &scenario(), "--count", &COUNT.to_string(), "--rate", "inf"]);
    assert!(out.status.success(), "inject failed: {}", String::from_utf8_lossy(&out.stderr));
    let (accepted, already, rejected, resends) = inject_figures(&out);
    let (_, _, restarts) = settle(&set, COUNT, Duration::from_secs(120));
    let status = set.status().expect("status");
    let fusion = status.processes.iter().find(|p| p.name == "map-fusion").and_then(|p| p.heartbeat);
    let m = status.measurements.expect("map-fusion's figures");
    let silence = set.longest_silence();
    let events = set.stop();
    let missed = missed_deadlines(&events);
    eprintln!(
        "max rate: {COUNT} measurements in {:.1} s ({:.0} per second); accepted {accepted} ({already} already \
         fused), rejected {rejected}, resends {resends}; map-fusion retries asked {}, resends recognised {}, \
         worst cycle {:.1} ms; longest heartbeat silence (ms) {silence:?}; restarts {restarts}; missed \
         deadlines {}",
        took.as_secs_f64(),
        COUNT as f64 / took.as_secs_f64(),
        m.retried,
        m.duplicate,
        fusion.map_or(0.0, |h| h.worst_cycle_ns as f64 / 1e6),
        missed.len(),
    );
    assert_eq!((accepted, rejected, resends), (COUNT, 0, 0));
    assert_eq!((m.fused, m.retried, m.duplicate, m.refused), (COUNT, 0, 0, 0));
    assert!(missed.is_empty(), "killed as hung: {missed:?}");
    assert_eq!(restarts, 0, "nothing restarts under load alone");
}
