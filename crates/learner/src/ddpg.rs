//! The DDPG agent: actor, critic, their targets and optimisers, the input
//! normaliser, and the update of the paper (SPEC section 3); the gradient
//! pieces TD3 shares with it.

use candle_core::{Device, Tensor};
use qmp_nets::{Activation, Adam, Grads, InputNormalizer, Mlp, Policy};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::agent::Agent;
use crate::config::LearnerConfig;
use crate::replay::Batch;

/// Result alias for tensor work.
pub type Result<T> = std::result::Result<T, qmp_nets::NetError>;

/// Losses and values of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Critic loss: mean squared TD error.
    pub q_loss: f32,
    /// Actor loss: `-mean Q(s, pi(s)) + action_l2 * mean(pi^2)`.
    pub pi_loss: f32,
    /// Mean Q of the actor's actions.
    pub mean_q: f32,
    /// Actor updates among the steps (1 a step for DDPG; TD3 updates its
    /// actor every `td3_policy_delay` steps). `pi_loss` and `mean_q` are
    /// those of these updates.
    pub actor_updates: u32,
}

/// The learning agent.
#[derive(Clone, Debug)]
pub struct Ddpg {
    /// Online actor.
    pub actor: Mlp,
    /// Online critic.
    pub critic: Mlp,
    /// Target actor.
    pub actor_target: Mlp,
    /// Target critic.
    pub critic_target: Mlp,
    /// Actor optimiser.
    pub actor_opt: Adam,
    /// Critic optimiser.
    pub critic_opt: Adam,
    /// Input statistics.
    pub norm: InputNormalizer,
    /// Observation width.
    pub obs_dim: usize,
    /// Goal width.
    pub goal_dim: usize,
    /// Action width.
    pub action_dim: usize,
    gamma: f32,
    polyak: f32,
    action_l2: f32,
    clip_target: bool,
    /// Compute critic and actor gradients on two threads.
    pub parallel: bool,
}

pub(crate) fn tensor(data: Vec<f32>, rows: usize, cols: usize) -> Result<Tensor> {
    Ok(Tensor::from_vec(data, (rows, cols), &Device::Cpu)?)
}

pub(crate) fn to_vec(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_vec1()?)
}

/// TD targets `r + gamma * q_next`, clipped to `[-1 / (1 - gamma), 0]` when `clip`.
pub fn td_targets(rewards: &[f32], q_next: &[f32], gamma: f32, clip: bool) -> Vec<f32> {
    let low = -1.0 / (1.0 - gamma);
    rewards
        .iter()
        .zip(q_next)
        .map(|(r, q)| {
            let y = r + gamma * q;
            if clip { y.clamp(low, 0.0) } else { y }
        })
        .collect()
}

/// The widths of a network from `input` through the configured hidden layers to `output`.
fn widths(input: usize, config: &LearnerConfig, output: usize) -> Vec<usize> {
    let mut s = vec![input];
    s.extend(&config.hidden);
    s.push(output);
    s
}

/// A fresh (Xavier) actor from `input` features to `action_dim` tanh actions.
pub(crate) fn fresh_actor<R: Rng>(input: usize, action_dim: usize, config: &LearnerConfig, rng: &mut R) -> Result<Mlp> {
    Mlp::new(&widths(input, config, action_dim), Activation::Tanh, rng)
}

/// A fresh (Xavier) critic of `input` features and an action, to one value.
pub(crate) fn fresh_critic<R: Rng>(
    input: usize,
    action_dim: usize,
    config: &LearnerConfig,
    rng: &mut R,
) -> Result<Mlp> {
    Mlp::new(&widths(input + action_dim, config, 1), Activation::Linear, rng)
}

impl Ddpg {
    /// Fresh networks (Xavier) for the given widths; targets start as copies.
    pub fn new<R: Rng>(
        obs_dim: usize,
        goal_dim: usize,
        action_dim: usize,
        config: &LearnerConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let actor = fresh_actor(obs_dim + goal_dim, action_dim, config, rng)?;
        let critic = fresh_critic(obs_dim + goal_dim, action_dim, config, rng)?;
        Ok(Ddpg {
            actor_opt: Adam::new(&actor, config.actor_lr),
            critic_opt: Adam::new(&critic, config.critic_lr),
            actor_target: actor.clone(),
            critic_target: critic.clone(),
            actor,
            critic,
            norm: InputNormalizer::new(obs_dim, goal_dim),
            obs_dim,
            goal_dim,
            action_dim,
            gamma: config.gamma,
            polyak: config.polyak,
            action_l2: config.action_l2,
            clip_target: config.clip_target,
            parallel: config.threads > 1,
        })
    }

    fn hyper(&self) -> Hyper {
        Hyper {
            gamma: self.gamma,
            action_l2: self.action_l2,
            clip_target: self.clip_target,
            in_dim: self.obs_dim + self.goal_dim,
            action_dim: self.action_dim,
            parallel: self.parallel,
        }
    }
}

/// `actor` proposing, `critic` scoring, both reading inputs through `norm`
/// (tensors are shared, so this is cheap).
pub(crate) fn acting_policy(actor: &Mlp, critic: &Mlp, norm: &InputNormalizer) -> Policy {
    Policy {
        actor: actor.clone(),
        critic: Some(critic.clone()),
        norm: norm.clone(),
    }
}

/// Normalised network inputs for rows of observations and goals.
pub(crate) fn inputs(norm: &InputNormalizer, obs: &[f32], goals: &[f32]) -> Result<Tensor> {
    let (obs_dim, goal_dim) = (norm.obs.dim(), norm.goal.dim());
    tensor(
        norm.normalize_batch(obs, goals),
        obs.len() / obs_dim,
        obs_dim + goal_dim,
    )
}

/// The scalars both halves of an update need.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Hyper {
    pub(crate) gamma: f32,
    pub(crate) action_l2: f32,
    pub(crate) clip_target: bool,
    pub(crate) in_dim: usize,
    pub(crate) action_dim: usize,
    pub(crate) parallel: bool,
}

/// Gradient of the mean squared TD error, and that loss.
#[allow(clippy::too_many_arguments)]
fn critic_gradients(
    critic: &Mlp,
    actor_target: &Mlp,
    critic_target: &Mlp,
    hp: Hyper,
    x: &Tensor,
    x_next: &Tensor,
    a: &Tensor,
    rewards: &[f32],
) -> Result<(Grads, f32)> {
    // TD targets from the target networks.
    let pi_next = actor_target.forward(x_next)?;
    let q_next = to_vec(&critic_target.forward(&Tensor::cat(&[x_next, &pi_next], 1)?)?)?;
    let y = td_targets(rewards, &q_next, hp.gamma, hp.clip_target);
    regression_gradients(critic, x, a, &y)
}

/// Gradient of the critic's mean squared error to the targets `y`, and that loss.
pub(crate) fn regression_gradients(critic: &Mlp, x: &Tensor, a: &Tensor, y: &[f32]) -> Result<(Grads, f32)> {
    let n = y.len();
    let nf = n as f32;
    let trace = critic.forward_trace(&Tensor::cat(&[x, a], 1)?)?;
    let q = to_vec(&trace.output)?;
    let err: Vec<f32> = q.iter().zip(y).map(|(q, y)| q - y).collect();
    let loss = err.iter().map(|e| e * e).sum::<f32>() / nf;
    let d_q = tensor(err.iter().map(|e| 2.0 * e / nf).collect(), n, 1)?;
    let (grads, _) = critic.backward(&trace, &d_q, true, false)?;
    Ok((grads.expect("asked for"), loss))
}

/// Gradient of `-mean Q(s, pi(s)) + action_l2 * mean(pi^2)` for the actor,
/// that loss and the mean Q.
pub(crate) fn actor_gradients(actor: &Mlp, critic: &Mlp, hp: Hyper, x: &Tensor) -> Result<(Grads, f32, f32)> {
    let n = x.dims()[0];
    let nf = n as f32;
    let trace = actor.forward_trace(x)?;
    let pi = &trace.output;
    let q_trace = critic.forward_trace(&Tensor::cat(&[x, pi], 1)?)?;
    let mean_q = q_trace.output.mean_all()?.to_scalar::<f32>()?;
    let d_q = Tensor::full(-1.0 / nf, (n, 1), &Device::Cpu)?;
    // Only the critic's input gradient: its weights are not trained here.
    let (_, d_in) = critic.backward(&q_trace, &d_q, false, true)?;
    let d_pi_q = d_in.expect("asked for").narrow(1, hp.in_dim, hp.action_dim)?;
    let l2_scale = hp.action_l2 / (nf * hp.action_dim as f32);
    let d_pi = (d_pi_q + (pi * (2.0 * l2_scale) as f64)?)?;
    let pi_l2 = pi.sqr()?.mean_all()?.to_scalar::<f32>()?;
    let (grads, _) = actor.backward(&trace, &d_pi, true, false)?;
    Ok((grads.expect("asked for"), -mean_q + hp.action_l2 * pi_l2, mean_q))
}

impl Agent for Ddpg {
    fn kind(&self) -> qmp_proto::AgentKind {
        qmp_proto::AgentKind::Ddpg
    }

    fn norm(&self) -> &InputNormalizer {
        &self.norm
    }

    fn norm_mut(&mut self) -> &mut InputNormalizer {
        &mut self.norm
    }

    /// One gradient step of critic and actor on `batch` (both gradients are
    /// taken with the critic as it was before the step, as the reference does).
    /// With `parallel`, the critic half (targets, TD error, critic backward,
    /// critic Adam) and the actor half (actor forward, critic input gradient,
    /// actor backward, actor Adam) run on two threads: they cost the same and
    /// share nothing but their inputs and the old critic.
    fn update(&mut self, batch: &Batch, _rng: &mut dyn rand::RngCore) -> Result<UpdateStats> {
        let n = batch.len();
        let x = inputs(&self.norm, &batch.obs, &batch.goals)?;
        let x_next = inputs(&self.norm, &batch.next_obs, &batch.goals)?;
        let a = tensor(batch.actions.clone(), n, self.action_dim)?;
        let hp = self.hyper();
        let Ddpg {
            actor,
            critic,
            actor_target,
            critic_target,
            actor_opt,
            critic_opt,
            ..
        } = self;
        let (old_actor, old_critic) = (&*actor, &*critic);
        let x_actor = x.clone(); // shares the data: tensors are reference-counted
        let mut critic_half = move || -> Result<(Mlp, f32)> {
            let (grads, loss) = critic_gradients(
                old_critic,
                actor_target,
                critic_target,
                hp,
                &x,
                &x_next,
                &a,
                &batch.rewards,
            )?;
            Ok((critic_opt.step(old_critic, &grads)?, loss))
        };
        let mut actor_half = move || -> Result<(Mlp, f32, f32)> {
            let (grads, pi_loss, mean_q) = actor_gradients(old_actor, old_critic, hp, &x_actor)?;
            Ok((actor_opt.step(old_actor, &grads)?, pi_loss, mean_q))
        };
        let (critic_part, actor_part) = if hp.parallel {
            std::thread::scope(|s| {
                let c = s.spawn(critic_half);
                let a = actor_half();
                (c.join().expect("critic update thread panicked"), a)
            })
        } else {
            (critic_half(), actor_half())
        };
        let (new_critic, q_loss) = critic_part?;
        let (new_actor, pi_loss, mean_q) = actor_part?;
        self.critic = new_critic;
        self.actor = new_actor;
        Ok(UpdateStats {
            q_loss,
            pi_loss,
            mean_q,
            actor_updates: 1,
        })
    }

    /// Polyak-averages the targets toward the online networks.
    fn update_targets(&mut self) -> Result<()> {
        let tau = 1.0 - self.polyak;
        self.actor_target.polyak_from(&self.actor, tau)?;
        self.critic_target.polyak_from(&self.critic, tau)
    }

    /// The online actor and critic with the current statistics (what test
    /// episodes and exported policies use). Cheap: tensors are shared.
    fn policy(&self) -> Policy {
        acting_policy(&self.actor, &self.critic, &self.norm)
    }

    /// The target actor with the online critic (QMP's behaviour: the target
    /// actor proposes, the critic scores).
    fn target_policy(&self) -> Policy {
        acting_policy(&self.actor_target, &self.critic, &self.norm)
    }

    fn updates(&self) -> u64 {
        self.critic_opt.t
    }

    fn nets(&self) -> Vec<(&'static str, &Mlp)> {
        vec![
            ("actor", &self.actor),
            ("critic", &self.critic),
            ("target actor", &self.actor_target),
            ("target critic", &self.critic_target),
        ]
    }

    fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)> {
        vec![
            ("actor", &mut self.actor),
            ("critic", &mut self.critic),
            ("target actor", &mut self.actor_target),
            ("target critic", &mut self.critic_target),
        ]
    }

    fn optimisers(&self) -> Vec<(&'static str, &Adam)> {
        vec![("actor", &self.actor_opt), ("critic", &self.critic_opt)]
    }

    fn optimisers_mut(&mut self) -> Vec<(&'static str, &mut Adam)> {
        vec![("actor", &mut self.actor_opt), ("critic", &mut self.critic_opt)]
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn td_targets_are_clipped_to_the_return_range() {
        let y = td_targets(&[-1.0, 0.0, -1.0, 0.0], &[-10.0, 5.0, -60.0, -1.0], 0.98, true);
        let expected = [-1.0 + 0.98 * -10.0, 0.0, -50.0, -0.98];
        for (y, e) in y.iter().zip(expected) {
            assert!((y - e).abs() < 1e-4, "{y} vs {e}");
        }
        let y = td_targets(&[-1.0], &[-60.0], 0.98, false);
        assert_eq!(y, vec![-1.0 + 0.98 * -60.0]);
    }

    /// One-step transitions rewarded 0 for positive actions, -1 otherwise.
    pub(crate) fn toy_batch(n: usize, rng: &mut impl Rng) -> Batch {
        let mut b = Batch::default();
        for _ in 0..n {
            let o: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            b.obs.extend(o);
            b.next_obs.extend(o);
            b.goals.extend([0.0]);
            let a: f32 = rng.random_range(-1.0..1.0);
            b.actions.push(a);
            // Reward 0 for positive actions, -1 otherwise: Q should learn to prefer a > 0.
            b.rewards.push(if a > 0.0 { 0.0 } else { -1.0 });
        }
        b
    }

    #[test]
    fn updates_reduce_the_critic_loss_and_the_actor_follows_the_critic() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let config = LearnerConfig {
            hidden: vec![32, 32],
            gamma: 0.0,
            action_l2: 0.0,
            ..LearnerConfig::default()
        };
        let mut agent = Ddpg::new(3, 1, 1, &config, &mut rng).unwrap();
        let b = toy_batch(128, &mut rng);
        let first = agent.update(&b, &mut rng).unwrap();
        let mut last = first;
        for _ in 0..300 {
            let b = toy_batch(128, &mut rng);
            last = agent.update(&b, &mut rng).unwrap();
            agent.update_targets().unwrap();
        }
        assert!(last.q_loss < 0.5 * first.q_loss, "{first:?} -> {last:?}");
        let policy = agent.policy();
        let acts = policy.act(&[0.1, 0.2, 0.3, -0.5, 0.0, 0.5], &[0.0, 0.0]).unwrap();
        assert!(acts.iter().all(|&a| a > 0.5), "actor learned a > 0: {acts:?}");
        let q = policy
            .q_values(&[0.1, 0.2, 0.3, 0.1, 0.2, 0.3], &[0.0, 0.0], &[0.9, -0.9])
            .unwrap()
            .unwrap();
        assert!(q[0] > q[1], "critic prefers the rewarded action: {q:?}");
    }
}
