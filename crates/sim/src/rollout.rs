//! Running one whole episode with a policy (experts, renders, evaluation).

use crate::env::{FetchEnv, GoalObs, SimError, goal_distance};

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Success at the last step (the paper's criterion).
    pub success: bool,
    /// Distance between achieved and desired goal at the last step.
    pub final_distance: f32,
    /// Steps taken.
    pub steps: usize,
}

/// Resets `env` with `seed` and runs `policy` for a full episode, calling
/// `observe` after the reset and after every step.
pub fn run_episode(
    env: &mut FetchEnv,
    seed: u64,
    mut policy: impl FnMut(&GoalObs) -> [f32; 4],
    mut observe: impl FnMut(&FetchEnv),
) -> Result<Outcome, SimError> {
    let mut obs = env.reset(seed);
    observe(env);
    let len = env.spec().episode_len;
    let mut success = false;
    for _ in 0..len {
        let step = env.step(&policy(&obs))?;
        observe(env);
        success = step.is_success;
        obs = step.obs;
        if step.done {
            break;
        }
    }
    Ok(Outcome {
        success,
        final_distance: goal_distance(&obs.achieved_goal, &obs.desired_goal),
        steps: env.elapsed(),
    })
}
