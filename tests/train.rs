//! Cross-process tests of `qmp train`, `qmp eval`, `qmp export-primitive`:
//! outputs, resume, and refusals with clear messages.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn qmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qmp"))
        .args(args)
        .output()
        .expect("run qmp")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "qmp failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn err(out: &Output) -> String {
    assert!(!out.status.success(), "qmp should have failed");
    let e = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!e.contains("panicked"), "panic instead of an error: {e}");
    e
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qmp-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A tiny but complete protocol: 2 warm-up episodes, 3 episodes a cycle.
const SMALL: [&str; 12] = [
    "--set",
    "warmup_steps=100",
    "--set",
    "episodes_per_cycle=3",
    "--set",
    "batches_per_episode=2",
    "--set",
    "test_episodes=4",
    "--set",
    "hidden=[32, 32]",
    "--set",
    "batch_size=16",
];

fn train(task: &str, dir: &Path, cycles: &str) -> Output {
    let mut args = vec!["train", task, "--cycles", cycles, "--out", dir.to_str().unwrap()];
    args.extend(SMALL);
    qmp(&args)
}

#[test]
fn train_writes_outputs_and_resume_continues_the_numbering() {
    let dir = tmp("resume");
    let line = ok(&train("reach", &dir, "2"));
    assert!(line.contains("\"cycles\":2"), "{line}");
    for f in [
        "progress.csv",
        "success.png",
        "config.toml",
        "checkpoint.bin",
        "episodes.bin",
    ] {
        assert!(dir.join(f).exists(), "missing {f}");
    }
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(
        config.contains("batch_size = 16") && config.contains("gamma = 0.98"),
        "resolved config: {config}"
    );

    ok(&qmp(&["train", "--resume", dir.to_str().unwrap(), "--cycles", "3"]));
    let csv = std::fs::read_to_string(dir.join("progress.csv")).unwrap();
    let cycles: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(cycles, ["1", "2", "3"]);
    assert!(csv.starts_with("cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,seconds"));

    // A run directory is not overwritten by a new run.
    let e = err(&train("reach", &dir, "1"));
    assert!(e.contains("already holds a run") && e.contains("--resume"), "{e}");
    // Nor resumed as another task.
    let e = err(&qmp(&["train", "push", "--resume", dir.to_str().unwrap()]));
    assert!(e.contains("trains reach, not push"), "{e}");

    // eval and export-primitive work on the run; the export evaluates the same.
    let eval_run = ok(&qmp(&["eval", dir.to_str().unwrap(), "--episodes", "5"]));
    let prim = dir.join("exported");
    ok(&qmp(&[
        "export-primitive",
        dir.to_str().unwrap(),
        "--out",
        prim.to_str().unwrap(),
    ]));
    assert!(prim.join("policy.safetensors").exists() && prim.join("policy.json").exists());
    // The manifest names the physics its success was measured in: the run's, the default.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(prim.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["eval"]["physics"], "calibrated-floor", "{manifest}");
    let eval_prim = ok(&qmp(&["eval", prim.to_str().unwrap(), "--episodes", "5"]));
    assert_eq!(eval_run, eval_prim, "exported policy acts exactly like the run's");
    assert!(eval_run.contains("\"episodes\":5"), "{eval_run}");

    let gif = dir.join("trained.gif");
    ok(&qmp(&[
        "render",
        "--policy",
        dir.to_str().unwrap(),
        "--out",
        gif.to_str().unwrap(),
    ]));
    assert!(std::fs::metadata(&gif).unwrap().len() > 1000);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn checkpoints_of_other_versions_are_refused() {
    let dir = tmp("version");
    ok(&train("reach", &dir, "1"));
    let path = dir.join("checkpoint.bin");
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[0] = 99; // the format version is the first field
    std::fs::write(&path, bytes).unwrap();
    let e = err(&qmp(&["train", "--resume", dir.to_str().unwrap()]));
    assert!(e.contains("format version 99"), "{e}");
    let e = err(&qmp(&["eval", dir.to_str().unwrap()]));
    assert!(e.contains("format version 99"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_configs_name_the_key() {
    let dir = tmp("config");
    let e = err(&qmp(&[
        "train",
        "reach",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "gama=0.9",
    ]));
    assert!(e.contains("gama"), "{e}");
    let e = err(&qmp(&[
        "train",
        "reach",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "gamma=2",
    ]));
    assert!(e.contains("`gamma`"), "{e}");
    let file = std::env::temp_dir().join(format!("qmp-bad-{}.toml", std::process::id()));
    std::fs::write(&file, "batch_size = \"big\"\n").unwrap();
    let e = err(&qmp(&[
        "train",
        "reach",
        "--out",
        dir.to_str().unwrap(),
        "--config",
        file.to_str().unwrap(),
    ]));
    assert!(e.contains("batch_size"), "{e}");
    let e = err(&qmp(&["train"]));
    assert!(e.contains("name a task"), "{e}");
    let e = err(&qmp(&["eval", "/nonexistent/run"]));
    assert!(e.contains("/nonexistent/run"), "{e}");
    let _ = std::fs::remove_file(file);
    assert!(!dir.join("checkpoint.bin").exists(), "nothing trained on a bad config");
}

#[test]
fn a_killed_run_resumes_from_its_last_checkpoint() {
    let dir = tmp("kill");
    let mut args = vec!["train", "reach", "--cycles", "1000", "--out", dir.to_str().unwrap()];
    args.extend(SMALL);
    let mut child = Command::new(env!("CARGO_BIN_EXE_qmp")).args(&args).spawn().unwrap();
    let csv = dir.join("progress.csv");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count()) < 3 {
        assert!(std::time::Instant::now() < deadline, "no progress within 60 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL, mid-cycle most likely
    child.wait().unwrap();
    let done = std::fs::read_to_string(&csv).unwrap().lines().count() as u64 - 1;
    let target = (done + 2).to_string();
    ok(&qmp(&["train", "--resume", dir.to_str().unwrap(), "--cycles", &target]));
    let text = std::fs::read_to_string(&csv).unwrap();
    let cycles: Vec<u64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(
        cycles,
        (1..=done + 2).collect::<Vec<_>>(),
        "numbering continues without gaps"
    );
    // Episodes grow by the same amount every cycle: nothing of the killed cycle leaked in.
    let episodes: Vec<u64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    for w in episodes.windows(2) {
        assert_eq!(w[1] - w[0], 3, "episodes per cycle: {episodes:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_resumed_run_matches_an_uninterrupted_one() {
    resumed_matches_uninterrupted("push", &[]);
}

/// TD3's twin critics, delayed actor and target noise resume as if never
/// stopped.
#[test]
fn a_resumed_td3_run_matches_an_uninterrupted_one() {
    resumed_matches_uninterrupted("push", &["--set", "agent=td3"]);
}

/// G-HGG's goal generation (the plan, its noise, the stop rule's state)
/// resumes as if never stopped; its goal distances are in the table.
#[test]
fn a_resumed_g_hgg_run_matches_an_uninterrupted_one() {
    let table = resumed_matches_uninterrupted("pick-obstacle", &["--method", "g-hgg"]);
    let header = table[0].clone();
    assert!(header.ends_with(",goal_distance"), "{header}");
    let distances: Vec<f64> = table[1..]
        .iter()
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(distances.iter().all(|d| (0.0..1.0).contains(d)), "{distances:?}");
}

/// Trains `task` for 3 cycles straight and for 1 then resumed to 3; the
/// progress tables agree but for wall-clock seconds. The table, without them.
fn resumed_matches_uninterrupted(task: &str, extra: &[&str]) -> Vec<String> {
    let (a, b) = (tmp(&format!("straight-{task}")), tmp(&format!("resumed-{task}")));
    let train = |dir: &Path, cycles: &str| {
        let mut args = vec!["train", task, "--cycles", cycles, "--out", dir.to_str().unwrap()];
        args.extend(SMALL);
        args.extend(extra);
        qmp(&args)
    };
    ok(&train(&a, "3"));
    ok(&train(&b, "1"));
    ok(&qmp(&["train", "--resume", b.to_str().unwrap(), "--cycles", "3"]));
    // Everything but the wall-clock column must agree to the last digit.
    let strip = |d: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(d.join("progress.csv")).unwrap();
        text.lines()
            .map(|l| {
                l.split(',')
                    .enumerate()
                    .filter(|(i, _)| *i != 7)
                    .map(|(_, f)| f)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    let table = strip(&a);
    assert_eq!(table, strip(&b));
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
    table
}

#[test]
fn episodes_reports_what_every_cycle_did_with_the_block() {
    let dir = tmp("episodes");
    let mut args = vec![
        "train",
        "pick-and-place",
        "--method",
        "her",
        "--cycles",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend(SMALL);
    // Every episode starts with the block in the gripper.
    args.extend(["--set", "grasped_starts=1"]);
    ok(&qmp(&args));
    let csv = ok(&qmp(&["episodes", dir.to_str().unwrap()]));
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(
        rows[0],
        [
            "cycle",
            "episodes",
            "moved",
            "rose_2cm",
            "rose_5cm",
            "up_at_end",
            "mean_steps_up"
        ]
    );
    // Cycle 0 is the warm-up (100 steps: 2 episodes), then 3 a cycle.
    let counts: Vec<(&str, &str)> = rows[1..].iter().map(|r| (r[0], r[1])).collect();
    assert_eq!(counts, [("0", "2"), ("1", "3"), ("2", "3")]);
    // A grasped start holds the block 0-20 cm up, so most of the 8 episodes
    // have it 2 cm up at their first step at least (random actions soon drop it).
    let mut risen = 0.0;
    for r in &rows[1..] {
        let shares: Vec<f64> = r[2..6].iter().map(|v| v.parse().unwrap()).collect();
        assert!(shares.iter().all(|v| (0.0..=1.0).contains(v)), "{r:?}");
        risen += shares[1] * r[1].parse::<f64>().unwrap();
    }
    assert!(risen >= 4.0, "grasped starts seen in {risen} of 8 episodes:\n{csv}");

    let reach = tmp("episodes-reach");
    ok(&train("reach", &reach, "1"));
    assert!(err(&qmp(&["episodes", reach.to_str().unwrap()])).contains("has no block"));
    assert!(err(&qmp(&["episodes", "/nonexistent"])).contains("is not a run directory"));
}
