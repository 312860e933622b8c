//! The calibration search: which contact and finger parameters make our
//! PickAndPlace explore like MuJoCo's (the exploration fingerprint,
//! `lab/scripts/fingerprint.py`), with the scripted experts still at their
//! SPEC bars.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example calibrate --
//!   --log lab/logs/calibrate-DATE.jsonl [--random 24] [--local 24] [--episodes 10000]
//!   [--her-episodes 3000] [--threads 2] [--seed 0] [--target lab/fingerprint/results]
//!   [--base original|calibrated|FILE.json] [--sigma 0.15]`
//!
//! Candidate 0 is the base physics (`--base`, by default the original one, as shipped until 2026-12-25:
//! the box's parameters are set on it, the others, such as the gripper's
//! servo, keep its values); then `--random` candidates drawn
//! uniformly from the box below (log-uniform where marked), then `--local`
//! steps of a (1+1) evolution strategy around the best feasible candidate
//! so far (a Gaussian step in the box's unit coordinates, `--sigma` at
//! first, doubled after a success and shrunk by a quarter after a failure). Every candidate
//! is one JSON line of the log, so an interrupted search resumes where it
//! stopped (the log is read back first; the same arguments give the same
//! candidates).
//!
//! `--candidate FILE.json` evaluates one given candidate instead (an object
//! of unit coordinates by parameter name, as the log's `unit`), appends it
//! to the log as phase `--phase` and prints its line:
//! `lab/scripts/calibrate_model.py` proposes candidates that way.
//!
//! A candidate's loss: over the behaviours of the target directory's MuJoCo
//! results (uniform and the HER policies) and the rows of the fingerprint,
//! the squared log ratio of its share to MuJoCo's (shares as (k + 0.5) / (n +
//! 1)) divided by that ratio's variance (1 / (k + 0.5) in each simulator,
//! plus 0.04 for what counting does not explain), plus the squared log ratio
//! of the touch speed's median and 90th percentile over 0.05: about one per
//! row for a simulator that explores as MuJoCo does. (Lines of the log before 2026-12-23 23:40
//! hold the unweighted loss; calibrate_model.py recomputes from the rows.) Feasible: the five experts, 100 episodes each on seeds
//! 900000 on, at their bars (reach 0.99, push 0.90, pick-and-place 0.95,
//! pick-obstacle 0.90, pick-and-throw 0.40).

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Parser;
use qmp_lab::{ROWS, SPEED_BIN, Tally};
use qmp_nets::SavedPolicy;
use qmp_sim::{Physics, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde_json::{Value, json};

#[derive(Parser)]
struct Args {
    /// The search's log (JSON lines; read back to resume).
    #[arg(long)]
    log: PathBuf,
    /// Candidates drawn at random from the box.
    #[arg(long, default_value_t = 24)]
    random: usize,
    /// (1+1) evolution steps after them.
    #[arg(long, default_value_t = 24)]
    local: usize,
    /// Uniform-random episodes per candidate.
    #[arg(long, default_value_t = 10000)]
    episodes: u64,
    /// Episodes per HER behaviour and candidate.
    #[arg(long, default_value_t = 3000)]
    her_episodes: u64,
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where fingerprint.py keeps the MuJoCo results (mujoco-*.json).
    #[arg(long, default_value = "lab/fingerprint/results")]
    target: PathBuf,
    /// Evaluate only this candidate: a JSON object of unit coordinates by parameter name.
    #[arg(long)]
    candidate: Option<PathBuf>,
    /// The phase a `--candidate` is logged under.
    #[arg(long, default_value = "given")]
    phase: String,
    /// The physics the box's parameters are set on: a preset's name or a JSON file of Physics fields.
    #[arg(long, default_value = "original")]
    base: String,
    /// The evolution strategy's first step size, in unit coordinates.
    #[arg(long, default_value_t = 0.15)]
    sigma: f32,
}

/// One searched parameter: its name, range and whether it is searched on a log scale.
struct Dim {
    name: &'static str,
    lo: f32,
    hi: f32,
    log: bool,
}

const fn dim(name: &'static str, lo: f32, hi: f32, log: bool) -> Dim {
    Dim { name, lo, hi, log }
}

/// The box. `pad_bottom` is how far the pads reach below the grip point
/// (their top stays at the palm); the softness pairs are (Hz, damping ratio).
const DIMS: [Dim; 12] = [
    dim("finger_close_speed", 0.3, 3.0, true),
    dim("finger_open_speed", 0.3, 3.0, true),
    dim("finger_close_force", 80.0, 800.0, true),
    dim("finger_open_force", 80.0, 3000.0, true),
    dim("finger_mass", 0.5, 8.0, true),
    dim("pad_bottom", 0.010, 0.022, false),
    dim("pad_friction", 0.8, 2.0, false),
    dim("block_friction", 0.7, 1.3, false),
    dim("contact_hz", 30.0, 150.0, true),
    dim("contact_damping", 1.0, 20.0, true),
    dim("static_hz", 20.0, 150.0, true),
    dim("static_damping", 1.0, 20.0, true),
];

/// The pads' top above the grip point (the shipped pads end at the palm).
fn pad_top() -> f32 {
    let d = Physics::original();
    d.pad_offset_z + d.pad_half[2]
}

/// Unit coordinates (0..1 per dimension) to physics, set on `base`.
fn physics_at(base: Physics, u: &[f32]) -> Physics {
    let v: Vec<f32> = DIMS
        .iter()
        .zip(u)
        .map(|(d, &x)| {
            let x = x.clamp(0.0, 1.0);
            if d.log {
                (d.lo.ln() + x * (d.hi.ln() - d.lo.ln())).exp()
            } else {
                d.lo + x * (d.hi - d.lo)
            }
        })
        .collect();
    let mut p = base;
    p.finger_close_speed = v[0];
    p.finger_open_speed = v[1];
    p.finger_close_force = v[2];
    p.finger_open_force = v[3];
    p.finger_mass = v[4];
    let (top, bottom) = (pad_top(), v[5]);
    p.pad_half[2] = 0.5 * (top + bottom);
    p.pad_offset_z = 0.5 * (top - bottom);
    p.pad_friction = v[6];
    p.block_friction = v[7];
    p.contact_softness = [v[8], v[9]];
    p.static_contact_softness = [v[10], v[11]];
    p
}

/// Physics to unit coordinates (the inverse of [`physics_at`], clamped to the box).
fn unit_of(p: &Physics) -> Vec<f32> {
    let v = [
        p.finger_close_speed,
        p.finger_open_speed,
        p.finger_close_force,
        p.finger_open_force,
        p.finger_mass,
        p.pad_bottom_below_grip(),
        p.pad_friction,
        p.block_friction,
        p.contact_softness[0],
        p.contact_softness[1],
        p.static_contact_softness[0],
        p.static_contact_softness[1],
    ];
    DIMS.iter()
        .zip(v)
        .map(|(d, x)| {
            let u = if d.log {
                (x.ln() - d.lo.ln()) / (d.hi.ln() - d.lo.ln())
            } else {
                (x - d.lo) / (d.hi - d.lo)
            };
            u.clamp(0.0, 1.0)
        })
        .collect()
}

/// MuJoCo's fingerprint, by behaviour.
struct Target {
    behaviour: String,
    episodes: u64,
    counts: Vec<u64>,
    speed: [f32; 2],
}

fn quantiles(hist: &[u64]) -> [f32; 2] {
    let total: u64 = hist.iter().sum();
    let at = |q: f64| {
        let mut acc = 0;
        for (i, c) in hist.iter().enumerate() {
            acc += c;
            if total > 0 && acc as f64 >= q * total as f64 {
                return (i as f32 + 0.5) * SPEED_BIN;
            }
        }
        f32::NAN
    };
    [at(0.5), at(0.9)]
}

fn targets(dir: &Path) -> Vec<Target> {
    let mut out = Vec::new();
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| {
            panic!(
                "{}: {e} (run lab/scripts/fingerprint.py --sims mujoco first)",
                dir.display()
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("mujoco-"))
        })
        .collect();
    files.sort();
    for f in files {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&f).expect("readable")).expect("JSON");
        if v["task"].as_str().is_some_and(|t| t != "pick-and-place") {
            continue; // push's fingerprint: other rows
        }
        let hist: Vec<u64> = v["touch_speed_hist"]["counts"]
            .as_array()
            .expect("hist")
            .iter()
            .map(|x| x.as_u64().unwrap_or(0))
            .collect();
        out.push(Target {
            behaviour: v["behaviour"].as_str().expect("behaviour").to_string(),
            episodes: v["episodes"].as_u64().expect("episodes"),
            counts: ROWS.iter().map(|r| v["counts"][r].as_u64().unwrap_or(0)).collect(),
            speed: quantiles(&hist),
        });
    }
    assert!(!out.is_empty(), "no mujoco-*.json in {}", dir.display());
    out
}

/// The log ratio's variance beyond counting: a row 1.5 times MuJoCo's (log
/// 0.405) with no counting noise scores about 4.
const TOLERANCE: f64 = 0.04;

fn share(k: u64, n: u64) -> f64 {
    (k as f64 + 0.5) / (n as f64 + 1.0)
}

/// Expert success over 100 episodes per task (seeds 900000 on), and whether every one is at its bar.
fn experts(physics: Physics) -> (Value, bool) {
    let (rates, all) = qmp_lab::experts(physics, 900_000, 100);
    let v = rates
        .into_iter()
        .map(|(t, ok)| (t.name().to_string(), ok.into()))
        .collect();
    (Value::Object(v), all)
}

fn evaluate(
    physics: Physics,
    targets: &[Target],
    policies: &[Option<SavedPolicy>],
    args: &Args,
) -> (f64, Value, Value, bool) {
    let mut loss = 0.0;
    let mut rows = serde_json::Map::new();
    for (t, p) in targets.iter().zip(policies) {
        let n = if p.is_none() { args.episodes } else { args.her_episodes };
        let tally: Tally = qmp_lab::run(Task::PickAndPlace, physics, p.as_ref(), 10000, 0, n, args.threads);
        let mut r = serde_json::Map::new();
        for (i, row) in ROWS.iter().enumerate() {
            let (ours, theirs) = (share(tally.counts[i], n), share(t.counts[i], t.episodes));
            // Divided by the log ratio's variance from counting, plus TOLERANCE.
            let var = 1.0 / (tally.counts[i] as f64 + 0.5) + 1.0 / (t.counts[i] as f64 + 0.5) + TOLERANCE;
            loss += (ours / theirs).ln().powi(2) / var;
            r.insert(row.to_string(), json!([tally.counts[i], n]));
        }
        let speed = quantiles(&tally.hist);
        for (ours, theirs) in speed.iter().zip(t.speed) {
            if ours.is_finite() && theirs.is_finite() {
                // A quantile's log ratio, counted as if its variance were 0.01.
                loss += ((ours / theirs) as f64).ln().powi(2) / (0.01 + TOLERANCE);
            }
        }
        r.insert("touch_speed_p50_p90".into(), json!(speed));
        rows.insert(t.behaviour.clone(), Value::Object(r));
    }
    let (experts, feasible) = experts(physics);
    (loss, Value::Object(rows), experts, feasible)
}

/// Evaluates the candidate at unit coordinates `u` (`physics` itself) and appends its line to `log`.
#[allow(clippy::too_many_arguments)]
fn evaluate_and_log(
    i: usize,
    phase: &str,
    u: &[f32],
    physics: Physics,
    targets: &[Target],
    policies: &[Option<SavedPolicy>],
    args: &Args,
    log: &mut std::fs::File,
) -> (f64, bool) {
    let t0 = std::time::Instant::now();
    let (loss, rows, experts, feasible) = evaluate(physics, targets, policies, args);
    let unit: serde_json::Map<String, Value> = DIMS
        .iter()
        .zip(u)
        .map(|(d, x)| (d.name.to_string(), json!(x)))
        .collect();
    let line = json!({
        "i": i, "phase": phase, "loss": loss, "feasible": feasible, "physics": physics, "unit": unit,
        "experts": experts, "rows": rows, "seconds": t0.elapsed().as_secs_f64().round(),
    });
    writeln!(log, "{line}").expect("log writable");
    eprintln!("{i:>3} {phase:<7} loss {loss:8.3} feasible {feasible} experts {experts}");
    (loss, feasible)
}

fn main() {
    // SAFETY: no other thread runs yet.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    let args = Args::parse();
    let base = qmp_lab::physics(&args.base).unwrap_or_else(|e| panic!("--base {e}"));
    let targets = targets(&args.target);
    let policies: Vec<Option<SavedPolicy>> = targets
        .iter()
        .map(|t| qmp_lab::behaviour(&t.behaviour).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let done: Vec<Value> = std::fs::read_to_string(&args.log)
        .map(|s| s.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
        .unwrap_or_default();
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&args.log)
        .unwrap_or_else(|e| panic!("{}: {e}", args.log.display()));
    if let Some(file) = &args.candidate {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(file).expect("readable")).expect("JSON");
        let u: Vec<f32> = DIMS
            .iter()
            .map(|d| {
                v[d.name]
                    .as_f64()
                    .unwrap_or_else(|| panic!("{}: no {}", file.display(), d.name)) as f32
            })
            .collect();
        evaluate_and_log(
            done.len(),
            &args.phase,
            &u,
            physics_at(base, &u),
            &targets,
            &policies,
            &args,
            &mut log,
        );
        return;
    }
    // The search's own lines (a --candidate line is not one of its steps).
    let done: Vec<&Value> = done
        .iter()
        .filter(|v| matches!(v["phase"].as_str(), Some("shipped" | "base" | "random" | "local")))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    // (loss, unit coordinates, physics) of the best feasible candidate, and the step size.
    let mut best: Option<(f64, Vec<f32>, Physics)> = None;
    let mut sigma = args.sigma;
    let first = if base == Physics::original() { "shipped" } else { "base" };
    let total = 1 + args.random + args.local;
    for i in 0..total {
        // The candidate: drawn even when the log has it, so the stream stays the same.
        let (phase, u) = if i == 0 {
            (first, unit_of(&base))
        } else if i <= args.random {
            ("random", (0..DIMS.len()).map(|_| rng.random::<f32>()).collect())
        } else {
            let base = best.as_ref().map(|b| b.1.clone()).unwrap_or_else(|| unit_of(&base));
            let step: Vec<f32> = base
                .iter()
                .map(|x| (x + sigma * Distribution::<f32>::sample(&StandardNormal, &mut rng)).clamp(0.0, 1.0))
                .collect();
            ("local", step)
        };
        let physics = if i == 0 { base } else { physics_at(base, &u) };
        let (loss, feasible) = match done.get(i) {
            Some(v) => (
                v["loss"].as_f64().unwrap_or(f64::INFINITY),
                v["feasible"].as_bool() == Some(true),
            ),
            None => evaluate_and_log(i, phase, &u, physics, &targets, &policies, &args, &mut log),
        };
        let better = feasible && best.as_ref().is_none_or(|b| loss < b.0);
        if phase == "local" {
            sigma = if better {
                (sigma * 2.0).min(0.5)
            } else {
                (sigma * 0.75).max(0.02)
            };
        }
        if better {
            best = Some((loss, u, physics));
        }
    }
    if let Some((loss, _, physics)) = best {
        println!("{}", json!({"best_loss": loss, "physics": physics}));
    }
}
