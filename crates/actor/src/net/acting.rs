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
use crate::method::Method;
use crate::qmp::QmpSwitch;
use crate::{ActError, Result};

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
    /// Online actor and critic.
    pub policy: Policy,
    /// Target actor with the online critic.
    pub target: Policy,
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
        let spec = task.spec();
        let online = SavedPolicy::from_bytes(&w.policy, "weights.policy")?;
        let target_actor = SavedPolicy::from_bytes(&w.target_actor, "weights.target_actor")?;
        for m in [&online.meta, &target_actor.meta] {
            if (m.obs_dim, m.goal_dim, m.action_dim) != (spec.obs_dim, spec.goal_dim, spec.action_dim) {
                return Err(usage(format!(
                    "networks for {}-wide observations, {}-wide goals and {}-wide actions; {task} has {}, {} and {}",
                    m.obs_dim, m.goal_dim, m.action_dim, spec.obs_dim, spec.goal_dim, spec.action_dim
                )));
            }
        }
        let online = online.policy;
        let target = Policy {
            actor: target_actor.policy.actor,
            critic: online.critic.clone(),
            norm: online.norm.clone(),
        };
        if current.as_ref().is_some_and(|o| o.info == w.run) {
            let old = current.take().expect("checked");
            *current = Some(Acting {
                learner_id: w.learner_id,
                learner: w.learner,
                version: w.version,
                warmup: w.warmup,
                policy: online,
                target,
                plan: w.plan,
                ..old
            });
            return Ok(());
        }
        let method =
            Method::from_name(&w.run.method).ok_or_else(|| usage(format!("unknown method `{}`", w.run.method)))?;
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
            policy: online,
            target,
            switch,
            plan: w.plan,
        });
        Ok(())
    }

    /// Deterministic episodes of the current online actor, as the learner's
    /// own tests run them ([`evaluate`]), on at most `envs` environments.
    pub fn test(&self, actor: &str, envs: usize, request: u64, episodes: u32, seed: u64) -> Result<TestResult> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let seeds: Vec<u64> = (0..episodes).map(|_| rng.next_u64()).collect();
        let mut envs = VecEnv::new(self.task, envs.min(seeds.len()).max(1)).with_physics(self.config.physics)?;
        let success_rate = evaluate(&mut envs, &seeds, &Behaviour::Deterministic(&self.policy), &mut rng)?;
        Ok(TestResult {
            request,
            actor: actor.to_string(),
            version: self.version,
            episodes,
            success_rate,
        })
    }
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
