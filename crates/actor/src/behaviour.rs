//! Behaviour policies: how exploration actions are chosen.

use qmp_nets::Policy;
use qmp_proto::SourceId;
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::Result;
use crate::qmp::{CurriculumStage, QmpSwitch};

/// HER's exploration (SPEC section 3): with probability `random_eps` a uniform
/// random action, else the actor's action plus N(0, `noise_eps`), clipped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exploration {
    /// Probability of a uniform random action.
    pub random_eps: f32,
    /// Standard deviation of the Gaussian noise.
    pub noise_eps: f32,
}

/// How actions are chosen for a batch of observations.
pub enum Behaviour<'a> {
    /// Uniform random actions (warm-up).
    Random,
    /// The actor's deterministic actions (test episodes).
    Deterministic(&'a Policy),
    /// The actor with HER's exploration noise.
    Explore(&'a Policy, Exploration),
    /// QMP's Q-switch over primitive candidates and the learner's target actor.
    Qmp {
        /// Target actor (candidate) and online critic (scores).
        learner: &'a Policy,
        /// Primitives and objectives.
        switch: &'a QmpSwitch,
        /// Warm-up: the actor's candidate is left out unless the task needs it.
        warmup: bool,
    },
    /// A fixed schedule of primitive stages, then the noisy learning actor.
    Curriculum {
        /// The learning actor.
        learner: &'a Policy,
        /// Where the stages' primitives and objectives come from.
        switch: &'a QmpSwitch,
        /// The schedule.
        stages: &'a [CurriculumStage],
        /// Exploration of the actor's part.
        explore: Exploration,
    },
}

/// A uniform random action in [-1, 1]^n.
pub fn random_action<R: Rng>(rng: &mut R, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

/// Source ids of the behaviours without a switch: the actor, or random.
pub const SOURCE_ACTOR: SourceId = 0;
/// See [`SOURCE_ACTOR`].
pub const SOURCE_RANDOM: SourceId = 1;

impl Behaviour<'_> {
    /// Names of the source ids this behaviour reports.
    pub fn source_names(&self) -> Vec<String> {
        match self {
            Behaviour::Qmp { switch, .. } | Behaviour::Curriculum { switch, .. } => switch.sources.names.clone(),
            _ => vec!["actor".into(), "random".into()],
        }
    }

    /// Actions (row-major, `action_dim` per row) for rows of observations and
    /// goals (`goal_dim` wide) at step `t` of the episode, and the source of
    /// each. The switches over primitives read qmp's Fetch goals (width 3).
    pub fn actions<R: Rng>(
        &self,
        t: usize,
        obs: &[f32],
        goals: &[f32],
        (goal_dim, action_dim): (usize, usize),
        rng: &mut R,
    ) -> Result<(Vec<f32>, Vec<SourceId>)> {
        let rows = goals.len() / goal_dim.max(1);
        match self {
            Behaviour::Random => Ok((
                (0..rows).flat_map(|_| random_action(rng, action_dim)).collect(),
                vec![SOURCE_RANDOM; rows],
            )),
            Behaviour::Deterministic(p) => Ok((p.act(obs, goals)?, vec![SOURCE_ACTOR; rows])),
            Behaviour::Explore(p, e) => explore(p, *e, obs, goals, action_dim, (SOURCE_ACTOR, SOURCE_RANDOM), rng),
            Behaviour::Qmp {
                learner,
                switch,
                warmup,
            } => switch.choose(learner, obs, goals, *warmup, rng),
            Behaviour::Curriculum {
                learner,
                switch,
                stages,
                explore: e,
            } => {
                let mut start = 0;
                for s in stages.iter() {
                    if t < start + s.steps {
                        let a = switch
                            .act_with(&s.primitive, &s.objective, obs, goals, learner.obs_dim())
                            .expect("stages are checked when the switch is built")?;
                        let id = switch.source_of(&s.primitive, &s.objective).expect("checked");
                        match a {
                            Some(a) => return Ok((a, vec![id; rows])),
                            // The primitives cannot be reached: the actor acts.
                            None => break,
                        }
                    }
                    start += s.steps;
                }
                let ids = (switch.sources.actor(), switch.sources.random());
                explore(learner, *e, obs, goals, action_dim, ids, rng)
            }
        }
    }
}

/// The actor's actions plus noise, or uniform random ones.
fn explore<R: Rng>(
    p: &Policy,
    e: Exploration,
    obs: &[f32],
    goals: &[f32],
    action_dim: usize,
    (actor_id, random_id): (SourceId, SourceId),
    rng: &mut R,
) -> Result<(Vec<f32>, Vec<SourceId>)> {
    let mut a = p.act(obs, goals)?;
    let mut ids = Vec::with_capacity(a.len() / action_dim);
    let noise = Normal::new(0.0, e.noise_eps.max(0.0)).expect("finite std");
    for row in a.chunks_exact_mut(action_dim) {
        if rng.random::<f32>() < e.random_eps {
            row.copy_from_slice(&random_action(rng, action_dim));
            ids.push(random_id);
        } else {
            for x in row.iter_mut() {
                *x = (*x + noise.sample(rng)).clamp(-1.0, 1.0);
            }
            ids.push(actor_id);
        }
    }
    Ok((a, ids))
}
