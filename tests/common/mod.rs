//! Helpers of the cross-process tests: spawning roles on private loopback
//! ports, waiting on their outputs, reading run directories.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Distributed tests share two cores: one at a time.
pub static SERIAL: Mutex<()> = Mutex::new(());

/// A role process whose output goes to files.
pub struct Role {
    pub child: Child,
    pub name: String,
    pub out: PathBuf,
    pub err: PathBuf,
}

impl Role {
    pub fn spawn(dir: &Path, name: &str, args: &[String]) -> Role {
        let (out, err) = (dir.join(format!("{name}.out")), dir.join(format!("{name}.err")));
        let child = Command::new(env!("CARGO_BIN_EXE_qmp"))
            .args(args)
            .env("RUST_BACKTRACE", "0")
            .stdout(Stdio::from(std::fs::File::create(&out).unwrap()))
            .stderr(Stdio::from(std::fs::File::create(&err).unwrap()))
            .spawn()
            .expect("spawn qmp");
        Role {
            child,
            name: name.into(),
            out,
            err,
        }
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.err).unwrap_or_default()
    }

    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.out).unwrap_or_default()
    }

    /// The last stdout line as JSON (roles end with one).
    pub fn last_json(&self) -> serde_json::Value {
        let s = self.stdout();
        let line = s
            .lines()
            .last()
            .unwrap_or_else(|| panic!("{}: no output; stderr:\n{}", self.name, self.stderr()));
        serde_json::from_str(line).unwrap_or_else(|e| panic!("{}: not JSON ({e}): {line}", self.name))
    }

    pub fn alive(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Waits for a clean exit.
    pub fn join(&mut self, limit: Duration) {
        let ok = wait_until(limit, || !self.alive());
        if !ok {
            self.kill();
            panic!(
                "{} did not finish within {limit:?}; stderr:\n{}",
                self.name,
                self.stderr()
            );
        }
        let status = self.child.wait().unwrap();
        assert!(
            status.success(),
            "{} failed ({status}); stderr:\n{}",
            self.name,
            self.stderr()
        );
    }
}

impl Drop for Role {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Polls `f` every 50 ms until it holds or `limit` passes.
pub fn wait_until(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    f()
}

/// A free loopback port (bound once and released).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Private endpoints and run id of one test.
pub struct Net {
    pub run: String,
    pub learner: String,
    pub server: String,
}

impl Net {
    pub fn new(run: &str) -> Net {
        Net {
            run: run.into(),
            learner: format!("tcp/127.0.0.1:{}", free_port()),
            server: format!("tcp/127.0.0.1:{}", free_port()),
        }
    }

    fn with(&self, mut v: Vec<String>) -> Vec<String> {
        v.splice(0..0, ["--run".to_string(), self.run.clone()]);
        v
    }

    pub fn learner_args<S: AsRef<str>>(&self, rest: &[S]) -> Vec<String> {
        let mut v: Vec<String> = vec!["learner".into()];
        v.extend(rest.iter().map(|s| s.as_ref().to_string()));
        v.extend(self.with(vec!["--listen".into(), self.learner.clone()]));
        v
    }

    pub fn server_args(&self) -> Vec<String> {
        let mut v: Vec<String> = vec!["primitive-server".into(), "--primitives-dir".into(), primitives_dir()];
        v.extend(self.with(vec![
            "--listen".into(),
            self.server.clone(),
            "--connect".into(),
            self.learner.clone(),
        ]));
        v
    }

    pub fn tap_args(&self, rest: &[&str]) -> Vec<String> {
        let mut v: Vec<String> = vec!["tap".into()];
        v.extend(rest.iter().map(|s| s.to_string()));
        v.extend(self.with(vec![
            "--connect".into(),
            self.learner.clone(),
            "--connect".into(),
            self.server.clone(),
        ]));
        v
    }

    pub fn actor_args(&self, id: &str, envs: usize) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "actor".into(),
            "--id".into(),
            id.into(),
            "--envs".into(),
            envs.to_string(),
        ];
        v.extend(self.with(vec![
            "--connect".into(),
            self.learner.clone(),
            "--connect".into(),
            self.server.clone(),
        ]));
        v
    }
}

pub fn primitives_dir() -> String {
    format!("{}/primitives", env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qmp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A QMP configuration for reach whose one primitive is the shipped reach policy.
pub fn reach_qmp_config(dir: &Path) -> PathBuf {
    let p = dir.join("reach-qmp.toml");
    std::fs::write(
        &p,
        "[qmp]\n[[qmp.primitives]]\nname = \"reach\"\nobjectives = [\"goal\"]\n[qmp.objectives.goal]\nfrom = \"goal\"\n",
    )
    .unwrap();
    p
}

/// Rows of progress.csv as (column name -> value) maps.
pub fn progress(run: &Path) -> Vec<std::collections::BTreeMap<String, f64>> {
    let Ok(text) = std::fs::read_to_string(run.join("progress.csv")) else {
        return Vec::new();
    };
    let mut lines = text.lines();
    let Some(header) = lines.next() else { return Vec::new() };
    let names: Vec<&str> = header.split(',').collect();
    lines
        .map(|l| {
            names
                .iter()
                .zip(l.split(','))
                .map(|(n, v)| (n.to_string(), v.parse().unwrap_or(f64::NAN)))
                .collect()
        })
        .collect()
}

/// Completed cycles of a run directory.
pub fn cycles(run: &Path) -> u64 {
    progress(run).last().map_or(0, |r| r["cycle"] as u64)
}

/// A bare Zenoh peer session connected to `endpoints` (an outsider to the
/// run: it neither joins nor declares liveliness).
pub fn peer_session(endpoints: &[&str]) -> zenoh::Session {
    use zenoh::Wait;
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""peer""#).unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    config
        .insert_json5("connect/endpoints", &serde_json::to_string(endpoints).unwrap())
        .unwrap();
    config
        .insert_json5("listen/endpoints", r#"["tcp/127.0.0.1:0"]"#)
        .unwrap();
    zenoh::open(config).wait().unwrap()
}
