//! The rover bench in quick mode: the report is well-formed and both searches agree on the
//! cost. No time is asserted.

use wtm_benches::rover::{InstructionSource, RoverBenchOptions, run_rover_bench};

#[test]
fn quick_rover_bench_is_well_formed() {
    let json = std::env::temp_dir().join(format!("wtm-bench-rover-test-{}.json", std::process::id()));
    let opts = RoverBenchOptions {
        quick: true,
        json: Some(json.clone()),
        instructions: InstructionSource::Auto,
        only_sweep_size: None,
    };
    let report = run_rover_bench(&opts).expect("bench runs");
    assert!(report.same_cost, "ours {} vs pathfinding {}", report.ours_cost, report.pathfinding_cost);
    assert!(report.ours_ms > 0.0 && report.pathfinding_ms > 0.0 && report.hull_ms > 0.0);
    assert!(report.ratio.is_finite() && report.hull_over_solve.is_finite());
    assert!(report.ours_best_ms > 0.0 && report.ours_best_ms <= report.ours_ms);
    assert!(report.pathfinding_best_ms > 0.0 && report.pathfinding_best_ms <= report.pathfinding_ms);
    assert!(report.ratio_best.is_finite());
    assert!(report.j_quantile <= report.j_surrogate);
    assert_eq!(report.sweep.len(), 3);
    for r in &report.sweep {
        assert_eq!(r.cells, r.side as u64 * r.side as u64);
        assert!(r.settled > 0 && r.settled <= r.cells && r.ns_per_cell > 0.0);
        assert!(r.ns_per_settled >= r.ns_per_cell, "a settled cell costs at least a grid cell's share");
        assert_eq!(r.instructions.is_some(), r.instructions_per_cell.is_some());
    }
    let text = report.to_string();
    for key in [
        "ours_ms",
        "pathfinding_ms",
        "ratio",
        "ratio_best",
        "same_cost",
        "hull/solve",
        "ns/cell",
        "ns/settled",
        "instr/cell",
    ] {
        assert!(text.contains(key), "display lacks {key}:\n{text}");
    }
    let parsed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    for key in ["ours_ms", "pathfinding_ms", "ratio", "ratio_best", "same_cost", "hull_over_solve", "sweep"] {
        assert!(parsed.get(key).is_some(), "json lacks {key}");
    }
    let _ = std::fs::remove_file(&json);
    eprintln!("{text}");
}

/// The full bench (800 x 800, the 200..1600 sweep), for measuring by hand:
/// `cargo test --release -p wheretomap --test bench_rover -- --ignored --nocapture`.
/// With `WTM_BENCH_ONLY_SIDE=N` it runs the callgrind child mode (one solve of side N
/// inside `callgrind_solve`), for `valgrind --tool=callgrind --toggle-collect=*callgrind_solve*`.
#[test]
#[ignore = "full bench; run in release with --ignored --nocapture"]
fn full_rover_bench() {
    let only_sweep_size = std::env::var("WTM_BENCH_ONLY_SIDE").ok().and_then(|s| s.parse().ok());
    let opts = RoverBenchOptions {
        quick: false,
        json: None,
        instructions: InstructionSource::Auto,
        only_sweep_size,
    };
    let report = run_rover_bench(&opts).expect("bench runs");
    println!("{report}");
}
