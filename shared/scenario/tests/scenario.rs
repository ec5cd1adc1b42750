//! The scenario files load and validate; every validation path gives a clear error.

use std::path::{Path, PathBuf};

use wtm_scenario::{Scenario, ScenarioError};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

fn jezero_text() -> String {
    std::fs::read_to_string(config("jezero.toml")).expect("config/jezero.toml is readable")
}

#[test]
fn shipped_scenarios_load_and_validate() {
    for name in ["jezero.toml", "small.toml", "examples/byo_class_png.toml"] {
        let s = Scenario::load(&config(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        s.cost_model().expect("cost model");
        s.default_camera().expect("camera");
        s.flight_constraints(s.copter.max_images).expect("constraints");
    }
}

#[test]
fn jezero_is_the_papers_scenario() {
    let s = Scenario::load(&config("jezero.toml")).expect("loads");
    assert_eq!((s.site.width, s.site.height, s.site.resolution_m), (800, 800, 0.2));
    assert_eq!(s.rover.start_m, [20.0, 20.0]);
    assert_eq!(s.rover.goal_m, [140.0, 140.0]);
    assert_eq!(s.copter.start_m, [30.0, 70.0, 2.0]);
    assert_eq!(s.copter.goal_m, [120.0, 140.0, 2.0]);
    assert_eq!(s.model.quantile_p, 0.95);
    assert_eq!(s.copter.flight_budget_s, 90.0);
    let fc = s.flight_constraints(3).expect("3 images fit");
    assert!((fc.max_flight_length_m(3) - 225.0).abs() < 1e-9);
    assert_eq!(fc.rover_start, [20.0, 20.0]);
    let (hi, lo) = (s.camera("high-res").expect("hi"), s.camera("low-res").expect("lo"));
    // 10 m altitude: a 20 m footprint; low-res: 4x the noise at the same altitude.
    assert!((hi.footprint_side_m(10.0).expect("ok") - 20.0).abs() < 1e-9);
    let ratio = lo.noise_var(10.0).expect("ok") / hi.noise_var(10.0).expect("ok");
    assert!((ratio - 4.0).abs() < 1e-9);
    assert_eq!(s.candidate_count(), 32 * 32 * 4);
    let lattice = s.lattice();
    assert_eq!(lattice.spacing_m, 5.0);
    assert!(lattice.altitudes_m.iter().all(|z| (2.0..=10.0).contains(z)));
    let cm = s.cost_model().expect("model");
    assert!((cm.z_p() - 1.644_853_626_951_472).abs() < 1e-9);
    assert!(matches!(s.camera("mid-res"), Err(ScenarioError::UnknownCamera { .. })));
    assert!(s.flight_constraints(0).is_err() && s.flight_constraints(17).is_err());
    assert!(s.class("dunes").is_ok() && s.class("ice").is_err());
    assert_eq!(s.clone().with_seed(5).site.seed, 5);
}

#[test]
fn toml_round_trip() {
    let s = Scenario::load(&config("jezero.toml")).expect("loads");
    let text = s.to_toml_string().expect("serialises");
    let back = Scenario::from_toml_str(&text, "<round trip>").expect("reloads");
    assert_eq!(s, back);
    // A full 6x6 matrix parses to the same model as its diagonal.
    let full = jezero_text().replace(
        "weight = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
        "weight = [[1,0,0,0,0,0],[0,1,0,0,0,0],[0,0,1,0,0,0],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]",
    );
    let f = Scenario::from_toml_str(&full, "<full>").expect("full matrix");
    assert_eq!(f.model.weight.matrix(), s.model.weight.matrix());
    let again = Scenario::from_toml_str(&f.to_toml_string().expect("ser"), "<full rt>").expect("reloads");
    assert_eq!(f, again);
}

/// `text` with `from` replaced by `to` (`from` must occur).
fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "test case: `{from}` is not in the scenario");
    text.replacen(from, to, 1)
}

#[test]
fn every_validation_error_names_key_and_problem() {
    let base = jezero_text();
    let cases: &[(&str, &str, &str)] = &[
        // (replace, with, expected message fragment)
        ("width = 800 ", "width = = 800 ", "jezero:11:"),
        ("resolution_m = 0.2          # m, side", "# gone", "missing field `resolution_m`"),
        ("seed = 2020 ", "sede = 1\nseed = 2020 ", "unknown field `sede`"),
        ("width = 800 ", "width = \"800\" ", "invalid type"),
        ("source = \"synthetic\"", "source = \"satellite\"", "unknown variant `satellite`"),
        ("solver = \"exact\"", "solver = \"magic\"", "unknown variant `magic`"),
        ("speed_mps = 3.0", "speed_mps = nan", "copter.speed_mps = NaN is not a finite number"),
        ("flight_budget_s = 90.0", "flight_budget_s = -90.0", "copter.flight_budget_s = -90 must be > 0"),
        ("hover_s_per_image = 5.0", "hover_s_per_image = -1.0", "copter.hover_s_per_image = -1 must be >= 0"),
        (
            "altitude_max_m = 10.0",
            "altitude_max_m = 1.5",
            "copter.altitude_max_m = 1.5 is below copter.altitude_min_m = 2",
        ),
        ("[2.5, 5.0, 7.5, 10.0]", "[2.5, 5.0, 7.5, 12.0]", "planner.altitudes_m[3] = 12 is outside"),
        ("[2.5, 5.0, 7.5, 10.0]", "[2.5, 7.5, 5.0]", "planner.altitudes_m[2] = 5 must be greater"),
        ("[2.5, 5.0, 7.5, 10.0]", "[]", "planner.altitudes_m = [] must list"),
        ("camera = \"high-res\"", "camera = \"mid-res\"", "copter.camera = \"mid-res\": unknown camera"),
        ("role = \"dunes\"\n", "", "a [[terrain.classes]] entry with role = \"dunes\" is required"),
        (
            "prior_var = 0.49 ",
            "prior_var = -2.0 ",
            "terrain class 'sand_ripples': terrain.classes[3].prior_var = -2 must be > 0",
        ),
        ("prior_var = 0.49 ", "prior_var = 0.0 ", "terrain.classes[3].prior_var = 0 must be > 0"),
        (
            "prior_var = 0.49 ",
            "prior_var = 6.0 ",
            "terrain class 'sand_ripples': terrain.classes[3].prior_var = 6 puts 21.3 % of the class's truth below the floor",
        ),
        (
            "prior_mean = 2.0",
            "prior_mean = inf",
            "terrain.classes[3].prior_mean = inf is not a finite number",
        ),
        ("texture = 1.8 ", "texture = 0.0 ", "terrain.classes[3].texture = 0 must be > 0"),
        (
            "texture = 1.8 ",
            "texture = 3.1423454320572174e38 ",
            "terrain.classes[3].texture = 3.1423454320572174e38 must be <= 2.722258773108231e38 (the synthetic",
        ),
        ("id = 5", "id = 4", "terrain.classes[4].id: id 4 is used twice"),
        ("name = \"dunes\"", "name = \"sand_ripples\"", "name 'sand_ripples' is used twice"),
        ("colour = [244, 216, 164]", "colour = [226, 190, 138]", "colour [226, 190, 138] is used twice"),
        ("id = 5", "id = 300", "invalid value"),
        ("passable = false", "passable = true", "role = \"hazard\" needs passable = false"),
        ("name = \"low-res\"", "name = \"high-res\"", "cameras[1].name: name 'high-res' is used twice"),
        ("fov_deg = 90.0              # deg, full", "fov_deg = 180.0 #", "field of view 180 deg"),
        ("pixels = 1000 ", "pixels = 0 ", "pixels (0)"),
        ("quantile_p = 0.95", "quantile_p = 1.0", "model.quantile_p = 1 must be strictly between 0 and 1"),
        (
            "sigma_unit = [1.0e-4, 1.0e-4",
            "sigma_unit = [nan, 1.0e-4",
            "model.sigma_unit[0] = NaN is not a finite",
        ),
        (
            "sigma_unit = [1.0e-4, 1.0e-4",
            "sigma_unit = [-1.0e-4, 1.0e-4",
            "model.sigma_unit[0] = -0.0001 must be >= 0",
        ),
        ("sigma_unit = [1.0e-4, 1.0e-4, 1.0e-4,", "sigma_unit = [1.0e-4, 1.0e-4,", "expected 6 numbers"),
        (
            "sigma_unit = [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-6, 1.0e-6, 1.0e-6]",
            "sigma_unit = [0, 0, 0, 0, 0, 0]",
            "must not be all zero",
        ),
        (
            "weight = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
            "weight = [[1,2,0,0,0,0],[0,1,0,0,0,0],[0,0,1,0,0,0],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]",
            "model.weight = (matrix) must be symmetric",
        ),
        (
            "weight = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
            "weight = [[1,2,0,0,0,0],[2,1,0,0,0,0],[0,0,1,0,0,0],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]",
            "model.weight = (matrix) must be positive semi-definite",
        ),
        (
            "weight = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
            "weight = [1, 1, \"x\", 1, 1, 1]",
            "entry 0 is a integer",
        ),
        (
            "width = 800 ",
            "width = 40000 ",
            "= 1600000000 cells exceeds the rover planner's limit = 1073741824",
        ),
        ("width = 800 ", "width = 0 ", "site.width = 0 must be >= 1 cell"),
        (
            "max_cells = 16777216",
            "max_cells = 100000",
            "= 640000 cells exceeds capacities.max_cells = 100000",
        ),
        (
            "max_cells = 16777216",
            "max_cells = 9999999999",
            "capacities.max_cells = 9999999999 must be <= 1073741824 (the rover planner's limit)",
        ),
        ("max_path_cells = 65536", "max_path_cells = 100", "more than capacities.max_path_cells = 100"),
        ("resolution_m = 0.2 ", "resolution_m = 0.0 ", "site.resolution_m = 0 must be > 0"),
        (
            "source = \"synthetic\"",
            "source = \"synthetic\"\ntruth_correlation_m = -1.0",
            "site.truth_correlation_m = -1 must be >= 0",
        ),
        (
            "source = \"synthetic\"",
            "source = \"synthetic\"\ntruth_correlation_m = 1e9",
            "site.truth_correlation_m = 1000000000 needs a synthetic-truth kernel",
        ),
        ("\ncorrelation_m = 2.0 ", "\ncorrelation_m = -0.5 ", "model.correlation_m = -0.5 must be >= 0"),
        ("\ncorrelation_m = 2.0 ", "\ncorrelation_m = nan ", "model.correlation_m"),
        (
            "\ncorrelation_m = 2.0 ",
            "\ncorrelation_m = 1000.0 ",
            "model.correlation_m = 1000 reaches 25000 cells",
        ),
        ("\ncorrelation_m = 2.0 ", "\n", "missing field `correlation_m`"),
        (
            "[20.0, 20.0], [140.0, 140.0], [30.0",
            "[200.0, 20.0], [140.0, 140.0], [30.0",
            "site.keep_clear_m[0] = [200, 20] is outside",
        ),
        (
            "start_m = [20.0, 20.0]",
            "start_m = [200.0, 20.0]",
            "rover.start_m = [200, 20] is outside the 160 m x 160 m map",
        ),
        ("start_m = [20.0, 20.0]", "start_m = [140.05, 140.1]", "are in the same cell"),
        (
            "goal_m = [120.0, 140.0, 2.0]",
            "goal_m = [120.0, 140.0, 12.0]",
            "copter.goal_m[2] = 12 must be within [0, copter.altitude_max_m = 10] m",
        ),
        (
            "safety_distance_m = 10.0",
            "safety_distance_m = 25.0",
            "copter.goal_m is 20.00 m from rover.goal_m, not more than copter.safety_distance_m = 25 m",
        ),
        (
            "start_m = [30.0, 70.0, 2.0]",
            "start_m = [25.0, 25.0, 2.0]",
            "copter.start_m is 7.07 m from rover.start_m",
        ),
        (
            "max_images = 1 ",
            "max_images = 17 ",
            "copter.max_images = 17 must be within [1, capacities.max_images = 16]",
        ),
        ("max_images = 1 ", "max_images = 0 ", "copter.max_images = 0 must be within"),
        (
            "hover_s_per_image = 5.0",
            "hover_s_per_image = 45.0",
            "2 images x copter.hover_s_per_image = 45 s need 90 s",
        ),
        (
            "speed_mps = 3.0",
            "speed_mps = 0.5",
            "the direct flight from copter.start_m to copter.goal_m is 114.0 m, beyond",
        ),
        (
            "source = \"synthetic\"",
            "source = \"class_png\"",
            "site.class_png is required: site.source = \"class_png\" reads it",
        ),
        ("source = \"synthetic\"", "source = \"npy\"", "site.mean_npy is required"),
        (
            "seed = 2020 ",
            "mean_npy = \"m.npy\"\nseed = 2020 ",
            "site.mean_npy is set, but site.source = \"synthetic\" does not read it",
        ),
        (
            "lattice_spacing_m = 5.0",
            "lattice_spacing_m = 0.1",
            "more than capacities.max_candidates = 200000",
        ),
        (
            "lattice_spacing_m = 5.0",
            "lattice_spacing_m = 500.0",
            "planner.lattice_spacing_m = 500 is larger than",
        ),
        (
            "sampling_iterations = 20000",
            "sampling_iterations = 0",
            "planner.sampling_iterations = 0 must be >= 1",
        ),
        ("iteration_cap = 10", "iteration_cap = 0", "planner.iteration_cap = 0 must be >= 1"),
    ];
    // Two cases edit a second line: 2 images with 45 s hover each; a 40000 x 40000 grid (within a 32-bit index, above the planner's 2^30 cells).
    for (from, to, want) in cases {
        let mut text = edit(&base, from, to);
        if from.starts_with("hover_s_per_image = 5.0") && to.contains("45") {
            text = edit(&text, "max_images = 1 ", "max_images = 2 ");
        }
        if *to == "width = 40000 " {
            text = edit(&text, "height = 800 ", "height = 40000 ");
        }
        let err = Scenario::from_toml_str(&text, "jezero").expect_err(&format!("`{to}` must be refused"));
        let msg = err.to_string();
        assert!(msg.contains(want), "replacing `{from}` by `{to}`:\n  got  {msg}\n  want ...{want}...");
        if let ScenarioError::Parse { line, column, .. } = err {
            assert!(line > 0 && column > 0, "parse error without a position: {msg}");
        }
    }
}

#[test]
fn parse_errors_point_at_the_line() {
    let text = edit(&jezero_text(), "speed_mps = 3.0", "speed_mps = \"fast\"");
    let line = text.lines().position(|l| l.contains("speed_mps")).expect("present") + 1;
    match Scenario::from_toml_str(&text, "x.toml") {
        Err(ScenarioError::Parse { line: got, origin, .. }) => {
            assert_eq!(got, line);
            assert_eq!(origin, "x.toml");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    assert!(matches!(Scenario::from_toml_str("", "empty"), Err(ScenarioError::Parse { .. })));
    assert!(matches!(Scenario::load(Path::new("/nonexistent/x.toml")), Err(ScenarioError::Io { .. })));
}

#[test]
fn fields_can_be_overridden_and_revalidated() {
    let mut s = Scenario::load(&config("jezero.toml")).expect("loads");
    s.rover.start_m = [50.0, 20.0];
    s.validate().expect("a Table II start is valid");
    s.copter.altitude_min_m = 20.0;
    assert!(s.validate().is_err());
}
