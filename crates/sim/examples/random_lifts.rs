//! How often uniform random actions move, lift and hold the block in our
//! PickAndPlace, optionally with the gripper slowed: our side of the
//! random-exploration comparison with MuJoCo in docs/results.md ("Why the
//! lift comes late"), and the test of whether chance lifts are rarer here
//! because random actions move our gripper faster (they are not: slowing it
//! makes touches and 2 cm rises rarer, and 5 cm lifts no more common).
//!
//! Each episode resets `Task::PickAndPlace` (plain resets, no grasped starts)
//! with a seed drawn from the run's generator and takes 50 actions drawn
//! uniform in [-1, 1]^4, whose x, y and z components are then multiplied by
//! `--scale` (the finger component is left as drawn). The counts are those of
//! `qmp episodes` (src/episodes.rs): "moved" = the block centre came 1 cm
//! (horizontally) from where the first observation had it, at some step after
//! it; "rose 2 cm" / "rose 5 cm" = at some step after the first observation
//! it was that far above its resting height `BLOCK_REST_Z`; "up at end" = still
//! 2 cm above it at the last step.
//!
//! Also measured, from the same steps: how far the gripper moved per step in
//! free space (block at least 12 cm away and gripper 5 cm above the table before
//! and after the step, target not clipped by the workspace), next to how far the
//! action asked it to move.
//!
//! Run: `cargo run --release -p qmp-sim --example random_lifts -- --episodes N --scale S --seed K`
//! (defaults 2000, 1, 0). Prints one JSON line.
//!
//! At `--scale 1` these are the episodes of HER's random warm-up, so its shares
//! compare with the cycle-0 row of `qmp episodes DIR` after `qmp train
//! pick-and-place --method her --cycles 1 --set warmup_steps=100000 --out DIR`
//! (2,000 random episodes, other seeds) and with `bench/mujoco_lift_rates.py`
//! (MuJoCo's FetchPickAndPlace; it measures rises from the first observation's
//! block height, which is the resting height there).

use std::time::Instant;

use qmp_sim::task::{ACTION_SCALE, BLOCK_REST_Z, TABLE_TOP_Z};
use qmp_sim::{FetchEnv, Task};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Heights above the resting block's centre that count as lifted (as in `qmp episodes`).
const LOW: f32 = 0.02;
const HIGH: f32 = 0.05;
/// Horizontal travel that counts as having moved the block.
const MOVED: f32 = 0.01;
/// Free space: the block at least this far from the grip point ...
const FREE_BLOCK_DIST: f32 = 0.12;
/// ... and the grip point at least this high above the table top.
const FREE_ABOVE_TABLE: f32 = 0.05;

#[derive(Default)]
struct Counts {
    moved: u64,
    rose_low: u64,
    rose_high: u64,
    up_at_end: u64,
    steps_up: u64,
}

/// Gripper displacement per step, summed over the free-space steps.
#[derive(Default)]
struct Speed {
    steps: u64,
    free: u64,
    /// Sum of |displacement| (m).
    moved: f64,
    /// Sum of |commanded displacement| (m): |a_xyz| * ACTION_SCALE after scaling.
    asked: f64,
    /// Sum of |displacement| along each axis (m).
    moved_axis: [f64; 3],
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub(a: &[f32], b: &[f32]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| {
            v.parse().unwrap_or_else(|_| panic!("{name} takes a number, got {v}"))
        })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        eprintln!("usage: random_lifts [--episodes N (2000)] [--scale S (1)] [--seed K (0)]");
        return;
    }
    let episodes: u64 = arg(&args, "--episodes", 2000);
    let scale: f32 = arg(&args, "--scale", 1.0);
    let seed: u64 = arg(&args, "--seed", 0);

    let task = Task::PickAndPlace;
    let len = task.spec().episode_len;
    let [lo, hi] = task.workspace();
    let mut env = FetchEnv::new(task);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = Counts::default();
    let mut sp = Speed::default();
    let mut first_block_z = None;
    let free = |o: &[f32]| norm(sub(&o[3..6], &o[0..3])) >= FREE_BLOCK_DIST && o[2] >= TABLE_TOP_Z + FREE_ABOVE_TABLE;
    let t0 = Instant::now();

    for _ in 0..episodes {
        let mut o = env.reset(rng.next_u64()).observation;
        let start = [o[3], o[4], o[5]];
        first_block_z.get_or_insert(start[2]);
        let (mut moved, mut rose_low, mut rose_high) = (false, false, false);
        let mut up = 0.0;
        for _ in 0..len {
            let mut a: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
            for x in &mut a[..3] {
                *x *= scale;
            }
            let next = env.step(&a).expect("finite action of length 4").obs.observation;
            // The gripper's step, where nothing but the servo moved it.
            let delta = [a[0] * ACTION_SCALE, a[1] * ACTION_SCALE, a[2] * ACTION_SCALE];
            let clipped = (0..3).any(|i| !(lo[i]..=hi[i]).contains(&(o[i] + delta[i])));
            sp.steps += 1;
            if !clipped && free(&o) && free(&next) {
                let d = sub(&next[0..3], &o[0..3]);
                sp.free += 1;
                sp.moved += f64::from(norm(d));
                sp.asked += f64::from(norm(delta));
                for (s, x) in sp.moved_axis.iter_mut().zip(d) {
                    *s += f64::from(x.abs());
                }
            }
            o = next;
            let (dx, dy) = (o[3] - start[0], o[4] - start[1]);
            moved |= (dx * dx + dy * dy).sqrt() >= MOVED;
            up = o[5] - BLOCK_REST_Z;
            rose_low |= up >= LOW;
            rose_high |= up >= HIGH;
            c.steps_up += u64::from(up >= LOW);
        }
        c.moved += u64::from(moved);
        c.rose_low += u64::from(rose_low);
        c.rose_high += u64::from(rose_high);
        c.up_at_end += u64::from(up >= LOW);
    }
    let dt = t0.elapsed().as_secs_f64();

    let n = episodes.max(1) as f64;
    let share = |k: u64| k as f64 / n;
    let free_n = sp.free.max(1) as f64;
    let cm = |m: f64| (m / free_n * 1e4).round() / 100.0;
    println!(
        "{{\"sim\": \"qmp-sim (rapier3d)\", \"task\": \"{task}\", \"scale\": {scale}, \"episodes\": {episodes}, \
         \"steps_per_episode\": {len}, \"seed\": {seed}, \
         \"moved\": {}, \"rose_2cm\": {}, \"rose_5cm\": {}, \"up_at_end\": {}, \
         \"moved_count\": {}, \"rose_2cm_count\": {}, \"rose_5cm_count\": {}, \"up_at_end_count\": {}, \
         \"mean_steps_up\": {:.4}, \
         \"free_steps\": {}, \"free_step_share\": {:.4}, \"grip_step_cm_free\": {}, \"asked_step_cm_free\": {}, \
         \"grip_step_cm_free_by_axis\": [{}, {}, {}], \
         \"block_rest_z\": {BLOCK_REST_Z}, \"first_reset_block_z\": {}, \"env_steps\": {}, \"steps_per_s\": {:.0}}}",
        share(c.moved),
        share(c.rose_low),
        share(c.rose_high),
        share(c.up_at_end),
        c.moved,
        c.rose_low,
        c.rose_high,
        c.up_at_end,
        c.steps_up as f64 / n,
        sp.free,
        sp.free as f64 / sp.steps.max(1) as f64,
        cm(sp.moved),
        cm(sp.asked),
        cm(sp.moved_axis[0]),
        cm(sp.moved_axis[1]),
        cm(sp.moved_axis[2]),
        first_block_z.unwrap_or(f32::NAN),
        sp.steps,
        sp.steps as f64 / dt,
    );
}
