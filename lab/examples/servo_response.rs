//! How far the gripper moves per step under a constant action, in free
//! space (Reach, x axis), for the shipped physics or `--physics FILE.json`:
//! the calibration of `servo_gain` and `servo_max_accel` against MuJoCo's
//! figures (`lab/logs/lift-probes-2026-12-15.log`, `x_disp_cm_by_action`:
//! 0.8 cm per step at 0.25, 3.2 at 1, after a first step of about 0.9 of it).
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example servo_response -- [--physics FILE.json]`
use qmp_sim::{FetchEnv, Physics, Task};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let physics = match args.iter().position(|a| a == "--physics") {
        Some(i) => serde_json::from_str(&std::fs::read_to_string(&args[i + 1]).expect("readable")).expect("JSON"),
        None => Physics::default(),
    };
    for a in [0.25f32, 0.5, 0.75, 1.0] {
        let mut env = FetchEnv::with_physics(Task::Reach, physics).expect("valid");
        let mut x = env.reset(0).observation[0];
        let mut steps = Vec::new();
        for t in 0..9 {
            let act = if t < 6 { [-a, 0.0, 0.0, 0.0] } else { [0.0; 4] };
            let nx = env.step(&act).expect("finite").obs.observation[0];
            steps.push(format!("{:.2}", (x - nx) * 100.0));
            x = nx;
        }
        println!("action {a}: cm per step {}", steps.join(" "));
    }
}
