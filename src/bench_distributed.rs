//! `qmp bench distributed`: the distributed roles as separate processes on
//! loopback, measured through their own metrics topics.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde_json::Value;
use zenoh::Wait;

/// Children killed on drop, so a failed bench leaves no process behind.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

fn spawn(dir: &Path, name: &str, args: &[String]) -> Result<Child> {
    let err = std::fs::File::create(dir.join(format!("{name}.err")))?;
    Command::new(std::env::current_exe()?)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::from(err))
        .spawn()
        .with_context(|| format!("cannot start {name}"))
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Options of one measurement.
pub struct Setup<'a> {
    pub task: qmp_sim::Task,
    pub envs: usize,
    pub seconds: f64,
    pub train: bool,
    pub primitives_dir: &'a Path,
}

/// Starts a learner (free-running actors), a primitive-server and `actors`
/// actors, waits for warm-up to end, and measures for `seconds`.
pub fn measure(actors: usize, s: &Setup) -> Result<Value> {
    let dir: PathBuf = std::env::temp_dir().join(format!("qmp-bench-dist-{}-{actors}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let run = format!("bench-{}-{actors}", std::process::id());
    let (l, p) = (
        format!("tcp/127.0.0.1:{}", free_port()?),
        format!("tcp/127.0.0.1:{}", free_port()?),
    );
    let out = dir.join("run").display().to_string();
    let mut learner = strings(&["learner", s.task.name(), "--cycles", "1000000", "--out", &out]);
    learner.extend(strings(&[
        "--set",
        "warmup_steps=2000",
        "--set",
        "test_episodes=10",
        "--set",
        "threads=1",
    ]));
    if s.train {
        // Actors run free; the learner trains as fast as it can next to them.
        learner.push("--free-run".into());
    } else {
        // The learner only stores: the actors have the cores to themselves.
        learner.extend(strings(&["--set", "batches_per_episode=0"]));
    }
    learner.extend(strings(&["--run", &run, "--listen", &l]));
    let mut kids = Children(vec![spawn(&dir, "learner", &learner)?]);
    let pdir = s.primitives_dir.display().to_string();
    let server = strings(&[
        "primitive-server",
        "--primitives-dir",
        &pdir,
        "--run",
        &run,
        "--listen",
        &p,
        "--connect",
        &l,
    ]);
    kids.0.push(spawn(&dir, "server", &server)?);
    std::thread::sleep(Duration::from_millis(500));
    for i in 0..actors {
        let envs = s.envs.to_string();
        let a = strings(&[
            "actor",
            "--id",
            &format!("a{i}"),
            "--envs",
            &envs,
            "--run",
            &run,
            "--connect",
            &l,
            "--connect",
            &p,
        ]);
        kids.0.push(spawn(&dir, &format!("a{i}"), &a)?);
    }
    let net = qmp_node::NetArgs {
        run: run.clone(),
        listen: Some(vec![qmp_node::net::EPHEMERAL_ENDPOINT.into()]),
        connect: Some(vec![l.clone(), p.clone()]),
        zenoh_config: None,
    };
    let session = net.open(&[], &[])?;
    let seen: Arc<Mutex<Vec<Value>>> = Arc::default();
    let sink = seen.clone();
    let _sub = session
        .declare_subscriber(net.keys()?.all_metrics())
        .callback(move |sample| {
            if let Ok(v) = serde_json::from_slice::<Value>(&sample.payload().to_bytes()) {
                sink.lock().expect("not poisoned").push(v);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // Past warm-up, and one more second for the rates to settle.
    let start = Instant::now();
    loop {
        let warm = seen
            .lock()
            .expect("not poisoned")
            .iter()
            .any(|v| v["role"] == "learner" && v["warmup"] == false);
        if warm {
            break;
        }
        anyhow::ensure!(
            start.elapsed() < Duration::from_secs(120),
            "warm-up did not finish; logs in {}",
            dir.display()
        );
        for c in &mut kids.0 {
            if let Some(st) = c.try_wait()? {
                anyhow::bail!("a role exited ({st}); logs in {}", dir.display());
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    seen.lock().expect("not poisoned").clear();
    std::thread::sleep(Duration::from_secs_f64(s.seconds));
    let window = std::mem::take(&mut *seen.lock().expect("not poisoned"));
    drop(kids);
    let of = |role: &str| window.iter().filter(move |v| v["role"] == role).collect::<Vec<_>>();
    let field = |vs: &[&Value], k: &str| vs.iter().map(|v| v[k].as_f64().unwrap_or(0.0)).collect::<Vec<_>>();
    let acts = of("actor");
    let mut steps = 0.0;
    for i in 0..actors {
        let mine: Vec<&Value> = acts.iter().copied().filter(|v| v["id"] == format!("a{i}")).collect();
        steps += mean(&field(&mine, "env_steps_per_s"));
    }
    let learner = of("learner");
    // Actors report percentiles per second: the p99 is their mean over the
    // window, the worst second is reported beside it.
    let p99s = field(&acts, "candidate_p99_ms");
    let worst = p99s.iter().copied().fold(0.0, f64::max);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(serde_json::json!({
        "bench": "distributed", "task": s.task.name(), "actors": actors, "envs_per_actor": s.envs,
        "train": s.train, "seconds": s.seconds,
        "env_steps_per_s": steps.round(),
        "candidate_p50_ms": (mean(&field(&acts, "candidate_p50_ms")) * 1000.0).round() / 1000.0,
        "candidate_p99_ms": (mean(&p99s) * 1000.0).round() / 1000.0,
        "candidate_p99_ms_worst_second": (worst * 1000.0).round() / 1000.0,
        "learner_updates_per_s": mean(&field(&learner, "updates_per_s")).round(),
        "policy_lag_versions": (mean(&field(&learner, "policy_lag")) * 100.0).round() / 100.0,
    }))
}
