//! `wheretomap bench ipc` in quick mode: it runs (the process set on config/small.toml, the
//! peer process, the socket) and its report is well-formed. No time is asserted.

mod common;

use common::*;
use wheretomap::bench::ipc::{IpcBenchOptions, LatencyStats, run_ipc_bench};

fn well_formed(name: &str, s: &LatencyStats, samples: usize) {
    assert_eq!(s.samples, samples, "{name}: samples");
    assert!(s.min_us > 0.0, "{name}: a latency of zero");
    assert!(s.min_us <= s.p50_us && s.p50_us <= s.p99_us && s.p99_us <= s.max_us, "{name}: {s:?}");
    assert!(s.mean_us >= s.min_us && s.mean_us <= s.max_us && s.max_us.is_finite(), "{name}: {s:?}");
}

#[test]
fn quick_ipc_bench_is_well_formed() {
    ensure_process_binaries();
    let json = std::env::temp_dir().join(format!("wtm-bench-ipc-test-{}.json", std::process::id()));
    let opts = IpcBenchOptions {
        quick: true,
        json: Some(json.clone()),
        scenario: Some(root().join("config/small.toml")),
        bin_dir: wheretomap().parent().map(std::path::Path::to_path_buf),
        peer_exe: Some(wheretomap()),
        log: false,
    };
    let report = run_ipc_bench(&opts).expect("bench runs");
    let e = &report.end_to_end;
    assert_eq!(e.grid, [200, 200]);
    let cell = core::mem::size_of::<wtm_ipc::IpcCell>();
    assert_eq!(cell, 12);
    assert_eq!(e.belief_bytes, 56 + 200 * 200 * cell);
    assert!(e.cells_per_measurement > 0);
    let n = wheretomap::bench::ipc::E2E_SAMPLES.0;
    well_formed("measurement_to_belief", &e.measurement_to_belief, n);
    well_formed("measurement_to_rover_path", &e.measurement_to_rover_path, n);
    assert!(
        e.measurement_to_rover_path.min_us >= e.measurement_to_belief.min_us,
        "the path follows the belief"
    );

    let t = &report.transport;
    assert_eq!((t.full_bytes, t.small_bytes), (56 + 800 * 800 * cell, 56 + 336 * cell));
    let n = wheretomap::bench::ipc::TRANSPORT_SAMPLES.0;
    for (name, s) in [
        ("iceoryx2_small", &t.iceoryx2_small),
        ("iceoryx2_full", &t.iceoryx2_full),
        ("full_write", &t.full_write),
        ("socket_small", &t.socket_small),
        ("socket_full", &t.socket_full),
    ] {
        well_formed(name, s, n);
    }
    for r in [
        t.iceoryx2_full_over_small_p50,
        t.iceoryx2_full_over_small_p99,
        t.socket_over_iceoryx2_full_p50,
        t.socket_over_iceoryx2_full_p99,
    ] {
        assert!(r.is_finite() && r > 0.0, "ratio {r}");
    }
    assert_eq!(t.size_independent, t.iceoryx2_full_over_small_p50 <= 1.5);
    assert_eq!(t.beats_socket_20x, t.socket_over_iceoryx2_full_p50 >= 20.0);

    let text = report.to_string();
    for key in [
        "measurement -> fused belief",
        "rover path",
        "iceoryx2 4 KiB",
        "iceoryx2 full belief",
        "unix socket",
        "p50",
        "p99",
        "max",
        "full / 4 KiB",
        "socket / iceoryx2",
    ] {
        assert!(text.contains(key), "display lacks {key:?}:\n{text}");
    }
    let parsed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("valid json");
    for key in ["end_to_end", "transport", "quick", "cpus"] {
        assert!(parsed.get(key).is_some(), "json lacks {key}");
    }
    for key in [
        "iceoryx2_full",
        "iceoryx2_small",
        "socket_full",
        "iceoryx2_full_over_small_p50",
        "socket_over_iceoryx2_full_p50",
    ] {
        assert!(parsed["transport"].get(key).is_some(), "json lacks transport.{key}");
    }
    assert!(parsed["end_to_end"]["measurement_to_belief"]["p99_us"].is_number());
    let _ = std::fs::remove_file(&json);
    eprintln!("{text}");
}
