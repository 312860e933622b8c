//! Cross-process tests of the `qmp` binary: JSON result lines and error messages.

use std::process::{Command, Output};

fn qmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qmp"))
        .args(args)
        .output()
        .expect("run qmp")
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
fn expert_prints_success_json() {
    let out = qmp(&["expert", "reach", "--episodes", "10", "--seed", "5"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = last_json(&out);
    assert_eq!(v["task"], "reach");
    assert_eq!(v["episodes"], 10);
    assert!(v["success_rate"].as_f64().unwrap() >= 0.9);
}

#[test]
fn bench_sim_prints_steps_per_sec() {
    let out = qmp(&["bench", "sim", "--task", "push", "--steps", "2000"]);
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
        let args = [
            "bench",
            "qmp",
            "--envs",
            "2",
            "--steps",
            "120",
            "--behaviour",
            behaviour,
        ];
        let out = qmp(&args);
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

#[test]
fn render_writes_gif_and_png() {
    let dir = std::env::temp_dir().join(format!("qmp-cli-render-{}", std::process::id()));
    for name in ["ep.gif", "nested/ep.png"] {
        let path = dir.join(name);
        let out = qmp(&[
            "render",
            "pick-obstacle",
            "--seed",
            "1",
            "--out",
            path.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(std::fs::metadata(&path).unwrap().len() > 1000, "{name} too small");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let out = qmp(&["expert", "fly"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown task `fly`") && err.contains("pick-and-place"),
        "{err}"
    );

    let out = qmp(&["render", "reach", "--out", "/tmp/x.jpg"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".gif or .png"));

    let out = qmp(&["expert", "reach", "--episodes", "0"]);
    assert!(!out.status.success());
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
}
