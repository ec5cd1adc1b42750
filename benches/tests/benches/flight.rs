//! The flight bench in quick mode (config/small.toml under callgrind): the report is
//! well-formed. Skipped, with a message, only when valgrind is not installed. No time or
//! instruction count is asserted against a target.

use std::path::PathBuf;
use std::process::{Command, Stdio};

use wtm_benches::flight::{FlightBenchOptions, STAGES, run_flight_bench};

fn valgrind_installed() -> bool {
    Command::new("valgrind")
        .arg("--help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn quick_flight_bench_is_well_formed() {
    if !valgrind_installed() {
        eprintln!("SKIPPED: valgrind is not installed; the flight bench needs valgrind's callgrind");
        return;
    }
    let json = std::env::temp_dir().join(format!("wtm-bench-flight-test-{}.json", std::process::id()));
    let opts = FlightBenchOptions {
        quick: true,
        json: Some(json.clone()),
        // The test binary is not wtm-bench: callgrind runs the real binary's child mode.
        exe: Some(PathBuf::from(env!("CARGO_BIN_EXE_wtm-bench"))),
    };
    let report = run_flight_bench(&opts).expect("bench runs");
    assert_eq!(report.stages.len(), STAGES.len());
    let by = |name: &str| report.stages.iter().find(|s| s.stage == name).map(|s| s.instructions).expect(name);
    for (stage, _) in STAGES {
        assert!(by(stage) > 0, "stage {stage} counted no instructions");
    }
    let total = by("total iteration");
    assert_eq!(total, report.iteration_instructions);
    // The stages nest: the hull search is part of the rover solves, and the planning stages
    // are part of the iteration; the iteration is part of the program.
    assert!(by("hull search") <= by("rover solves"));
    assert!(by("rover solves") + by("copter solve") + by("predictive update") <= total);
    assert!(total < report.program_instructions);
    for s in &report.stages {
        assert!(s.rad750_s > 0.0 && s.snapdragon_s > 0.0 && s.rad750_s > s.snapdragon_s, "{s:?}");
    }
    assert_eq!(report.within_target, total as f64 <= report.target_instructions);
    assert!(report.iteration.copter_plans >= 1 && report.iteration.images == 3);
    let text = report.to_string();
    for key in [
        "site build",
        "rover solves",
        "hull search",
        "copter solve",
        "predictive update",
        "total iteration",
        "RAD750",
        "Snapdragon",
        "IPC",
    ] {
        assert!(text.contains(key), "display lacks {key}:\n{text}");
    }
    let parsed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    for key in [
        "stages",
        "iteration_instructions",
        "program_instructions",
        "target_instructions",
        "within_target",
        "snapdragon_ipc",
    ] {
        assert!(parsed.get(key).is_some(), "json lacks {key}");
    }
    let _ = std::fs::remove_file(&json);
    eprintln!("{text}");
}
