//! What an actor is made of for a method: its behaviour policy, the Q-switch
//! it builds, and the test episodes it runs. The embedded run and the
//! distributed actor both build their acting from here.

use std::path::Path;
use std::sync::Arc;

use qmp_nets::Policy;
use qmp_sim::{Physics, Task, VecEnv};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::behaviour::{Behaviour, Exploration};
use crate::collect::evaluate;
use crate::config::ActorConfig;
use crate::qmp::{PrimitiveRunner, PrimitiveSpec, QmpError, QmpSwitch};
use crate::{ActError, Result};
use qmp_proto::Method;

/// The behaviour of `method`; `policy` is the online actor and critic,
/// `target` the target actor with the online critic.
pub fn behaviour<'a>(
    method: Method,
    switch: Option<&'a QmpSwitch>,
    cfg: &'a ActorConfig,
    policy: &'a Policy,
    target: &'a Policy,
    warmup: bool,
) -> Behaviour<'a> {
    let explore = Exploration {
        random_eps: cfg.random_eps,
        noise_eps: cfg.noise_eps,
    };
    match (method, switch) {
        (Method::Her | Method::Hgg | Method::GHgg, _) if warmup => Behaviour::Random,
        (Method::Her | Method::Hgg | Method::GHgg, _) | (_, None) => Behaviour::Explore(policy, explore),
        (Method::Qmp, Some(switch)) => Behaviour::Qmp {
            learner: target,
            switch,
            warmup,
        },
        (Method::Curriculum, Some(switch)) => Behaviour::Curriculum {
            learner: policy,
            switch,
            stages: &cfg.qmp.curriculum,
            explore,
        },
    }
}

/// The primitives `method` acts with, in candidate order: `only` (the
/// `--primitive` choices; empty: the configuration's list), plus the
/// curriculum's stages for the curriculum. Empty for HER.
pub fn primitive_specs(method: Method, cfg: &ActorConfig, task: Task, only: &[String]) -> Result<Vec<PrimitiveSpec>> {
    if !method.uses_primitives() {
        return Ok(Vec::new());
    }
    let mut only = only.to_vec();
    if method == Method::Curriculum {
        if cfg.qmp.curriculum.is_empty() {
            return Err(usage(format!(
                "--method curriculum needs a schedule: [[qmp.curriculum]] stages in the config of {task}"
            )));
        }
        for s in &cfg.qmp.curriculum {
            if !only.contains(&s.primitive) {
                only.push(s.primitive.clone());
            }
        }
    }
    Ok(QmpSwitch::specs(&cfg.qmp, task, &only)?)
}

/// The switch of `method` (`None` for HER) with the primitives loaded from
/// `dir` into this process (the embedded run).
pub fn local_switch(
    method: Method,
    cfg: &ActorConfig,
    task: Task,
    dir: &Path,
    only: &[String],
) -> Result<Option<QmpSwitch>> {
    switch_with(method, cfg, task, only, |specs| {
        let names: Vec<String> = specs.iter().map(|s| s.name.clone()).collect();
        Ok(QmpSwitch::load(&cfg.qmp, task, dir, &names, cfg.random_eps)?)
    })
}

/// The switch of `method` (`None` for HER) whose primitives `runner`
/// computes (a primitive-server's client, for distributed actors).
pub fn remote_switch(
    method: Method,
    cfg: &ActorConfig,
    task: Task,
    only: &[String],
    runner: Arc<dyn PrimitiveRunner>,
) -> Result<Option<QmpSwitch>> {
    switch_with(method, cfg, task, only, |specs| {
        Ok(QmpSwitch::build(&cfg.qmp, task, runner, specs, cfg.random_eps)?)
    })
}

fn switch_with(
    method: Method,
    cfg: &ActorConfig,
    task: Task,
    only: &[String],
    make: impl FnOnce(&[PrimitiveSpec]) -> Result<QmpSwitch>,
) -> Result<Option<QmpSwitch>> {
    if !method.uses_primitives() {
        return Ok(None);
    }
    let switch = make(&primitive_specs(method, cfg, task, only)?)?;
    if method == Method::Curriculum {
        for s in &cfg.qmp.curriculum {
            if switch.source_of(&s.primitive, &s.objective).is_none() {
                return Err(usage(format!(
                    "curriculum stage uses {}/{}, which [[qmp.primitives]] does not list",
                    s.primitive, s.objective
                )));
            }
        }
    }
    Ok(Some(switch))
}

fn usage(message: String) -> ActError {
    ActError::Qmp(QmpError::Config(message))
}

/// Deterministic test success of `policy` after cycle `cycle` of a run
/// seeded `seed`: `episodes` episodes on seeds that depend only on those two,
/// stepped `episodes.min(100)` at a time, in a simulator with `physics`.
pub fn test_success(
    task: Task,
    physics: Physics,
    seed: u64,
    cycle: u64,
    episodes: usize,
    policy: &Policy,
) -> Result<f64> {
    let (seeds, mut rng) = test_seeds(seed, cycle, episodes);
    let mut envs = VecEnv::new(task, episodes.min(100)).with_physics(physics)?;
    evaluate(&mut envs, &seeds, &Behaviour::Deterministic(policy), &mut rng)
}

/// The seeds of the test episodes after cycle `cycle` of a run seeded
/// `seed`, and the randomness that drew them (any environment's tests use
/// the same).
pub fn test_seeds(seed: u64, cycle: u64, episodes: usize) -> (Vec<u64>, ChaCha8Rng) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (cycle.wrapping_mul(0x9e37_79b9_7f4a_7c15)));
    let seeds: Vec<u64> = (0..episodes).map(|_| rng.next_u64()).collect();
    (seeds, rng)
}
