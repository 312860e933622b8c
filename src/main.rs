//! `qmp`: the command line, a thin layer over the `qmp` library (src/lib.rs):
//! it parses arguments and calls the library's commands.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use qmp::observer::progress;
use qmp::{embedded, episodes, policy, render, roles, run_dir};
use qmp_sim::{FetchEnv, Outcome, Task, expert::Expert, run_episode};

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
    /// Draw one episode as an animated GIF (.gif) or a PNG strip (.png).
    ///
    /// Draws the task's scripted expert, or with --policy a trained run or an
    /// exported policy (its deterministic actor).
    Render {
        /// The task to draw (taken from the policy when --policy is given).
        task: Option<Task>,
        /// A run directory or policy directory to draw instead of the expert.
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file; its extension picks the format.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train a policy (embedded: all roles in this process).
    ///
    /// Writes DIR/progress.csv, DIR/success.png (redrawn every cycle),
    /// DIR/config.toml (the resolved configuration) and a checkpoint after
    /// every cycle; `--resume DIR` continues with the same cycle numbering.
    Train(run_dir::TrainArgs),
    /// Distributed: the learner role. Receives episodes from `qmp actor`s,
    /// trains, publishes weights, status and metrics, checkpoints.
    ///
    /// Takes the same training arguments as `qmp train` (task, method,
    /// config, cycles, --resume). Listens on tcp/127.0.0.1:7447 unless
    /// --listen says otherwise. Topics and metrics: docs/distributed.md.
    Learner(roles::LearnerCli),
    /// Distributed: an actor. Steps --envs simulators, asks the
    /// primitive-server for candidates, publishes finished episodes.
    ///
    /// Everything about the run (task, method, configuration, weights) comes
    /// from the learner; start as many actors as there are cores to spare.
    Actor(roles::ActorCli),
    /// Distributed: serves the frozen primitives under --primitives-dir to actors.
    PrimitiveServer(roles::ServerCli),
    /// Live metrics of a run (cycle, success, env steps/s, updates/s, policy
    /// lag, actors alive, primitive shares).
    Tap(roles::TapCli),
    /// Distributed: a Zenoh router (Zenoh's own router mode). Roles started
    /// with `--mode client --connect tcp/HOST:7447` reach each other through
    /// it, so a machine that adds actors needs only its address.
    Router(roles::RouterCli),
    /// Measure a trained run's or exported policy's deterministic success.
    ///
    /// Ends with one JSON line: {"task":..,"episodes":..,"success_rate":..}.
    Eval {
        /// Run directory or policy directory.
        dir: PathBuf,
        /// Number of episodes; episode i uses seed S + i.
        #[arg(long, default_value_t = 100)]
        episodes: u64,
        /// First seed.
        #[arg(long, default_value_t = 1_000_000)]
        seed: u64,
        /// The simulator's physics, a preset (default = calibrated-floor, calibrated-lag, calibrated, original)
        /// [default: a run's own, else default].
        #[arg(long, value_name = "PRESET")]
        physics: Option<String>,
    },
    /// What a run's training episodes did with the block, per cycle.
    ///
    /// Reads DIR/episodes.bin (every stored episode, warm-up included) and
    /// prints CSV: cycle (0 = warm-up), episodes, and the shares of episodes in
    /// which the block moved 1 cm sideways, rose 2 cm and 5 cm above its resting
    /// height, and was still 2 cm up at the last step; then the mean number of
    /// steps it spent 2 cm up. These are the behaviour policy's episodes (noise,
    /// primitive candidates and grasped starts included), not an evaluation.
    Episodes {
        /// Run directory.
        dir: PathBuf,
    },
    /// Export a run's policy (actor, critic, normaliser, input layout) for reuse as a primitive.
    ExportPrimitive {
        /// Run directory.
        dir: PathBuf,
        /// Output directory, e.g. primitives/reach.
        #[arg(long)]
        out: PathBuf,
    },
    /// Draw the success curves of runs on one chart: one line per method
    /// (mean over its seeds) with the min-max band.
    Plot {
        /// Run directories (each with progress.csv).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Chart title.
        #[arg(long, default_value = "test success")]
        title: String,
        /// The shipped primitives: a run whose primitives' manifests differ
        /// from these is labelled as using earlier ones.
        #[arg(long, default_value = "primitives")]
        primitives_dir: PathBuf,
    },
    /// Speed and memory measurements, and the fuzzer: runs `qmp-bench`
    /// (crates/bench, built beside this binary) with the arguments given.
    ///
    /// `qmp bench --help` lists what it measures: sim, learner, qmp,
    /// distributed, memory, fuzz.
    #[command(disable_help_flag = true)]
    Bench {
        /// What to measure, and its options (see `qmp-bench --help`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
}

#[allow(unsafe_code)]
fn main() -> Result<()> {
    // The learner splits its own work over threads; candle's matrix products
    // must not spread over the same cores again (oversubscription).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: no other thread exists yet.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    // An empty QMP_* variable counts as unset, so that a compose file can
    // pass every variable through whether the user set it or not.
    for (key, value) in std::env::vars_os() {
        if key.to_str().is_some_and(|k| k.starts_with("QMP_")) && value.is_empty() {
            // SAFETY: no other thread exists yet.
            unsafe { std::env::remove_var(&key) };
        }
    }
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
        Command::Render {
            task,
            policy,
            seed,
            out,
        } => match policy {
            Some(dir) => render_policy(task, &dir, seed, &out),
            None => render(
                task.context("name a task to draw its expert, or give --policy DIR")?,
                seed,
                &out,
            ),
        },
        Command::Train(args) => embedded::command(&args),
        Command::Learner(args) => roles::learner(args),
        Command::Actor(args) => roles::actor(args),
        Command::PrimitiveServer(args) => roles::primitive_server(args),
        Command::Tap(args) => roles::tap(args),
        Command::Router(args) => roles::router(args),
        Command::Eval {
            dir,
            episodes,
            seed,
            physics,
        } => policy::eval(&dir, episodes, seed, physics.as_deref()),
        Command::Episodes { dir } => episodes::run(&dir),
        Command::ExportPrimitive { dir, out } => policy::export_primitive(&dir, &out),
        Command::Bench { args } => bench(&args),
        Command::Plot {
            runs,
            out,
            title,
            primitives_dir,
        } => {
            print!("{}", qmp_report::plot_runs(&runs, &primitives_dir, &title, &out)?);
            eprintln!("wrote {}", out.display());
            Ok(())
        }
    }
}

fn expert(task: Task, episodes: u64, seed: u64) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let mut env = FetchEnv::new(task);
    let policy = Expert::new(task);
    let bar = progress(episodes, &format!("expert {task}"));
    let mut successes = 0u64;
    for i in 0..episodes {
        let s = seed.checked_add(i).context("seed + episodes overflows u64")?;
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
    let outcome = run_episode(&mut env, seed, |o| policy.act(o), |e| frames.extend(e.snapshot()))?;
    draw(task, &frames, out, "the expert", &outcome)
}

/// Draws an episode's `frames` to `out` and says what was drawn.
fn draw(task: Task, frames: &[qmp_sim::Snapshot], out: &std::path::Path, what: &str, outcome: &Outcome) -> Result<()> {
    render::render_episode(task, frames, out)?;
    let result = if outcome.success { "succeeded" } else { "failed" };
    eprintln!(
        "wrote {} ({what}, {} frames, {result}, final distance {:.3} m)",
        out.display(),
        frames.len(),
        outcome.final_distance
    );
    Ok(())
}

fn render_policy(task: Option<Task>, dir: &std::path::Path, seed: u64, out: &std::path::Path) -> Result<()> {
    let policy::LoadedPolicy {
        task: policy_task,
        policy,
        what,
        physics,
    } = policy::load_policy(dir)?;
    if let Some(t) = task {
        anyhow::ensure!(t == policy_task, "{what} was trained on {policy_task}, not {t}");
    }
    let mut env = FetchEnv::with_physics(policy_task, physics)?;
    let mut frames = Vec::new();
    let mut failure = None;
    let outcome = run_episode(
        &mut env,
        seed,
        |o| match policy.act(&o.observation, &o.desired_goal) {
            Ok(a) => std::array::from_fn(|i| a[i]),
            Err(e) => {
                failure.get_or_insert(e);
                [0.0; 4]
            }
        },
        |e| frames.extend(e.snapshot()),
    )?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    draw(policy_task, &frames, out, &what, &outcome)
}

/// `qmp bench ARGS`: `qmp-bench ARGS` (`QMP_BENCH_BIN`, else the binary
/// beside this one), its exit status passed on.
fn bench(args: &[std::ffi::OsString]) -> Result<()> {
    let bin = match std::env::var_os("QMP_BENCH_BIN") {
        Some(bin) => PathBuf::from(bin),
        None => std::env::current_exe()?.with_file_name("qmp-bench"),
    };
    let status = std::process::Command::new(&bin).args(args).status().with_context(|| {
        format!(
            "cannot run {}: `qmp bench` needs the qmp-bench binary beside qmp \
             (cargo build --release -p qmp-bench), or QMP_BENCH_BIN",
            bin.display()
        )
    })?;
    std::process::exit(status.code().unwrap_or(1));
}
