//! The whole rover-copter iteration (`Mission::run`) allocates nothing after one warm-up
//! call, on the default scenario (config/jezero.toml) and on config/small.toml, counted by
//! wtm_runtime's counting global allocator (thread-local probe, so other test threads do
//! not disturb the count). Runs in debug and in release (`tools/test.sh`).

wtm_runtime::install_counting_allocator!();

use std::path::{Path, PathBuf};

use wtm_mission::{MissionSetup, Overrides};
use wtm_planner::copter::CopterSolverKind;
use wtm_planner::iteration::Mission;
use wtm_planner::rover::RoverObjective;
use wtm_runtime::alloc::{AllocationProbe, counting_installed};

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

/// Builds the mission once, runs the iteration once as a warm-up, then counts the
/// allocations of a second run; returns the reduction rate for the log.
fn allocations_of_run(file: &str, overrides: &Overrides) -> (u64, f64) {
    let setup = MissionSetup::load(&scenario(file), overrides).expect("scenario loads");
    let mut mission = Mission::new(*setup.grid(), setup.capacities).expect("mission");
    let inputs = setup.inputs();
    let warm = mission.run(&inputs, &setup.settings).expect("warm-up run").reduction_rate_pct;
    let probe = AllocationProbe::thread();
    let out = mission.run(&inputs, &setup.settings).expect("run");
    let n = probe.allocations();
    assert_eq!(out.reduction_rate_pct, warm, "the second run differs from the first");
    (n, out.reduction_rate_pct)
}

fn check(file: &str, overrides: Overrides) {
    assert!(counting_installed(), "the counting allocator is not the global allocator");
    let (n, rate) = allocations_of_run(file, &overrides);
    eprintln!("{file} {overrides:?}: Mission::run allocated {n} times (reduction {rate:.2} %)");
    assert_eq!(n, 0, "{file} {overrides:?}: Mission::run allocated {n} times after the warm-up");
}

#[test]
fn default_scenario_iteration_allocates_nothing() {
    check("jezero.toml", Overrides::default());
}

#[test]
fn default_scenario_iteration_with_three_images_allocates_nothing() {
    check("jezero.toml", Overrides { images: Some(3), ..Overrides::default() });
}

#[test]
fn default_scenario_greedy_surrogate_iteration_allocates_nothing() {
    let o = Overrides {
        images: Some(3),
        solver: Some(CopterSolverKind::Greedy),
        objective: Some(RoverObjective::Surrogate),
        ..Overrides::default()
    };
    check("jezero.toml", o);
}

#[test]
fn small_scenario_iteration_allocates_nothing_for_every_solver_and_objective() {
    for solver in [
        CopterSolverKind::Exact,
        CopterSolverKind::Greedy,
        CopterSolverKind::Sampling,
        CopterSolverKind::Random,
    ] {
        for objective in [RoverObjective::Quantile, RoverObjective::Surrogate] {
            for images in [1, 3] {
                let o = Overrides {
                    images: Some(images),
                    solver: Some(solver),
                    objective: Some(objective),
                    ..Overrides::default()
                };
                check("small.toml", o);
            }
        }
    }
}

/// The stages one by one on the real default scenario (n = 3): the rover solve (both
/// objectives; the quantile one is the hull search), the copter solve (all four solvers),
/// the predictive update and the fusion of one measurement, each counted after its own
/// warm-up call.
#[test]
fn default_scenario_stages_allocate_nothing() {
    use wtm_belief::{CellReading, fuse_readings};
    use wtm_planner::copter::{CopterPlanner, CopterProblem, predict_belief};
    use wtm_planner::iteration::landing_keep_out;
    use wtm_planner::rover::RoverPlanner;

    assert!(counting_installed());
    let setup =
        MissionSetup::load(&scenario("jezero.toml"), &Overrides { images: Some(3), ..Overrides::default() })
            .expect("scenario loads");
    let grid = *setup.grid();
    let prior = setup.site.prior.cells();
    let mut mask = vec![0u8; grid.cells()];
    landing_keep_out(&grid, &setup.site.passable, &setup.constraints, &mut mask).expect("mask");

    // Rover solve, both objectives.
    let mut rover = RoverPlanner::new(grid, setup.capacities.max_path_cells);
    let mut path = Vec::new();
    for objective in [RoverObjective::Surrogate, RoverObjective::Quantile] {
        let plan = |r: &mut RoverPlanner| {
            r.plan(&setup.cost, prior, &mask, setup.rover_start, setup.rover_goal, objective)
                .map(|s| s.probes)
        };
        plan(&mut rover).expect("warm-up");
        let probe = AllocationProbe::thread();
        let probes = plan(&mut rover).expect("rover plan");
        let n = probe.allocations();
        eprintln!("rover solve {objective:?} ({probes} searches): {n} allocations");
        assert_eq!(n, 0, "rover solve {objective:?} allocated {n} times");
    }
    let sol = rover
        .plan(&setup.cost, prior, &mask, setup.rover_start, setup.rover_goal, RoverObjective::Quantile)
        .expect("rover plan");
    path.extend_from_slice(sol.path);

    // Copter solve, all four solvers, and the predictive update of each plan.
    let mut copter = CopterPlanner::new(grid, setup.capacities.copter).expect("copter planner");
    let problem = CopterProblem {
        grid: &grid,
        belief: prior,
        texture: Some(&setup.site.texture),
        rover_path: &path,
        cost: &setup.cost,
        camera: &setup.camera,
        constraints: &setup.constraints,
        lattice: &setup.lattice,
        options: setup.options,
    };
    let mut predicted = vec![wtm_belief::BeliefCell::default(); grid.cells()];
    for solver in [
        CopterSolverKind::Exact,
        CopterSolverKind::Greedy,
        CopterSolverKind::Sampling,
        CopterSolverKind::Random,
    ] {
        copter.plan(&problem, solver, 7).expect("warm-up");
        let probe = AllocationProbe::thread();
        let plan = *copter.plan(&problem, solver, 7).expect("copter plan");
        let n = probe.allocations();
        eprintln!("copter solve {solver:?} ({} images): {n} allocations", plan.observations().len());
        assert_eq!(n, 0, "copter solve {solver:?} allocated {n} times");
        let predict = |out: &mut [wtm_belief::BeliefCell]| {
            predict_belief(prior, Some(&setup.site.texture), &grid, &setup.camera, plan.observations(), out)
        };
        predict(&mut predicted).expect("warm-up");
        let probe = AllocationProbe::thread();
        predict(&mut predicted).expect("predict");
        let n = probe.allocations();
        assert_eq!(n, 0, "predictive update of the {solver:?} plan allocated {n} times");
    }

    // Fusion of one measurement: a 20 m footprint at 10 m altitude (10,000 readings), into a
    // reading buffer sized once, as map-fusion holds it.
    let footprint =
        setup.camera.footprint(80.0, 80.0, setup.constraints.altitude_max_m, 0.0).expect("footprint");
    let w = setup.camera.noise_var(setup.constraints.altitude_max_m).expect("noise") as f32;
    let mut readings: Vec<CellReading> = Vec::with_capacity(footprint.cell_count(&grid));
    let mut belief = prior.to_vec();
    let fill = |readings: &mut Vec<CellReading>| {
        readings.clear();
        footprint.for_each_cell(&grid, |i| {
            readings.push(CellReading { index: i, value: setup.site.truth[i as usize], noise_var: w })
        });
    };
    fill(&mut readings);
    fuse_readings(&mut belief, &readings).expect("warm-up");
    let probe = AllocationProbe::thread();
    fill(&mut readings);
    let fused = fuse_readings(&mut belief, &readings).expect("fuse");
    let n = probe.allocations();
    eprintln!("fusion of one measurement ({fused} cells): {n} allocations");
    assert_eq!(n, 0, "fusing a measurement allocated {n} times");
}
