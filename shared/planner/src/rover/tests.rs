//! Unit tests of the rover planner's internals; the independent checks (exhaustive search,
//! enumeration of every simple path, errors, determinism, the 800 x 800 map) are in
//! `tests/rover_*.rs`.

use super::bound::{TerrainBlocks, box_min};
use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wtm_geometry::{Mat6, TraceQuadratic};

fn model(p: f64) -> CostModel {
    let mut s = Mat6::zeros();
    for i in 0..3 {
        s[(i, i)] = 4e-4;
        s[(i + 3, i + 3)] = 1e-6;
    }
    CostModel::new(p, s, Mat6::identity(), Mat6::identity() * 1e-3).expect("valid model")
}

/// A deterministic belief with means from `least_mean` up in steps of 0.2, variances up to
/// 0.5 with correlated shares from none to all of the sd, and a passability mask with a wall
/// at column `wall_x` over rows `wall_rows`.
fn walled_map(
    grid: &Grid,
    least_mean: f32,
    wall_x: u32,
    wall_rows: std::ops::Range<u32>,
) -> (Vec<BeliefCell>, Vec<u8>) {
    let cells = (0..grid.cells())
        .map(|i| {
            let var = ((i * 104_729) % 11) as f32 * 0.05;
            BeliefCell {
                mean: least_mean + ((i * 7919) % 13) as f32 * 0.2,
                var,
                corr_sd: var.sqrt() * ((i * 31) % 5) as f32 * 0.25,
            }
        })
        .collect();
    let mut passable = vec![1u8; grid.cells()];
    for iy in wall_rows {
        passable[grid.index(wall_x, iy) as usize] = 0;
    }
    (cells, passable)
}

/// The closed-form box minimum against a dense scan of the box.
#[test]
fn box_min_matches_dense_scan() {
    let m = model(0.95);
    for k in 0..8 {
        let q: &TraceQuadratic = m.quadratic(k);
        for (x0, x1, y0, y1) in [(-3.0, 5.0, -2.0, 4.0), (10.0, 20.0, -30.0, -5.0), (0.0, 0.0, 1.0, 2.0)] {
            let got = box_min(q, x0, x1, y0, y1);
            let mut scan = f64::INFINITY;
            for i in 0..=200 {
                for j in 0..=200 {
                    let x = x0 + (x1 - x0) * i as f64 / 200.0;
                    let y = y0 + (y1 - y0) * j as f64 / 200.0;
                    scan = scan.min(q.eval(x, y));
                }
            }
            assert!(got <= scan * (1.0 + 1e-12), "k {k}: {got} above scan {scan}");
            assert!(got >= scan * (1.0 - 1e-3), "k {k}: {got} far below scan {scan}");
        }
    }
}

/// The bounds keep the searches exact: on a small map with a wall, the backward A* with
/// the start-centred ring bound finds the same weight as plain backward Dijkstra (the
/// bound switched off, all zero), for every kind of probe, and settles no more cells; and
/// the forward hull probe guided by the end probes' weights finds the same weight as plain
/// Dijkstra for several slopes.
#[test]
fn astar_equals_plain_dijkstra() {
    let grid = Grid::new(30, 20, 0.5).expect("grid");
    // Independent cells, and errors correlated over 1.5 m (the planning variance then
    // depends on the move).
    // And a plan that continues a traverse from 25 m east and 12 m south of its start,
    // whose coefficients are least back there (the bounds then take the lattice for every
    // probe).
    let continued =
        model(0.95).continued_from((25.0, -12.0), Mat6::identity() * 2e-3).expect("valid continued model");
    for m in [model(0.95), model(0.95).with_correlation(1.5, grid.resolution_m).expect("valid"), continued] {
        astar_equals_plain_dijkstra_for(&grid, &m);
    }
}

fn astar_equals_plain_dijkstra_for(grid: &Grid, m: &CostModel) {
    let grid = *grid;
    let (cells, passable) = walled_map(&grid, 0.3, 12, 3..17);
    let q = Query { model: m, cells: &cells, start: grid.index(2, 2), goal: grid.index(27, 15) };
    let least = LeastBelief { mean: 0.3, var: 0.0, surrogate: 0.3 };
    let mut search = Search::new(grid);
    search.prepare_moves(&passable);
    search.next_plan();
    let mut sums = StartBound::new(&grid);
    sums.prepare_plan(&grid, m, q.start);
    let mut blocks = TerrainBlocks::new(&grid);
    blocks.prepare_plan(&grid, &cells, &passable, &sums);
    let mut sums_mean = StartBound::new(&grid);
    let mut sums_var = StartBound::new(&grid);
    let (mut start_mean, mut start_var) = (0.0, 0.0);
    let plain_weight = |search: &mut Search, weighting: Weighting| {
        let mut zero = StartBound::new(&grid);
        zero.prepare_plan(&grid, m, q.start);
        zero.prepare(&mut TerrainBlocks::new(&grid), |_| (0.0, 0.0));
        let w = search.backward(&q, weighting, &zero, Record::Nothing).expect("reachable");
        (w, search.settled)
    };
    for (weighting, record) in [
        (Weighting::Surrogate { z: m.z_p() }, Record::Nothing),
        (Weighting::Lambda(3.0), Record::Nothing),
        (Weighting::Lambda(0.0), Record::Mean),
        (Weighting::VarianceOnly, Record::Var),
    ] {
        // As the planner: the lattice for probes that record nothing, the rings for the
        // hull's end probes unless the plan is not centred on its start.
        if record == Record::Nothing || !sums.centred() {
            sums.prepare(&mut blocks, |c| weighting.lower_cell_coefficients(c));
        } else {
            sums.prepare_rings(weighting.lower_coefficients(&least));
        }
        let with_bound = search.backward(&q, weighting, &sums, record).expect("reachable");
        let guided = search.settled;
        let path = read_backward(&search, &q, &grid);
        assert!((path_weight(&path, &q, weighting, &grid) - with_bound).abs() <= 1e-12 * with_bound);
        match record {
            Record::Mean => {
                sums_mean.copy_from(&sums);
                start_mean = with_bound;
            }
            Record::Var => {
                sums_var.copy_from(&sums);
                start_var = with_bound;
            }
            Record::Nothing => {}
        }
        // The plain search must not disturb the recorded tables: it records nothing.
        let (plain, plain_settled) = plain_weight(&mut search, weighting);
        assert!((with_bound - plain).abs() <= 1e-12 * plain, "{weighting:?}: {with_bound} vs {plain}");
        assert!(guided <= plain_settled, "the bound must not make the search settle more cells");
    }
    for lambda in [0.0, 0.5, 3.0, 40.0] {
        let hb = HullBound { sums_mean: &sums_mean, sums_var: &sums_var, start_mean, start_var };
        assert!(search.forward_hull(&q, lambda, &hb));
        let guided = search.settled;
        let path = read_forward(&search, &q, &grid);
        let got = path_weight(&path, &q, Weighting::Lambda(lambda), &grid);
        let (plain, plain_settled) = plain_weight(&mut search, Weighting::Lambda(lambda));
        assert!((got - plain).abs() <= 1e-12 * plain, "lambda {lambda}: {got} vs {plain}");
        assert!(guided <= plain_settled);
    }
}

fn read_backward(search: &Search, q: &Query<'_>, grid: &Grid) -> Vec<u32> {
    let mut path = vec![q.start];
    let mut v = q.start;
    while v != q.goal {
        let k = search.cell_move(v);
        v = (v as i64 + (MOVES[k].0 as i64 + MOVES[k].1 as i64 * grid.width as i64)) as u32;
        path.push(v);
    }
    path
}

fn read_forward(search: &Search, q: &Query<'_>, grid: &Grid) -> Vec<u32> {
    let mut path = vec![q.goal];
    let mut v = q.goal;
    while v != q.start {
        let k = search.cell_move(v);
        v = (v as i64 - (MOVES[k].0 as i64 + MOVES[k].1 as i64 * grid.width as i64)) as u32;
        path.push(v);
    }
    path.reverse();
    path
}

fn path_weight(path: &[u32], q: &Query<'_>, weighting: Weighting, grid: &Grid) -> f64 {
    let mut total = 0.0;
    q.model
        .for_each_move(grid, path, |i, k, c| {
            let cell = q.cells[i as usize];
            let (mu, var, plan) = (cell.mean as f64, cell.var as f64, q.model.plan_var(cell, k));
            total += match weighting {
                Weighting::Surrogate { z } => c * (mu + z * var.sqrt()),
                Weighting::Lambda(l) => c * mu + l * c * c * plan,
                Weighting::VarianceOnly => c * c * plan,
            };
        })
        .expect("8-connected");
    total
}

#[test]
fn start_equal_goal_is_the_single_cell() {
    let grid = Grid::new(5, 5, 1.0).expect("grid");
    let m = model(0.95);
    let cells = vec![BeliefCell::prior(1.0, 0.1); 25];
    let passable = vec![1u8; 25];
    let mut planner = RoverPlanner::new(grid, 10);
    for objective in [RoverObjective::Surrogate, RoverObjective::Quantile] {
        let sol = planner.plan(&m, &cells, &passable, 12, 12, objective).expect("trivial plan");
        assert_eq!(sol.path, &[12]);
        assert_eq!(sol.cost.mean, m.trace_wp0());
        assert_eq!(sol.cost.var, 0.0);
    }
}

/// The legal-move table is cached across plans: a changed passability map must rebuild
/// it (a wall added between two plans is respected), and the same map must give the same
/// path as a fresh planner.
#[test]
fn move_table_follows_a_changed_map() {
    let grid = Grid::new(9, 9, 1.0).expect("grid");
    let m = model(0.95);
    let cells = vec![BeliefCell::prior(1.0, 0.1); 81];
    let mut passable = vec![1u8; 81];
    let (start, goal) = (grid.index(0, 4), grid.index(8, 4));
    let mut planner = RoverPlanner::new(grid, 81);
    let open = planner
        .plan(&m, &cells, &passable, start, goal, RoverObjective::Surrogate)
        .expect("open")
        .path
        .to_vec();
    assert!(open.contains(&grid.index(4, 4)), "straight line expected: {open:?}");
    // A wall at x = 4 with one gap at the top row.
    for iy in 0..8 {
        passable[grid.index(4, iy) as usize] = 0;
    }
    let walled = planner.plan(&m, &cells, &passable, start, goal, RoverObjective::Surrogate).expect("walled");
    assert!(walled.path.contains(&grid.index(4, 8)), "must pass the gap: {:?}", walled.path);
    assert!(walled.path.iter().all(|&c| passable[c as usize] != 0));
    let walled = walled.path.to_vec();
    let mut fresh = RoverPlanner::new(grid, 81);
    let again = fresh.plan(&m, &cells, &passable, start, goal, RoverObjective::Surrogate).expect("fresh");
    assert_eq!(again.path, walled.as_slice());
    passable.iter_mut().for_each(|p| *p = 1);
    let reopened =
        planner.plan(&m, &cells, &passable, start, goal, RoverObjective::Surrogate).expect("reopened");
    assert_eq!(reopened.path, open.as_slice());
}

/// The probe stamp (which says which cells the current probe reached) and the plan stamp
/// (which says which cells' goal weights the current plan recorded) wrap around after 2^32
/// probes or plans. Each is checked by leaving records of another plan with the stamp the
/// wrap comes back to, and running a plan across the wrap: it must give, bit for bit, what
/// a fresh planner gives, down to the cells each probe settled (a stale weight to the goal
/// can leave the path alone and still change the search), so no record of a probe or plan
/// 2^32 earlier is taken for the current one.
#[test]
fn stamps_wrap_around_cleanly() {
    let grid = Grid::new(24, 18, 0.5).expect("grid");
    let m = model(0.95);
    let (cells, passable) = walled_map(&grid, 0.4, 10, 2..15);
    let plan = |planner: &mut RoverPlanner, (start, goal): (u32, u32), objective| {
        let sol = planner.plan(&m, &cells, &passable, start, goal, objective).expect("plan");
        (sol.path.to_vec(), sol.cost.j.to_bits(), sol.probes, sol.settled_cells)
    };
    let a = (grid.index(1, 1), grid.index(22, 16));
    // B: the other direction, so its records are wrong for A.
    let b = (a.1, a.0);
    let want = plan(&mut RoverPlanner::new(grid, grid.cells()), a, RoverObjective::Quantile);
    assert!(want.2 >= 3, "the quantile plan must take several probes: {}", want.2);

    // Probe stamp: B's single probe leaves settled records with stamp 1; the first probe
    // after the wrap has stamp 1 again.
    let mut planner = RoverPlanner::new(grid, grid.cells());
    planner.search.set_stamps(0, 0);
    plan(&mut planner, b, RoverObjective::Surrogate);
    planner.search.set_stamps(u32::MAX, 7);
    assert_eq!(plan(&mut planner, a, RoverObjective::Quantile), want, "across the probe stamp's wrap");

    // Plan stamp: B's plan leaves its weights to the goal with plan stamp 1; the plan after
    // the wrap has plan stamp 1 again.
    let mut planner = RoverPlanner::new(grid, grid.cells());
    planner.search.set_stamps(0, 0);
    plan(&mut planner, b, RoverObjective::Quantile);
    planner.search.set_stamps(1000, u32::MAX);
    assert_eq!(plan(&mut planner, a, RoverObjective::Quantile), want, "across the plan stamp's wrap");
}

/// `segment_bound` is a valid lower bound: on random point sets standing in for the
/// achievable `(M, V)` pairs, every point below a segment (one the dichotomic search would
/// still have to find) has `J` at least the segment's bound, and the bound is never looser
/// than the corner bound.
#[test]
fn segment_bound_is_valid_and_tighter_than_the_corner() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x2545_f491_4f6c_dd1d);
    let mut unit = || rng.random::<f64>();
    let z = 1.645;
    let mut tighter = 0;
    for _ in 0..200 {
        let pts: Vec<HullPoint> =
            (0..40).map(|_| HullPoint { mean: 1.0 + 3.0 * unit(), var: 0.01 + 2.0 * unit() }).collect();
        let argmin = |lambda: f64| {
            let key = |p: &HullPoint| {
                if lambda.is_infinite() { (p.var, p.mean) } else { (p.mean + lambda * p.var, p.var) }
            };
            *pts.iter().min_by(|x, y| key(x).partial_cmp(&key(y)).expect("finite")).expect("points")
        };
        let mut stack = vec![(argmin(0.0), 0.0, argmin(f64::INFINITY), f64::INFINITY)];
        while let Some((a, la, b, lb)) = stack.pop() {
            if !(a.var > b.var && b.mean > a.mean) {
                continue;
            }
            let bound = segment_bound(a, la, b, lb, z);
            let corner = a.mean + z * b.var.sqrt();
            assert!(bound >= corner, "looser than the corner bound: {bound} < {corner}");
            tighter += (bound > corner * (1.0 + 1e-6)) as usize;
            let lambda = (b.mean - a.mean) / (a.var - b.var);
            let line = a.mean + lambda * a.var;
            for q in &pts {
                if q.mean + lambda * q.var < line - 1e-12 {
                    let j = q.mean + z * q.var.sqrt();
                    assert!(j >= bound, "point {q:?} with J {j} below bound {bound} of {a:?}-{b:?}");
                }
            }
            let c = argmin(lambda);
            if c.mean + lambda * c.var < line - 1e-12 {
                stack.push((a, la, c, lambda));
                stack.push((c, lambda, b, lb));
            }
        }
    }
    assert!(tighter > 0, "the refined corner never tightened the bound");
}

/// The backward probes' start-centred bounds (the rings, and the terrain lattice) are each
/// consistent for every legal move of every weighting and zero at the start, and the
/// lattice is tighter than the rings on many cells:
/// on odd-sized grids (partial edge blocks), with hazard disks and a walled-in pocket
/// (lattice corners the start cannot reach), for starts in the middle, at an edge and in a
/// corner. Consistency is checked without tolerance (the bound's scale leaves the slack).
#[test]
fn start_bound_is_consistent_and_sees_the_terrain() {
    for m in [model(0.95), model(0.95).continued_from((-9.0, 31.0), Mat6::identity() * 1e-3).expect("valid")]
    {
        start_bound_is_consistent_for(&m);
    }
}

/// [`start_bound_is_consistent_and_sees_the_terrain`] for one model.
fn start_bound_is_consistent_for(m: &CostModel) {
    let m = m.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(0x51ed_270b_2767_4c3f);
    // The last map has a few almost free, exactly known cells: its densities span more than
    // the lattice's bucket ring (and for the variance alone include 0), so its lattice is
    // searched with the heap; the others' with the buckets.
    for (w, h, free) in [(37u32, 23u32, false), (64, 64, false), (9, 50, false), (40, 31, true)] {
        let grid = Grid::new(w, h, 0.3).expect("grid");
        // Smooth classes with jitter: cheap bedrock bands, expensive sand elsewhere.
        let cells: Vec<BeliefCell> = (0..grid.cells())
            .map(|i| {
                let (x, y) = grid.coords(i as u32);
                let sand = ((x as f32 * 0.31).sin() + (y as f32 * 0.17).cos()) > 0.3;
                let j = 0.9 + 0.2 * rng.random::<f32>();
                if free && (x * 7 + y * 3) % 61 == 0 {
                    BeliefCell::prior(1e-5, 0.0)
                } else if sand {
                    BeliefCell::prior(2.2 * j, 1.2 * j)
                } else {
                    BeliefCell::prior(0.4 * j, 0.01 * j)
                }
            })
            .collect();
        let mut passable = vec![1u8; grid.cells()];
        for _ in 0..(grid.cells() / 150).max(1) {
            let (cx, cy, r) =
                (rng.random_range(0..w) as i64, rng.random_range(0..h) as i64, rng.random_range(1..4) as i64);
            for (i, p) in passable.iter_mut().enumerate() {
                let (x, y) = grid.coords(i as u32);
                if (x as i64 - cx).pow(2) + (y as i64 - cy).pow(2) <= r * r {
                    *p = 0;
                }
            }
        }
        // A walled pocket in the top-right corner.
        let (px, py) = (w * 3 / 4, h * 3 / 4);
        for (i, p) in passable.iter_mut().enumerate() {
            let (x, y) = grid.coords(i as u32);
            if (x == px && y >= py) || (y == py && x >= px) {
                *p = 0;
            }
        }
        let starts = [(w / 3, h / 2), (0, h / 3), (0, 0)];
        for &(sx, sy) in &starts {
            passable[grid.index(sx, sy) as usize] = 1;
        }
        let search = {
            let mut s = Search::new(grid);
            s.prepare_moves(&passable);
            s
        };
        for (sx, sy) in starts {
            let start = grid.index(sx, sy);
            let mut bound = StartBound::new(&grid);
            bound.prepare_plan(&grid, &m, start);
            let mut blocks = TerrainBlocks::new(&grid);
            blocks.prepare_plan(&grid, &cells, &passable, &bound);
            let least = if free {
                LeastBelief { mean: 1e-5, var: 0.0, surrogate: 1e-5 }
            } else {
                LeastBelief { mean: 0.36, var: 0.009, surrogate: 0.36 + m.z_p() * 0.009f64.sqrt() }
            };
            let mut rings_only = StartBound::new(&grid);
            rings_only.prepare_plan(&grid, &m, start);
            let mut tighter = 0usize;
            let heap_before = blocks.heap_searches;
            for weighting in [
                Weighting::Surrogate { z: m.z_p() },
                Weighting::Lambda(0.0),
                Weighting::Lambda(4.0),
                Weighting::VarianceOnly,
            ] {
                bound.prepare(&mut blocks, |c| weighting.lower_cell_coefficients(c));
                rings_only.prepare_rings(weighting.lower_coefficients(&least));
                for (name, b) in [("lattice", &bound), ("rings", &rings_only)] {
                    assert_eq!(b.eval(sx, sy), 0.0, "{weighting:?}: the {name} bound at the start");
                }
                let (tsx, tsy) = (sx as f64, sy as f64);
                for v in 0..grid.cells() as u32 {
                    if passable[v as usize] == 0 {
                        continue;
                    }
                    let (vx, vy) = grid.coords(v);
                    let (tx, ty) =
                        ((vx as f64 - tsx) * grid.resolution_m, (vy as f64 - tsy) * grid.resolution_m);
                    tighter += (bound.eval(vx, vy) > rings_only.eval(vx, vy) * 1.01) as usize;
                    let (alpha, beta) =
                        weighting.coefficients(cells[v as usize], m.correlation().kappa_extras());
                    for (k, &(dx, dy)) in MOVES.iter().enumerate() {
                        // Cell v entered by move k from u = v - MOVES[k], legal if u's move k is.
                        let (ux, uy) = (vx as i64 - dx as i64, vy as i64 - dy as i64);
                        if ux < 0 || uy < 0 || ux >= w as i64 || uy >= h as i64 {
                            continue;
                        }
                        let u = grid.index(ux as u32, uy as u32);
                        if search.legal_moves(u) & (1 << k) == 0 {
                            continue;
                        }
                        let c = m.step_coefficient(k, tx, ty, grid.resolution_m);
                        let weight = c * (alpha + beta[k % 2] * c);
                        for (name, b) in [("lattice", &bound), ("rings", &rings_only)] {
                            let rise = b.eval(vx, vy) - b.eval(ux as u32, uy as u32);
                            assert!(
                                rise <= weight,
                                "{name}, {weighting:?}, {w} x {h} from ({sx}, {sy}): move {k} into ({vx}, {vy}) weighs {weight:e}, the bound rises {rise:e}",
                            );
                        }
                    }
                }
            }
            assert!(tighter > grid.cells() / 10, "the lattice tightened only {tighter} cells' bounds");
            let heap = blocks.heap_searches - heap_before;
            assert_eq!(heap, if free { 4 } else { 0 }, "{w} x {h}: lattice searches with the heap");
        }
    }
}
