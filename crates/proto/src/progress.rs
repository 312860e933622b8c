//! One row of a run's progress table (`progress.csv`): what a cycle did.

use serde::{Deserialize, Serialize};

use crate::Method;

/// One completed cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgressRow {
    /// Cycle number, from 1.
    pub cycle: u64,
    /// Training episodes so far (warm-up included).
    pub episodes: u64,
    /// Environment steps so far (warm-up included, test episodes excluded).
    pub env_steps: u64,
    /// Deterministic test success rate after the cycle.
    pub success_rate: f64,
    /// Mean critic loss over the cycle's updates.
    pub q_loss: f64,
    /// Mean actor loss.
    pub pi_loss: f64,
    /// Mean Q of the actor's actions.
    pub mean_q: f64,
    /// Wall seconds of the cycle (HGG's planning, collection, updates, tests).
    pub seconds: f64,
    /// Share of executed actions per source (QMP diagnostics), by name.
    pub shares: Vec<(String, f64)>,
    /// HGG and G-HGG: mean distance from the cycle's generated goals to the
    /// task's target goals (the curriculum's progress); `None` for other
    /// methods. (Always written: checkpoints hold rows as bincode, which
    /// cannot skip a field; `default` reads JSON rows written before it.)
    #[serde(default)]
    pub goal_distance: Option<f64>,
}

/// The learner's answer to a progress query (JSON at `qmp/<run>/progress`):
/// what the run is and the cycles it has completed (after `since`, when asked).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgressReply {
    /// Task name.
    pub task: String,
    /// The training method.
    pub method: Method,
    /// Completed cycles, in order.
    pub rows: Vec<ProgressRow>,
}
