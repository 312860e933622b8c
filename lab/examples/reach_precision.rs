//! How fast and how close a reach policy brings the gripper to its goal.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example reach_precision -- DIR [DIR ...]`
//! runs 200 Reach episodes (seeds 1,000,000 on) with each exported policy's
//! deterministic actor (in f32) and prints, per policy, the share of
//! episodes whose gripper comes within 5, 2 and 1 cm of the goal and the
//! mean first step it does, and the mean distance over the last 10 steps.
//! A diagnostic for primitives, not a test.
use qmp_nets::SavedPolicy;
use qmp_sim::{FetchEnv, Task, goal_distance};

fn main() {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    if dirs.is_empty() {
        eprintln!("usage: reach_precision DIR [DIR ...] (exported reach policies, e.g. primitives/reach)");
        std::process::exit(2);
    }
    for dir in dirs {
        let saved = match SavedPolicy::load(std::path::Path::new(&dir)) {
            Ok(s) if s.meta.task == "reach" => s,
            Ok(s) => {
                eprintln!("{dir}: a {} policy, not a reach one", s.meta.task);
                std::process::exit(2);
            }
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(2);
            }
        };
        let mut env = FetchEnv::new(Task::Reach);
        let len = env.spec().episode_len;
        let radii = [0.05f32, 0.02, 0.01];
        let (mut first, mut hits) = ([0.0f64; 3], [0u32; 3]);
        let mut tail = 0.0f64;
        let n = 200u64;
        for i in 0..n {
            let mut o = env.reset(1_000_000 + i);
            let mut got = [None; 3];
            for t in 0..len {
                let a = saved.policy.act(&o.observation, &o.desired_goal).expect("act");
                let s = env.step(&a).expect("step");
                o = s.obs;
                let d = goal_distance(&o.achieved_goal, &o.desired_goal);
                for (k, r) in radii.iter().enumerate() {
                    if got[k].is_none() && d < *r {
                        got[k] = Some(t + 1);
                    }
                }
                if t + 10 >= len {
                    tail += d as f64 / 10.0;
                }
            }
            for k in 0..3 {
                if let Some(t) = got[k] {
                    first[k] += t as f64;
                    hits[k] += 1;
                }
            }
        }
        let within: Vec<String> = (0..3)
            .map(|k| match hits[k] {
                0 => format!("{:.0} cm never", radii[k] * 100.0),
                h => format!(
                    "{:.0} cm in {:.0}% (first at step {:.1})",
                    radii[k] * 100.0,
                    h as f64 / n as f64 * 100.0,
                    first[k] / h as f64
                ),
            })
            .collect();
        println!(
            "{dir}: within {}; mean distance over the last 10 steps {:.2} cm",
            within.join(", "),
            tail / n as f64 * 100.0
        );
    }
}
