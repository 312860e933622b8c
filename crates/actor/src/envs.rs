//! The seam between acting and environments: a batch of goal environments
//! stepped in lock-step ([`GoalEnvs`]), read and written as row-major
//! batches ([`Frame`]). Episode collection and test episodes run against
//! it; qmp's rapier [`VecEnv`] is one implementation, a Gymnasium vector env
//! stepped from Python (the `qmp_fetch` package) another.

use qmp_proto::EnvShape;
use qmp_sim::VecEnv;

use crate::{ActError, Result};

/// What a batch of `n` environments shows after a reset or a step, row-major:
/// environment `i`'s observation is `obs[i * obs_dim..][..obs_dim]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    /// Observations, `n * obs_dim`.
    pub obs: Vec<f32>,
    /// Achieved goals, `n * goal_dim`.
    pub achieved: Vec<f32>,
    /// Desired goals, `n * goal_dim`.
    pub desired: Vec<f32>,
    /// Whether each environment's achieved goal is within the threshold of
    /// its desired goal (false after a reset).
    pub success: Vec<bool>,
}

impl Frame {
    /// Checks that the frame holds `n` environments of `shape` with finite
    /// numbers; `what` names the call that made it.
    pub fn check(&self, shape: &EnvShape, n: usize, what: &str) -> Result<()> {
        let (od, gd) = (shape.obs_dim, shape.goal_dim);
        for (name, v, w) in [
            ("observation", &self.obs, od),
            ("achieved_goal", &self.achieved, gd),
            ("desired_goal", &self.desired, gd),
        ] {
            if v.len() != n * w {
                return Err(ActError::Env(format!(
                    "{what}: {name} holds {} numbers for {n} environments of width {w}",
                    v.len()
                )));
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(ActError::Env(format!(
                    "{what}: {name} of environment {} is not finite ({}) at entry {}",
                    k / w,
                    v[k],
                    k % w
                )));
            }
        }
        if self.success.len() != n {
            return Err(ActError::Env(format!(
                "{what}: {} successes for {n} environments",
                self.success.len()
            )));
        }
        Ok(())
    }
}

/// A batch of goal environments of one shape, stepped together.
pub trait GoalEnvs {
    /// Widths, episode length and success distance.
    fn shape(&self) -> EnvShape;
    /// Number of environments.
    fn len(&self) -> usize;
    /// Whether the batch is empty.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Resets every environment, the `i`-th with `seeds[i]`.
    fn reset(&mut self, seeds: &[u64]) -> Result<Frame>;
    /// Replaces environment `i`'s desired goal until its next reset (HGG's
    /// exploration goals); environments that cannot say so.
    fn set_goal(&mut self, i: usize, goal: &[f32]) -> Result<()>;
    /// Steps every environment with its action, `actions` row-major
    /// (`len() * action_dim`, each entry in [-1, 1]).
    fn step(&mut self, actions: &[f32]) -> Result<Frame>;
}

/// Appends a qmp observation to a frame.
fn push(frame: &mut Frame, o: &qmp_sim::GoalObs) {
    frame.obs.extend(&o.observation);
    frame.achieved.extend(o.achieved_goal);
    frame.desired.extend(o.desired_goal);
}

impl GoalEnvs for VecEnv {
    fn shape(&self) -> EnvShape {
        // An empty batch has no task: Reach's shape, with nothing to step.
        self.spec().unwrap_or(qmp_sim::Task::Reach.spec()).shape()
    }

    fn len(&self) -> usize {
        VecEnv::len(self)
    }

    fn reset(&mut self, seeds: &[u64]) -> Result<Frame> {
        let mut frame = Frame::default();
        for o in self.reset_all(seeds) {
            push(&mut frame, &o);
        }
        frame.success = vec![false; seeds.len()];
        Ok(frame)
    }

    fn set_goal(&mut self, i: usize, goal: &[f32]) -> Result<()> {
        let g: [f32; 3] = goal
            .try_into()
            .map_err(|_| ActError::Env(format!("a goal of width {} for a goal of width 3", goal.len())))?;
        VecEnv::set_goal(self, i, g)?;
        Ok(())
    }

    fn step(&mut self, actions: &[f32]) -> Result<Frame> {
        let batch: Vec<[f32; 4]> = actions.chunks_exact(4).map(|a| std::array::from_fn(|i| a[i])).collect();
        let mut frame = Frame::default();
        for s in VecEnv::step(self, &batch)? {
            push(&mut frame, &s.obs);
            frame.success.push(s.is_success);
        }
        Ok(frame)
    }
}
