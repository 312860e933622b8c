//! The Fetch manipulation tasks of the QMP-HER paper, simulated with rapier3d.
//!
//! What it is: five goal-conditioned tasks ([`Task`]) behind a Gymnasium-like
//! API ([`FetchEnv`]), a batch of environments ([`VecEnv`]), and a scripted
//! expert per task ([`expert`]) that proves each task can be solved, and one
//! frame of the scene as pixels ([`render`]).
//! What it is not: a learner, nor an image encoder (GIF and PNG are the CLI's).

#![forbid(unsafe_code)]

pub mod env;
pub mod expert;
pub mod lift;
pub mod physics;
pub mod render;
pub mod rollout;
pub mod sampling;
pub mod scene;
pub mod task;
pub mod vec_env;

pub use env::{FetchEnv, GoalObs, SimError, Snapshot, Step, compute_reward, goal_distance};
pub use physics::Physics;
pub use rollout::{Outcome, run_episode};
pub use task::{Task, TaskSpec};
pub use vec_env::VecEnv;
