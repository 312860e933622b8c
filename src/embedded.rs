//! The embedded run: every role in this process, in the paper's order.
//!
//! Collect an episode with the method's behaviour (the actor's code), hand
//! it to the learner (store, update, and at a cycle's end test with the
//! actor's code and checkpoint), repeat. For HGG and G-HGG the learner
//! first plans the cycle's episodes (a seed and an exploration goal each). The distributed run wires the same
//! two sides over the network instead (`qmp_learner::net`, `qmp_actor::net`).

use anyhow::Result;
use qmp_actor::agent::behaviour;
use qmp_actor::{ActorConfig, GoalEnvs, Method, PlanCursor, QmpSwitch, run_episodes_toward};

use qmp_learner::{Observer, Received, Run, Tester};
use qmp_proto::ProgressRow;
use qmp_sim::VecEnv;
use rand::RngCore;

use crate::observer::CliObserver;
use crate::run_dir::{self, Acting, Opened, TrainArgs};
use crate::wiring::{ActorTests, summary};

/// A run whose acting happens here.
pub struct Embedded {
    /// The learner's side.
    pub run: Run,
    method: Method,
    actor: ActorConfig,
    switch: Option<QmpSwitch>,
    /// HGG: where the episodes are in the learner's plan.
    planned: PlanCursor,
    /// Where training episodes run, one at a time.
    envs: Box<dyn GoalEnvs>,
    tests: Box<dyn Tester>,
}

impl Embedded {
    /// The run `opened` (with [`crate::run_dir::Acting::Here`]), acted here
    /// in qmp's simulator: one environment for training episodes, its test
    /// episodes as [`ActorTests`] runs them.
    pub fn new(opened: Opened) -> Result<Embedded> {
        let task = opened
            .run
            .state
            .env
            .fetch_task("acting in qmp's simulator")
            .map_err(anyhow::Error::msg)?;
        let physics = opened.actor.physics;
        let envs = VecEnv::new(task, 1)
            .with_physics(physics)?
            .with_grasped_starts(opened.actor.grasped_starts);
        Ok(Embedded::with_envs(
            opened,
            Box::new(envs),
            Box::new(ActorTests(physics)),
        ))
    }

    /// The run `opened`, acted here in `envs` (one episode at a time: the
    /// paper's protocol stores each before the next), its test episodes
    /// measured by `tests`.
    pub fn with_envs(opened: Opened, envs: Box<dyn GoalEnvs>, tests: Box<dyn Tester>) -> Embedded {
        Embedded {
            run: opened.run,
            method: opened.method,
            actor: opened.actor,
            switch: opened.switch,
            planned: PlanCursor::default(),
            envs,
            tests,
        }
    }

    /// Trains until `cycles` cycles are complete, or until a cycle's test
    /// success reaches `stop_at`: the random warm-up first (skipped when
    /// done), then cycle after cycle.
    pub fn train(&mut self, cycles: u64, stop_at: Option<f64>, obs: &mut dyn Observer) -> Result<()> {
        self.warmup(obs)?;
        while self.run.state.cycle < cycles {
            let row = self.cycle(obs)?;
            if stop_at.is_some_and(|s| row.success_rate >= s) {
                break;
            }
        }
        Ok(())
    }

    /// Random-action episodes until `warmup_steps` environment steps.
    pub fn warmup(&mut self, obs: &mut dyn Observer) -> Result<()> {
        while self.run.in_warmup() {
            self.episode(true, obs)?;
        }
        Ok(())
    }

    /// Episodes until the learner completes a cycle; its progress row.
    pub fn cycle(&mut self, obs: &mut dyn Observer) -> Result<ProgressRow> {
        loop {
            let warmup = self.run.in_warmup();
            if let Received::Cycle(row) = self.episode(warmup, obs)? {
                return Ok(row);
            }
        }
    }

    /// The next episode's seed, and its exploration goal where HGG plans
    /// one: the cycle's episodes follow the learner's plan in order.
    fn next_episode(&mut self) -> Result<(u64, Option<[f32; 3]>)> {
        let planned = self.run.goal_plan()?.and_then(|p| self.planned.take(p, 1, 0));
        Ok(match planned {
            Some((seeds, goals)) => (seeds[0], Some(goals[0])),
            None => (self.run.state.actor_rng.next_u64(), None),
        })
    }

    /// One episode with the current networks, handed to the learner.
    fn episode(&mut self, warmup: bool, obs: &mut dyn Observer) -> Result<Received> {
        let (seed, goal) = self.next_episode()?;
        let rng = &mut self.run.state.actor_rng;
        let agent = &self.run.learner.agent;
        let (policy, target) = (agent.policy(), agent.target_policy());
        let b = behaviour(self.method, self.switch.as_ref(), &self.actor, &policy, &target, warmup);
        let goals: Vec<[f32; 3]> = goal.into_iter().collect();
        let episode = run_episodes_toward(&mut *self.envs, &[seed], &goals, &b, rng)?
            .remove(0)
            .episode;
        Ok(self
            .run
            .receive(&episode, &b.source_names(), true, &mut *self.tests, obs)?)
    }
}

/// HGG's target pairs read off an environment batch's resets (a Gymnasium
/// env's, whose starts and goals qmp cannot sample): each seed's achieved
/// goal after its reset (the block's start) and its goal, `len()` seeds at a
/// time.
pub struct ResetPairs<E>(pub E);

impl<E: GoalEnvs + Send> qmp_learner::TargetPairs for ResetPairs<E> {
    fn pairs(&mut self, seeds: &[u64]) -> Result<Vec<qmp_learner::Target>, String> {
        let (n, gd) = (self.0.len(), self.0.shape().goal_dim);
        if n == 0 {
            return Err("no environment to reset for HGG's target pairs".into());
        }
        if gd != 3 {
            return Err(format!(
                "HGG plans goals that are points; this env's goals have {gd} values"
            ));
        }
        let point = |v: &[f32]| [v[0], v[1], v[2]];
        let mut out = Vec::with_capacity(seeds.len());
        for chunk in seeds.chunks(n) {
            // A batch resets whole: pad a short last chunk with its first seed.
            let mut batch = chunk.to_vec();
            batch.resize(n, chunk[0]);
            let frame = self.0.reset(&batch).map_err(|e| e.to_string())?;
            frame
                .check(&self.0.shape(), batch.len(), "reset")
                .map_err(|e| e.to_string())?;
            out.extend((0..chunk.len()).map(|i| qmp_learner::Target {
                init: point(&frame.achieved[i * gd..]),
                goal: point(&frame.desired[i * gd..]),
            }));
        }
        Ok(out)
    }
}

/// Trains the run `args` describe, every role in this process: a new run in
/// `args.out` (default `runs/<task>-<method>-s<seed>`), or the one
/// `args.resume` names, continued. Writes what `qmp train` writes (the
/// run's configuration and record, a checkpoint per cycle) and tells `obs`
/// of every episode and cycle; returns the run after its last cycle, whose
/// `state` holds the progress rows and whose agent acts
/// (`run.learner.agent.policy()`).
///
/// ```
/// use qmp::{Method, Task, TrainArgs};
///
/// let dir = std::env::temp_dir().join(format!("qmp-doc-train-{}", std::process::id()));
/// let args = TrainArgs {
///     method: Some(Method::Her),
///     cycles: Some(1),
///     out: Some(dir.clone()),
///     // A short cycle: fewer episodes, updates and test episodes than the paper's.
///     set: ["warmup_steps=100", "episodes_per_cycle=2", "batch_size=32", "test_episodes=5"]
///         .map(String::from)
///         .to_vec(),
///     ..TrainArgs::new(Task::Reach)
/// };
/// let run = qmp::train(&args, &mut qmp::Quiet)?;
/// assert_eq!(run.state.cycle, 1);
/// assert_eq!(run.state.progress.len(), 1);
/// assert!(dir.join(qmp_learner::checkpoint::STATE_FILE).exists());
/// # std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), anyhow::Error>(())
/// ```
pub fn train(args: &TrainArgs, obs: &mut dyn Observer) -> Result<Run> {
    let opened = run_dir::open(args, Acting::Here)?;
    let target = opened.target;
    let mut embedded = Embedded::new(opened)?;
    embedded.train(target, args.stop_at, obs)?;
    Ok(embedded.run)
}

/// Runs `qmp train`: [`train`] with the progress bar and the per-cycle
/// outputs of [`CliObserver`]; ends with one JSON line.
pub fn command(args: &TrainArgs) -> Result<()> {
    crate::wiring::init_logging();
    let opened = run_dir::open(args, Acting::Here)?;
    let target = opened.target;
    let mut embedded = Embedded::new(opened)?;
    let state = &embedded.run.state;
    let dir = embedded.run.dir().to_path_buf();
    // The switch's kernel changes a run's numbers (docs/qmp.md): say which.
    let switch = match state.record.switch.as_str() {
        qmp_proto::record::switch::NONE => String::new(),
        k => format!(", switch {k}"),
    };
    eprintln!(
        "training {} with {} into {} (cycles {}..={target}{switch})",
        state.env,
        state.record.method,
        dir.display(),
        state.cycle + 1
    );
    let mut obs = CliObserver::new(&dir);
    embedded.train(target, args.stop_at, &mut obs)?;
    obs.finish();
    println!("{}", summary(&embedded.run.state, &dir));
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use qmp_sim::Task;

    /// A short end-to-end run: DDPG + HER must learn Reach, embedded.
    #[test]
    fn her_learns_reach_within_a_few_short_cycles() {
        let dir = std::env::temp_dir().join(format!("qmp-learns-reach-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // The paper's networks and update; a shorter protocol so that CI can afford it.
        let set = [
            "warmup_steps=500",
            "episodes_per_cycle=10",
            "batch_size=128",
            "test_episodes=50",
        ];
        let args = TrainArgs {
            task: Some(Task::Reach),
            method: Some(qmp_proto::Method::Her),
            config: None,
            set: set.iter().map(|s| s.to_string()).collect(),
            cycles: Some(8),
            stop_at: None,
            seed: 1,
            out: Some(dir.clone()),
            resume: None,
            continue_run: false,
            primitives: Vec::new(),
            primitives_dir: PathBuf::from("primitives"),
        };
        let mut e = Embedded::new(run_dir::open(&args, Acting::Here).unwrap()).unwrap();
        // --stop-at: the run ends at its first cycle at 0.8, or at cycle 8.
        e.train(8, Some(0.8), &mut qmp_learner::Quiet).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let rows = &e.run.state.progress;
        let best = rows.last().unwrap().success_rate;
        assert!(best >= 0.8, "reach success after {} cycles: {best}", e.run.state.cycle);
        assert!(
            rows[..rows.len() - 1].iter().all(|r| r.success_rate < 0.8),
            "ran past its first 0.8"
        );
    }
}
