//! The learner: DDPG + Hindsight Experience Replay, as the QMP-HER paper ran it.
//!
//! What it is: the hyperparameters ([`LearnerConfig`]), episodic replay with
//! HER relabelling and energy prioritisation ([`replay`]), the agent seam
//! ([`Agent`]) with DDPG ([`Ddpg`]) and TD3 ([`Td3`]) behind it, the learner that stores episodes and trains
//! ([`learner`]), a run of the paper's protocol with its cycle accounting
//! ([`run`]) and checkpoints ([`checkpoint`]), HGG's and G-HGG's goal
//! generation from the replay ([`goals`]), and the distributed learner
//! role, the edge where its messages cross the network ([`net`]).
//! What it is not: acting. Episodes come in as plain values from whoever
//! collected them (the embedded loop or remote actors); this crate never
//! imports the actor's.

#![forbid(unsafe_code)]

pub mod agent;
pub mod checkpoint;
pub mod config;
pub mod ddpg;
pub mod goals;
pub mod learner;
pub mod net;
pub mod replay;
pub mod run;
pub mod td3;

pub use agent::Agent;
pub use config::{LearnerConfig, Prioritization};
pub use ddpg::{Ddpg, UpdateStats};
pub use goals::{GoalDistance, Goals, Plan, Target, TargetPairs};
pub use replay::{Batch, ReplayBuffer};
pub use run::{Observer, Phase, Quiet, Received, Run, StartOptions, Tester, TrainError};
pub use td3::Td3;
