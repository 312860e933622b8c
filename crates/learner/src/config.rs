//! The learner's hyperparameters and the training protocol in one struct;
//! the defaults are the paper's. Its keys sit at the top level of a task's
//! TOML file, next to the actor's (the `qmp` CLI reads the file and gives
//! each role its part).

use qmp_proto::invalid::check;
use qmp_proto::{AgentKind, InvalidKey};
use serde::{Deserialize, Serialize};

/// How episodes are drawn from replay.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prioritization {
    /// Every stored episode equally likely.
    Uniform,
    /// Episodes in proportion to the block's trajectory energy (the reference default).
    Energy,
}

/// The agent's hyperparameters (DDPG + HER by default) and the training protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// The learning agent (`ddpg`, `td3`).
    pub agent: AgentKind,
    /// Hidden layer widths of actor and critic.
    pub hidden: Vec<usize>,
    /// Actor learning rate (Adam).
    pub actor_lr: f32,
    /// Critic learning rate (Adam).
    pub critic_lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Target networks: `target = polyak * target + (1 - polyak) * online`.
    pub polyak: f32,
    /// Weight of the mean squared action in the actor loss.
    pub action_l2: f32,
    /// Clip TD targets to `[-1 / (1 - gamma), 0]`.
    pub clip_target: bool,
    /// Transitions per gradient batch.
    pub batch_size: usize,
    /// Replay capacity, in episodes.
    pub buffer_episodes: usize,
    /// Probability that a sampled transition's goal is replaced by a future achieved goal.
    pub relabel_prob: f32,
    /// Episode prioritisation.
    pub prioritization: Prioritization,
    /// Per-transition clip of the energy increase (energy prioritisation).
    pub energy_clip: f32,
    /// Episodes per cycle (the paper's "policy update").
    pub episodes_per_cycle: usize,
    /// Gradient batches after each stored episode.
    pub batches_per_episode: usize,
    /// Environment steps of uniform random actions before training starts.
    pub warmup_steps: usize,
    /// Deterministic test episodes after each cycle.
    pub test_episodes: usize,
    /// HGG and G-HGG (`--method hgg|g-hgg`): weight `c` of the initial-state
    /// distance in the matching cost (the authors' `--hgg_c`).
    pub hgg_c: f32,
    /// HGG: Lipschitz constant `L` of the value term (`--hgg_L`).
    pub hgg_lipschitz: f32,
    /// HGG: the most recent trajectories (that moved the block over 1 cm)
    /// offered to the matching (`--hgg_pool_size`).
    pub hgg_pool: usize,
    /// HGG: std of the Gaussian noise on x and y of each generated goal, metres.
    pub hgg_goal_noise: f32,
    /// HGG: stop generating goals for good once more than this fraction of
    /// them lie within the task's threshold of fresh target goals
    /// (`--stop_hgg_threshold`; above 1: never).
    pub hgg_stop: f32,
    /// G-HGG: nodes of the distance grid along x, y and z (`--n_x --n_y --n_z`).
    pub hgg_grid: [usize; 3],
    /// TD3: critic updates per actor update (the actor's delay).
    pub td3_policy_delay: u64,
    /// TD3: std of the Gaussian noise on the target actor's actions (target
    /// policy smoothing), in action units.
    pub td3_target_noise: f32,
    /// TD3: that noise is clipped to `[-td3_noise_clip, td3_noise_clip]`.
    pub td3_noise_clip: f32,
    /// Threads for an update: 2 computes critic and actor gradients in parallel
    /// (right when nothing else runs during updates, as in the embedded trainer);
    /// 1 keeps the learner on one core next to actors.
    pub threads: usize,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            agent: AgentKind::Ddpg,
            hidden: vec![256, 256, 256],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            gamma: 0.98,
            polyak: 0.95,
            action_l2: 1.0,
            clip_target: true,
            batch_size: 256,
            buffer_episodes: 10_000,
            relabel_prob: 0.8,
            prioritization: Prioritization::Energy,
            energy_clip: 0.5,
            episodes_per_cycle: 50,
            batches_per_episode: 20,
            warmup_steps: 10_000,
            test_episodes: 100,
            threads: 2,
            hgg_c: 3.0,
            hgg_lipschitz: 5.0,
            hgg_pool: 1000,
            hgg_goal_noise: 0.05,
            hgg_stop: 2.0,
            hgg_grid: [31, 31, 11],
            td3_policy_delay: 2,
            td3_target_noise: 0.2,
            td3_noise_clip: 0.5,
        }
    }
}

impl LearnerConfig {
    /// Checks every value against its range.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        self.validate_agent()?;
        self.validate_protocol()?;
        self.validate_hgg()
    }

    /// The networks and their updates.
    fn validate_agent(&self) -> Result<(), InvalidKey> {
        check(
            !self.hidden.is_empty() && self.hidden.iter().all(|&h| h > 0),
            "hidden",
            format!("{:?}", self.hidden),
            "at least one layer, every width > 0",
        )?;
        check(
            self.actor_lr > 0.0 && self.actor_lr.is_finite(),
            "actor_lr",
            self.actor_lr,
            "must be > 0",
        )?;
        check(
            self.critic_lr > 0.0 && self.critic_lr.is_finite(),
            "critic_lr",
            self.critic_lr,
            "must be > 0",
        )?;
        check(
            (0.0..1.0).contains(&self.gamma),
            "gamma",
            self.gamma,
            "must be in [0, 1)",
        )?;
        check(
            (0.0..=1.0).contains(&self.polyak),
            "polyak",
            self.polyak,
            "must be in [0, 1]",
        )?;
        check(
            self.action_l2 >= 0.0 && self.action_l2.is_finite(),
            "action_l2",
            self.action_l2,
            "must be >= 0",
        )?;
        check(
            self.td3_policy_delay > 0,
            "td3_policy_delay",
            self.td3_policy_delay,
            "must be > 0",
        )?;
        check(
            self.td3_target_noise >= 0.0 && self.td3_target_noise.is_finite(),
            "td3_target_noise",
            self.td3_target_noise,
            "must be >= 0",
        )?;
        check(
            self.td3_noise_clip >= 0.0 && self.td3_noise_clip.is_finite(),
            "td3_noise_clip",
            self.td3_noise_clip,
            "must be >= 0",
        )
    }

    /// Replay, cycles and threads.
    fn validate_protocol(&self) -> Result<(), InvalidKey> {
        check(self.batch_size > 0, "batch_size", self.batch_size, "must be > 0")?;
        check(
            self.buffer_episodes > 0,
            "buffer_episodes",
            self.buffer_episodes,
            "must be > 0",
        )?;
        check(
            (0.0..=1.0).contains(&self.relabel_prob),
            "relabel_prob",
            self.relabel_prob,
            "must be in [0, 1]",
        )?;
        check(self.energy_clip > 0.0, "energy_clip", self.energy_clip, "must be > 0")?;
        check(
            self.episodes_per_cycle > 0,
            "episodes_per_cycle",
            self.episodes_per_cycle,
            "must be > 0",
        )?;
        check(
            self.test_episodes > 0,
            "test_episodes",
            self.test_episodes,
            "must be > 0",
        )?;
        check(self.threads > 0, "threads", self.threads, "must be > 0")
    }

    /// HGG's and G-HGG's goal generation.
    fn validate_hgg(&self) -> Result<(), InvalidKey> {
        check(
            self.hgg_c >= 0.0 && self.hgg_c.is_finite(),
            "hgg_c",
            self.hgg_c,
            "must be >= 0",
        )?;
        check(
            self.hgg_lipschitz > 0.0 && self.hgg_lipschitz.is_finite(),
            "hgg_lipschitz",
            self.hgg_lipschitz,
            "must be > 0",
        )?;
        check(self.hgg_pool > 0, "hgg_pool", self.hgg_pool, "must be > 0")?;
        check(
            self.hgg_goal_noise >= 0.0 && self.hgg_goal_noise.is_finite(),
            "hgg_goal_noise",
            self.hgg_goal_noise,
            "must be >= 0",
        )?;
        check(
            self.hgg_stop >= 0.0 && self.hgg_stop.is_finite(),
            "hgg_stop",
            self.hgg_stop,
            "must be >= 0",
        )?;
        check(
            self.hgg_grid.iter().all(|&n| (2..=101).contains(&n)),
            "hgg_grid",
            format!("{:?}", self.hgg_grid),
            "2 to 101 nodes per axis",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let c = LearnerConfig::default();
        assert_eq!(
            (c.gamma, c.polyak, c.relabel_prob, c.batch_size),
            (0.98, 0.95, 0.8, 256)
        );
        assert_eq!(
            (
                c.episodes_per_cycle,
                c.batches_per_episode,
                c.warmup_steps,
                c.test_episodes
            ),
            (50, 20, 10_000, 100)
        );
        c.validate().unwrap();
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        for (c, key) in [
            (
                LearnerConfig {
                    gamma: 1.5,
                    ..Default::default()
                },
                "`gamma`",
            ),
            (
                LearnerConfig {
                    batch_size: 0,
                    ..Default::default()
                },
                "`batch_size`",
            ),
            (
                LearnerConfig {
                    hidden: vec![],
                    ..Default::default()
                },
                "`hidden`",
            ),
        ] {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }
}
