//! The rover planner's rules: no corner cutting, every error, determinism.

use crate::rover_support::{model, realistic_map};
use wtm_belief::{BeliefCell, Grid};
use wtm_planner::rover::{RoverError, RoverObjective, RoverPlanner};

const BOTH: [RoverObjective; 2] = [RoverObjective::Surrogate, RoverObjective::Quantile];

/// (4) A wall with a one-diagonal gap: cutting the corner would be far cheaper than the
/// detour, but the diagonal passes between two blocked cells and is never taken.
#[test]
fn diagonals_never_cut_corners() {
    let grid = Grid::new(9, 9, 1.0).expect("grid");
    let mut passable = vec![1u8; grid.cells()];
    // A wall on the anti-diagonal x + y = 8, x = 1..8. Consecutive wall cells (x, 8 - x)
    // and (x + 1, 7 - x) touch only at a corner, so the diagonal (x, 7 - x) -> (x + 1, 8 - x)
    // between them would cross the wall in one step by cutting both corners: from (3, 3),
    // (3, 4) -> (4, 5) then (5, 5) is 3 steps. The only legal way round is the wall's open
    // end at (0, 8), a long detour.
    for x in 1..=8 {
        passable[grid.index(x, 8 - x) as usize] = 0;
    }
    let cells = vec![BeliefCell::prior(1.0, 0.01); grid.cells()];
    let m = model(0.95);
    let (start, goal) = (grid.index(3, 3), grid.index(5, 5));
    let mut planner = RoverPlanner::new(grid, grid.cells());
    for objective in BOTH {
        let sol = planner.plan(&m, &cells, &passable, start, goal, objective).expect("detour exists");
        for w in sol.path.windows(2) {
            let (a, b) = (grid.coords(w[0]), grid.coords(w[1]));
            let (dx, dy) = (b.0 as i64 - a.0 as i64, b.1 as i64 - a.1 as i64);
            assert!(passable[w[1] as usize] != 0);
            if dx != 0 && dy != 0 {
                let side1 = grid.index(b.0, a.1) as usize;
                let side2 = grid.index(a.0, b.1) as usize;
                assert!(passable[side1] != 0 && passable[side2] != 0, "corner cut {a:?} -> {b:?}");
            }
        }
        // The corner-cutting route (3,3) -> (4,4)... -> (5,5) would be 2 diagonal steps;
        // the legal one goes round the wall's open end at (0, 8).
        assert!(sol.path.len() > 8, "{objective:?}: path {:?} too short to be legal", sol.path);
        assert!(sol.path.contains(&grid.index(0, 8)));
        let cut: Vec<u32> = [(3, 3), (3, 4), (4, 5), (5, 5)].iter().map(|&(x, y)| grid.index(x, y)).collect();
        let cut_cost = m.evaluate_path(&grid, &cells, &cut).expect("8-connected");
        assert!(cut_cost.j < sol.cost.j, "cutting must be the cheaper, forbidden, route");
    }
    // With the only way round also closed, the goal is unreachable (the cutting diagonal
    // does not count as a connection).
    passable[grid.index(0, 8) as usize] = 0;
    for objective in BOTH {
        assert!(matches!(
            planner.plan(&m, &cells, &passable, start, goal, objective),
            Err(RoverError::Unreachable { start_ix: 3, start_iy: 3, goal_ix: 5, goal_iy: 5 })
        ));
    }
}

/// (5) Every error, with the problem and the cell named in the message.
#[test]
fn every_error_is_reported() {
    let grid = Grid::new(6, 5, 0.5).expect("grid");
    let n = grid.cells();
    let m = model(0.95);
    let cells = vec![BeliefCell::prior(1.0, 0.1); n];
    let mut passable = vec![1u8; n];
    passable[grid.index(2, 2) as usize] = 0;
    let mut planner = RoverPlanner::new(grid, n);
    let (start, goal) = (grid.index(0, 0), grid.index(5, 4));
    let plan = |planner: &mut RoverPlanner, cells: &[BeliefCell], passable: &[u8], s: u32, g: u32| {
        planner.plan(&m, cells, passable, s, g, RoverObjective::Quantile).map(|sol| sol.path.len())
    };
    let msg = |e: RoverError| e.to_string();

    let e = plan(&mut planner, &cells, &passable, 30, goal).expect_err("start out of map");
    assert!(
        matches!(e, RoverError::StartOutOfMap { index: 30, .. }) && msg(e).contains("start cell index 30")
    );
    let e = plan(&mut planner, &cells, &passable, start, u32::MAX).expect_err("goal out of map");
    assert!(matches!(e, RoverError::GoalOutOfMap { .. }) && msg(e).contains("outside the 6 x 5 map"));
    let e = plan(&mut planner, &cells, &passable, grid.index(2, 2), goal).expect_err("start keep-out");
    assert!(matches!(e, RoverError::StartKeepOut { ix: 2, iy: 2, .. }) && msg(e).contains("(2, 2)"));
    let e = plan(&mut planner, &cells, &passable, start, grid.index(2, 2)).expect_err("goal keep-out");
    assert!(matches!(e, RoverError::GoalKeepOut { ix: 2, iy: 2, .. }) && msg(e).contains("keep-out"));

    let mut walled = passable.clone();
    for iy in 0..5 {
        walled[grid.index(3, iy) as usize] = 0;
    }
    let e = plan(&mut planner, &cells, &walled, start, goal).expect_err("unreachable");
    assert!(msg(e).contains("unreachable from start cell (0, 0)"));

    let mut short = RoverPlanner::new(grid, 4);
    let e = plan(&mut short, &cells, &passable, start, goal).expect_err("too long");
    assert!(matches!(e, RoverError::PathTooLong { cells, max: 4, .. } if cells > 5), "{e:?}");
    assert!(msg(e).contains("capacity of 4 path cells"));

    let e = plan(&mut planner, &cells[..29], &passable, start, goal).expect_err("belief size");
    assert!(matches!(e, RoverError::BeliefSize { expected: 30, got: 29, .. }));
    let e = plan(&mut planner, &cells, &passable[..10], start, goal).expect_err("mask size");
    assert!(matches!(e, RoverError::MaskSize { expected: 30, got: 10, .. }));

    // Every kind of invalid value, at a cell inside the validation's 8-cell blocks, at one
    // in the 6 cells left over after them (30 = 3 * 8 + 6), and at the goal.
    let invalid = [
        (f32::NAN, 0.1),
        (1.0, f32::NAN),
        (1.0, f32::INFINITY),
        (1.0, -0.5),
        (-1.0, 0.1),
        (f32::INFINITY, 0.1),
        (f32::NEG_INFINITY, 0.1),
        (1.0, -f32::MIN_POSITIVE),
    ];
    for (ix, iy) in [(4, 1), (1, 4), (5, 4)] {
        for (mean, var) in invalid {
            let mut bad = cells.clone();
            bad[grid.index(ix, iy) as usize] = BeliefCell::prior(mean, var);
            let e = plan(&mut planner, &bad, &passable, start, goal).expect_err("invalid belief");
            assert!(
                matches!(e, RoverError::InvalidBelief { ix: x, iy: y, .. } if (x, y) == (ix, iy)),
                "{e:?}"
            );
            assert!(msg(e).contains(&format!("belief cell ({ix}, {iy})")));
        }
    }
    // Zero, of either sign, and the largest finite value are valid.
    let mut edge = cells.clone();
    edge[grid.index(4, 1) as usize] = BeliefCell::prior(-0.0, 0.0);
    edge[grid.index(1, 4) as usize] = BeliefCell::prior(f32::MAX, -0.0);
    assert!(plan(&mut planner, &edge, &passable, start, goal).is_ok());
    // An invalid belief on a keep-out cell is never driven on, so it is accepted.
    let mut bad = cells.clone();
    bad[grid.index(2, 2) as usize] = BeliefCell::prior(f32::NAN, -1.0);
    assert!(plan(&mut planner, &bad, &passable, start, goal).is_ok());

    let low = model(0.3);
    let e =
        planner.plan(&low, &cells, &passable, start, goal, RoverObjective::Surrogate).expect_err("p < 0.5");
    assert!(matches!(e, RoverError::QuantileBelowHalf { .. }) && msg(e).contains("p = 0.3"));
    // And the planner still works after errors.
    assert!(plan(&mut planner, &cells, &passable, start, goal).is_ok());
}

/// (6) Two planners, and one planner reused, give the same bytes.
#[test]
fn same_inputs_same_bytes() {
    let (grid, cells, passable) = realistic_map(3, 120);
    let m = model(0.95);
    let (start, goal) = (grid.index(5, 7), grid.index(110, 100));
    let mut a = RoverPlanner::new(grid, grid.cells());
    let mut b = RoverPlanner::new(grid, grid.cells());
    let bytes = |sol: &wtm_planner::rover::RoverSolution<'_>| {
        let mut v: Vec<u8> = sol.path.iter().flat_map(|c| c.to_le_bytes()).collect();
        for x in [sol.cost.mean, sol.cost.var, sol.cost.j] {
            v.extend_from_slice(&x.to_le_bytes());
        }
        v.extend_from_slice(&sol.probes.to_le_bytes());
        v
    };
    for objective in BOTH {
        let first = bytes(&a.plan(&m, &cells, &passable, start, goal, objective).expect("plan"));
        // Disturb `b`'s buffers with another plan first.
        b.plan(&m, &cells, &passable, goal, start, objective).expect("plan");
        let second = bytes(&b.plan(&m, &cells, &passable, start, goal, objective).expect("plan"));
        let again = bytes(&a.plan(&m, &cells, &passable, start, goal, objective).expect("plan"));
        assert_eq!(first, second, "{objective:?}: two planners differ");
        assert_eq!(first, again, "{objective:?}: a reused planner differs");
    }
}
