//! `qmp`: the command-line front end. A thin layer over the library crates:
//! it parses arguments, shows progress and prints results; the simulation,
//! experts and (later) learning live in the crates it calls.

mod bench;
mod render;

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use qmp_sim::{FetchEnv, Task, expert::Expert, run_episode};

/// QMP-HER: DDPG + HER with Q-switched primitive reuse on rapier3d Fetch tasks.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a task's scripted expert and report its success rate.
    ///
    /// Ends with one JSON line: {"task":..,"episodes":..,"success_rate":..}.
    Expert {
        /// reach, push, pick-and-place, pick-obstacle or pick-and-throw.
        task: Task,
        /// Number of episodes; episode i uses seed S + i.
        #[arg(long, default_value_t = 200)]
        episodes: u64,
        /// First seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also draw the first episode to this file (.gif or .png).
        #[arg(long)]
        render: Option<PathBuf>,
    },
    /// Draw one expert episode as an animated GIF (.gif) or a PNG strip (.png).
    Render {
        /// The task to draw.
        task: Task,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file; its extension picks the format.
        #[arg(long)]
        out: PathBuf,
    },
    /// Speed measurements.
    Bench {
        #[command(subcommand)]
        what: bench::Bench,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Expert {
            task,
            episodes,
            seed,
            render: out,
        } => {
            if let Some(out) = out {
                render(task, seed, &out)?;
            }
            expert(task, episodes, seed)
        }
        Command::Render { task, seed, out } => render(task, seed, &out),
        Command::Bench { what } => bench::run(what),
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub(crate) fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

fn expert(task: Task, episodes: u64, seed: u64) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let mut env = FetchEnv::new(task);
    let policy = Expert::new(task);
    let bar = progress(episodes, &format!("expert {task}"));
    let mut successes = 0u64;
    for i in 0..episodes {
        let s = seed
            .checked_add(i)
            .context("seed + episodes overflows u64")?;
        successes += run_episode(&mut env, s, |o| policy.act(o), |_| {})?.success as u64;
        bar.inc(1);
        bar.set_message(format!("success {:.3}", successes as f64 / (i + 1) as f64));
    }
    bar.finish_and_clear();
    let line = serde_json::json!({
        "task": task.name(),
        "episodes": episodes,
        "success_rate": successes as f64 / episodes as f64,
    });
    println!("{line}");
    Ok(())
}

fn render(task: Task, seed: u64, out: &std::path::Path) -> Result<()> {
    let mut env = FetchEnv::new(task);
    let policy = Expert::new(task);
    let mut frames = Vec::new();
    let outcome = run_episode(
        &mut env,
        seed,
        |o| policy.act(o),
        |e| frames.extend(e.snapshot()),
    )?;
    render::render_episode(task, &frames, out)?;
    eprintln!(
        "wrote {} ({} frames, expert {}, final distance {:.3} m)",
        out.display(),
        frames.len(),
        if outcome.success {
            "succeeded"
        } else {
            "failed"
        },
        outcome.final_distance
    );
    Ok(())
}
