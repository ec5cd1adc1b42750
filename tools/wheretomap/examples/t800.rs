use std::time::Instant;
use wheretomap::bench::rover::{bench_model, callgrind_solve, synthetic_site};
use wtm_planner::rover::RoverPlanner;
fn main() {
    let side: u32 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(800);
    let model = bench_model();
    let site = synthetic_site(2024, side).unwrap();
    let mut planner = RoverPlanner::new(site.grid, 8 * side as usize);
    let mut v = Vec::new();
    let mut settled = 0;
    for _ in 0..21 {
        let t = Instant::now();
        settled = callgrind_solve(&mut planner, &model, &site);
        v.push(t.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(f64::total_cmp);
    println!(
        "side {side}: median {:.2} ms min {:.2} settled {settled} ns/settled {:.1}",
        v[10],
        v[0],
        v[10] * 1e6 / settled as f64
    );
}
