//! `qmp-bench`: qmp's speed and memory measurements, each printing one JSON
//! line per result, and the mutation fuzzer over what a network message
//! meets ([`fuzz`]). `qmp bench ...` runs this binary (it sits beside `qmp`
//! in `target/release`). The commands and their latest figures are in the
//! docs (docs/sim.md, docs/learner.md, docs/qmp.md, docs/distributed.md).
//! What it is not: part of a run. Nothing in the product imports it.

mod behaviour;
mod distributed;
mod fuzz;

use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use qmp_learner::Agent;
use qmp_sim::{FetchEnv, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// qmp's benchmarks and fuzzer; each prints one JSON line per result.
#[derive(Parser)]
#[command(name = "qmp-bench", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    what: Bench,
}

#[allow(unsafe_code)]
fn main() -> Result<()> {
    // As in `qmp`: candle's matrix products on one thread each, so that the
    // timings are those of a run (the learner splits its work itself).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: no other thread exists yet.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    run(Cli::parse().what)
}

/// What to measure.
#[derive(Subcommand)]
enum Bench {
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
        /// The simulator's physics preset (default = calibrated-floor, calibrated-lag, calibrated, original).
        #[arg(long, default_value = "default")]
        physics: String,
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
        #[arg(long, value_parser = qmp::run_dir::method_parser(), default_value_t = qmp_proto::Method::Her)]
        cycle_method: qmp_proto::Method,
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
    /// each of those ten steps (`switch_us_first_steps`), and the kernel the
    /// switch ran on (--switch-kernel).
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
        /// (--switch-kernel does not apply).
        #[arg(long, value_enum, default_value = "qmp")]
        behaviour: crate::behaviour::BenchBehaviour,
        /// What the switch runs on: f32 (every CPU), or amx-int8 / amx-bf16
        /// on CPUs with AMX.
        #[arg(long, default_value = "f32")]
        switch_kernel: qmp_nets::SwitchKernel,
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
    /// A mutation fuzzer over every decoder and validator a network message
    /// meets (crates/bench/src/fuzz.rs), from the committed corpus.
    ///
    /// Prints {"bench":"fuzz","inputs":..,"crashes":..,..}; fails if any input crashed.
    Fuzz {
        /// Mutated inputs to try.
        #[arg(long, default_value_t = 100_000)]
        inputs: u64,
        /// Seed of the mutations.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The corpus (seed inputs, `<target>-<name>.bin`).
        #[arg(long, default_value = crate::fuzz::CORPUS)]
        corpus: std::path::PathBuf,
        /// Primitives the candidate requests are answered with.
        #[arg(long, default_value = "primitives")]
        primitives_dir: std::path::PathBuf,
        /// Instead of fuzzing: write the seed inputs into DIR.
        #[arg(long, value_name = "DIR")]
        write_corpus: Option<std::path::PathBuf>,
    },
}

/// Runs a benchmark.
fn run(what: Bench) -> Result<()> {
    match what {
        Bench::Sim { task, steps, physics } => sim(task, steps, &physics),
        Bench::Memory { task, episodes } => memory(task, episodes),
        Bench::Fuzz {
            inputs,
            seed,
            corpus,
            primitives_dir,
            write_corpus,
        } => match write_corpus {
            Some(dir) => crate::fuzz::write_corpus(&dir),
            None => crate::fuzz::run(&corpus, inputs, seed, &primitives_dir),
        },
        Bench::Distributed {
            task,
            actors,
            envs,
            seconds,
            no_train,
            primitives_dir,
        } => {
            let setup = crate::distributed::Setup {
                task,
                envs,
                seconds,
                train: !no_train,
                primitives_dir: &primitives_dir,
            };
            crate::distributed::run(&setup, &actors)
        }
        Bench::Qmp {
            task,
            envs,
            steps,
            primitives_dir,
            random_eps,
            behaviour,
            switch_kernel,
        } => {
            qmp_nets::amx::select(switch_kernel)?;
            for n in envs {
                crate::behaviour::qmp_cost(task, n, steps, &primitives_dir, random_eps, behaviour)?;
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
fn round_to(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

/// `qmp-bench sim`: one line per task.
fn sim(task: Option<Task>, steps: u64, physics: &str) -> Result<()> {
    anyhow::ensure!(steps > 0, "--steps must be at least 1");
    let p = qmp_sim::Physics::preset(physics).with_context(|| {
        format!(
            "--physics {physics}: no such preset (known: {})",
            qmp_sim::Physics::PRESETS.join(", ")
        )
    })?;
    let tasks = task.map_or(Task::ALL.to_vec(), |t| vec![t]);
    for t in tasks {
        let rate = sim_steps_per_sec(FetchEnv::with_physics(t, p)?, steps)?;
        println!(
            "{}",
            serde_json::json!({"task": t.name(), "physics": physics, "steps": steps, "steps_per_sec": rate.round()})
        );
    }
    Ok(())
}

/// `qmp-bench learner`'s update lines: one per batch size and thread count.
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
        agent.update(&b, &mut rng)?;
    }
    let start = Instant::now();
    for i in 0..updates {
        agent.update(&b, &mut rng)?;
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
fn cycle_seconds(task: Task, threads: usize, method: qmp_proto::Method) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("qmp-bench-cycle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let args = qmp::run_dir::TrainArgs {
        task: Some(task),
        method: Some(method),
        config: None,
        set: vec![format!("threads={threads}")],
        cycles: Some(1),
        stop_at: None,
        seed: 0,
        out: Some(dir.clone()),
        resume: None,
        continue_run: false,
        primitives: Vec::new(),
        primitives_dir: "primitives".into(),
    };
    let mut embedded = qmp::embedded::Embedded::new(qmp::run_dir::open(&args, qmp::run_dir::Acting::Here)?)?;
    let mut quiet = qmp_learner::Quiet;
    embedded.warmup(&mut quiet)?;
    let start = Instant::now();
    let row = embedded.cycle(&mut quiet)?;
    let total = start.elapsed().as_secs_f64();
    let run = &embedded.run;
    let test_start = Instant::now();
    let episodes = run.learner.config.test_episodes;
    qmp_actor::agent::test_success(
        task,
        qmp_sim::Physics::default(),
        0,
        1,
        episodes,
        &run.learner.agent.policy(),
    )?;
    let test = test_start.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{}",
        serde_json::json!({
            "bench": "cycle", "task": task.name(), "method": method.name(), "threads": threads,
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

fn sim_steps_per_sec(mut env: FetchEnv, steps: u64) -> Result<f64> {
    let task = env.task();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let bar = qmp::observer::progress(steps, &format!("bench sim {task}"));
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
    let mut learner = qmp_learner::learner::Learner::new(qmp_learner::checkpoint::fetch_shape(task), config, 0)?;
    let mut envs = qmp_sim::VecEnv::new(task, 10);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let real = qmp_actor::run_episodes(
        &mut envs,
        &(0..10).collect::<Vec<_>>(),
        &qmp_actor::Behaviour::Random,
        &mut rng,
    )?;
    let bar = qmp::observer::progress(episodes as u64, "fill replay");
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
