//! Trains push with QMP-HER through the `qmp` library, then measures the
//! policy the run ends with: what `qmp train push` and `qmp eval` do,
//! called from Rust.
//!
//! `cargo run --release --example train_push [CYCLES]` (default 10; on this
//! project's 2-core machines a cycle takes about 5 s, and QMP-HER's push is
//! near 90% by cycle 25). The run goes to `runs/example-push`; an earlier
//! one there is continued.

use anyhow::{Context, Result};
use qmp::{Method, Task, TrainArgs};
use qmp_learner::checkpoint::TrainState;
use qmp_learner::{Observer, Phase};
use qmp_proto::ProgressRow;

/// Prints a line per cycle (the CLI's observer also draws charts).
struct Lines;

impl Observer for Lines {
    fn episode(&mut self, phase: Phase, done: u64, total: u64) {
        if phase == Phase::Warmup && done == total {
            println!("warm-up done: {total} random-action episodes");
        }
    }

    fn cycle(&mut self, row: &ProgressRow, _state: &TrainState) {
        println!(
            "cycle {:>3}  success {:.2}  env steps {:>7}  {:.1} s",
            row.cycle, row.success_rate, row.env_steps, row.seconds
        );
    }
}

fn main() -> Result<()> {
    let cycles: u64 = match std::env::args().nth(1) {
        Some(n) => n.parse().context("the argument is a number of cycles")?,
        None => 10,
    };
    let out = std::path::PathBuf::from("runs/example-push");
    // The shipped configuration (configs/push.toml) and primitives; only the
    // method, the length and the directory are chosen here.
    let args = TrainArgs {
        method: Some(Method::Qmp),
        cycles: Some(cycles),
        out: Some(out.clone()),
        continue_run: true,
        ..TrainArgs::new(Task::Push)
    };
    let run = qmp::train(&args, &mut Lines)?;
    println!("trained {} cycles into {}", run.state.cycle, out.display());

    // The run directory holds its checkpoint: load the actor from it, as
    // `qmp eval` would, and measure it on held-out seeds.
    let policy = qmp::load_policy(&out)?;
    let e = qmp::evaluate(&policy, 100, 1_000_000, None)?;
    println!(
        "{}: success {:.2} over {} episodes (seeds 1000000..)",
        policy.what, e.success_rate, e.episodes
    );
    Ok(())
}
