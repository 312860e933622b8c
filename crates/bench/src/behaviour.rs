//! `qmp-bench qmp`: what the behaviour policy (QMP's switch, or HER's noisy
//! actor) costs between simulator steps, against the same steps replayed
//! without it.

use std::time::Instant;

use anyhow::Result;
use qmp_learner::Agent;
use qmp_sim::Task;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{random_batch, round_to};

/// What `qmp-bench qmp` times next to the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchBehaviour {
    /// QMP's Q-switch.
    Qmp,
    /// HER's noisy actor.
    Her,
}

impl BenchBehaviour {
    fn name(self) -> &'static str {
        match self {
            BenchBehaviour::Qmp => qmp_proto::Method::Qmp.name(),
            BenchBehaviour::Her => qmp_proto::Method::Her.name(),
        }
    }
}

/// `qmp-bench qmp` with `n` environments: `steps` lock-step steps, each
/// episode run with the switch and then replayed without it; one JSON line.
pub fn qmp_cost(
    task: Task,
    n: usize,
    steps: usize,
    dir: &std::path::Path,
    random_eps: Option<f32>,
    behaviour: BenchBehaviour,
) -> Result<()> {
    anyhow::ensure!(n > 0 && steps > 0, "--envs and --steps must be > 0");
    let mut bench = SwitchBench::new(task, n, dir, random_eps, behaviour)?;
    let len = task.spec().episode_len;
    let mut timings = SwitchTimings::new(len);
    let bar = qmp::observer::progress(steps as u64, &format!("switch, {n} env"));
    let (mut t, mut episode) = (0, 0u64);
    while t < steps {
        let seeds: Vec<u64> = (0..n as u64).map(|i| episode * n as u64 + i).collect();
        let steps_here = len.min(steps - t);
        let end = bench.with_switch(&seeds, steps_here, &mut timings)?;
        t += steps_here;
        bar.set_position(t as u64);
        bench.replay_alone(&seeds, &end, &mut timings)?;
        episode += 1;
    }
    bar.finish_and_clear();
    println!("{}", timings.json(&bench, steps));
    Ok(())
}

/// The environments of `qmp-bench qmp`, the learner whose weights change
/// before every episode, and the behaviour timed between simulator steps.
struct SwitchBench {
    task: Task,
    n: usize,
    action_dim: usize,
    behaviour: BenchBehaviour,
    switch: qmp_actor::QmpSwitch,
    explore: qmp_actor::Exploration,
    rng: ChaCha8Rng,
    agent: qmp_learner::Ddpg,
    /// The batch of the untimed DDPG update before each episode.
    updates: qmp_learner::Batch,
    envs: qmp_sim::VecEnv,
    /// The last episode's actions, per step, for its replay without the switch.
    actions: Vec<Vec<[f32; 4]>>,
}

impl SwitchBench {
    /// The task's shipped QMP config and primitives, and a learner seeded with 0.
    fn new(
        task: Task,
        n: usize,
        dir: &std::path::Path,
        random_eps: Option<f32>,
        behaviour: BenchBehaviour,
    ) -> Result<Self> {
        let config = qmp::config::RunConfig::for_task(task, None, Some(qmp_actor::Method::Qmp), &[])?;
        let eps = random_eps.unwrap_or(config.actor.random_eps);
        anyhow::ensure!((0.0..=1.0).contains(&eps), "--random-eps must be in [0, 1], got {eps}");
        let switch = qmp_actor::QmpSwitch::load(&config.actor.qmp, task, dir, &[], eps)?;
        let explore = qmp_actor::Exploration {
            random_eps: eps,
            noise_eps: config.actor.noise_eps,
        };
        let spec = task.spec();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let agent = qmp_learner::Ddpg::new(spec.obs_dim, spec.goal_dim, spec.action_dim, &config.learner, &mut rng)?;
        let updates = random_batch(task, 64, &mut rng);
        Ok(Self {
            task,
            n,
            action_dim: spec.action_dim,
            behaviour,
            switch,
            explore,
            rng,
            agent,
            updates,
            envs: qmp_sim::VecEnv::new(task, n),
            actions: Vec::with_capacity(spec.episode_len),
        })
    }

    /// One episode of `steps` steps from `seeds`, the behaviour and the
    /// simulator timed apart; records its actions and returns where it ended.
    fn with_switch(
        &mut self,
        seeds: &[u64],
        steps: usize,
        timings: &mut SwitchTimings,
    ) -> Result<Vec<qmp_sim::GoalObs>> {
        let mut obs = self.envs.reset_all(seeds);
        self.actions.clear();
        // As in training, the learner's critic and target actor change
        // between episodes (untimed), and the switch's first pass with them
        // pays for preparing them again (AMX packs their weights).
        self.new_weights()?;
        let learner = self.agent.target_policy();
        for step in 0..steps {
            let (o, g) = qmp_actor::collect::rows(&obs);
            let start = Instant::now();
            let actions = self.act(&learner, &o, &g)?;
            timings.add_switch(step, start.elapsed().as_secs_f64());
            let batch: Vec<[f32; 4]> = actions.chunks_exact(4).map(|a| [a[0], a[1], a[2], a[3]]).collect();
            obs = step_timed(&mut self.envs, &batch, &mut timings.sim)?;
            self.actions.push(batch);
        }
        Ok(obs)
    }

    /// The same episode again, from the same seeds with the same actions
    /// but no switch, after the same untimed updates: the simulator's time
    /// alone, for what running the switch between its steps costs it.
    fn replay_alone(&mut self, seeds: &[u64], end: &[qmp_sim::GoalObs], timings: &mut SwitchTimings) -> Result<()> {
        self.new_weights()?;
        let mut again = self.envs.reset_all(seeds);
        for batch in &self.actions {
            again = step_timed(&mut self.envs, batch, &mut timings.alone)?;
        }
        let same = end.iter().zip(&again).all(|(a, b)| a.observation == b.observation);
        anyhow::ensure!(same, "the replayed episode left the recorded one");
        Ok(())
    }

    /// An untimed DDPG update, as the learner makes between episodes.
    fn new_weights(&mut self) -> Result<()> {
        self.agent.update(&self.updates, &mut self.rng)?;
        self.agent.update_targets()?;
        Ok(())
    }

    /// The timed part of a step: every environment's action, from the
    /// switch or from HER's noisy actor.
    fn act(&mut self, learner: &qmp_nets::Policy, o: &[f32], g: &[f32]) -> Result<Vec<f32>> {
        let (actions, _) = match self.behaviour {
            BenchBehaviour::Her => qmp_actor::Behaviour::Explore(learner, self.explore).actions(
                0,
                o,
                g,
                (3, self.action_dim),
                &mut self.rng,
            )?,
            BenchBehaviour::Qmp => self.switch.choose(learner, o, g, false, &mut self.rng)?,
        };
        Ok(actions)
    }
}

/// Steps `envs` once, adding the seconds the step took to `clock`.
fn step_timed(envs: &mut qmp_sim::VecEnv, batch: &[[f32; 4]], clock: &mut f64) -> Result<Vec<qmp_sim::GoalObs>> {
    let start = Instant::now();
    let out = envs.step(batch)?;
    *clock += start.elapsed().as_secs_f64();
    Ok(out.into_iter().map(|s| s.obs).collect())
}

/// Seconds `qmp-bench qmp` measured, summed over its steps.
struct SwitchTimings {
    /// The simulator, with the switch between its steps.
    sim: f64,
    /// The switch (or HER's actor).
    switch: f64,
    /// The simulator in the replays without the switch.
    alone: f64,
    /// The switch's time by step within the episode, and how many episodes
    /// reached that step: the first steps after new weights pay for
    /// preparing them and for the caches the update left cold.
    by_step: Vec<(f64, u64)>,
}

impl SwitchTimings {
    fn new(episode_len: usize) -> Self {
        Self {
            sim: 0.0,
            switch: 0.0,
            alone: 0.0,
            by_step: vec![(0.0, 0); episode_len],
        }
    }

    fn add_switch(&mut self, step: usize, seconds: f64) {
        self.switch += seconds;
        self.by_step[step].0 += seconds;
        self.by_step[step].1 += 1;
    }

    /// Microseconds of the switch per environment step at each step of the
    /// episode that the bench reached (`--steps` need not be a whole number
    /// of episodes).
    fn switch_us_by_step(&self, n: usize) -> Vec<f64> {
        self.by_step
            .iter()
            .filter(|(_, count)| *count > 0)
            .map(|(t, count)| t / *count as f64 / n as f64 * 1e6)
            .collect()
    }

    /// The bench's JSON line for `steps` lock-step steps of `bench`.
    fn json(&self, bench: &SwitchBench, steps: usize) -> serde_json::Value {
        let n = bench.n;
        let per = (steps * n) as f64;
        let (sim_us, qmp_us, alone_us) = (self.sim / per * 1e6, self.switch / per * 1e6, self.alone / per * 1e6);
        let at = self.switch_us_by_step(n);
        let head = 10.min(at.len() / 2);
        let steady = at[head..].iter().sum::<f64>() / (at.len() - head).max(1) as f64;
        let extra: f64 = at[..head].iter().map(|t| t - steady).sum();
        let her = bench.behaviour == BenchBehaviour::Her;
        serde_json::json!({
            "bench": "qmp", "task": bench.task.name(), "envs": n, "behaviour": bench.behaviour.name(),
            "random_eps": round_to(bench.explore.random_eps as f64, 3),
            "candidates_per_env": if her { 1 } else { bench.switch.sources.names.len() - 1 },
            "kernel": if her { "f32" } else { qmp_nets::amx::kernel_name() },
            "sim_us_per_env_step": round_to(sim_us, 1),
            "switch_us_per_env_step": round_to(qmp_us, 1),
            "switch_over_sim": round_to(qmp_us / sim_us, 3),
            "sim_alone_us_per_env_step": round_to(alone_us, 1),
            "added_over_sim_alone": round_to((sim_us + qmp_us - alone_us) / alone_us, 3),
            "switch_us_steady_per_env_step": round_to(steady, 1),
            // `+ 0.0` prints a rounded -0 (no first steps beyond the steady ones) as 0.
            "switch_us_first_steps_extra_per_env_episode": extra.round() + 0.0,
            "switch_us_first_steps": at[..head].iter().map(|&t| round_to(t, 1)).collect::<Vec<_>>(),
        })
    }
}
