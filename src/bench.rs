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
}

/// Runs a benchmark.
pub fn run(what: Bench) -> Result<()> {
    match what {
        Bench::Sim { task, steps } => {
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
    }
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
