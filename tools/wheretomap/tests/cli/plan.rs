//! `wheretomap plan` as a user runs it: the JSON's keys, determinism, the picture, the
//! export, and clear errors for bad requests.

use std::path::{Path, PathBuf};

use super::wheretomap;

fn small() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml").display().to_string()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wtm-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn plan_json(dir: &Path, tag: &str, extra: &[&str]) -> serde_json::Value {
    let json = dir.join(format!("{tag}.json"));
    let scenario = small();
    let mut args = vec!["plan", "--scenario", scenario.as_str(), "--json", json.to_str().expect("utf-8")];
    args.extend_from_slice(extra);
    let out = wheretomap(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("valid JSON")
}

#[test]
fn json_has_the_documented_keys_and_is_deterministic() {
    let dir = temp_dir("keys");
    let mut a = plan_json(&dir, "a", &["--images", "2"]);
    let mut b = plan_json(&dir, "b", &["--images", "2"]);
    for key in ["width", "height", "resolution_m"] {
        assert!(a["grid"][key].is_number(), "grid.{key}");
    }
    for key in ["quantile_p", "z_p", "sigma_unit", "weight", "p0", "rover_start", "correlation_m"] {
        assert!(!a["model"][key].is_null(), "model.{key}");
    }
    assert_eq!(a["model"]["correlation_m"].as_f64(), Some(2.0));
    assert_eq!(a["truth"]["correlation_m"].as_f64(), Some(2.0));
    assert!(a["truth"]["clamped_fraction"].as_f64().is_some_and(|f| (0.0..0.01).contains(&f)));
    assert_eq!(a["model"]["sigma_unit"].as_array().map(Vec::len), Some(6));
    for part in ["initial", "final"] {
        assert!(a[part]["rover_path"].as_array().is_some_and(|p| p.len() > 10), "{part}.rover_path");
        let cost = &a[part]["cost"];
        for key in ["mean", "var", "var_plan", "j", "j_plan", "paper_j"] {
            assert!(cost[key].is_number(), "{part}.cost.{key}");
        }
        let f = |k: &str| cost[k].as_f64().unwrap_or(f64::NAN);
        // J is the exact quantile, J_plan the planning one, J_paper the per-cell sum above both.
        let z = a["model"]["z_p"].as_f64().unwrap_or(f64::NAN);
        assert!((f("j") - (f("mean") + z * f("var").sqrt())).abs() < 1e-9 * f("j"), "{part}: J");
        assert!(
            (f("j_plan") - (f("mean") + z * f("var_plan").sqrt())).abs() < 1e-9 * f("j"),
            "{part}: J_plan"
        );
        assert!(f("paper_j") > f("j"), "{part}: J_paper {} <= J {}", f("paper_j"), f("j"));
        assert!((0.8..1.2).contains(&(f("var") / f("var_plan"))), "{part}: V / V_plan");
    }
    assert!(a["paper_reduction_rate_pct"].as_f64().is_some_and(|r| r > 0.0));
    let copter = &a["final"]["copter"];
    let obs = copter["observations"].as_array().expect("observations");
    assert!(!obs.is_empty() && obs.len() <= 2);
    for key in ["x", "y", "z", "footprint_side_m", "noise_var"] {
        assert!(obs[0][key].is_number(), "observation.{key}");
    }
    let flight = copter["flight_path"].as_array().expect("flight path");
    assert_eq!(flight.len(), obs.len() + 2, "take-off, images, landing");
    assert!(copter["flight_length_m"].as_f64().is_some_and(|l| l > 0.0));
    assert!(a["iterations"].as_u64().is_some_and(|n| n >= 1));
    assert!(a["reduction_rate_pct"].as_f64().is_some_and(|r| r > 0.0));
    assert!(a["timing_ms"]["total"].as_f64().is_some());
    // Paths run start first, goal last, in metres (cell centres).
    let start = &a["initial"]["rover_path"][0];
    assert!((start[0].as_f64().unwrap_or(0.0) - 4.1).abs() < 1e-9, "start cell centre, got {start}");
    // Everything but the timings is identical between two runs.
    a.as_object_mut().map(|o| o.remove("timing_ms"));
    b.as_object_mut().map(|o| o.remove("timing_ms"));
    assert_eq!(a, b);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn picture_and_export_are_written() {
    let dir = temp_dir("export");
    let png = dir.join("plan.png");
    let export = dir.join("rasters");
    plan_json(
        &dir,
        "p",
        &["--png", png.to_str().expect("utf-8"), "--export", export.to_str().expect("utf-8")],
    );
    let bytes = std::fs::read(&png).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    for (name, descr) in [
        ("prior_mean.npy", "'<f4'"),
        ("prior_var.npy", "'<f4'"),
        ("prior_corr_sd.npy", "'<f4'"),
        ("predicted_var.npy", "'<f4'"),
        ("predicted_corr_sd.npy", "'<f4'"),
        ("texture.npy", "'<f4'"),
        ("passable.npy", "'|u1'"),
    ] {
        let b = std::fs::read(export.join(name)).expect("exported");
        let header = String::from_utf8_lossy(&b[..128.min(b.len())]).to_string();
        assert!(header.contains(descr), "{name}: {header}");
        assert!(header.contains("(200, 200"), "{name}: {header}");
    }
    // The predicted variance is never above the prior's, and somewhere below it.
    let read = |n: &str| {
        let b = std::fs::read(export.join(n)).expect("exported");
        let start = b.len() - 200 * 200 * 4;
        b[start..].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect::<Vec<_>>()
    };
    let (prior, predicted) = (read("prior_var.npy"), read("predicted_var.npy"));
    assert!(prior.iter().zip(&predicted).all(|(p, q)| q <= p));
    assert!(prior.iter().zip(&predicted).any(|(p, q)| q < p));
    // The prior's correlated share is its whole sd; the images shrink it where they shrink
    // the variance, by the same factor (1 - K) = var' / var.
    let (prior_s, predicted_s) = (read("prior_corr_sd.npy"), read("predicted_corr_sd.npy"));
    for i in 0..prior.len() {
        assert_eq!(prior_s[i], (prior[i] as f64).sqrt() as f32, "cell {i}");
        let want = (prior_s[i] as f64 * predicted[i] as f64 / prior[i] as f64) as f32;
        assert!(
            (predicted_s[i] - want).abs() <= 1e-6 * want.max(1e-6),
            "cell {i}: {} vs {want}",
            predicted_s[i]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A plan replayed through the `npy` source from its own export (prior mean, variance and
/// correlated share, texture, and the rover mask) gives the same rover paths, images and
/// costs.
#[test]
fn export_replays_through_the_npy_source() {
    let dir = temp_dir("replay");
    let export = dir.join("rasters");
    let original =
        plan_json(&dir, "original", &["--images", "2", "--export", export.to_str().expect("utf-8")]);
    let text = std::fs::read_to_string(small()).expect("small.toml");
    let keep_clear = text.lines().find(|l| l.starts_with("keep_clear_m")).expect("keep_clear_m line");
    let text = text.replacen(keep_clear, "", 1).replacen(
        "source = \"synthetic\"",
        "source = \"npy\"\nmean_npy = \"rasters/prior_mean.npy\"\nvar_npy = \"rasters/prior_var.npy\"\n\
         corr_sd_npy = \"rasters/prior_corr_sd.npy\"\npassable_npy = \"rasters/passable.npy\"\n\
         texture_npy = \"rasters/texture.npy\"",
        1,
    );
    let scenario = dir.join("replay.toml");
    std::fs::write(&scenario, text).expect("scenario written");
    let json = dir.join("replayed.json");
    let out = wheretomap(&[
        "plan",
        "--scenario",
        scenario.to_str().expect("utf-8"),
        "--images",
        "2",
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let replayed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid JSON");
    for part in ["initial", "final"] {
        assert_eq!(replayed[part]["rover_path"], original[part]["rover_path"], "{part} path");
        assert_eq!(replayed[part]["cost"], original[part]["cost"], "{part} cost");
    }
    assert_eq!(replayed["final"]["copter"]["observations"], original["final"]["copter"]["observations"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `wheretomap calibrate` as a user runs it: the JSON's keys, a coverage near p on a few
/// draws, and clear errors.
#[test]
fn calibrate_reports_coverage() {
    let dir = temp_dir("calibrate");
    let json = dir.join("cal.json");
    let scenario = small();
    let out = wheretomap(&[
        "calibrate",
        "--scenario",
        scenario.as_str(),
        "--runs",
        "60",
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("coverage") && text.contains("initial") && text.contains("final"), "{text}");
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("JSON");
    assert_eq!(c["runs"].as_u64(), Some(60));
    assert_eq!(c["p"].as_f64(), Some(0.95));
    assert_eq!(c["correlation_m"].as_f64(), Some(2.0));
    for part in ["initial", "final"] {
        for key in ["coverage", "coverage_independent", "coverage_paper"] {
            assert!(c[part][key].as_f64().is_some_and(|v| (0.0..=1.0).contains(&v)), "{part}.{key}");
        }
        assert!(c[part]["coverage"].as_f64().is_some_and(|v| v > 0.85), "{part}: {}", c[part]["coverage"]);
    }
    assert!(c["clamped_fraction"].as_f64().is_some());
    let out = wheretomap(&["calibrate", "--scenario", scenario.as_str(), "--runs", "0"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--runs"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_requests_get_clear_errors() {
    let scenario = small();
    for (args, needle) in [
        (vec!["--rover-start", "50,50"], "outside"),
        (vec!["--rover-goal", "30,36"], "safety_distance_m"),
        (vec!["--camera", "fisheye"], "fisheye"),
        (vec!["--images", "0"], "images"),
        (vec!["--copter-start", "6,22,99"], "altitude"),
        (vec!["--rover-start", "nan,3"], "finite"),
    ] {
        let mut full = vec!["plan", "--scenario", scenario.as_str()];
        full.extend_from_slice(&args);
        let out = wheretomap(&full);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} must fail");
        assert!(err.contains(needle), "{args:?}: `{err}` should mention `{needle}`");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
    let out = wheretomap(&["plan", "--scenario", "/nonexistent/scenario.toml"]);
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("/nonexistent/scenario.toml")
    );
}

/// `wheretomap clean` as a user runs it: a named domain with nothing in it reports an empty
/// sweep as JSON; a dry run of the automatic sweep prints one line per domain found (or
/// that there is none; that it removes nothing is checked in
/// `shared/supervisor/tests/supervisor/stale.rs`); a bad domain name is refused by name.
#[test]
fn clean_reports_and_refuses_bad_names() {
    let domain = wtm_ipc::unique_domain_name();
    let out = wheretomap(&["clean", "--domain", &domain, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(report[0]["domain"], domain.as_str());
    assert_eq!(report[0]["outcome"], "removed");
    assert_eq!((report[0]["files_before"].as_u64(), report[0]["files_after"].as_u64()), (Some(0), Some(0)));

    let out = wheretomap(&["clean", "--dry-run"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.lines().all(|l| l.starts_with("wtm_") || l.starts_with("no process-set domain")), "{text}");

    let out = wheretomap(&["clean", "--domain", "bad/name"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad/name"), "{err}");
}
