//! One finished episode, as an actor hands it to the learner.

use serde::{Deserialize, Serialize};

/// Where an executed action came from (QMP diagnostics).
pub type SourceId = u16;

/// One finished episode, as an actor hands it to the learner.
///
/// Row-major arrays: `obs` has `len + 1` rows of `obs_dim`, `achieved` has
/// `len + 1` rows of `goal_dim`, `actions` has `len` rows of `action_dim`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Observation width.
    pub obs_dim: usize,
    /// Goal width.
    pub goal_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Steps in the episode.
    pub len: usize,
    /// Observations, `len + 1` rows.
    pub obs: Vec<f32>,
    /// Achieved goals, `len + 1` rows.
    pub achieved: Vec<f32>,
    /// The episode's desired goal (constant over an episode).
    pub goal: Vec<f32>,
    /// Executed actions, `len` rows.
    pub actions: Vec<f32>,
    /// Which candidate source produced each executed action (empty when not tracked).
    pub sources: Vec<SourceId>,
    /// Success at the last step.
    pub success: bool,
}

impl Episode {
    /// An empty episode for the given widths, with room for `len` steps.
    pub fn with_capacity(obs_dim: usize, goal_dim: usize, action_dim: usize, len: usize) -> Self {
        Episode {
            obs_dim,
            goal_dim,
            action_dim,
            len: 0,
            obs: Vec::with_capacity((len + 1) * obs_dim),
            achieved: Vec::with_capacity((len + 1) * goal_dim),
            goal: Vec::with_capacity(goal_dim),
            actions: Vec::with_capacity(len * action_dim),
            sources: Vec::with_capacity(len),
            success: false,
        }
    }

    /// Whether the array lengths agree with the widths and `len`.
    pub fn is_consistent(&self) -> bool {
        self.obs.len() == (self.len + 1) * self.obs_dim
            && self.achieved.len() == (self.len + 1) * self.goal_dim
            && self.goal.len() == self.goal_dim
            && self.actions.len() == self.len * self.action_dim
            && (self.sources.is_empty() || self.sources.len() == self.len)
    }

    /// Observation row `t`.
    pub fn obs_at(&self, t: usize) -> &[f32] {
        &self.obs[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    /// Achieved-goal row `t`.
    pub fn achieved_at(&self, t: usize) -> &[f32] {
        &self.achieved[t * self.goal_dim..(t + 1) * self.goal_dim]
    }
}
