//! `qmp-bench distributed`: the distributed roles as separate processes on
//! loopback, measured through their own metrics topics.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde_json::Value;
use zenoh::Wait;

use crate::round_to;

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

/// The `qmp` binary whose roles are measured: `QMP_BIN`, else the one
/// beside this binary (both are in `target/release`).
fn qmp_binary() -> Result<PathBuf> {
    if let Some(bin) = std::env::var_os("QMP_BIN") {
        return Ok(bin.into());
    }
    let exe = std::env::current_exe()?;
    let bin = exe.with_file_name("qmp");
    anyhow::ensure!(
        bin.exists(),
        "no qmp binary beside {} (build it: cargo build --release), or set QMP_BIN",
        exe.display()
    );
    Ok(bin)
}

fn spawn(dir: &Path, name: &str, args: &[String]) -> Result<Child> {
    let err = std::fs::File::create(dir.join(format!("{name}.err")))?;
    Command::new(qmp_binary()?)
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

/// `qmp-bench distributed`: one JSON line per actor count.
pub fn run(s: &Setup, actors: &[usize]) -> Result<()> {
    anyhow::ensure!(s.seconds > 0.0 && s.envs > 0, "--seconds and --envs must be positive");
    for &n in actors {
        println!("{}", measure(n, s)?);
    }
    Ok(())
}

/// Starts a learner (free-running actors), a primitive-server and `actors`
/// actors, waits for warm-up to end, and measures for `seconds`.
fn measure(actors: usize, s: &Setup) -> Result<Value> {
    let mut roles = Roles::start(actors, s)?;
    let metrics = Metrics::subscribe(&roles)?;
    wait_for_warmup(&mut roles, &metrics)?;
    // Past warm-up, and two more seconds for the rates to settle.
    std::thread::sleep(Duration::from_secs(2));
    let window = metrics.window(Duration::from_secs_f64(s.seconds));
    let dir = roles.stop();
    let summary = summary(&window, actors, s);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(summary)
}

/// The role processes of one measurement on loopback, their logs in `dir`.
struct Roles {
    dir: PathBuf,
    run: String,
    learner_endpoint: String,
    server_endpoint: String,
    children: Children,
}

impl Roles {
    /// The learner, then the primitive-server, then (after half a second)
    /// the actors `a0`, `a1`, ...
    fn start(actors: usize, s: &Setup) -> Result<Self> {
        let dir: PathBuf = std::env::temp_dir().join(format!("qmp-bench-dist-{}-{actors}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        let mut roles = Roles {
            run: format!("bench-{}-{actors}", std::process::id()),
            learner_endpoint: format!("tcp/127.0.0.1:{}", free_port()?),
            server_endpoint: format!("tcp/127.0.0.1:{}", free_port()?),
            dir,
            children: Children(Vec::new()),
        };
        roles.spawn("learner", &roles.learner_args(s))?;
        roles.spawn("server", &roles.server_args(s))?;
        std::thread::sleep(Duration::from_millis(500));
        for i in 0..actors {
            let id = format!("a{i}");
            roles.spawn(&id, &roles.actor_args(&id, s))?;
        }
        Ok(roles)
    }

    fn spawn(&mut self, name: &str, args: &[String]) -> Result<()> {
        self.children.0.push(spawn(&self.dir, name, args)?);
        Ok(())
    }

    fn learner_args(&self, s: &Setup) -> Vec<String> {
        let out = self.dir.join("run").display().to_string();
        let mut args = strings(&["learner", s.task.name(), "--cycles", "1000000", "--out", &out]);
        args.extend(strings(&[
            "--set",
            "warmup_steps=2000",
            "--set",
            "test_episodes=10",
            "--set",
            "threads=1",
        ]));
        if s.train {
            // Actors run free; the learner trains as fast as it can next to them.
            args.push("--free-run".into());
        } else {
            // The learner only stores: the actors have the cores to themselves.
            args.extend(strings(&["--set", "batches_per_episode=0"]));
        }
        args.extend(strings(&["--run", &self.run, "--listen", &self.learner_endpoint]));
        args
    }

    fn server_args(&self, s: &Setup) -> Vec<String> {
        let pdir = s.primitives_dir.display().to_string();
        strings(&[
            "primitive-server",
            "--primitives-dir",
            &pdir,
            "--run",
            &self.run,
            "--listen",
            &self.server_endpoint,
            "--connect",
            &self.learner_endpoint,
        ])
    }

    fn actor_args(&self, id: &str, s: &Setup) -> Vec<String> {
        let envs = s.envs.to_string();
        strings(&[
            "actor",
            "--id",
            id,
            "--envs",
            &envs,
            "--run",
            &self.run,
            "--connect",
            &self.learner_endpoint,
            "--connect",
            &self.server_endpoint,
        ])
    }

    /// Fails, naming the logs, if a role has exited.
    fn ensure_running(&mut self) -> Result<()> {
        for c in &mut self.children.0 {
            if let Some(st) = c.try_wait()? {
                anyhow::bail!("a role exited ({st}); logs in {}", self.dir.display());
            }
        }
        Ok(())
    }

    /// Kills the roles and returns the folder of their logs.
    fn stop(self) -> PathBuf {
        let Roles { dir, children, .. } = self;
        drop(children);
        dir
    }
}

/// This process's subscription to every role's metrics, keeping what arrives.
struct Metrics {
    seen: Arc<Mutex<Vec<Value>>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _session: zenoh::Session,
}

impl Metrics {
    fn subscribe(roles: &Roles) -> Result<Self> {
        let net = qmp_proto::session::NetArgs {
            run: roles.run.clone(),
            listen: Some(vec![qmp_proto::session::EPHEMERAL_ENDPOINT.into()]),
            connect: Some(vec![roles.learner_endpoint.clone(), roles.server_endpoint.clone()]),
            ..Default::default()
        };
        let session = net.open(&[], &[])?;
        let seen: Arc<Mutex<Vec<Value>>> = Arc::default();
        let sink = seen.clone();
        let subscriber = session
            .declare_subscriber(net.keys()?.all_metrics())
            .callback(move |sample| {
                if let Ok(v) = serde_json::from_slice::<Value>(&sample.payload().to_bytes()) {
                    sink.lock().expect("not poisoned").push(v);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(Metrics {
            seen,
            _subscriber: subscriber,
            _session: session,
        })
    }

    fn seen(&self) -> MutexGuard<'_, Vec<Value>> {
        self.seen.lock().expect("not poisoned")
    }

    fn learner_warm(&self) -> bool {
        self.seen()
            .iter()
            .any(|v| v["role"] == "learner" && v["warmup"] == false)
    }

    /// What arrives during `length`, and nothing from before.
    fn window(&self, length: Duration) -> Vec<Value> {
        self.seen().clear();
        std::thread::sleep(length);
        std::mem::take(&mut *self.seen())
    }
}

/// Waits until the learner reports that warm-up is over; fails after two
/// minutes or when a role exits.
fn wait_for_warmup(roles: &mut Roles, metrics: &Metrics) -> Result<()> {
    let start = Instant::now();
    while !metrics.learner_warm() {
        anyhow::ensure!(
            start.elapsed() < Duration::from_secs(120),
            "warm-up did not finish; logs in {}",
            roles.dir.display()
        );
        roles.ensure_running()?;
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}

/// The bench's JSON line from the metrics of its window.
fn summary(window: &[Value], actors: usize, s: &Setup) -> Value {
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
    serde_json::json!({
        "bench": "distributed", "task": s.task.name(), "actors": actors, "envs_per_actor": s.envs,
        "train": s.train, "seconds": s.seconds,
        "env_steps_per_s": steps.round(),
        "candidate_p50_ms": round_to(mean(&field(&acts, "candidate_p50_ms")), 3),
        "candidate_p99_ms": round_to(mean(&p99s), 3),
        "candidate_p99_ms_worst_second": round_to(worst, 3),
        "learner_updates_per_s": mean(&field(&learner, "updates_per_s")).round(),
        "policy_lag_versions": round_to(mean(&field(&learner, "policy_lag")), 2),
    })
}
