//! With independent cells (`correlation_m = 0`) the planners give, bit for bit, the numbers
//! of the model without correlated errors: the same rover paths, images, `M`, `V`, `J` and
//! reduction rates. The expected values are that model's on the same scenarios (the default
//! and the small one, with their priors, the correlation key left out).

use std::path::{Path, PathBuf};

use wtm_mission::{MissionSetup, Overrides, apply_overrides};
use wtm_planner::iteration::Mission;

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

/// `M`, `V`, `J` bit patterns of a path's cost, its cell count, and the centre of its middle
/// cell (metres).
#[derive(Clone, Copy)]
struct PathRecord {
    bits: [u64; 3],
    cells: usize,
    middle: [f64; 2],
}

struct Record {
    file: &'static str,
    images: usize,
    initial: PathRecord,
    final_: PathRecord,
    observations: &'static [[f64; 3]],
    reduction_bits: u64,
}

fn check(r: &Record) {
    let base =
        MissionSetup::load(&config(r.file), &Overrides { images: Some(r.images), ..Overrides::default() })
            .expect("scenario");
    let mut scenario = apply_overrides(base.scenario.clone(), &Overrides::default()).expect("valid");
    scenario.model.correlation_m = 0.0;
    let setup = MissionSetup::from_parts(scenario, base.scenario_path.clone(), base.site.clone(), None)
        .expect("setup");
    assert!(setup.cost.correlation().is_independent());
    let mut mission = Mission::new(*setup.grid(), setup.capacities).expect("mission");
    let out = mission.run(&setup.inputs(), &setup.settings).expect("plans");
    let grid = *setup.grid();
    let tag = format!("{} n = {}", r.file, r.images);
    for (name, path, cost, want) in [
        ("initial", out.initial_path, out.initial_cost, &r.initial),
        ("final", out.final_path, out.final_cost, &r.final_),
    ] {
        let got = [cost.mean.to_bits(), cost.var.to_bits(), cost.j.to_bits()];
        assert_eq!(got, want.bits, "{tag} {name}: M, V, J {:?}", [cost.mean, cost.var, cost.j]);
        assert_eq!(path.len(), want.cells, "{tag} {name}: cells");
        let (x, y) = grid.centre_of(path[path.len() / 2]);
        assert!(
            (x - want.middle[0]).abs() < 1e-9 && (y - want.middle[1]).abs() < 1e-9,
            "{tag} {name}: middle"
        );
        // Independent cells: the planning measures are the exact ones.
        assert_eq!((cost.var_plan.to_bits(), cost.j_plan.to_bits()), (got[1], got[2]), "{tag} {name}");
    }
    let obs: Vec<[f64; 3]> = out.plan.observations().iter().map(|o| [o.x, o.y, o.z]).collect();
    assert_eq!(obs, r.observations, "{tag}: images");
    assert_eq!(out.reduction_rate_pct.to_bits(), r.reduction_bits, "{tag}: {} %", out.reduction_rate_pct);
}

#[test]
fn small_scenario_gives_the_independent_model_bit_for_bit() {
    let initial = PathRecord {
        bits: [0x3fc05918167e656a, 0x3ef88ea9d93634d7, 0x3fc15dee13cb5bd9],
        cells: 181,
        middle: [22.1, 19.1],
    };
    check(&Record {
        file: "small.toml",
        images: 1,
        initial,
        final_: PathRecord {
            bits: [0x3fc05918167e656a, 0x3ed423ccfab1fc45, 0x3fc0cf3375206969],
            cells: 181,
            middle: [22.1, 19.1],
        },
        observations: &[[31.0, 31.0, 5.0]],
        reduction_bits: 0x4009aec103ff1fb6,
    });
    check(&Record {
        file: "small.toml",
        images: 3,
        initial,
        final_: PathRecord {
            bits: [0x3fc05918167e656a, 0x3eb6a90390d2c55d, 0x3fc097bbd5953f38],
            cells: 181,
            middle: [22.1, 19.1],
        },
        observations: &[[27.0, 25.0, 5.0], [31.0, 31.0, 2.5], [35.0, 35.0, 2.5]],
        reduction_bits: 0x4011d4ea82d355bc,
    });
}

#[test]
fn default_scenario_gives_the_independent_model_bit_for_bit() {
    check(&Record {
        file: "jezero.toml",
        images: 1,
        initial: PathRecord {
            bits: [0x400a073f80e276c5, 0x3f679916ff118c1c, 0x400abc0c75ef7df7],
            cells: 824,
            middle: [91.7, 57.900000000000006],
        },
        final_: PathRecord {
            bits: [0x400a078052898c33, 0x3f62fe641919a58e, 0x400aa9b515ccaf3e],
            cells: 824,
            middle: [91.7, 57.900000000000006],
        },
        observations: &[[127.5, 112.5, 7.5]],
        reduction_bits: 0x3fd126bc22a90726,
    });
}
