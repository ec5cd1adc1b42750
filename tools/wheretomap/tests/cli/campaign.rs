//! `wheretomap campaign` as a user runs it, on the small scenario: the JSON's keys and
//! determinism, one-shot's first sol against `wheretomap plan`, the export (from which
//! `omega_true` is recomputed), the picture, a small Monte Carlo, and clear errors.

use std::path::{Path, PathBuf};

use super::wheretomap;

use wtm_belief::Grid;
use wtm_geometry::{Mat6, Pose, transport_covariance};

fn small() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wtm-cli-campaign-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn run_json(args: &[&str], json: &Path) -> serde_json::Value {
    let mut all: Vec<&str> = args.to_vec();
    all.extend_from_slice(&["--json", json.to_str().expect("utf-8")]);
    let out = wheretomap(&all);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(json).expect("json written")).expect("valid JSON")
}

#[test]
fn json_has_the_documented_keys_and_is_deterministic() {
    let dir = temp_dir("keys");
    let scenario = small();
    let s = scenario.to_str().expect("utf-8");
    let args = ["campaign", "--scenario", s, "--policy", "when-to-map", "--truth-seed", "3"];
    let a = run_json(&args, &dir.join("a.json"));
    let b = std::fs::read(dir.join("a.json")).expect("a");
    run_json(&args, &dir.join("b.json"));
    assert_eq!(b, std::fs::read(dir.join("b.json")).expect("b"), "same seeds, same bytes");
    for key in ["width", "height", "resolution_m"] {
        assert!(a["grid"][key].is_number(), "grid.{key}");
    }
    for key in ["quantile_p", "z_p", "sigma_unit", "weight", "p0", "rover_start", "correlation_m"] {
        assert!(!a["model"][key].is_null(), "model.{key}");
    }
    assert_eq!(a["policy"], "when-to-map");
    assert_eq!(a["truth_seed"], 3);
    let sols = a["sols"].as_array().expect("sols");
    assert!(sols.len() >= 3, "a traverse of several sols");
    for (k, sol) in sols.iter().enumerate() {
        assert_eq!(sol["sol"], k as u64 + 1);
        for key in ["driven_m", "battery_wh", "j_planned", "omega_true_so_far"] {
            assert!(sol[key].is_number(), "sols[{k}].{key}");
        }
        assert_eq!(sol["rover_cell"].as_array().map(Vec::len), Some(2));
        assert!(sol["flew"].is_boolean() && sol["observations"].is_array());
        assert_eq!(sol["flew"].as_bool(), Some(!sol["observations"].as_array().expect("array").is_empty()));
    }
    let flights = sols.iter().filter(|s| s["flew"] == true).count();
    assert!(flights >= 1);
    assert_eq!(a["flights"], flights as u64);
    let energy: f64 = sols.iter().filter_map(|s| s["sortie"]["energy_wh"].as_f64()).sum();
    assert!((a["energy_wh"].as_f64().expect("energy") - energy).abs() < 1e-9);
    assert_eq!(a["omega_true"], sols[sols.len() - 1]["omega_true_so_far"]);
    assert!(a["j_initial"].as_f64().is_some_and(|j| j > 0.0));
    assert_eq!(a["reached_goal"], true);
    let sha = a["belief_sha256"].as_str().expect("belief_sha256");
    assert!(sha.len() == 64 && sha.chars().all(|c| c.is_ascii_hexdigit()), "{sha}");
}

/// One-shot's first sol is what `wheretomap plan` plans with the sortie's budget and
/// image count: the same images, flight and first rover path.
#[test]
fn one_shot_first_sol_equals_plan() {
    let dir = temp_dir("oneshot");
    let scenario = small();
    let s = scenario.to_str().expect("utf-8");
    let c = run_json(
        &[
            "campaign",
            "--scenario",
            s,
            "--policy",
            "one-shot",
            "--export",
            dir.join("export").to_str().expect("utf-8"),
        ],
        &dir.join("campaign.json"),
    );
    let sol1 = &c["sols"][0];
    assert_eq!(sol1["flew"], true);
    let budget = sol1["sortie"]["budget_s"].as_f64().expect("budget");
    let images = sol1["observations"].as_array().expect("images").len();
    // The same scenario with that flight budget, planned by `wheretomap plan`.
    let text = std::fs::read_to_string(&scenario).expect("small.toml");
    let at = text.find("flight_budget_s = ").expect("key");
    let end = at + text[at..].find('\n').expect("line");
    let patched = format!("{}flight_budget_s = {budget:?}{}", &text[..at], &text[end..]);
    let patched_path = dir.join("small-budget.toml");
    std::fs::write(&patched_path, patched).expect("write");
    let n = c["sols"][0]["observations"].as_array().map(Vec::len).expect("n");
    let campaign_n = {
        let s: wtm_scenario::Scenario = wtm_scenario::Scenario::load(&scenario).expect("loads");
        s.campaign.expect("[campaign]").images_per_sortie
    };
    assert!(n <= campaign_n);
    let p = run_json(
        &["plan", "--scenario", patched_path.to_str().expect("utf-8"), "--images", &campaign_n.to_string()],
        &dir.join("plan.json"),
    );
    let plan_obs = p["final"]["copter"]["observations"].as_array().expect("observations");
    assert_eq!(plan_obs.len(), images);
    assert_eq!(&sol1["observations"], &p["final"]["copter"]["observations"]);
    assert_eq!(sol1["sortie"]["flight_path"], p["final"]["copter"]["flight_path"]);
    assert_eq!(c["j_initial"], p["initial"]["cost"]["j"]);
    assert_eq!(c["driven_path"][0], p["initial"]["rover_path"][0]);
    // Later sols do not fly.
    assert!(c["sols"].as_array().expect("sols")[1..].iter().all(|s| s["flew"] == false));
}

/// `--export` writes the truth, the prior mean and the rover mask, and the driven path:
/// `omega_true` follows from them and the model alone.
#[test]
fn export_lets_anyone_recompute_omega_true() {
    let dir = temp_dir("export");
    let scenario = small();
    let s = scenario.to_str().expect("utf-8");
    let export = dir.join("out");
    let png = dir.join("campaign.png");
    let c = run_json(
        &[
            "campaign",
            "--scenario",
            s,
            "--policy",
            "greedy",
            "--truth-seed",
            "2",
            "--export",
            export.to_str().expect("utf-8"),
            "--png",
            png.to_str().expect("utf-8"),
        ],
        &dir.join("c.json"),
    );
    let g = &c["grid"];
    let grid = Grid::new(
        g["width"].as_u64().expect("w") as u32,
        g["height"].as_u64().expect("h") as u32,
        g["resolution_m"].as_f64().expect("res"),
    )
    .expect("grid");
    let truth = wtm_scenario::read_npy_f32(&export.join("truth.npy"), &grid).expect("truth.npy");
    wtm_scenario::read_npy_f32(&export.join("prior_mean.npy"), &grid).expect("prior_mean.npy");
    let mask = wtm_scenario::read_npy_u8(&export.join("passable.npy"), &grid).expect("passable.npy");
    let matrix = |v: &serde_json::Value| Mat6::from_fn(|r, k| v[r][k].as_f64().expect("entry"));
    let (sigma, w, p0) =
        (matrix(&c["model"]["sigma_unit"]), matrix(&c["model"]["weight"]), matrix(&c["model"]["p0"]));
    let path: Vec<(f64, f64)> = c["driven_path"]
        .as_array()
        .expect("driven_path")
        .iter()
        .map(|p| (p[0].as_f64().expect("x"), p[1].as_f64().expect("y")))
        .collect();
    let (sx, sy) = path[0];
    let mut p = p0;
    for pair in path.windows(2) {
        let ((ax, ay), (bx, by)) = (pair[0], pair[1]);
        let cell = grid.index_at(bx, by).expect("in the map") as usize;
        assert_eq!(mask[cell], 1, "the rover drove only passable cells");
        let d = (bx - ax).hypot(by - ay);
        let pose = Pose::planar(bx - sx, by - sy, (by - ay).atan2(bx - ax));
        p += transport_covariance(&pose, &sigma) * (d * truth[cell] as f64);
    }
    let omega = (w * p).trace();
    let reported = c["omega_true"].as_f64().expect("omega_true");
    assert!((omega - reported).abs() <= 1e-9 * reported, "recomputed {omega} vs reported {reported}");
    let bytes = std::fs::read(&png).expect("png");
    assert_eq!(&bytes[1..4], b"PNG");
}

#[test]
fn monte_carlo_compares_the_policies_on_paired_draws() {
    let dir = temp_dir("mc");
    let scenario = small();
    let s = scenario.to_str().expect("utf-8");
    let mc = run_json(&["campaign", "--scenario", s, "--policy", "all", "--runs", "4"], &dir.join("mc.json"));
    assert_eq!(mc["runs"], 4);
    let policies = mc["policies"].as_array().expect("policies");
    let names: Vec<&str> = policies.iter().map(|p| p["policy"].as_str().expect("name")).collect();
    assert_eq!(names, ["never", "one-shot", "greedy", "when-to-map"]);
    let wtm: Vec<f64> = policies[3]["omega_true"]
        .as_array()
        .expect("runs")
        .iter()
        .map(|v| v.as_f64().expect("f64"))
        .collect();
    for p in policies {
        let omega: Vec<f64> =
            p["omega_true"].as_array().expect("runs").iter().map(|v| v.as_f64().expect("f64")).collect();
        assert_eq!(omega.len(), 4);
        let mean = omega.iter().sum::<f64>() / 4.0;
        assert!((p["mean"].as_f64().expect("mean") - mean).abs() < 1e-12);
        let d: Vec<f64> = omega.iter().zip(&wtm).map(|(a, b)| a - b).collect();
        let dm = d.iter().sum::<f64>() / 4.0;
        let diff = &p["diff_to_when_to_map"];
        assert!((diff["mean"].as_f64().expect("diff") - dm).abs() < 1e-12);
        let ci = diff["ci95"].as_array().expect("ci");
        if d.iter().any(|&x| x != dm) {
            assert!(ci[0].as_f64().expect("lo") < dm && dm < ci[1].as_f64().expect("hi"));
        }
        for key in ["p95", "flights_mean", "within_j_initial"] {
            assert!(p[key].is_number(), "{key}");
        }
    }
    assert_eq!(policies[0]["flights_mean"], 0.0);
    assert_eq!(policies[1]["flights_mean"], 1.0);
}

#[test]
fn bad_requests_are_refused_clearly() {
    let scenario = small();
    let s = scenario.to_str().expect("utf-8");
    let out = wheretomap(&["campaign", "--scenario", s, "--runs", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--runs must be at least 1"));
    let out = wheretomap(&["campaign", "--scenario", s, "--sols", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least one sol"));
    let out = wheretomap(&["campaign", "--scenario", s, "--images", "99"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("images"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let byo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/examples/byo_class_png.toml");
    let out = wheretomap(&["campaign", "--scenario", byo.to_str().expect("utf-8")]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no [campaign] table"));
    let out = wheretomap(&["campaign", "--scenario", s, "--policy", "sometimes"]);
    assert!(!out.status.success());
}
