//! The campaign against independent computations, on the small scenario (200 x 200 cells):
//! the pose covariance against a direct sum over the driven cells, the energy ledger, a
//! campaign that learns nothing against driving its first plan, one-shot's first sol against
//! the single-shot iteration, the when-to-map programme against brute force, and
//! determinism.

use std::path::Path;

use wtm_belief::BeliefCell;
use wtm_campaign::{
    Campaign, CampaignSettings, CampaignState, Energy, EnergyModel, OracleTable, Policy, SortieOption,
    WhenToMapDp,
};
use wtm_geometry::{Mat6, Pose, transport_covariance};
use wtm_mission::{MissionSetup, Overrides};
use wtm_planner::iteration::Mission;

fn small() -> MissionSetup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml");
    MissionSetup::load(&path, &Overrides::default()).expect("small scenario")
}

/// A whole campaign of `policy` on the site's own truth.
fn run(setup: &MissionSetup, settings: &CampaignSettings, policy: Policy) -> CampaignState {
    let mut campaign = Campaign::new(setup, settings).expect("planners");
    let mut state = CampaignState::new(setup, settings, policy, 0);
    let mut belief = setup.site.prior.cells().to_vec();
    campaign
        .run(setup, settings, &mut state, &mut belief, &setup.site.truth, None, |_, _| {})
        .expect("campaign");
    state
}

/// `P` after the campaign against the direct sum over the driven cells of
/// `d m Ad(C) Sigma Ad(C)^T` (6x6 products, `C` from the move's heading and the cell's
/// offset from the start), and `tr(W P)` against the cost model's mean of the driven path
/// on a belief whose means are the truth.
#[test]
fn covariance_is_the_sum_over_the_driven_cells() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let state = run(&setup, &settings, Policy::Greedy);
    assert!(state.at_goal(&setup) && state.records.len() >= 3, "{} sols", state.records.len());
    assert!(state.flights >= 1);
    let grid = setup.grid();
    let driven = &state.track.driven;
    let (sx, sy) = grid.centre_of(driven[0]);
    let mut p: Mat6 = *setup.cost.p0();
    for w in driven.windows(2) {
        let (ax, ay) = grid.centre_of(w[0]);
        let (bx, by) = grid.centre_of(w[1]);
        let d = (bx - ax).hypot(by - ay);
        let pose = Pose::planar(bx - sx, by - sy, (by - ay).atan2(bx - ax));
        p += transport_covariance(&pose, setup.cost.sigma_unit())
            * (d * setup.site.truth[w[1] as usize] as f64);
    }
    let got = state.track.covariance();
    assert!((got - p).abs().max() <= 1e-12 * p.abs().max(), "P {got} vs direct {p}");
    let truth_cells: Vec<BeliefCell> = setup.site.truth.iter().map(|&m| BeliefCell::prior(m, 0.01)).collect();
    let mean = setup.cost.evaluate_path(grid, &truth_cells, driven).expect("connected").mean;
    let omega = state.track.omega(setup.cost.weight());
    assert!((omega - mean).abs() <= 1e-12 * mean, "Omega {omega} vs the cost model's {mean}");
    // The sols' records add up: metres, cells, and the last sol's Omega is the end's.
    let metres: f64 = state.records.iter().map(|r| r.driven_m).sum();
    assert!((metres - state.track.driven_m).abs() < 1e-9);
    let cells: u32 = state.records.iter().map(|r| r.cells_entered).sum();
    assert_eq!(cells as usize + 1, driven.len());
    assert_eq!(state.records.last().map(|r| r.omega_true_so_far), Some(omega));
    for r in &state.records {
        assert!(r.driven_m <= settings.config.drive_per_sol_m + 1e-9, "sol {}: {} m", r.sol, r.driven_m);
    }
}

/// Every sortie leaves at least the reserve, costs what the ledger says, and the nights
/// add the recharge up to the capacity; a battery that starts at the reserve never flies.
#[test]
fn no_sortie_without_energy_and_the_reserve_is_kept() {
    let setup = small();
    for (initial, recharge) in [(36.0, 2.0), (24.0, 0.5), (16.0, 6.0)] {
        let mut s = setup.scenario.clone();
        let c = s.campaign.as_mut().expect("[campaign]");
        c.battery_initial_wh = initial;
        c.recharge_wh_per_sol = recharge;
        let setup = MissionSetup::from_parts(s, setup.scenario_path.clone(), setup.site.clone(), None)
            .expect("setup");
        let settings = CampaignSettings::new(&setup, None, None).expect("settings");
        let e = settings.energy;
        for policy in [Policy::Greedy, Policy::WhenToMap, Policy::OneShot] {
            let state = run(&setup, &settings, policy);
            let mut battery = e.initial;
            let mut flights = 0;
            for r in &state.records {
                assert_eq!(Energy::floor_wh(r.battery_wh), battery, "{policy:?} sol {}", r.sol);
                let mut after = battery;
                if let Some(s) = &r.sortie {
                    flights += 1;
                    let energy = Energy::ceil_wh(s.energy_wh);
                    assert_eq!(energy, e.sortie_energy(s.duration_s));
                    assert!(s.duration_s <= s.budget_s + 1e-9 && s.budget_s <= e.max_flight_s);
                    assert!(
                        e.can_fly(battery, energy),
                        "{policy:?} sol {}: flew {energy:?} on {battery:?}",
                        r.sol
                    );
                    after = Energy(battery.0 - energy.0);
                    assert!(after >= e.reserve, "{policy:?} sol {}: {after:?} below the reserve", r.sol);
                }
                battery = e.overnight(after);
                assert!(battery <= e.capacity);
                assert_eq!(Energy::floor_wh(r.battery_end_wh), battery, "{policy:?} sol {}", r.sol);
            }
            assert_eq!(flights, state.flights);
        }
    }
    // At the reserve, with no recharge: nothing flies, whatever the policy.
    let mut s = setup.scenario.clone();
    let c = s.campaign.as_mut().expect("[campaign]");
    c.battery_initial_wh = c.reserve_wh;
    c.recharge_wh_per_sol = 0.0;
    let setup =
        MissionSetup::from_parts(s, setup.scenario_path.clone(), setup.site.clone(), None).expect("setup");
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    for policy in Policy::ALL {
        assert_eq!(run(&setup, &settings, policy).flights, 0, "{policy:?}");
    }
}

/// `never` with the rover's own readings off learns nothing: it drives its first plan to
/// the goal, sol by sol, and its `Omega_true` is that plan's cost on the truth.
#[test]
fn never_without_readings_drives_its_first_plan() {
    let mut setup = small();
    if let Some(c) = setup.scenario.campaign.as_mut() {
        c.rover_readings = false;
    }
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let state = run(&setup, &settings, Policy::Never);
    let mask = wtm_campaign::campaign_mask(&setup).expect("mask");
    let mut planner = wtm_planner::rover::RoverPlanner::new(*setup.grid(), setup.capacities.max_path_cells);
    let first = planner
        .plan(
            &setup.cost,
            setup.site.prior.cells(),
            &mask,
            setup.rover_start,
            setup.rover_goal,
            setup.settings.objective,
        )
        .expect("plan");
    assert_eq!(state.track.driven, first.path, "the driven path is the first plan");
    assert!(state.records.len() > 2, "the traverse takes several sols");
    assert_eq!(state.records.iter().map(|r| r.rover_plans).sum::<u32>(), 1, "one plan, on sol 1");
    let truth_cells: Vec<BeliefCell> = setup.site.truth.iter().map(|&m| BeliefCell::prior(m, 0.01)).collect();
    let direct = setup.cost.evaluate_path(setup.grid(), &truth_cells, first.path).expect("connected").mean;
    let omega = state.track.omega(setup.cost.weight());
    assert!((omega - direct).abs() <= 1e-12 * direct, "{omega} vs {direct}");
    assert_eq!(state.j_initial, Some(first.cost.j));
    // With its readings on, the rover plans again every sol (its belief changed).
    let on = small();
    let with = run(&on, &CampaignSettings::new(&on, None, None).expect("settings"), Policy::Never);
    assert_eq!(with.records.iter().map(|r| r.rover_plans).sum::<u32>() as usize, with.records.len());
}

/// One-shot's first sol is the single-shot iteration (`wheretomap plan`) with the sortie's
/// budget and images: the same first plan and `J`, the same images and flight.
#[test]
fn one_shot_first_sol_is_the_single_shot_plan() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let state = run(&setup, &settings, Policy::OneShot);
    let first = &state.records[0];
    let sortie = first.sortie.as_ref().expect("one-shot flies on sol 1");
    assert!(state.records[1..].iter().all(|r| !r.flew));
    let mut s = setup.scenario.clone();
    s.copter.flight_budget_s = sortie.budget_s;
    s.copter.max_images = settings.config.images_per_sortie;
    let plan_setup =
        MissionSetup::from_parts(s, setup.scenario_path.clone(), setup.site.clone(), None).expect("setup");
    let mut mission = Mission::new(*plan_setup.grid(), plan_setup.capacities).expect("mission");
    let out = mission.run(&plan_setup.inputs(), &plan_setup.settings).expect("plan");
    assert_eq!(state.j_initial, Some(out.initial_cost.j));
    assert_eq!(sortie.observations, out.plan.observations());
    assert_eq!(sortie.flight_path, out.plan.flight_path());
    assert_eq!(sortie.value, out.plan.value);
    assert_eq!(state.track.driven[0], out.initial_path[0]);
}

/// Every fly/skip schedule over the table's sols (skip or one of the budget levels each
/// sol), its total reduction, by plain recursion over the energy ledger.
fn brute_force(o: &OracleTable, e: &EnergyModel, s: usize, b: Energy, flown: bool) -> f64 {
    if s == o.sols() {
        return 0.0;
    }
    let mut best = brute_force(o, e, s + 1, Energy((b.0 + e.recharge.0).min(e.capacity.0)), flown);
    for k in 0..o.levels() {
        if let Some(opt) = o.get(s, flown, k)
            && b.0 >= opt.energy.0 + e.reserve.0
        {
            let after = Energy((b.0 - opt.energy.0 + e.recharge.0).min(e.capacity.0));
            best = best.max(opt.reduction + brute_force(o, e, s + 1, after, true));
        }
    }
    best
}

/// The when-to-map programme's value equals the best of every schedule, and its first
/// action starts a best schedule: on random tables with energies that bind, and on the
/// small scenario's own table.
#[test]
fn when_to_map_programme_matches_brute_force() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, Some(6), None).expect("settings");
    let mut e = settings.energy;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut dp = WhenToMapDp::new(e.capacity);
    let mut checked = 0;
    for trial in 0..60 {
        let sols = 1 + (next() % 6) as usize;
        let levels = 1 + (next() % 3) as usize;
        e.recharge = Energy(next() % 400);
        e.reserve = Energy(1000 + next() % 800);
        let mut o = OracleTable::new(sols, levels);
        o.reset(sols);
        for s in 0..sols {
            for flown in [false, true] {
                for k in 0..levels {
                    let option = (next() % 5 != 0).then(|| SortieOption {
                        reduction: (next() % 1000) as f64 * 1e-4,
                        energy: Energy(200 + next() % 1200),
                    });
                    o.set(s, flown, k, option);
                }
            }
        }
        for (battery, flown) in [(Energy(3600), false), (Energy(1500 + next() % 2000), trial % 2 == 0)] {
            let choice = dp.solve(&o, &e, battery, flown);
            let best = brute_force(&o, &e, 0, battery, flown);
            assert!(
                (choice.value - best).abs() <= 1e-12 * best.max(1e-12),
                "trial {trial}: {} vs {best}",
                choice.value
            );
            // Today's action, then the best from tomorrow, reaches the optimum.
            let after = match choice.level {
                None => (brute_force(&o, &e, 1, e.overnight(battery), flown), 0.0),
                Some(k) => {
                    let opt = o.get(0, flown, k).expect("a chosen option exists");
                    assert!(e.can_fly(battery, opt.energy));
                    (
                        brute_force(&o, &e, 1, e.overnight(Energy(battery.0 - opt.energy.0)), true),
                        opt.reduction,
                    )
                }
            };
            assert!((after.0 + after.1 - best).abs() <= 1e-12 * best.max(1e-12));
            checked += 1;
        }
    }
    assert_eq!(checked, 120);
    // The small scenario's own table, on sol 1 of a greedy-free campaign.
    let mut campaign = Campaign::new(&setup, &settings).expect("planners");
    let mut st = CampaignState::new(&setup, &settings, Policy::WhenToMap, 0);
    let prior = setup.site.prior.cells();
    campaign.first_decision(&setup, &settings, &mut st, prior).expect("decision");
    campaign.fill_oracle(&setup, &settings, &st, prior).expect("oracle");
    let o = campaign.oracle().clone();
    assert!(o.sols() >= 3 && (0..o.sols()).any(|s| o.get(s, false, 0).is_some()));
    let e = settings.energy;
    for battery in [e.initial, Energy(e.reserve.0 + 900), Energy(e.reserve.0 + 300)] {
        let choice = dp.solve(&o, &e, battery, false);
        let best = brute_force(&o, &e, 0, battery, false);
        assert!(
            (choice.value - best).abs() <= 1e-12 * best.max(1e-12),
            "{battery:?}: {} vs {best}",
            choice.value
        );
    }
}

/// The same seeds give the same bytes: two runs of every policy serialise identically, and
/// the policies run together (sharing their common steps) end exactly as run alone.
#[test]
fn campaigns_are_deterministic_and_sharing_changes_nothing() {
    let setup = small();
    let settings = CampaignSettings::new(&setup, None, None).expect("settings");
    let mut alone = Vec::new();
    for policy in Policy::ALL {
        let a = serde_json::to_string(&run(&setup, &settings, policy)).expect("json");
        let b = serde_json::to_string(&run(&setup, &settings, policy)).expect("json");
        assert_eq!(a, b, "{policy:?}");
        alone.push(a);
    }
    let mut campaign = Campaign::new(&setup, &settings).expect("planners");
    let prior = setup.site.prior.cells();
    let starts: Vec<_> = Policy::ALL
        .iter()
        .map(|&p| {
            let mut s = CampaignState::new(&setup, &settings, p, 0);
            let d = campaign.first_decision(&setup, &settings, &mut s, prior).expect("decision");
            (s, d)
        })
        .collect();
    let together = campaign.run_shared(&setup, &settings, &starts, prior, &setup.site.truth).expect("shared");
    for (state, a) in together.iter().zip(&alone) {
        let mut s: CampaignState = state.clone();
        // A first decision made beforehand records no plan on sol 1's morning (it was made
        // before the run); the runs alone made it then.
        if let Some(r) = s.records.first_mut() {
            r.rover_plans += 1;
        }
        assert_eq!(&serde_json::to_string(&s).expect("json"), a, "{:?}", state.policy);
    }
}
