//! What an actor acts with: the policies and switch built from the
//! learner's latest weights, and the run they belong to.

use std::sync::Arc;

use qmp_nets::{Policy, SavedPolicy};
use qmp_proto::{GoalPlan, RunInfo, TestResult, Weights};
use qmp_sim::{Task, VecEnv};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::primitives::RemotePrimitives;
use crate::agent::remote_switch;
use crate::behaviour::Behaviour;
use crate::collect::evaluate;
use crate::config::ActorConfig;
use crate::qmp::QmpSwitch;
use crate::{ActError, Result};
use qmp_proto::Method;

/// The policies and switch built from one set of weights.
pub struct Acting {
    /// The learner the weights came from (its liveliness id).
    pub learner_id: String,
    /// The learner incarnation the weights came from.
    pub learner: u64,
    /// Their version (updates so far).
    pub version: u64,
    /// Whether the learner is still in warm-up.
    pub warmup: bool,
    /// The run.
    pub info: RunInfo,
    /// Its task.
    pub task: Task,
    /// Its method.
    pub method: Method,
    /// Its acting configuration.
    pub config: ActorConfig,
    /// What the behaviour policy acts with: the online actor, or for
    /// QMP-HER the target actor with the online critic (see
    /// [`qmp_proto::acts_with_target`]).
    pub acts: Policy,
    /// The online actor, which test episodes run, when the weights carried
    /// it (`acts` is the online actor itself unless QMP-HER).
    pub online: Option<Policy>,
    /// Primitives and objectives (QMP and curriculum).
    pub switch: Option<QmpSwitch>,
    /// The learner's goal plan for its cycle in progress (HGG, G-HGG).
    pub plan: Option<GoalPlan>,
}

fn usage(e: impl std::fmt::Display) -> ActError {
    ActError::Usage(e.to_string())
}

impl Acting {
    /// Whether `w` should replace what `current` acts with.
    pub fn is_newer(current: Option<&Acting>, w: &Weights) -> bool {
        current.is_none_or(|a| a.learner != w.learner || w.version > a.version || w.warmup != a.warmup)
    }

    /// Builds or refreshes what the actor acts with from `w`; the switch is
    /// kept while the run stays the same. Weights that do not fit (files
    /// that do not parse, NaN, networks of other widths than the run's
    /// task, an unknown task, method or configuration, primitives the
    /// server cannot feed) are an error and leave `current` as it was.
    pub fn adopt(w: Weights, current: &mut Option<Acting>, runner: &Arc<RemotePrimitives>) -> Result<()> {
        let task: Task = w.run.task.parse().map_err(usage)?;
        let (acts, online) = parse_nets(&w, task)?;
        if current.as_ref().is_some_and(|o| o.info == w.run) {
            let old = current.take().expect("checked");
            *current = Some(Acting {
                learner_id: w.learner_id,
                learner: w.learner,
                version: w.version,
                warmup: w.warmup,
                acts,
                online,
                plan: w.plan,
                ..old
            });
            return Ok(());
        }
        let method = w.run.method;
        let config: ActorConfig = toml::from_str(&w.run.config_toml).map_err(usage)?;
        config.validate().map_err(usage)?;
        qmp_nets::amx::select(config.switch_kernel)?;
        let switch = remote_switch(method, &config, task, &w.run.primitives, runner.clone())?;
        if let Some(sw) = &switch {
            probe(sw, task, runner)?;
        }
        *current = Some(Acting {
            learner_id: w.learner_id,
            learner: w.learner,
            version: w.version,
            warmup: w.warmup,
            info: w.run,
            task,
            method,
            config,
            acts,
            online,
            switch,
            plan: w.plan,
        });
        Ok(())
    }

    /// Deterministic episodes of `online` (the online actor of weights
    /// `version`), as the learner's own tests run them ([`evaluate`]), on
    /// at most `envs` environments.
    pub fn test(
        &self,
        (online, version): (&Policy, u64),
        actor: &str,
        envs: usize,
        request: u64,
        episodes: u32,
        seed: u64,
    ) -> Result<TestResult> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let seeds: Vec<u64> = (0..episodes).map(|_| rng.next_u64()).collect();
        let mut envs = VecEnv::new(self.task, envs.min(seeds.len()).max(1)).with_physics(self.config.physics)?;
        let success_rate = evaluate(&mut envs, &seeds, &Behaviour::Deterministic(online), &mut rng)?;
        Ok(TestResult {
            request,
            actor: actor.to_string(),
            version,
            episodes,
            success_rate,
        })
    }
}

/// The networks of `w` for `task`: what the behaviour acts with and, when
/// carried or the same, the online actor. Files that do not parse, other
/// widths than the task's, or QMP-HER's acting networks without a critic
/// are refused.
pub fn parse_nets(w: &Weights, task: Task) -> Result<(Policy, Option<Policy>)> {
    let spec = task.spec();
    let acts = SavedPolicy::from_bytes(&w.acting, "weights.acting")?;
    let online = match &w.online_actor {
        Some(bytes) => Some(SavedPolicy::from_bytes(bytes, "weights.online_actor")?),
        None => None,
    };
    for m in std::iter::once(&acts.meta).chain(online.as_ref().map(|o| &o.meta)) {
        if (m.obs_dim, m.goal_dim, m.action_dim) != (spec.obs_dim, spec.goal_dim, spec.action_dim) {
            return Err(usage(format!(
                "networks for {}-wide observations, {}-wide goals and {}-wide actions; {task} has {}, {} and {}",
                m.obs_dim, m.goal_dim, m.action_dim, spec.obs_dim, spec.goal_dim, spec.action_dim
            )));
        }
    }
    let with_target = w.run.method.acts_with_target();
    if with_target && acts.policy.critic.is_none() {
        return Err(usage(format!(
            "{} acts with the learner's critic, and the weights carry none",
            w.run.method
        )));
    }
    let online = match online {
        Some(o) => Some(o.policy),
        None if !with_target => Some(acts.policy.clone()),
        None => None,
    };
    Ok((acts.policy, online))
}

/// Refuses primitives the task cannot feed now, not at every step.
fn probe(sw: &QmpSwitch, task: Task, runner: &RemotePrimitives) -> Result<()> {
    let od = task.spec().obs_dim;
    match runner.probe(&sw.request(&vec![0.0; od], &[0.0; 3], od)) {
        Some(Err(e)) => Err(usage(format!(
            "the primitive-server refuses this run's primitives: {e}"
        ))),
        Some(Ok(())) => {
            tracing::info!("primitive-server answers");
            Ok(())
        }
        None => {
            tracing::warn!("primitive-server not answering yet: acting without primitives until it does");
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qmp_nets::{Activation, InputNormalizer, Mlp, PolicyMeta, Precision};

    /// A small reach policy, with or without a critic, as weight bytes (f16).
    fn nets(critic: bool, seed: u64) -> Vec<u8> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = Task::Reach.spec();
        let input = s.obs_dim + s.goal_dim;
        SavedPolicy {
            meta: PolicyMeta {
                format_version: qmp_nets::FORMAT_VERSION,
                task: "reach".into(),
                obs_fields: Task::Reach
                    .observation_fields()
                    .iter()
                    .map(|(n, w)| (n.to_string(), *w))
                    .collect(),
                obs_dim: s.obs_dim,
                goal_dim: s.goal_dim,
                action_dim: s.action_dim,
                hidden: vec![8],
                has_critic: critic,
            },
            policy: Policy {
                actor: Mlp::new(&[input, 8, s.action_dim], Activation::Tanh, &mut rng).unwrap(),
                critic: critic.then(|| Mlp::new(&[input + s.action_dim, 8, 1], Activation::Linear, &mut rng).unwrap()),
                norm: InputNormalizer::new(s.obs_dim, s.goal_dim),
            },
        }
        .to_bytes_as(Precision::F16)
        .unwrap()
    }

    fn weights(method: Method, acting: Vec<u8>, online_actor: Option<Vec<u8>>) -> Weights {
        Weights {
            learner_id: "learner".into(),
            learner: 1,
            version: 40,
            warmup: false,
            run: RunInfo {
                task: "reach".into(),
                method,
                config_toml: String::new(),
                primitives: vec![],
            },
            acting,
            online_actor,
            plan: None,
        }
    }

    /// HER acts with the online actor, which its tests run too; QMP-HER's
    /// push holds the target actor and critic only, its queryable reply the
    /// online actor as well; QMP-HER weights without a critic are refused.
    #[test]
    fn each_method_gets_the_networks_it_acts_and_tests_with() {
        let obs = vec![0.1; Task::Reach.spec().obs_dim];
        let goal = [1.3, 0.7, 0.5];
        let (acts, online) = parse_nets(&weights(Method::Her, nets(false, 1), None), Task::Reach).unwrap();
        assert!(acts.critic.is_none());
        assert_eq!(
            online.unwrap().act(&obs, &goal).unwrap(),
            acts.act(&obs, &goal).unwrap()
        );

        let (acts, online) = parse_nets(&weights(Method::Qmp, nets(true, 2), None), Task::Reach).unwrap();
        assert!(acts.critic.is_some() && online.is_none());
        let (acts, online) =
            parse_nets(&weights(Method::Qmp, nets(true, 2), Some(nets(false, 3))), Task::Reach).unwrap();
        assert_ne!(
            online.unwrap().act(&obs, &goal).unwrap(),
            acts.act(&obs, &goal).unwrap()
        );

        let err = parse_nets(&weights(Method::Qmp, nets(false, 2), None), Task::Reach)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("acts with the learner's critic"), "{err}");
        let err = parse_nets(&weights(Method::Her, nets(false, 1), None), Task::Push)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("push has 25"), "{err}");
    }
}
