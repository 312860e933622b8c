//! How fast and how close a reach policy brings the gripper to its goal.
//!
//! `cargo run --release -p qmp-actor --example reach_precision -- DIR [DIR ...]`
//! runs 200 Reach episodes (seeds 1,000,000 on) with each exported policy's
//! deterministic actor and prints, per policy, the mean first step within
//! 5, 2 and 1 cm of the goal, the share of episodes that get there, and the
//! mean distance over the last 10 steps. A diagnostic for primitives, not a test.
use qmp_nets::SavedPolicy;
use qmp_sim::{FetchEnv, Task, goal_distance};

fn main() {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    assert!(!dirs.is_empty(), "usage: reach_precision DIR [DIR ...]");
    for dir in dirs {
        let saved = SavedPolicy::load(std::path::Path::new(&dir)).expect("policy");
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
        let f = |k: usize| first[k] / hits[k].max(1) as f64;
        println!(
            "{dir}: within 5 cm {:.0}% at step {:.1}, 2 cm {:.0}% at {:.1}, 1 cm {:.0}% at {:.1}; last-10-step distance {:.2} cm",
            hits[0] as f64 / n as f64 * 100.0,
            f(0),
            hits[1] as f64 / n as f64 * 100.0,
            f(1),
            hits[2] as f64 / n as f64 * 100.0,
            f(2),
            tail / n as f64 * 100.0
        );
    }
}
