//! Cross-process tests of the `qmp-bench` binary: its JSON result lines,
//! which the timing scripts and the docs' figures read.

use std::process::{Command, Output};

fn bench(args: &[&str]) -> Output {
    // Defaults such as `primitives` are relative to the repository's root.
    Command::new(env!("CARGO_BIN_EXE_qmp-bench"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .output()
        .expect("run qmp-bench")
}

fn last_json(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .last()
        .unwrap_or_else(|| panic!("no output; stderr: {}", String::from_utf8_lossy(&out.stderr)));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"))
}

#[test]
fn bench_sim_prints_steps_per_sec() {
    let out = bench(&["sim", "--task", "push", "--steps", "2000"]);
    assert!(out.status.success());
    let v = last_json(&out);
    assert_eq!(v["task"], "push");
    assert!(v["steps_per_sec"].as_f64().unwrap() > 0.0);
}

#[test]
fn bench_qmp_times_the_same_steps_alone() {
    // 120 steps of 2 environments: two whole episodes and a part of one,
    // each replayed without the switch (the bench fails if a replay does
    // not end where its episode did).
    for behaviour in ["qmp", "her"] {
        let args = ["qmp", "--envs", "2", "--steps", "120", "--behaviour", behaviour];
        let out = bench(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v = last_json(&out);
        assert_eq!(v["behaviour"], behaviour);
        assert_eq!(v["envs"], 2);
        let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"));
        let (sim, alone, switch) = (
            f("sim_us_per_env_step"),
            f("sim_alone_us_per_env_step"),
            f("switch_us_per_env_step"),
        );
        assert!(sim > 0.0 && alone > 0.0 && switch > 0.0, "{v}");
        // Both ratios from the printed (rounded) times, within their rounding.
        assert!(
            (f("added_over_sim_alone") - ((sim + switch) / alone - 1.0)).abs() < 0.01,
            "{v}"
        );
        assert!((f("switch_over_sim") - switch / sim).abs() < 0.01, "{v}");
        if behaviour == "her" {
            assert_eq!(v["candidates_per_env"], 1);
            assert_eq!(v["kernel"], "f32");
        } else {
            assert_eq!(v["candidates_per_env"], 8);
        }
    }
}
