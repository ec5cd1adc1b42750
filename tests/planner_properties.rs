//! The planner's properties on whole scenarios: more images help, the high-res camera beats
//! the low-res one, the exact copter solver is never beaten by the heuristic ones on the same
//! rover path, the proposed planner beats the random baseline by a wide margin (each
//! ordering in the calibrated `J` and in the paper's `J_paper`), and the quantile path's
//! `J_plan` is never above the surrogate's.
//!
//! These run on `config/small.toml` (40 m x 40 m) over several seeds and rover starts, and on
//! the default scenario.

use std::path::{Path, PathBuf};

use wtm_mission::{MissionSetup, Overrides, apply_overrides};
use wtm_planner::copter::{CopterPlanner, CopterProblem, CopterSolverKind};
use wtm_planner::iteration::Mission;
use wtm_planner::rover::RoverObjective;

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("config").join(name)
}

fn setup(file: &str, o: &Overrides) -> MissionSetup {
    MissionSetup::load(&config(file), o).expect("scenario loads")
}

fn variant(base: &MissionSetup, o: &Overrides) -> MissionSetup {
    let scenario = apply_overrides(base.scenario.clone(), o).expect("valid overrides");
    MissionSetup::from_parts(scenario, base.scenario_path.clone(), base.site.clone(), o.objective)
        .expect("valid setup")
}

/// The reduction rate in the calibrated `J` and in the paper's measure.
fn reductions(s: &MissionSetup) -> [f64; 2] {
    let mut m = Mission::new(*s.grid(), s.capacities).expect("mission");
    let out = m.run(&s.inputs(), &s.settings).expect("plans");
    [out.reduction_rate_pct, out.paper_reduction_rate_pct]
}

const MEASURES: [&str; 2] = ["J", "J_paper"];

/// The scenarios the properties are checked on: small-site seeds, and a moved rover start.
fn cases() -> Vec<MissionSetup> {
    let mut v = Vec::new();
    for seed in [7u64, 11, 23] {
        v.push(setup("small.toml", &Overrides { seed: Some(seed), ..Overrides::default() }));
    }
    v.push(setup("small.toml", &Overrides { rover_start: Some([14.0, 5.0]), ..Overrides::default() }));
    v
}

#[test]
fn more_images_help_and_high_res_beats_low_res() {
    for base in cases() {
        // [camera][measure]
        let mut last = [[0.0f64; 2]; 2];
        for n in 1..=3 {
            let mut r = [[0.0; 2]; 2];
            for (k, camera) in ["high-res", "low-res"].iter().enumerate() {
                let s = variant(
                    &base,
                    &Overrides { images: Some(n), camera: Some(camera.to_string()), ..Overrides::default() },
                );
                r[k] = reductions(&s);
                for (m, measure) in MEASURES.iter().enumerate() {
                    assert!(
                        r[k][m] >= last[k][m] - 1e-9,
                        "seed {}: {camera} n = {n} gives {} % < {} % at n - 1 ({measure})",
                        base.scenario.site.seed,
                        r[k][m],
                        last[k][m]
                    );
                }
            }
            for (m, measure) in MEASURES.iter().enumerate() {
                assert!(
                    r[0][m] > r[1][m],
                    "seed {} n = {n}: high-res {} % must beat low-res {} % ({measure})",
                    base.scenario.site.seed,
                    r[0][m],
                    r[1][m]
                );
                assert!(r[0][m] > 0.0);
            }
            last = r;
        }
    }
}

#[test]
fn exact_copter_solver_is_never_beaten_on_the_same_rover_path() {
    for base in cases() {
        for n in 1..=3 {
            let s = variant(&base, &Overrides { images: Some(n), ..Overrides::default() });
            let mut mission = Mission::new(*s.grid(), s.capacities).expect("mission");
            let path = mission.run(&s.inputs(), &s.settings).expect("plans").initial_path.to_vec();
            let mut copter = CopterPlanner::new(*s.grid(), s.capacities.copter).expect("planner");
            let problem = CopterProblem {
                grid: s.grid(),
                belief: s.site.prior.cells(),
                texture: Some(&s.site.texture),
                rover_path: &path,
                cost: &s.cost,
                camera: &s.camera,
                constraints: &s.constraints,
                lattice: &s.lattice,
                options: s.options,
            };
            let exact = copter.plan(&problem, CopterSolverKind::Exact, 1).expect("exact").value;
            for solver in [CopterSolverKind::Greedy, CopterSolverKind::Sampling, CopterSolverKind::Random] {
                for seed in 0..3 {
                    let v = copter.plan(&problem, solver, seed).expect("solves").value;
                    assert!(exact >= v - 1e-12 * exact.abs(), "n = {n}: exact {exact} < {solver:?} {v}");
                }
            }
        }
    }
}

#[test]
fn proposed_beats_the_random_baseline_by_a_wide_margin() {
    for base in cases() {
        let proposed = reductions(&variant(&base, &Overrides { images: Some(1), ..Overrides::default() }));
        let mut random = variant(
            &base,
            &Overrides { images: Some(1), solver: Some(CopterSolverKind::Random), ..Overrides::default() },
        );
        random.settings.iteration_cap = 1;
        let runs = 20;
        let mut mean = [0.0; 2];
        for seed in 0..runs {
            random.settings.seed = seed;
            let r = reductions(&random);
            for m in 0..2 {
                mean[m] += r[m] / runs as f64;
            }
        }
        for (m, measure) in MEASURES.iter().enumerate() {
            assert!(
                proposed[m] > 1.5 * mean[m],
                "seed {}: proposed {} % vs random {} % ({measure})",
                base.scenario.site.seed,
                proposed[m],
                mean[m]
            );
        }
    }
}

#[test]
fn quantile_objective_is_never_above_the_surrogate() {
    for base in cases() {
        let q =
            variant(&base, &Overrides { objective: Some(RoverObjective::Quantile), ..Overrides::default() });
        let s =
            variant(&base, &Overrides { objective: Some(RoverObjective::Surrogate), ..Overrides::default() });
        let mut mq = Mission::new(*q.grid(), q.capacities).expect("mission");
        let oq = mq.run(&q.inputs(), &q.settings).expect("plans");
        // The quantile path minimises J_plan exactly, so it is never above the surrogate's
        // J_plan; the surrogate path minimises J_paper.
        let sur = oq.initial_surrogate_cost.expect("quantile reports the surrogate");
        assert!(oq.initial_cost.j_plan <= sur.j_plan + 1e-12, "{} > {}", oq.initial_cost.j_plan, sur.j_plan);
        assert!(
            sur.paper_j <= oq.initial_cost.paper_j + 1e-12,
            "{} > {}",
            sur.paper_j,
            oq.initial_cost.paper_j
        );
        let (jq_initial, jq_final) = (oq.initial_cost.j_plan, oq.final_cost.j);
        let mut ms = Mission::new(*s.grid(), s.capacities).expect("mission");
        let os = ms.run(&s.inputs(), &s.settings).expect("plans");
        // On the prior both search the same belief: the quantile path can't be worse in J_plan.
        assert!(jq_initial <= os.initial_cost.j_plan + 1e-12, "{jq_initial} > {}", os.initial_cost.j_plan);
        assert_eq!(sur, os.initial_cost, "the reported surrogate is the surrogate planner's path");
        assert!(jq_final.is_finite() && os.final_cost.j.is_finite());
    }
}

/// The default scenario (800 x 800): the orderings hold there too.
#[test]
fn default_scenario_orderings() {
    let base = MissionSetup::load_or_default(None, &Overrides::default()).expect("built-in scenario");
    assert_eq!((base.grid().width, base.grid().height), (800, 800));
    let r: Vec<[f64; 2]> = (1..=2)
        .map(|n| reductions(&variant(&base, &Overrides { images: Some(n), ..Overrides::default() })))
        .collect();
    let low = reductions(&variant(
        &base,
        &Overrides { images: Some(1), camera: Some("low-res".into()), ..Overrides::default() },
    ));
    for (m, measure) in MEASURES.iter().enumerate() {
        assert!(
            r[1][m] > r[0][m] && r[0][m] > low[m] && low[m] > 0.0,
            "{measure}: n=1 {} %, n=2 {} %, low-res n=1 {} %",
            r[0][m],
            r[1][m],
            low[m]
        );
    }
}
