//! DDPG + Hindsight Experience Replay, as the QMP-HER paper ran it.
//!
//! What it is: the hyperparameters ([`Config`]), episodic replay with HER
//! relabelling and energy prioritisation ([`replay`]), the DDPG agent and its
//! update ([`Ddpg`]), the learner role that stores episodes and trains
//! ([`learner`]), and the embedded training loop of the paper's protocol
//! ([`trainer`]) with checkpoints ([`checkpoint`]).
//! What it is not: a transport. Episodes come in and weights go out as plain
//! values; the distributed roles wrap this crate.

pub mod checkpoint;
pub mod config;
pub mod ddpg;
pub mod learner;

pub mod replay;
pub mod trainer;

pub use config::{Config, ConfigError, Prioritization};
pub use ddpg::{Ddpg, UpdateStats};
pub use replay::{Batch, ReplayBuffer};
pub use trainer::{Method, Received, Run, TrainError, TrainOptions};
