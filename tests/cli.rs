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
fn bench_runs_qmp_bench_with_its_arguments_and_status() {
    // A stand-in for qmp-bench that echoes its arguments and exits 3.
    let dir = std::env::temp_dir().join(format!("qmp-cli-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fake = dir.join("qmp-bench");
    std::fs::write(&fake, "#!/bin/sh\necho \"$@\"\nexit 3\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_qmp"))
        .args(["bench", "sim", "--steps", "10", "--help"])
        .env("QMP_BENCH_BIN", &fake)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "sim --steps 10 --help");
    // Without it: a clear error, not a panic.
    let out = Command::new(env!("CARGO_BIN_EXE_qmp"))
        .args(["bench", "sim"])
        .env("QMP_BENCH_BIN", dir.join("missing"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("qmp-bench") && !err.contains("panicked"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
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
