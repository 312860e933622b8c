//! `qmp bench ...`: speed measurements that print one JSON line per result.

use std::time::Instant;

use anyhow::Result;
use clap::Subcommand;
use qmp_sim::{FetchEnv, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to measure.
#[derive(Subcommand)]
pub enum Bench {
    /// Environment steps per second: one environment, one thread, random actions.
    ///
    /// Prints {"task":..,"steps_per_sec":..} per task.
    Sim {
        /// Task to step; all five when omitted.
        #[arg(long)]
        task: Option<Task>,
        /// Steps to time (resets included, as they occur every episode).
        #[arg(long, default_value_t = 50_000)]
        steps: u64,
    },
    /// DDPG updates per second with the paper's networks, and the wall time of one cycle.
    ///
    /// Prints {"bench":"update","batch":..,"threads":..,"ms_per_update":..} per setting,
    /// then {"bench":"cycle",..} for one full cycle of --cycle-task.
    Learner {
        /// Batch sizes to time.
        #[arg(long, value_delimiter = ',', default_values_t = [256, 64])]
        batch: Vec<usize>,
        /// Thread counts to time (2 splits critic and actor gradients over two threads).
        #[arg(long, value_delimiter = ',', default_values_t = [1, 2])]
        threads: Vec<usize>,
        /// Updates to time per setting.
        #[arg(long, default_value_t = 300)]
        updates: usize,
        /// Task whose cycle is timed (warm-up first, untimed); `none` to skip.
        #[arg(long, default_value = "push")]
        cycle_task: String,
        /// Threads for the timed cycle.
        #[arg(long, default_value_t = 2)]
        cycle_threads: usize,
        /// Method of the timed cycle (qmp and curriculum use the task's shipped config and primitives).
        #[arg(long, value_enum, default_value = "her")]
        cycle_method: crate::run_dir::MethodArg,
    },
    /// Cost of QMP's candidate generation and scoring next to the environment step.
    ///
    /// Steps --envs environments in lock-step; per step, times the simulator
    /// and, separately, the Q-switch (all primitive candidates plus the actor's,
    /// scored in one critic pass). As in training, the learner's critic and
    /// target actor change before every episode (an untimed DDPG update), so
    /// the switch's time includes preparing new weights. After each episode
    /// the same episode runs again, from the same seeds with the same
    /// actions but without the switch (after an update too), and its
    /// simulator steps are timed as well: the simulator runs slower with the
    /// switch between its steps (docs/qmp.md). Prints {"bench":"qmp",..}
    /// with microseconds per environment step for the simulator with the
    /// switch, for the switch, and for the simulator alone
    /// (`sim_alone_us_per_env_step`), the switch's time over the
    /// simulator's in the same steps (`switch_over_sim`) and what the
    /// switch adds to a step (`added_over_sim_alone`: simulator plus switch,
    /// over the same steps replayed without it, minus 1),
    /// the switch's steady cost (from the eleventh step of each episode on)
    /// and what its first ten steps cost beyond that, per environment and
    /// episode (new weights, cold caches; the lock-step batch pays it once
    /// for all its environments), the switch's time per environment step at
    /// each of those ten steps (`switch_us_first_steps`), and the kernel the switch ran on
    /// (`amx-int8` where the CPU has AMX-INT8, `amx-bf16` with
    /// `QMP_AMX=bf16`, else `f32`; `QMP_AMX=0` forces f32).
    Qmp {
        /// Task (its shipped config names the primitives).
        #[arg(long, default_value = "push")]
        task: Task,
        /// Environments stepped together (the candidate batch grows with them).
        #[arg(long, value_delimiter = ',', default_values_t = [1, 4, 8, 32])]
        envs: Vec<usize>,
        /// Lock-step steps to time per setting.
        #[arg(long, default_value_t = 3000)]
        steps: usize,
        /// Where primitives live.
        #[arg(long, default_value = "primitives")]
        primitives_dir: std::path::PathBuf,
        /// Share of uniform random steps, which skip the switch; default: the
        /// task config's `random_eps` (0.3), as in training. 0 times a switch
        /// at every step.
        #[arg(long)]
        random_eps: Option<f32>,
        /// `her` times HER's behaviour policy in the switch's place, for
        /// comparison: the learner's actor in f32 for every environment at
        /// every step, plus noise, with --random-eps of the actions replaced
        /// by uniform random ones afterwards. The `switch_*` fields are then
        /// its time, `candidates_per_env` is 1 and `kernel` is `f32`
        /// (`QMP_AMX` does not apply).
        #[arg(long, value_enum, default_value = "qmp")]
        behaviour: BenchBehaviour,
    },
    /// The distributed roles as processes on loopback: env steps/s with
    /// 1, 2 and 4 actors, candidate query latency, learner updates/s and
    /// policy lag while the actors run.
    ///
    /// Starts a learner (free-running actors), a primitive-server and the
    /// actors for each count, measures --seconds after warm-up through the
    /// metrics topics, and prints {"bench":"distributed",..} per count.
    Distributed {
        /// Task (QMP with its shipped primitives when its config lists them).
        #[arg(long, default_value = "push")]
        task: Task,
        /// Actor counts to measure.
        #[arg(long, value_delimiter = ',', default_values_t = [1, 2, 4])]
        actors: Vec<usize>,
        /// Environments per actor.
        #[arg(long, default_value_t = 4)]
        envs: usize,
        /// Seconds measured per count.
        #[arg(long, default_value_t = 15.0)]
        seconds: f64,
        /// Skip gradient updates (measures the actors alone).
        #[arg(long)]
        no_train: bool,
        /// Where primitives live.
        #[arg(long, default_value = "primitives")]
        primitives_dir: std::path::PathBuf,
    },
    /// Learner resident memory with a full replay buffer.
    ///
    /// Fills the buffer with copies of real random-action episodes, runs a
    /// few updates, and prints {"bench":"memory","rss_mb":..,"peak_rss_mb":..,..}.
    Memory {
        /// Task whose episodes fill the buffer.
        #[arg(long, default_value = "pick-obstacle")]
        task: Task,
        /// Buffer capacity in episodes.
        #[arg(long, default_value_t = 10_000)]
        episodes: usize,
    },
}

/// Runs a benchmark.
pub fn run(what: Bench) -> Result<()> {
    match what {
        Bench::Sim { task, steps } => sim(task, steps),
        Bench::Memory { task, episodes } => memory(task, episodes),
        Bench::Distributed {
            task,
            actors,
            envs,
            seconds,
            no_train,
            primitives_dir,
        } => {
            let setup = crate::bench_distributed::Setup {
                task,
                envs,
                seconds,
                train: !no_train,
                primitives_dir: &primitives_dir,
            };
            crate::bench_distributed::run(&setup, &actors)
        }
        Bench::Qmp {
            task,
            envs,
            steps,
            primitives_dir,
            random_eps,
            behaviour,
        } => {
            for n in envs {
                qmp_cost(task, n, steps, &primitives_dir, random_eps, behaviour)?;
            }
            Ok(())
        }
        Bench::Learner {
            batch,
            threads,
            updates,
            cycle_task,
            cycle_threads,
            cycle_method,
        } => {
            update_speeds(&batch, &threads, updates)?;
            if cycle_task != "none" {
                let task: Task = cycle_task.parse()?;
                cycle_seconds(task, cycle_threads, cycle_method)?;
            }
            Ok(())
        }
    }
}

/// `x` rounded to `decimals` decimal places, as the JSON lines print it.
pub(crate) fn round_to(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

/// `qmp bench sim`: one line per task.
fn sim(task: Option<Task>, steps: u64) -> Result<()> {
    anyhow::ensure!(steps > 0, "--steps must be at least 1");
    let tasks = task.map_or(Task::ALL.to_vec(), |t| vec![t]);
    for t in tasks {
        let rate = sim_steps_per_sec(t, steps)?;
        println!(
            "{}",
            serde_json::json!({"task": t.name(), "steps": steps, "steps_per_sec": rate.round()})
        );
    }
    Ok(())
}

/// `qmp bench learner`'s update lines: one per batch size and thread count.
fn update_speeds(batch: &[usize], threads: &[usize], updates: usize) -> Result<()> {
    for &b in batch {
        for &t in threads {
            let ms = update_ms(b, t, updates)?;
            println!(
                "{}",
                serde_json::json!({"bench": "update", "batch": b, "threads": t, "ms_per_update": round_to(ms, 2), "updates_per_sec": (1000.0 / ms).round()})
            );
        }
    }
    Ok(())
}

/// Milliseconds per DDPG update on a random push-sized batch.
fn update_ms(batch: usize, threads: usize, updates: usize) -> Result<f64> {
    anyhow::ensure!(
        batch > 0 && threads > 0 && updates > 0,
        "batch, threads and updates must be > 0"
    );
    let config = qmp_learner::LearnerConfig {
        batch_size: batch,
        threads,
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let spec = Task::Push.spec();
    let mut agent = qmp_learner::Ddpg::new(spec.obs_dim, spec.goal_dim, spec.action_dim, &config, &mut rng)?;
    let b = random_batch(Task::Push, batch, &mut rng);
    for _ in 0..20 {
        agent.update(&b)?;
    }
    let start = Instant::now();
    for i in 0..updates {
        agent.update(&b)?;
        if i % 20 == 19 {
            agent.update_targets()?;
        }
    }
    Ok(start.elapsed().as_secs_f64() * 1e3 / updates as f64)
}

/// `batch` transitions of uniform random numbers, shaped for `task`.
fn random_batch(task: Task, batch: usize, rng: &mut ChaCha8Rng) -> qmp_learner::Batch {
    let spec = task.spec();
    let mut b = qmp_learner::Batch::default();
    for _ in 0..batch {
        b.obs.extend((0..spec.obs_dim).map(|_| rng.random::<f32>()));
        b.next_obs.extend((0..spec.obs_dim).map(|_| rng.random::<f32>()));
        b.goals.extend((0..spec.goal_dim).map(|_| rng.random::<f32>()));
        b.actions
            .extend((0..spec.action_dim).map(|_| rng.random_range(-1.0..1.0f32)));
        b.rewards.push(-1.0);
    }
    b
}

/// Times one full training cycle after an untimed warm-up.
fn cycle_seconds(task: Task, threads: usize, method: crate::run_dir::MethodArg) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("qmp-bench-cycle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let args = crate::run_dir::TrainArgs {
        task: Some(task),
        method: Some(method),
        config: None,
        set: vec![format!("threads={threads}")],
        cycles: Some(1),
        seed: 0,
        out: Some(dir.clone()),
        resume: None,
        continue_run: false,
        primitives: Vec::new(),
        primitives_dir: "primitives".into(),
    };
    let mut embedded = crate::embedded::Embedded::new(crate::run_dir::open(&args, crate::run_dir::Acting::Here)?);
    let mut quiet = qmp_learner::Quiet;
    embedded.warmup(&mut quiet)?;
    let start = Instant::now();
    let row = embedded.cycle(&mut quiet)?;
    let total = start.elapsed().as_secs_f64();
    let run = &embedded.run;
    let test_start = Instant::now();
    let episodes = run.learner.config.test_episodes;
    qmp_actor::agent::test_success(task, 0, 1, episodes, &run.learner.agent.policy())?;
    let test = test_start.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{}",
        serde_json::json!({
            "bench": "cycle", "task": task.name(), "method": qmp_actor::Method::from(method).name(), "threads": threads,
            "episodes": run.learner.config.episodes_per_cycle,
            "updates": run.learner.config.episodes_per_cycle * run.learner.config.batches_per_episode,
            "batch": run.learner.config.batch_size,
            "cycle_seconds": round_to(total, 2),
            "test_seconds": round_to(test, 2),
            "cycle_seconds_without_tests": round_to(total - test, 2),
            "row_seconds": row.seconds,
        })
    );
    Ok(())
}

fn sim_steps_per_sec(task: Task, steps: u64) -> Result<f64> {
    let mut env = FetchEnv::new(task);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let bar = crate::progress(steps, &format!("bench sim {task}"));
    let mut episode = 0;
    env.reset(episode);
    let start = Instant::now();
    for i in 0..steps {
        let a: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
        if env.step(&a)?.done {
            episode += 1;
            env.reset(episode);
        }
        if i % 1000 == 0 {
            bar.set_position(i);
        }
    }
    let secs = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    Ok(steps as f64 / secs)
}

/// Resident and peak resident memory of this process, in MiB (Linux).
fn rss_mib() -> (f64, f64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<f64>().ok())
            .map_or(f64::NAN, |kb| kb / 1024.0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

fn memory(task: Task, episodes: usize) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let config = qmp_learner::LearnerConfig {
        buffer_episodes: episodes,
        ..Default::default()
    };
    let mut learner = qmp_learner::learner::Learner::new(task.spec(), config, 0)?;
    let mut envs = qmp_sim::VecEnv::new(task, 10);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let real = qmp_actor::run_episodes(
        &mut envs,
        &(0..10).collect::<Vec<_>>(),
        &qmp_actor::Behaviour::Random,
        &mut rng,
    )?;
    let bar = crate::progress(episodes as u64, "fill replay");
    for i in 0..episodes {
        learner.store(&real[i % real.len()].episode)?;
        if i % 500 == 0 {
            bar.set_position(i as u64);
        }
    }
    bar.finish_and_clear();
    for _ in 0..5 {
        learner.train()?;
    }
    let (rss, peak) = rss_mib();
    println!(
        "{}",
        serde_json::json!({
            "bench": "memory", "task": task.name(), "buffer_episodes": learner.replay.len(),
            "buffer_mb": round_to(learner.replay.bytes() as f64 / 1048576.0, 1),
            "rss_mb": round_to(rss, 1), "peak_rss_mb": round_to(peak, 1),
        })
    );
    Ok(())
}

/// What `qmp bench qmp` times next to the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum BenchBehaviour {
    /// QMP's Q-switch.
    Qmp,
    /// HER's noisy actor.
    Her,
}

impl BenchBehaviour {
    fn name(self) -> &'static str {
        match self {
            BenchBehaviour::Qmp => "qmp",
            BenchBehaviour::Her => "her",
        }
    }
}

/// `qmp bench qmp` with `n` environments: `steps` lock-step steps, each
/// episode run with the switch and then replayed without it; one JSON line.
fn qmp_cost(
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
    let bar = crate::progress(steps as u64, &format!("switch, {n} env"));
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

/// The environments of `qmp bench qmp`, the learner whose weights change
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
        let config = crate::config::RunConfig::for_task(task, None, Some(qmp_actor::Method::Qmp), &[])?;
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
        self.agent.update(&self.updates)?;
        self.agent.update_targets()?;
        Ok(())
    }

    /// The timed part of a step: every environment's action, from the
    /// switch or from HER's noisy actor.
    fn act(&mut self, learner: &qmp_nets::Policy, o: &[f32], g: &[f32]) -> Result<Vec<f32>> {
        let (actions, _) = match self.behaviour {
            BenchBehaviour::Her => {
                qmp_actor::Behaviour::Explore(learner, self.explore).actions(0, o, g, self.action_dim, &mut self.rng)?
            }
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

/// Seconds `qmp bench qmp` measured, summed over its steps.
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
