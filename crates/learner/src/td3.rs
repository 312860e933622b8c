//! TD3 (Fujimoto, van Hoof and Meger 2018, "Addressing Function
//! Approximation Error in Actor-Critic Methods") in the HER paper's setting:
//! twin critics whose smaller target value makes the TD target, target
//! policy smoothing (clipped Gaussian noise on the target actor's actions),
//! and an actor updated every `td3_policy_delay` critic updates against the
//! first critic. Everything else is DDPG's as configured: Adam rates, the
//! action penalty, the clipped TD targets, Polyak targets updated once per
//! round of updates.
//!
//! What crosses to actors is DDPG's: the actor with the first critic (the
//! critic the actor climbs). So QMP-TD3's switch ranks candidates by Q1,
//! exported policies and primitives have DDPG's layout, and the weights
//! message stays the same size. The twin minimum is a pessimistic value for
//! the TD target; the switch only compares candidates in one state, where
//! Q1 is what the actor itself is trained to maximise.

use candle_core::Tensor;
use qmp_nets::{Adam, InputNormalizer, Mlp, Policy};
use qmp_proto::AgentKind;
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::agent::Agent;
use crate::config::LearnerConfig;
use crate::ddpg::{
    Hyper, Result, UpdateStats, acting_policy, actor_gradients, fresh_actor, fresh_critic, inputs,
    regression_gradients, td_targets, tensor, to_vec,
};
use crate::replay::Batch;

/// A new actor with its loss and mean Q.
type ActorStep = (Mlp, f32, f32);

/// The TD3 agent.
#[derive(Clone, Debug)]
pub struct Td3 {
    /// Online actor.
    pub actor: Mlp,
    /// The first online critic: the actor's objective, and what actors rank with.
    pub critic1: Mlp,
    /// The second online critic.
    pub critic2: Mlp,
    /// Target actor.
    pub actor_target: Mlp,
    /// Target of the first critic.
    pub critic1_target: Mlp,
    /// Target of the second critic.
    pub critic2_target: Mlp,
    /// Actor optimiser.
    pub actor_opt: Adam,
    /// First critic's optimiser (its step count is the agent's update count).
    pub critic1_opt: Adam,
    /// Second critic's optimiser.
    pub critic2_opt: Adam,
    /// Input statistics.
    pub norm: InputNormalizer,
    hp: Hyper,
    polyak: f32,
    policy_delay: u64,
    target_noise: f32,
    noise_clip: f32,
}

impl Td3 {
    /// Fresh networks (Xavier) for the given widths; targets start as copies.
    pub fn new<R: Rng>(
        obs_dim: usize,
        goal_dim: usize,
        action_dim: usize,
        config: &LearnerConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let input = obs_dim + goal_dim;
        let actor = fresh_actor(input, action_dim, config, rng)?;
        let critic1 = fresh_critic(input, action_dim, config, rng)?;
        let critic2 = fresh_critic(input, action_dim, config, rng)?;
        Ok(Td3 {
            actor_opt: Adam::new(&actor, config.actor_lr),
            critic1_opt: Adam::new(&critic1, config.critic_lr),
            critic2_opt: Adam::new(&critic2, config.critic_lr),
            actor_target: actor.clone(),
            critic1_target: critic1.clone(),
            critic2_target: critic2.clone(),
            actor,
            critic1,
            critic2,
            norm: InputNormalizer::new(obs_dim, goal_dim),
            hp: Hyper {
                gamma: config.gamma,
                action_l2: config.action_l2,
                clip_target: config.clip_target,
                in_dim: input,
                action_dim,
                parallel: config.threads > 1,
            },
            polyak: config.polyak,
            policy_delay: config.td3_policy_delay,
            target_noise: config.td3_target_noise,
            noise_clip: config.td3_noise_clip,
        })
    }

    /// The TD targets: `r + gamma * min(Q1', Q2')` at the target actor's
    /// smoothed action `clip(pi'(s') + clip(noise, -c, c), -1, 1)`.
    fn targets(&self, x_next: &Tensor, rewards: &[f32], rng: &mut dyn rand::RngCore) -> Result<Vec<f32>> {
        let pi_next = tensor(self.smoothed_actions(x_next, rng)?, rewards.len(), self.hp.action_dim)?;
        let xa_next = Tensor::cat(&[x_next, &pi_next], 1)?;
        let q1 = to_vec(&self.critic1_target.forward(&xa_next)?)?;
        let q2 = to_vec(&self.critic2_target.forward(&xa_next)?)?;
        let q_next: Vec<f32> = q1.iter().zip(&q2).map(|(a, b)| a.min(*b)).collect();
        Ok(td_targets(rewards, &q_next, self.hp.gamma, self.hp.clip_target))
    }
}

impl Td3 {
    /// The target actor's actions at `x_next` with clipped Gaussian noise,
    /// kept inside the action box.
    fn smoothed_actions(&self, x_next: &Tensor, rng: &mut dyn rand::RngCore) -> Result<Vec<f32>> {
        let mut pi_next = to_vec(&self.actor_target.forward(x_next)?)?;
        if self.target_noise > 0.0 {
            let normal = Normal::new(0.0f32, self.target_noise).expect("validated: a finite std >= 0");
            for a in &mut pi_next {
                let e = normal.sample(rng).clamp(-self.noise_clip, self.noise_clip);
                *a = (*a + e).clamp(-1.0, 1.0);
            }
        }
        Ok(pi_next)
    }
}

impl Agent for Td3 {
    fn kind(&self) -> AgentKind {
        AgentKind::Td3
    }

    fn norm(&self) -> &InputNormalizer {
        &self.norm
    }

    fn norm_mut(&mut self) -> &mut InputNormalizer {
        &mut self.norm
    }

    /// Both critics toward the shared targets and, every `policy_delay`
    /// steps, the actor against the first critic as it was before the step.
    /// With `threads > 1` the second critic's half runs on its own thread.
    fn update(&mut self, batch: &Batch, rng: &mut dyn rand::RngCore) -> Result<UpdateStats> {
        let n = batch.len();
        let x = inputs(&self.norm, &batch.obs, &batch.goals)?;
        let x_next = inputs(&self.norm, &batch.next_obs, &batch.goals)?;
        let a = tensor(batch.actions.clone(), n, self.hp.action_dim)?;
        let y = self.targets(&x_next, &batch.rewards, rng)?;
        let actor_step = (self.critic1_opt.t + 1).is_multiple_of(self.policy_delay);
        let hp = self.hp;
        let Td3 {
            actor,
            critic1,
            critic2,
            actor_opt,
            critic1_opt,
            critic2_opt,
            ..
        } = self;
        let (old_actor, old_critic1, old_critic2) = (&*actor, &*critic1, &*critic2);
        let (x1, y1, a2, x2, y2) = (&x, &y, a.clone(), x.clone(), y.clone());
        let mut first = move || -> Result<(Mlp, f32, Option<ActorStep>)> {
            let (grads, loss) = regression_gradients(old_critic1, x1, &a, y1)?;
            let new_critic1 = critic1_opt.step(old_critic1, &grads)?;
            let new_actor = if actor_step {
                let (grads, pi_loss, mean_q) = actor_gradients(old_actor, old_critic1, hp, x1)?;
                Some((actor_opt.step(old_actor, &grads)?, pi_loss, mean_q))
            } else {
                None
            };
            Ok((new_critic1, loss, new_actor))
        };
        let mut second = move || -> Result<(Mlp, f32)> {
            let (grads, loss) = regression_gradients(old_critic2, &x2, &a2, &y2)?;
            Ok((critic2_opt.step(old_critic2, &grads)?, loss))
        };
        let (first, second) = if hp.parallel {
            std::thread::scope(|s| {
                let c2 = s.spawn(second);
                let c1 = first();
                (c1, c2.join().expect("second critic's update thread panicked"))
            })
        } else {
            (first(), second())
        };
        let (new_critic1, loss1, new_actor) = first?;
        let (new_critic2, loss2) = second?;
        self.critic1 = new_critic1;
        self.critic2 = new_critic2;
        let mut stats = UpdateStats {
            q_loss: 0.5 * (loss1 + loss2),
            ..UpdateStats::default()
        };
        if let Some((new_actor, pi_loss, mean_q)) = new_actor {
            self.actor = new_actor;
            (stats.pi_loss, stats.mean_q, stats.actor_updates) = (pi_loss, mean_q, 1);
        }
        Ok(stats)
    }

    fn update_targets(&mut self) -> Result<()> {
        let tau = 1.0 - self.polyak;
        self.actor_target.polyak_from(&self.actor, tau)?;
        self.critic1_target.polyak_from(&self.critic1, tau)?;
        self.critic2_target.polyak_from(&self.critic2, tau)
    }

    fn policy(&self) -> Policy {
        acting_policy(&self.actor, &self.critic1, &self.norm)
    }

    fn target_policy(&self) -> Policy {
        acting_policy(&self.actor_target, &self.critic1, &self.norm)
    }

    fn updates(&self) -> u64 {
        self.critic1_opt.t
    }

    fn nets(&self) -> Vec<(&'static str, &Mlp)> {
        vec![
            ("actor", &self.actor),
            ("critic", &self.critic1),
            ("critic 2", &self.critic2),
            ("target actor", &self.actor_target),
            ("target critic", &self.critic1_target),
            ("target critic 2", &self.critic2_target),
        ]
    }

    fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)> {
        vec![
            ("actor", &mut self.actor),
            ("critic", &mut self.critic1),
            ("critic 2", &mut self.critic2),
            ("target actor", &mut self.actor_target),
            ("target critic", &mut self.critic1_target),
            ("target critic 2", &mut self.critic2_target),
        ]
    }

    fn optimisers(&self) -> Vec<(&'static str, &Adam)> {
        vec![
            ("actor", &self.actor_opt),
            ("critic", &self.critic1_opt),
            ("critic 2", &self.critic2_opt),
        ]
    }

    fn optimisers_mut(&mut self) -> Vec<(&'static str, &mut Adam)> {
        vec![
            ("actor", &mut self.actor_opt),
            ("critic", &mut self.critic1_opt),
            ("critic 2", &mut self.critic2_opt),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddpg::tests::toy_batch;
    use rand::SeedableRng;

    fn config() -> LearnerConfig {
        LearnerConfig {
            agent: AgentKind::Td3,
            hidden: vec![32, 32],
            gamma: 0.0,
            action_l2: 0.0,
            ..LearnerConfig::default()
        }
    }

    #[test]
    fn the_critics_learn_and_the_actor_follows_the_first() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut agent = Td3::new(3, 1, 1, &config(), &mut rng).unwrap();
        let first = agent.update(&toy_batch(128, &mut rng), &mut rng).unwrap();
        let mut last = first;
        for _ in 0..400 {
            last = agent.update(&toy_batch(128, &mut rng), &mut rng).unwrap();
            agent.update_targets().unwrap();
        }
        assert!(last.q_loss < 0.5 * first.q_loss, "{first:?} -> {last:?}");
        let policy = agent.policy();
        let acts = policy.act(&[0.1, 0.2, 0.3, -0.5, 0.0, 0.5], &[0.0, 0.0]).unwrap();
        assert!(acts.iter().all(|&a| a > 0.5), "actor learned a > 0: {acts:?}");
    }

    #[test]
    fn the_actor_waits_for_the_delay_and_the_critics_do_not() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let cfg = LearnerConfig {
            td3_policy_delay: 3,
            ..config()
        };
        let mut agent = Td3::new(3, 1, 1, &cfg, &mut rng).unwrap();
        let mut updated = Vec::new();
        for _ in 0..6 {
            let (actor, critic2) = (agent.actor.clone(), agent.critic2.clone());
            let s = agent.update(&toy_batch(16, &mut rng), &mut rng).unwrap();
            let moved = |a: &Mlp, b: &Mlp| a.to_state().unwrap() != b.to_state().unwrap();
            assert!(moved(&critic2, &agent.critic2), "the second critic learns every step");
            assert_eq!(moved(&actor, &agent.actor), s.actor_updates == 1);
            updated.push(s.actor_updates);
        }
        assert_eq!(updated, [0, 0, 1, 0, 0, 1]);
        assert_eq!(agent.updates(), 6);
    }

    #[test]
    fn targets_take_the_smaller_critic_and_smoothed_actions_stay_in_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let cfg = LearnerConfig {
            gamma: 0.5,
            clip_target: false,
            td3_target_noise: 0.0,
            ..config()
        };
        let agent = Td3::new(3, 1, 1, &cfg, &mut rng).unwrap();
        let b = toy_batch(64, &mut rng);
        let x_next = inputs(&agent.norm, &b.next_obs, &b.goals).unwrap();
        let y = agent.targets(&x_next, &b.rewards, &mut rng).unwrap();
        let pi = agent.actor_target.forward(&x_next).unwrap();
        let xa = Tensor::cat(&[&x_next, &pi], 1).unwrap();
        let q1 = to_vec(&agent.critic1_target.forward(&xa).unwrap()).unwrap();
        let q2 = to_vec(&agent.critic2_target.forward(&xa).unwrap()).unwrap();
        for i in 0..64 {
            let want = b.rewards[i] + 0.5 * q1[i].min(q2[i]);
            assert!((y[i] - want).abs() < 1e-6, "{} vs {want}", y[i]);
        }
        // Noise moves the actions by at most the clip, and never out of the box.
        let noisy = LearnerConfig {
            td3_target_noise: 5.0,
            td3_noise_clip: 0.3,
            ..cfg
        };
        let noisy = Td3 {
            target_noise: noisy.td3_target_noise,
            noise_clip: noisy.td3_noise_clip,
            ..agent.clone()
        };
        let plain = to_vec(&pi).unwrap();
        let smoothed = noisy.smoothed_actions(&x_next, &mut rng).unwrap();
        assert!(smoothed.iter().all(|a| (-1.0..=1.0).contains(a)));
        assert!(smoothed.iter().zip(&plain).all(|(s, p)| (s - p).abs() <= 0.3 + 1e-6));
        assert!(
            smoothed.iter().zip(&plain).any(|(s, p)| (s - p).abs() > 0.1),
            "the noise is there"
        );
    }
}
