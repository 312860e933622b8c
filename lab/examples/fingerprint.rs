//! The exploration fingerprint on our pick-and-place or push: the Rust twin of
//! `lab/scripts/fingerprint_mujoco.py`, with the same behaviours, episodes,
//! rows and JSON (that script's docstring defines them). `lab/scripts/fingerprint.py`
//! runs both and prints the table of docs/sim.md.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example fingerprint --
//!   [--task pick-and-place|push] --behaviour uniform|her:DIR --episodes N [--first I] [--seed S]
//!   [--threads T] [--physics FILE.json]`
//!
//! `--physics` takes a preset's name (`calibrated`) or a JSON object of
//! `qmp_sim::Physics` fields (the others keep their shipped values): the
//! calibration's candidates. Prints one JSON
//! line. The episode streams differ from the MuJoCo script's (ChaCha here,
//! numpy there), so the two agree in distribution, not episode by episode.

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use qmp_lab::SPEED_BIN;
use qmp_sim::{Physics, Task};

#[derive(Parser)]
struct Args {
    /// pick-and-place or push (their rows differ: lifts, or pushes and coasting)
    #[arg(long, default_value = "pick-and-place", value_parser = parse_task)]
    task: Task,
    /// uniform, or her:POLICY_DIR (HER's behaviour policy with that actor)
    #[arg(long, default_value = "uniform")]
    behaviour: String,
    #[arg(long, default_value_t = 2000)]
    episodes: u64,
    /// First episode index (to add episodes to a run).
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Episode i resets with seed + i.
    #[arg(long, default_value_t = 10000)]
    seed: u64,
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// A preset's name (default, calibrated) or a JSON object of
    /// qmp_sim::Physics fields to change.
    #[arg(long)]
    physics: Option<PathBuf>,
}

fn parse_task(s: &str) -> Result<Task, String> {
    match s.parse::<Task>() {
        Ok(t @ (Task::PickAndPlace | Task::Push)) => Ok(t),
        _ => Err(format!("{s}: pick-and-place or push")),
    }
}

fn main() {
    // One thread per candle call: the episodes are split over threads already.
    // SAFETY: no other thread runs yet.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    let args = Args::parse();
    let physics = match &args.physics {
        None => Physics::default(),
        Some(p) => qmp_lab::physics(&p.to_string_lossy()).unwrap_or_else(|e| panic!("--physics {e}")),
    };
    let actor = qmp_lab::behaviour(&args.behaviour).unwrap_or_else(|e| panic!("--behaviour {e}"));
    let start = Instant::now();
    let total = qmp_lab::run(
        args.task,
        physics,
        actor.as_ref(),
        args.seed,
        args.first,
        args.episodes,
        args.threads,
    );
    let counts: serde_json::Map<String, serde_json::Value> = qmp_lab::rows(args.task)
        .iter()
        .zip(total.counts)
        .map(|(k, c)| (k.to_string(), c.into()))
        .collect();
    let out = serde_json::json!({
        "sim": "qmp-sim (rapier3d)",
        "task": args.task.to_string(),
        "env_id": args.task.to_string(),
        "behaviour": args.behaviour,
        "episodes": args.episodes,
        "first": args.first,
        "seed": args.seed,
        "physics": physics,
        "counts": counts,
        "touch_speed_hist": {"bin_m_per_s": SPEED_BIN, "counts": total.hist},
        "env_steps": total.steps,
        "seconds": (start.elapsed().as_secs_f64() * 10.0).round() / 10.0,
    });
    println!("{out}");
}
