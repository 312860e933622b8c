//! Where push's "coasting" comes from (the fingerprint's coasted rows,
//! `lab/src/lib.rs`): over uniform-random push episodes, every free step
//! (gripper 9+ cm from the block at both ends, block on the table) binned by
//! how far the block moved in it, and the block's tilt at those steps. The
//! twin of `lab/scripts/coast_probe_mujoco.py`; both print one JSON line.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example coast_probe --
//!   [--episodes 3000] [--seed 10000] [--physics FILE.json]`

use clap::Parser;
use qmp_lab::{FREE, ON_TABLE};
use qmp_sim::{FetchEnv, Physics, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Upper edges of the per-step displacement bins, m.
const BINS: [f32; 5] = [0.0005, 0.002, 0.005, 0.02, f32::INFINITY];

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 3000)]
    episodes: u64,
    #[arg(long, default_value_t = 10000)]
    seed: u64,
    /// A preset's name or a JSON object of qmp_sim::Physics fields to change.
    #[arg(long)]
    physics: Option<String>,
}

fn main() {
    let args = Args::parse();
    let physics = match &args.physics {
        None => Physics::default(),
        Some(p) => qmp_lab::physics(p).unwrap_or_else(|e| panic!("--physics {e}")),
    };
    let mut env = FetchEnv::with_physics(Task::Push, physics).expect("validated");
    let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
    // Per bin: free steps and the path they add up to.
    let (mut steps, mut path) = ([0u64; BINS.len()], [0f64; BINS.len()]);
    // Free steps that move the block 2 mm+, with the block tilted 5 degrees+.
    let (mut moving, mut tilted) = (0u64, 0u64);
    for i in 0..args.episodes {
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i);
        let mut prev = env.reset(args.seed + i).observation;
        let z0 = prev[5];
        for _ in 0..env.spec().episode_len {
            let a: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0..=1.0)).collect();
            let o = env.step(&a).expect("finite").obs.observation;
            let free = norm(&prev[6..9]) > FREE && norm(&o[6..9]) > FREE;
            let on = prev[5] - z0 > ON_TABLE && o[5] - z0 > ON_TABLE;
            if free && on {
                let d = norm(&[o[3] - prev[3], o[4] - prev[4]]);
                let k = BINS.iter().position(|&e| d < e).expect("last bin is infinite");
                steps[k] += 1;
                path[k] += d as f64;
                if d >= 0.002 {
                    moving += 1;
                    tilted += (o[11].abs().max(o[12].abs()) > 5f32.to_radians()) as u64;
                }
            }
            prev = o;
        }
    }
    println!(
        "{}",
        serde_json::json!({
            "sim": "qmp-sim (rapier3d)", "episodes": args.episodes, "physics": args.physics,
            "bins_m": BINS.iter().map(|e| if e.is_finite() { serde_json::json!(e) } else { serde_json::json!("inf") }).collect::<Vec<_>>(),
            "free_steps": steps, "path_m": path, "moving_steps": moving, "moving_tilted_5deg": tilted,
        })
    );
}
