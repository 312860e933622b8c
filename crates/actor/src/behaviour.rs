//! Behaviour policies: how exploration actions are chosen.

use qmp_nets::Policy;
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::Result;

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
}

/// A uniform random action in [-1, 1]^n.
pub fn random_action<R: Rng>(rng: &mut R, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

impl Behaviour<'_> {
    /// Actions (row-major, `action_dim` per row) for rows of observations and goals.
    pub fn actions<R: Rng>(&self, obs: &[f32], goals: &[f32], action_dim: usize, rng: &mut R) -> Result<Vec<f32>> {
        let rows = goals.len() / 3;
        match self {
            Behaviour::Random => Ok((0..rows).flat_map(|_| random_action(rng, action_dim)).collect()),
            Behaviour::Deterministic(p) => Ok(p.act(obs, goals)?),
            Behaviour::Explore(p, e) => {
                let mut a = p.act(obs, goals)?;
                let noise = Normal::new(0.0, e.noise_eps.max(0.0)).expect("finite std");
                for row in a.chunks_exact_mut(action_dim) {
                    if rng.random::<f32>() < e.random_eps {
                        row.copy_from_slice(&random_action(rng, action_dim));
                    } else {
                        for x in row.iter_mut() {
                            *x = (*x + noise.sample(rng)).clamp(-1.0, 1.0);
                        }
                    }
                }
                Ok(a)
            }
        }
    }
}
