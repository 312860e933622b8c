//! Following an HGG goal plan: where an actor is in the learner's list of
//! (seed, exploration goal) entries for a cycle. Both wirings take their
//! episodes through a [`PlanCursor`]: the embedded run one at a time from
//! the plan's start, a distributed actor a batch at a time from an offset of
//! its own, so that actors spread over the plan.
//! What it is not: the planning itself (crate `qmp-hgg`, run by the learner).

use qmp_proto::GoalPlan;

/// A position in the current cycle's [`GoalPlan`]. A plan for another cycle
/// than the last one seen starts again at the offset given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanCursor {
    /// The cycle of the plan followed; `None` before the first.
    cycle: Option<u64>,
    next: usize,
}

impl PlanCursor {
    /// The next `n` entries of `plan`, its seeds and goals, in turn (the
    /// list wraps round); a plan of a new cycle is entered at `offset`.
    /// `None` for a plan without entries.
    pub fn take(&mut self, plan: &GoalPlan, n: usize, offset: usize) -> Option<(Vec<u64>, Vec<[f32; 3]>)> {
        let len = plan.seeds.len().min(plan.goals.len());
        if len == 0 {
            return None;
        }
        if self.cycle != Some(plan.cycle) {
            *self = PlanCursor {
                cycle: Some(plan.cycle),
                next: offset % len,
            };
        }
        let at = |k: usize| (self.next + k) % len;
        let seeds = (0..n).map(|k| plan.seeds[at(k)]).collect();
        let goals = (0..n).map(|k| plan.goals[at(k)]).collect();
        self.next = (self.next + n) % len;
        Some((seeds, goals))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(cycle: u64, len: u64) -> GoalPlan {
        GoalPlan {
            cycle,
            seeds: (0..len).collect(),
            goals: (0..len).map(|i| [i as f32, 0.0, 0.0]).collect(),
        }
    }

    #[test]
    fn walks_the_plan_in_turn_and_restarts_at_a_new_cycle() {
        let mut c = PlanCursor::default();
        let p = plan(1, 5);
        assert_eq!(c.take(&p, 2, 3).unwrap().0, [3, 4]);
        assert_eq!(c.take(&p, 4, 3).unwrap().0, [0, 1, 2, 3]);
        let (seeds, goals) = c.take(&p, 1, 3).unwrap();
        assert_eq!((seeds, goals), (vec![4], vec![[4.0, 0.0, 0.0]]));
        // Cycle 2: from the offset again, which wraps round the plan.
        assert_eq!(c.take(&plan(2, 5), 2, 7).unwrap().0, [2, 3]);
        assert_eq!(c.take(&plan(3, 2), 3, 0).unwrap().0, [0, 1, 0]);
    }

    #[test]
    fn the_first_plan_is_entered_at_the_offset_whatever_its_cycle() {
        let mut c = PlanCursor::default();
        assert_eq!(c.take(&plan(0, 5), 1, 2).unwrap().0, [2]);
    }

    #[test]
    fn an_empty_plan_gives_nothing() {
        let mut c = PlanCursor::default();
        assert_eq!(c.take(&plan(1, 0), 1, 0), None);
        assert_eq!(c, PlanCursor::default());
    }
}
