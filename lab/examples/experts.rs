//! The scripted experts in a given physics: each one's success beside its
//! SPEC bar, the check every calibration candidate must pass
//! (`lab/examples/calibrate.rs`), for one physics at a time.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example experts --
//!   [--physics calibrated|FILE.json] [--episodes 200] [--seed 900000]`
//!
//! Prints one line per expert, then `all at their bars: true|false`.

use std::path::PathBuf;

use clap::Parser;
use qmp_lab::EXPERT_BARS;
use qmp_sim::Physics;

#[derive(Parser)]
struct Args {
    /// A preset's name or a JSON object of qmp_sim::Physics fields to change.
    #[arg(long)]
    physics: Option<PathBuf>,
    #[arg(long, default_value_t = 200)]
    episodes: u64,
    /// Episode i resets with seed + i (900000 on: seeds no test or run uses).
    #[arg(long, default_value_t = 900_000)]
    seed: u64,
}

fn main() {
    let args = Args::parse();
    let physics = match &args.physics {
        None => Physics::default(),
        Some(p) => qmp_lab::physics(&p.to_string_lossy()).unwrap_or_else(|e| panic!("--physics {e}")),
    };
    if args.episodes == 0 {
        panic!("--episodes: at least 1");
    }
    let (rates, all) = qmp_lab::experts(physics, args.seed, args.episodes);
    for ((task, ok), (_, bar)) in rates.iter().zip(EXPERT_BARS) {
        println!("{:<15} {ok:.3} (bar {bar:.2})", task.name());
    }
    println!("all at their bars: {all}");
}
