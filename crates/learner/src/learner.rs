//! The learner role: takes finished episodes, keeps replay, trains.

use qmp_proto::EnvShape;
use qmp_proto::Episode;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::agent::{self, Agent};
use crate::config::LearnerConfig;
use crate::ddpg::UpdateStats;
use crate::replay::{ReplayBuffer, ReplayError};

/// Errors of the learner.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The networks failed.
    #[error(transparent)]
    Net(#[from] qmp_nets::NetError),
    /// An episode did not fit the buffer.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// HGG's goal generation failed.
    #[error("goal generation: {0}")]
    Goals(String),
}

/// Replay, agent and the sampling RNG.
pub struct Learner {
    /// The agent being trained (the configuration's `agent`).
    pub agent: Box<dyn Agent>,
    /// Experience.
    pub replay: ReplayBuffer,
    /// Hyperparameters.
    pub config: LearnerConfig,
    /// The environment's widths, episode length and success distance.
    pub spec: EnvShape,
    /// Sampling randomness.
    pub rng: ChaCha8Rng,
}

impl Learner {
    /// A fresh learner for environments of shape `spec`.
    pub fn new(spec: EnvShape, config: LearnerConfig, seed: u64) -> Result<Self, LearnError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let agent = agent::build(spec.obs_dim, spec.goal_dim, spec.action_dim, &config, &mut rng)?;
        let replay = ReplayBuffer::new(
            spec.obs_dim,
            spec.goal_dim,
            spec.action_dim,
            spec.episode_len,
            config.buffer_episodes,
        );
        Ok(Learner {
            agent,
            replay,
            config,
            spec,
            rng,
        })
    }

    /// The sparse reward, as HER recomputes it on relabelled goals: 0
    /// within `threshold` of the goal (Euclidean), -1 elsewhere; for goals
    /// of width 3 the same float as `qmp_sim::compute_reward`.
    fn reward(threshold: f32) -> impl Fn(&[f32], &[f32]) -> f32 {
        move |a: &[f32], g: &[f32]| {
            let d = a.iter().zip(g).fold(0.0f32, |s, (x, y)| s + (x - y).powi(2)).sqrt();
            -((d > threshold) as u8 as f32)
        }
    }

    /// Stores an episode and updates the input statistics from relabelled
    /// transitions of it (as the reference does after every stored episode).
    pub fn store(&mut self, ep: &Episode) -> Result<(), LearnError> {
        let slot = self.replay.store(ep, self.config.energy_clip)?;
        let sample = self.replay.sample_episode(
            slot,
            self.spec.episode_len,
            self.config.relabel_prob,
            Self::reward(self.spec.threshold),
            &mut self.rng,
        );
        let norm = self.agent.norm_mut();
        norm.obs.update(&sample.obs);
        norm.goal.update(&sample.goals);
        Ok(())
    }

    /// `batches_per_episode` updates, then one target update; mean
    /// statistics (the actor's over the steps that updated it).
    pub fn train(&mut self) -> Result<UpdateStats, LearnError> {
        let n = self.config.batches_per_episode;
        let mut sum = UpdateStats::default();
        for _ in 0..n {
            let batch = self.replay.sample(
                self.config.batch_size,
                self.config.relabel_prob,
                self.config.prioritization,
                Self::reward(self.spec.threshold),
                &mut self.rng,
            );
            let s = self.agent.update(&batch, &mut self.rng)?;
            sum.q_loss += s.q_loss;
            if s.actor_updates > 0 {
                sum.pi_loss += s.pi_loss;
                sum.mean_q += s.mean_q;
                sum.actor_updates += s.actor_updates;
            }
        }
        self.agent.update_targets()?;
        let k = n.max(1) as f32;
        let ka = sum.actor_updates.max(1) as f32;
        Ok(UpdateStats {
            q_loss: sum.q_loss / k,
            pi_loss: sum.pi_loss / ka,
            mean_q: sum.mean_q / ka,
            actor_updates: sum.actor_updates,
        })
    }
}
