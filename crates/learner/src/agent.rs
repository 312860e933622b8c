//! The agent seam: what a learning agent is to the rest of qmp.
//!
//! The learner, checkpoints, the weights it publishes and HGG's planning
//! see an agent only through [`Agent`]: it acts through the [`Policy`]s it
//! hands out (an actor with the critic that scores QMP's candidates), it
//! updates from a replay [`Batch`], and it lists its networks and
//! optimisers by name for checkpoints. [`build`] is the one registration:
//! DDPG ([`crate::Ddpg`]) and TD3 ([`crate::Td3`]) today; another agent is
//! a file of its own and a line there.
//!
//! What it is not: exploration. Behaviour policies (noise, random actions,
//! the Q-switch) live with the actors, which see only the policies.

use qmp_nets::{Adam, InputNormalizer, Mlp, Policy};
use qmp_proto::AgentKind;
use rand::Rng;

use crate::config::LearnerConfig;
use crate::ddpg::{Ddpg, Result, UpdateStats};
use crate::replay::Batch;
use crate::td3::Td3;

/// A learning agent: networks, their optimisers and their update.
pub trait Agent: Send + Sync {
    /// Which agent this is.
    fn kind(&self) -> AgentKind;

    /// The input statistics every network normalises with.
    fn norm(&self) -> &InputNormalizer;

    /// The input statistics, to be updated from stored episodes.
    fn norm_mut(&mut self) -> &mut InputNormalizer;

    /// One gradient step on `batch`. `rng` is the learner's (agents that
    /// draw noise draw it there, so that a checkpoint resumes them exactly).
    fn update(&mut self, batch: &Batch, rng: &mut dyn rand::RngCore) -> Result<UpdateStats>;

    /// Moves the target networks toward the online ones (after each round
    /// of updates).
    fn update_targets(&mut self) -> Result<()>;

    /// The online actor and the critic that scores actions, with the
    /// current statistics: test episodes, exported policies, HGG's values.
    fn policy(&self) -> Policy;

    /// The target actor and that critic: what QMP-HER's behaviour acts with.
    fn target_policy(&self) -> Policy;

    /// Gradient updates so far.
    fn updates(&self) -> u64;

    /// Every network, by a name unique within the agent (checkpoints).
    fn nets(&self) -> Vec<(&'static str, &Mlp)>;

    /// Every network, mutably, in the order of [`Agent::nets`].
    fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)>;

    /// Every optimiser, by name.
    fn optimisers(&self) -> Vec<(&'static str, &Adam)>;

    /// Every optimiser, mutably, in the order of [`Agent::optimisers`].
    fn optimisers_mut(&mut self) -> Vec<(&'static str, &mut Adam)>;
}

/// A fresh agent of the configuration's kind (`agent`) for these widths.
pub fn build<R: Rng>(
    obs_dim: usize,
    goal_dim: usize,
    action_dim: usize,
    config: &LearnerConfig,
    rng: &mut R,
) -> Result<Box<dyn Agent>> {
    Ok(match config.agent {
        AgentKind::Ddpg => Box::new(Ddpg::new(obs_dim, goal_dim, action_dim, config, rng)?),
        AgentKind::Td3 => Box::new(Td3::new(obs_dim, goal_dim, action_dim, config, rng)?),
    })
}
