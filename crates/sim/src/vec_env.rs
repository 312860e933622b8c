//! A batch of environments stepped together (actors run many).

use crate::env::{FetchEnv, GoalObs, SimError, Step};
use crate::physics::{Physics, PhysicsError};
use crate::task::{Task, TaskSpec};

/// `n` environments of one task, stepped in lock-step.
pub struct VecEnv {
    envs: Vec<FetchEnv>,
    grasped: f32,
}

impl VecEnv {
    /// `n` environments of `task`.
    pub fn new(task: Task, n: usize) -> Self {
        VecEnv {
            envs: (0..n).map(|_| FetchEnv::new(task)).collect(),
            grasped: 0.0,
        }
    }

    /// The same environments with `physics` instead of the shipped one;
    /// refused when a value is out of range ([`Physics::validate`]).
    pub fn with_physics(mut self, physics: Physics) -> Result<Self, PhysicsError> {
        for e in &mut self.envs {
            *e = FetchEnv::with_physics(e.task(), physics)?;
        }
        Ok(self)
    }

    /// The physics its environments run with (the shipped one when empty).
    pub fn physics(&self) -> Physics {
        self.envs.first().map_or_else(Physics::default, |e| *e.physics())
    }

    /// Probability that a reset starts with the block grasped ([`FetchEnv::reset_with`]); 0 by default.
    pub fn with_grasped_starts(mut self, probability: f32) -> Self {
        self.grasped = probability;
        self
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The task's spec.
    pub fn spec(&self) -> Option<TaskSpec> {
        self.envs.first().map(FetchEnv::spec)
    }

    /// Resets environment `i` with `seed`.
    pub fn reset(&mut self, i: usize, seed: u64) -> GoalObs {
        self.envs[i].reset_with(seed, self.grasped)
    }

    /// Resets every environment, the i-th with `seeds[i]`.
    pub fn reset_all(&mut self, seeds: &[u64]) -> Vec<GoalObs> {
        assert_eq!(seeds.len(), self.envs.len(), "one seed per environment");
        let g = self.grasped;
        self.envs
            .iter_mut()
            .zip(seeds)
            .map(|(e, &s)| e.reset_with(s, g))
            .collect()
    }

    /// Replaces environment `i`'s desired goal until its next reset ([`FetchEnv::set_goal`]).
    pub fn set_goal(&mut self, i: usize, goal: [f32; 3]) -> Result<GoalObs, SimError> {
        self.envs[i].set_goal(goal)
    }

    /// Steps every environment with its action. All actions are checked
    /// before any environment moves, so a bad action leaves the batch unchanged.
    pub fn step(&mut self, actions: &[[f32; 4]]) -> Result<Vec<Step>, SimError> {
        assert_eq!(actions.len(), self.envs.len(), "one action per environment");
        if let Some(a) = actions.iter().find(|a| a.iter().any(|x| !x.is_finite())) {
            return Err(SimError::NonFiniteAction(a.to_vec()));
        }
        self.envs.iter_mut().zip(actions).map(|(e, a)| e.step(a)).collect()
    }

    /// The environments, for reading state.
    pub fn envs(&self) -> &[FetchEnv] {
        &self.envs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batch_matches_single_environments() {
        let mut batch = VecEnv::new(Task::Push, 3);
        let seeds = [1, 2, 3];
        let first = batch.reset_all(&seeds);
        let actions = [[0.5, 0.0, -0.2, 0.0], [-0.3, 0.4, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let steps = batch.step(&actions).unwrap();
        for i in 0..3 {
            let mut env = FetchEnv::new(Task::Push);
            assert_eq!(env.reset(seeds[i]), first[i]);
            assert_eq!(env.step(&actions[i]).unwrap(), steps[i]);
        }
    }

    #[test]
    fn one_bad_action_leaves_the_whole_batch_unchanged() {
        let mut batch = VecEnv::new(Task::Reach, 2);
        batch.reset_all(&[0, 1]);
        let before: Vec<_> = batch.envs().iter().map(FetchEnv::observe).collect();
        let err = batch.step(&[[0.1; 4], [0.0, f32::NAN, 0.0, 0.0]]);
        assert!(matches!(err, Err(SimError::NonFiniteAction(_))));
        let after: Vec<_> = batch.envs().iter().map(FetchEnv::observe).collect();
        assert_eq!(before, after);
    }
}
