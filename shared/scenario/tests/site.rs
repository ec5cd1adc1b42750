//! The synthetic site: determinism, class proportions, spatial structure, hazards that
//! never wall anything off, and a ground truth drawn from the prior.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use wtm_scenario::{Scenario, Site, TRUTH_FLOOR, TerrainRole, TruthSampler};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

fn load(name: &str) -> Scenario {
    Scenario::load(&config(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn build(s: &Scenario) -> Site {
    Site::build(s, &config("")).unwrap_or_else(|e| panic!("site: {e}"))
}

/// The default site, built once for all tests of this file.
fn jezero() -> &'static (Scenario, Site) {
    static SITE: OnceLock<(Scenario, Site)> = OnceLock::new();
    SITE.get_or_init(|| {
        let s = load("jezero.toml");
        let t = std::time::Instant::now();
        let site = build(&s);
        eprintln!("jezero site built in {:?} (this build profile)", t.elapsed());
        (s, site)
    })
}

/// Cells reachable from `start` through passable cells, 4-connected (stricter than the
/// rover's 8-connected moves without corner cutting).
fn reachable(site: &Site, start: u32) -> Vec<bool> {
    let (w, h) = (site.grid.width as usize, site.grid.height as usize);
    let mut seen = vec![false; w * h];
    let mut queue = VecDeque::from([start as usize]);
    seen[start as usize] = true;
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % w, i / w);
        let mut visit = |j: usize| {
            if !seen[j] && site.passable[j] == 1 {
                seen[j] = true;
                queue.push_back(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < w {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - w);
        }
        if y + 1 < h {
            visit(i + w);
        }
    }
    seen
}

/// Pearson correlation of `v[i]` and `v[i + step]` over all valid pairs.
fn lag_correlation(v: &[f32], w: usize, horizontal: bool) -> f64 {
    let h = v.len() / w;
    let mut pairs = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let j = if horizontal {
                (x + 1 < w).then(|| y * w + x + 1)
            } else {
                (y + 1 < h).then(|| (y + 1) * w + x)
            };
            if let Some(j) = j {
                pairs.push((v[y * w + x] as f64, v[j] as f64));
            }
        }
    }
    let n = pairs.len() as f64;
    let (ma, mb) = (pairs.iter().map(|p| p.0).sum::<f64>() / n, pairs.iter().map(|p| p.1).sum::<f64>() / n);
    let cov = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum::<f64>() / n;
    let va = pairs.iter().map(|p| (p.0 - ma).powi(2)).sum::<f64>() / n;
    let vb = pairs.iter().map(|p| (p.1 - mb).powi(2)).sum::<f64>() / n;
    cov / (va * vb).sqrt()
}

fn class_of(site: &Site, role: TerrainRole) -> u8 {
    site.classes.iter().position(|c| c.role == Some(role)).expect("role present") as u8
}

#[test]
fn every_class_present_in_the_planned_proportions() {
    let (_, site) = jezero();
    let fractions = site.class_fractions();
    for (c, f) in site.classes.iter().zip(&fractions) {
        eprintln!("{:>13}: {:6.2} %", c.name, 100.0 * f);
    }
    let want = [
        (TerrainRole::Bedrock, 0.16, 0.01),
        (TerrainRole::SandRipples, 0.17, 0.01),
        (TerrainRole::Dunes, 0.08, 0.01),
        (TerrainRole::RockField, 0.12, 0.01),
        (TerrainRole::Regolith, 0.46, 0.03),
        (TerrainRole::Hazard, 0.01, 0.009),
    ];
    for (role, frac, tol) in want {
        let got = fractions[class_of(site, role) as usize];
        assert!((got - frac).abs() <= tol, "{role:?}: {got} vs {frac}");
    }
    assert!(site.class_map.iter().all(|&c| (c as usize) < site.classes.len()));
}

#[test]
fn the_maps_have_spatial_structure() {
    let (_, site) = jezero();
    let w = site.grid.width as usize;
    let mean = site.prior_mean();
    for horizontal in [true, false] {
        let r = lag_correlation(&mean, w, horizontal);
        assert!(r > 0.9, "lag-1 autocorrelation of the prior mean {r} (white noise would be ~0)");
        let t = lag_correlation(&site.truth, w, horizontal);
        assert!(t > 0.8, "lag-1 autocorrelation of the truth {t}");
    }
    // Sand patches are blobs, not speckle: most sand cells have all 4 neighbours sandy.
    let sand = [class_of(site, TerrainRole::SandRipples), class_of(site, TerrainRole::Dunes)];
    let h = site.grid.height as usize;
    let is_sand = |i: usize| sand.contains(&site.class_map[i]);
    let (mut inner, mut total) = (0usize, 0usize);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            if is_sand(i) {
                total += 1;
                if [i - 1, i + 1, i - w, i + w].into_iter().all(is_sand) {
                    inner += 1;
                }
            }
        }
    }
    assert!(inner as f64 > 0.9 * total as f64, "{inner} of {total} sand cells are interior");
    // Ripples: the texture on rippled sand varies periodically, more than on regolith.
    let rip = class_of(site, TerrainRole::SandRipples);
    let spread = |c: u8| {
        let v: Vec<f64> = (0..site.texture.len())
            .filter(|&i| site.class_map[i] == c)
            .map(|i| site.texture[i] as f64 / site.classes[c as usize].texture)
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    assert!(spread(rip) > 0.15, "ripple modulation {}", spread(rip));
    assert!(site.texture.iter().all(|&t| t > 0.0 && t.is_finite()));
}

#[test]
fn hazards_exist_but_never_block_the_experiments() {
    let (s, site) = jezero();
    let hazard = class_of(site, TerrainRole::Hazard);
    let hazards = site.class_map.iter().filter(|&&c| c == hazard).count();
    assert!(hazards > 1000, "{hazards} hazard cells");
    assert_eq!(site.passable.iter().filter(|&&p| p == 0).count(), hazards);
    let g = site.grid;
    let start = g.index_at(s.rover.start_m[0], s.rover.start_m[1]).expect("in map");
    let seen = reachable(site, start);
    let mut points: Vec<[f64; 2]> = s.site.keep_clear_m.clone();
    points.push(s.rover.goal_m);
    points.push([s.copter.goal_m[0], s.copter.goal_m[1]]);
    for p in points {
        let i = g.index_at(p[0], p[1]).expect("in map");
        assert!(site.is_passable(i), "{p:?} is a hazard");
        assert!(seen[i as usize], "{p:?} is not reachable from the rover start");
    }
    // No pocket anywhere: every passable cell is reachable.
    let passable = site.passable.iter().filter(|&&p| p == 1).count();
    let reached = seen.iter().filter(|&&r| r).count();
    assert_eq!(passable, reached, "some passable cells are walled off");
}

#[test]
fn small_sites_stay_connected_on_many_seeds() {
    let base = load("small.toml");
    for seed in 0..12 {
        let s = base.clone().with_seed(seed);
        let site = build(&s);
        let g = site.grid;
        let start = g.index_at(s.rover.start_m[0], s.rover.start_m[1]).expect("in map");
        let seen = reachable(&site, start);
        let passable = site.passable.iter().filter(|&&p| p == 1).count();
        assert_eq!(passable, seen.iter().filter(|&&r| r).count(), "seed {seed}: a pocket");
        let goal = g.index_at(s.rover.goal_m[0], s.rover.goal_m[1]).expect("in map");
        assert!(seen[goal as usize], "seed {seed}: goal unreachable");
        assert!(site.passable.contains(&0), "seed {seed}: no hazard");
        assert!(site.class_fractions().iter().all(|&f| f > 0.0), "seed {seed}: a class is missing");
    }
}

#[test]
fn same_seed_same_site_other_seed_other_site() {
    let s = load("small.toml");
    let (a, b) = (build(&s), build(&s));
    assert_eq!(a.class_map, b.class_map);
    assert_eq!(a.prior.fingerprint(), b.prior.fingerprint());
    assert_eq!(a.truth, b.truth);
    assert_eq!(a.texture, b.texture);
    assert_eq!(a.passable, b.passable);
    let c = build(&s.clone().with_seed(s.site.seed + 1));
    assert_ne!(a.class_map, c.class_map);
    assert_ne!(a.truth, c.truth);
    // Moving a vehicle does not change the map.
    let mut moved = s.clone();
    moved.rover.start_m = [5.0, 5.0];
    assert_eq!(build(&moved).prior.fingerprint(), a.prior.fingerprint());
}

/// The site's truth is draw 0 of its sampler, and the truth's moments per class (over eight
/// draws: within one draw a class's cells are correlated over metres, so a single map holds
/// only a few hundred independent samples of it) are the clamped prior's.
#[test]
fn truth_is_drawn_from_the_prior() {
    let (s, site) = jezero();
    assert!(site.truth.iter().all(|&t| t >= TRUTH_FLOOR && t.is_finite()));
    let mut sampler = TruthSampler::new(&site.grid, s.truth_correlation_m(), s.site.seed).expect("sampler");
    let mut draws = vec![vec![0.0f32; site.grid.cells()]; 8];
    for (d, truth) in draws.iter_mut().enumerate() {
        sampler.draw(site.prior.cells(), d as u64, truth);
    }
    assert_eq!(draws[0], site.truth, "the site's truth is draw 0");
    for (k, class) in site.classes.iter().enumerate() {
        let idx: Vec<usize> =
            (0..site.class_map.len()).filter(|&i| site.class_map[i] as usize == k).collect();
        if idx.len() < 20_000 {
            continue; // too few (correlated) samples for a tight check: the hazards
        }
        let n = (idx.len() * draws.len()) as f64;
        let values = || draws.iter().flat_map(|t| idx.iter().map(move |&i| t[i] as f64));
        let mean = values().sum::<f64>() / n;
        let var = values().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let (pm, pv) = (class.prior_mean, class.prior_var);
        // The truth is max(N(pm, pv), TRUTH_FLOOR): compare with that clamped normal's moments,
        // integrated numerically (the floor matters when the sd is as large as the mean).
        let (cm, cv) = clamped_normal_moments(pm, pv.sqrt(), TRUTH_FLOOR as f64);
        eprintln!(
            "{:>13}: truth mean {mean:.3} (clamped prior {cm:.3}), var {var:.4} (clamped prior {cv:.4})",
            class.name
        );
        let sd = pv.sqrt();
        assert!((mean - cm).abs() < 0.1 * sd, "{}: truth mean {mean} vs clamped prior {cm}", class.name);
        assert!((var / cv - 1.0).abs() < 0.2, "{}: truth var {var} vs clamped prior {cv}", class.name);
    }
}

/// Mean and variance of max(X, floor) for X ~ N(mean, sd^2), by Simpson's rule over +-12 sd.
fn clamped_normal_moments(mean: f64, sd: f64, floor: f64) -> (f64, f64) {
    let n = 20_000;
    let (lo, hi) = (mean - 12.0 * sd, mean + 12.0 * sd);
    let h = (hi - lo) / n as f64;
    let (mut m1, mut m2) = (0.0, 0.0);
    for k in 0..=n {
        let x = lo + k as f64 * h;
        let w = if k == 0 || k == n {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let pdf = (-0.5 * ((x - mean) / sd).powi(2)).exp() / (sd * (2.0 * std::f64::consts::PI).sqrt());
        let y = x.max(floor);
        m1 += w * pdf * y;
        m2 += w * pdf * y * y;
    }
    let (m1, m2) = (m1 * h / 3.0, m2 * h / 3.0);
    (m1, m2 - m1 * m1)
}
