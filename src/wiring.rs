//! What both wirings of a run share: the embedded run (`crate::embedded`)
//! and the distributed roles (`crate::roles`) use this module and never
//! each other. Logging, the test episodes as an actor runs them, and the
//! JSON line a finished run ends with.
//! What it is not: acting or learning (crates `qmp-actor`, `qmp-learner`).

use std::io::IsTerminal;
use std::path::Path;

use anyhow::Result;
use qmp_actor::agent::test_success;
use qmp_learner::Tester;
use qmp_learner::checkpoint::{RunEnv, TrainState};
use qmp_nets::Policy;
use qmp_sim::Physics;

/// Logs to stderr, filtered by `QMP_LOG` (default `info,zenoh=error`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("QMP_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=error"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .try_init();
}

/// The test episodes of a cycle, as the actor runs them, in the run's physics.
pub struct ActorTests(pub Physics);

impl Tester for ActorTests {
    fn success(
        &mut self,
        env: &RunEnv,
        seed: u64,
        cycle: u64,
        episodes: usize,
        policy: &Policy,
    ) -> Result<f64, String> {
        let task = env.fetch_task("test episodes in qmp's simulator")?;
        test_success(task, self.0, seed, cycle, episodes, policy).map_err(|e| e.to_string())
    }
}

/// The JSON line a finished `qmp train` or `qmp learner` ends with.
pub fn summary(state: &TrainState, dir: &Path) -> serde_json::Value {
    let last = state.progress.last().map_or(0.0, |r| r.success_rate);
    serde_json::json!({
        "task": state.env.name(), "method": state.record.method, "cycles": state.cycle,
        "success_rate": last, "run": dir.display().to_string(),
    })
}
