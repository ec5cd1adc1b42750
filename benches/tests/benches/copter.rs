//! The copter bench in quick mode (config/small.toml): the report is well-formed and the
//! solvers' values are consistent with exact's optimality. No time is asserted.

use wtm_benches::copter::{CopterBenchOptions, run_copter_bench};

#[test]
fn quick_copter_bench_is_well_formed() {
    let json = std::env::temp_dir().join(format!("wtm-bench-copter-test-{}.json", std::process::id()));
    let report =
        run_copter_bench(&CopterBenchOptions { quick: true, json: Some(json.clone()) }).expect("bench runs");
    assert!(report.rover_path_cells > 1 && report.candidates > 0);
    for solver in ["exact", "greedy", "sampling", "random"] {
        let ns: Vec<usize> = report.runs.iter().filter(|r| r.solver == solver).map(|r| r.n).collect();
        assert_eq!(ns, (1..=4).collect::<Vec<_>>(), "{solver} ran for n = {ns:?}");
    }
    for r in &report.runs {
        assert!(r.ms >= 0.0 && r.ms.is_finite(), "{r:?}");
        assert!(r.images <= r.n && r.value >= 0.0, "{r:?}");
        assert_eq!(r.node_limit.is_some(), r.solver == "exact", "{r:?}");
        let exact = report.runs.iter().find(|e| e.solver == "exact" && e.n == r.n).expect("exact at every n");
        match r.gap_to_exact_pct {
            // Exact is proven optimal: nothing beats it (up to rounding).
            Some(gap) => {
                assert!(exact.proven_optimal && gap >= -1e-6, "{r:?} vs {exact:?}");
                assert!(r.value <= exact.value * (1.0 + 1e-9) + 1e-12, "{r:?} beats proven exact {exact:?}");
            }
            None => assert!(r.solver == "exact" || !exact.proven_optimal, "{r:?}"),
        }
    }
    // On the small scenario exact proves n = 1..3 optimal.
    assert!(report.runs.iter().filter(|r| r.solver == "exact" && r.n <= 3).all(|r| r.proven_optimal));
    assert!(report.exact_n3_ms.is_some() && report.exact_n3_within_target.is_some());
    let text = report.to_string();
    for key in ["exact", "greedy", "sampling", "random", "gap %", "exact n = 3"] {
        assert!(text.contains(key), "display lacks {key}:\n{text}");
    }
    let parsed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    for key in ["runs", "exact_n3_ms", "candidates", "rover_path_cells"] {
        assert!(parsed.get(key).is_some(), "json lacks {key}");
    }
    let _ = std::fs::remove_file(&json);
    eprintln!("{text}");
}
