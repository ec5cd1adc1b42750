//! rover-nav's decisions, without IPC: which beliefs to plan on, and the rover-path message
//! made from a plan.
#![deny(missing_docs)]

use wtm_ipc::{PlanOutcome, RoverPath};
use wtm_planner::rover::RoverSolution;

/// What a belief says of itself (its sample header).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BeliefMeta {
    /// The belief's sequence (fused and predicted beliefs share one sequence).
    pub seq: u64,
    /// The last measurement fused into it (for a predicted belief: into the fused belief it
    /// was predicted from).
    pub source_measurement_seq: u64,
}

/// Which beliefs are worth a plan: every new fused belief, and a predicted belief only if
/// no newer fused belief (nor one with more measurements) has been planned on since; an
/// older prediction answers a copter plan that is no longer current.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Freshness {
    newest_fused: Option<BeliefMeta>,
}

impl Freshness {
    /// A fused belief arrived: plan on it (always), and it makes older predictions stale.
    pub fn on_fused(&mut self, belief: BeliefMeta) -> bool {
        self.newest_fused = Some(belief);
        true
    }

    /// Whether a predicted belief is still current and worth a plan.
    pub fn on_predicted(&self, belief: BeliefMeta) -> bool {
        self.newest_fused
            .is_none_or(|f| belief.source_measurement_seq >= f.source_measurement_seq && belief.seq > f.seq)
    }
}

/// Where a path was planned: the belief's header fields the path message repeats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlannedOn {
    /// `1` if the belief was a predicted one.
    pub predicted: u32,
    /// The belief's sequence.
    pub belief_seq: u64,
    /// For a predicted belief: the copter plan it predicts.
    pub belief_plan_seq: u64,
}

/// Fills `out` with the plan (or its absence: `INFEASIBLE`) as path `seq` on `on`. Every
/// field is written, so a reused sample carries nothing of an earlier path.
pub fn write_path(out: &mut RoverPath, seq: u64, on: PlannedOn, plan: Option<&RoverSolution<'_>>) {
    out.version = RoverPath::VERSION;
    out.predicted = on.predicted;
    out.seq = seq;
    out.belief_seq = on.belief_seq;
    out.belief_plan_seq = on.belief_plan_seq;
    match plan {
        Some(sol) if sol.path.len() <= out.cells.len() => {
            out.mean_m = sol.cost.mean;
            out.var = sol.cost.var;
            out.var_plan = sol.cost.var_plan;
            out.j = sol.cost.j;
            out.j_plan = sol.cost.j_plan;
            out.paper_j = sol.cost.paper_j;
            out.surrogate_j = sol.surrogate_cost.map_or(sol.cost.j, |c| c.j);
            out.status = PlanOutcome::Ok.wire();
            out.len = sol.path.len() as u32;
            out.cells[..sol.path.len()].copy_from_slice(sol.path);
        }
        _ => {
            out.mean_m = 0.0;
            out.var = 0.0;
            out.var_plan = 0.0;
            out.j = 0.0;
            out.j_plan = 0.0;
            out.paper_j = 0.0;
            out.surrogate_j = 0.0;
            out.status = PlanOutcome::Infeasible.wire();
            out.len = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wtm_planner::PathCost;

    fn meta(seq: u64, source: u64) -> BeliefMeta {
        BeliefMeta { seq, source_measurement_seq: source }
    }

    #[test]
    fn a_prediction_older_than_the_newest_fused_belief_is_stale() {
        let mut f = Freshness::default();
        assert!(f.on_predicted(meta(5, 0)), "nothing fused seen yet");
        assert!(f.on_fused(meta(10, 3)));
        assert!(!f.on_predicted(meta(9, 3)), "predicted before the fused belief");
        assert!(!f.on_predicted(meta(11, 2)), "predicted from fewer measurements");
        assert!(f.on_predicted(meta(11, 3)));
        assert!(f.on_fused(meta(12, 4)));
        assert!(!f.on_predicted(meta(11, 3)));
    }

    #[test]
    fn the_message_carries_the_plan_or_says_infeasible() {
        let mut out = wtm_ipc::boxed_zeroed::<RoverPath>();
        let cells = [3u32, 4, 5];
        let cost = PathCost { mean: 1.0, var: 0.25, var_plan: 0.2, j: 1.8, j_plan: 1.7, paper_j: 2.5 };
        let sol = RoverSolution {
            path: &cells,
            cost,
            probes: 3,
            surrogate_cost: None,
            proven_optimal: true,
            settled_cells: 10,
        };
        let on = PlannedOn { predicted: 1, belief_seq: 42, belief_plan_seq: 7 };
        write_path(&mut out, 9, on, Some(&sol));
        assert_eq!(
            (out.version, out.seq, out.predicted, out.belief_seq, out.belief_plan_seq),
            (RoverPath::VERSION, 9, 1, 42, 7)
        );
        assert_eq!((out.status, out.len), (PlanOutcome::Ok.wire(), 3));
        assert_eq!(out.path(), &cells);
        assert_eq!((out.j, out.surrogate_j, out.paper_j), (1.8, 1.8, 2.5));
        write_path(&mut out, 10, on, None);
        assert_eq!((out.status, out.len, out.j), (PlanOutcome::Infeasible.wire(), 0, 0.0));
        assert!(out.path().is_empty());
    }
}
