//! copter-sched's decisions, without IPC: what to do with each rover path that arrives.
//!
//! The paper's Algorithm 2 runs across the process set: a rover path planned on a fused
//! belief starts an iteration, and each path planned on the predicted belief of this
//! process's latest copter plan continues it, until the plan stops changing or the cap of
//! plans is reached. [`Schedule`] holds that state and applies
//! [`wtm_planner::iteration::IterationRule`], the same rule `Mission::run` follows in one
//! process, so both make the same plans in the same order. The process only moves samples.
#![deny(missing_docs)]

use wtm_planner::copter::CopterPlan;
use wtm_planner::iteration::{IterationRule, IterationStep, NextPlan};

/// What the schedule needs to know of a rover path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PathMeta {
    /// Whether the path was planned on a predicted belief (else on a fused one).
    pub predicted: bool,
    /// The sequence of the belief it was planned on (fused or predicted: they share one
    /// sequence).
    pub belief_seq: u64,
    /// For a predicted path: the sequence of the copter plan whose prediction it used.
    pub belief_plan_seq: u64,
    /// Whether the path is usable: the current message version and a planned path.
    pub usable: bool,
}

/// What to do with a rover path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OnPath {
    /// It was planned on a fused belief this process has not received yet: keep it and ask
    /// again when a belief arrives.
    WaitForBelief,
    /// Nothing to do: unusable, planned on an older belief, or answering a plan that is not
    /// the latest of a live iteration.
    Ignore,
    /// Plan the copter's images for it on the held belief, then [`Schedule::record`] the plan.
    Plan(PlanFor),
    /// The cap is reached: announce the last plan ([`Schedule::last_plan`]) again, as final.
    Final {
        /// Plans made in the iteration.
        iteration: u32,
    },
}

/// Which iteration a plan is made for (returned by [`Schedule::on_path`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanFor {
    base_belief: u64,
    starts_iteration: bool,
}

/// How to announce a recorded plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Announce {
    /// Whether the iteration goes on (map-fusion predicts, rover-nav replans) or has converged.
    pub step: IterationStep,
    /// Plans made in the iteration, this one included.
    pub iteration: u32,
}

/// The iteration in progress.
#[derive(Debug, Clone, Copy)]
struct Live {
    base_belief: u64,
    rule: IterationRule,
    last_seq: u64,
}

/// copter-sched's iteration state.
#[derive(Debug, Clone)]
pub struct Schedule {
    cap: usize,
    live: Option<Live>,
}

impl Schedule {
    /// A schedule whose iterations make at most `cap` copter plans.
    pub fn new(cap: usize) -> Self {
        Self { cap, live: None }
    }

    /// Decides what to do with `path`, given the sequence of the fused belief this process
    /// holds (`None`: none yet).
    pub fn on_path(&mut self, path: &PathMeta, held_belief: Option<u64>) -> OnPath {
        if !path.usable {
            return OnPath::Ignore;
        }
        let Some(base) = held_belief else { return OnPath::WaitForBelief };
        if !path.predicted {
            return if path.belief_seq > base {
                OnPath::WaitForBelief
            } else if path.belief_seq < base {
                OnPath::Ignore // a newer belief is here: its path is on its way
            } else {
                OnPath::Plan(PlanFor { base_belief: base, starts_iteration: true })
            };
        }
        let Some(live) = &mut self.live else { return OnPath::Ignore };
        if live.base_belief != base || path.belief_plan_seq != live.last_seq || live.rule.is_over() {
            return OnPath::Ignore;
        }
        match live.rule.next_step() {
            NextPlan::Plan => OnPath::Plan(PlanFor { base_belief: base, starts_iteration: false }),
            NextPlan::CapReached => OnPath::Final { iteration: live.rule.plans() as u32 },
            NextPlan::Over => OnPath::Ignore,
        }
    }

    /// The latest plan of the iteration in progress (or of the last one).
    pub fn last_plan(&self) -> Option<&CopterPlan> {
        self.live.as_ref().and_then(|l| l.rule.last())
    }

    /// Records the plan made for an [`OnPath::Plan`] decision, published as `seq`.
    pub fn record(&mut self, made_for: PlanFor, plan: CopterPlan, seq: u64) -> Announce {
        if made_for.starts_iteration || self.live.is_none_or(|l| l.base_belief != made_for.base_belief) {
            self.live = Some(Live {
                base_belief: made_for.base_belief,
                rule: IterationRule::new(self.cap),
                last_seq: 0,
            });
        }
        let Some(live) = &mut self.live else { unreachable!("set above") };
        let step = live.rule.record(plan);
        live.last_seq = seq;
        let converged = u32::from(step == IterationStep::Converged);
        Announce { step, iteration: live.rule.plans() as u32 + converged }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wtm_planner::copter::{CopterSolverKind, Observation};

    fn plan_at(points: &[(f64, f64, f64)]) -> CopterPlan {
        let obs: Vec<Observation> = points
            .iter()
            .map(|&(x, y, z)| Observation { x, y, z, footprint_side_m: 4.0, noise_var: 0.01 })
            .collect();
        CopterPlan::with_observations(CopterSolverKind::Exact, &obs)
    }

    fn fused(belief_seq: u64) -> PathMeta {
        PathMeta { predicted: false, belief_seq, belief_plan_seq: 0, usable: true }
    }

    fn predicted(belief_seq: u64, plan_seq: u64) -> PathMeta {
        PathMeta { predicted: true, belief_seq, belief_plan_seq: plan_seq, usable: true }
    }

    fn plan_for(s: &mut Schedule, p: &PathMeta, held: u64) -> PlanFor {
        match s.on_path(p, Some(held)) {
            OnPath::Plan(f) => f,
            other => panic!("expected a plan, got {other:?}"),
        }
    }

    #[test]
    fn a_fused_path_starts_an_iteration_that_converges() {
        let (a, b) = (plan_at(&[(1.0, 2.0, 5.0)]), plan_at(&[(3.0, 2.0, 5.0)]));
        let mut s = Schedule::new(5);
        let f = plan_for(&mut s, &fused(7), 7);
        assert_eq!(s.record(f, a, 1), Announce { step: IterationStep::Continue, iteration: 1 });
        let f = plan_for(&mut s, &predicted(7, 1), 7);
        assert_eq!(s.record(f, b, 2), Announce { step: IterationStep::Continue, iteration: 2 });
        // A path answering the older plan is stale.
        assert_eq!(s.on_path(&predicted(7, 1), Some(7)), OnPath::Ignore);
        let f = plan_for(&mut s, &predicted(7, 2), 7);
        assert_eq!(s.record(f, b, 3), Announce { step: IterationStep::Converged, iteration: 3 });
        // Over: later paths of it are ignored.
        assert_eq!(s.on_path(&predicted(7, 3), Some(7)), OnPath::Ignore);
    }

    #[test]
    fn at_the_cap_the_last_plan_is_announced_as_final() {
        let plans: Vec<_> = (0..3).map(|i| plan_at(&[(i as f64, 0.0, 5.0)])).collect();
        let mut s = Schedule::new(2);
        let f = plan_for(&mut s, &fused(1), 1);
        s.record(f, plans[0], 10);
        let f = plan_for(&mut s, &predicted(1, 10), 1);
        s.record(f, plans[1], 11);
        assert_eq!(s.on_path(&predicted(1, 11), Some(1)), OnPath::Final { iteration: 2 });
        assert_eq!(s.last_plan(), Some(&plans[1]));
        assert_eq!(s.on_path(&predicted(1, 11), Some(1)), OnPath::Ignore);
    }

    #[test]
    fn paths_wait_for_their_belief_and_old_ones_are_ignored() {
        let mut s = Schedule::new(3);
        assert_eq!(s.on_path(&fused(4), None), OnPath::WaitForBelief);
        assert_eq!(s.on_path(&fused(4), Some(3)), OnPath::WaitForBelief);
        assert_eq!(s.on_path(&fused(2), Some(3)), OnPath::Ignore);
        assert_eq!(s.on_path(&predicted(3, 1), Some(3)), OnPath::Ignore, "no live iteration");
        let unusable = PathMeta { usable: false, ..fused(3) };
        assert_eq!(s.on_path(&unusable, Some(3)), OnPath::Ignore);
        // A new fused belief starts a new iteration; the old one's paths no longer count.
        let a = plan_at(&[(1.0, 1.0, 5.0)]);
        let f = plan_for(&mut s, &fused(3), 3);
        s.record(f, a, 1);
        let f = plan_for(&mut s, &fused(5), 5);
        assert_eq!(s.record(f, a, 2), Announce { step: IterationStep::Continue, iteration: 1 });
        assert_eq!(s.on_path(&predicted(3, 1), Some(5)), OnPath::Ignore);
    }
}
