//! Training from Python: qmp's learner and acting (the `qmp` library's
//! embedded run) over goal environments stepped by Python.
//!
//! The Python side (`qmp_fetch/train.py`) checks the environment and hands
//! over two batches, one for training episodes and one for test episodes,
//! each an object with `reset(seeds)` and `step(actions)` returning float32
//! bytes. [`PyEnvs`] is the [`GoalEnvs`] those batches are to Rust. The run
//! itself (warm-up, cycles, updates, checkpoints, progress.csv and
//! success.png) is the `qmp` library's, with the GIL released while Rust
//! works; each call into the environments takes it back.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use qmp::embedded::{Embedded, ResetPairs};
use qmp::observer::CliObserver;
use qmp::run_dir::TrainArgs;
use qmp_actor::agent::test_seeds;
use qmp_actor::{ActError, Behaviour, Frame, GoalEnvs};
use qmp_learner::Tester;
use qmp_learner::checkpoint::RunEnv;
use qmp_nets::Policy;
use qmp_proto::Method;
use qmp_proto::{EnvShape, GymEnv};

use crate::floats;

/// The first Python exception an environment raised (Ctrl-C included):
/// the run stops at it, and `train` raises it again once Rust is done.
type Raised = Arc<Mutex<Option<PyErr>>>;

/// A Python batch of goal environments (`reset(seeds)`, `step(actions)`,
/// `set_goal(i, goal)`).
struct PyEnvs {
    batch: Py<PyAny>,
    shape: EnvShape,
    n: usize,
    raised: Raised,
}

impl PyEnvs {
    /// Calls `method` with the argument `arg` makes, reads the frame it
    /// returns, and checks for Ctrl-C; a Python exception is kept for
    /// `train` to raise.
    fn call(&self, method: &str, arg: impl FnOnce(Python<'_>) -> Py<PyAny>) -> Result<Frame, String> {
        Python::attach(|py| {
            let out = py
                .check_signals()
                .and_then(|()| self.batch.call_method1(py, method, (arg(py),)))
                .and_then(|r| read_frame(r.bind(py)));
            out.map_err(|e| {
                let msg = format!("{method}: {e}");
                self.raised.lock().expect("not poisoned").get_or_insert(e);
                msg
            })
        })
    }
}

/// `(observation, achieved_goal, desired_goal, success)`: three float32
/// byte strings and a sequence of booleans.
fn read_frame(r: &Bound<'_, PyAny>) -> PyResult<Frame> {
    let (o, a, d, s): (Vec<u8>, Vec<u8>, Vec<u8>, Vec<bool>) = r.extract()?;
    Ok(Frame {
        obs: floats(&o, "observation")?,
        achieved: floats(&a, "achieved_goal")?,
        desired: floats(&d, "desired_goal")?,
        success: s,
    })
}

impl GoalEnvs for PyEnvs {
    fn shape(&self) -> EnvShape {
        self.shape
    }

    fn len(&self) -> usize {
        self.n
    }

    fn reset(&mut self, seeds: &[u64]) -> Result<Frame, ActError> {
        let seeds = seeds.to_vec();
        self.call("reset", |py| {
            seeds.into_pyobject(py).expect("a list of ints").into_any().unbind()
        })
        .map_err(ActError::Env)
    }

    fn set_goal(&mut self, i: usize, goal: &[f32]) -> Result<(), ActError> {
        let goal = goal.to_vec();
        Python::attach(|py| {
            self.batch
                .call_method1(py, "set_goal", (i, goal))
                .map(drop)
                .map_err(|e| {
                    let msg = format!("set_goal: {e}");
                    self.raised.lock().expect("not poisoned").get_or_insert(e);
                    msg
                })
        })
        .map_err(ActError::Env)
    }

    fn step(&mut self, actions: &[f32]) -> Result<Frame, ActError> {
        let bytes: Vec<u8> = actions.iter().flat_map(|a| a.to_ne_bytes()).collect();
        self.call("step", |py| pyo3::types::PyBytes::new(py, &bytes).into_any().unbind())
            .map_err(ActError::Env)
    }
}

/// Test episodes in the Python test batch, on the seeds qmp's own tests use.
struct PyTests(PyEnvs);

impl Tester for PyTests {
    fn success(&mut self, _: &RunEnv, seed: u64, cycle: u64, episodes: usize, policy: &Policy) -> Result<f64, String> {
        let (seeds, mut rng) = test_seeds(seed, cycle, episodes);
        qmp_actor::evaluate(&mut self.0, &seeds, &Behaviour::Deterministic(policy), &mut rng).map_err(|e| e.to_string())
    }
}

fn method_arg(name: &str) -> PyResult<Option<Method>> {
    match name {
        "" => Ok(None),
        name => name
            .parse()
            .map(Some)
            .map_err(|e| PyValueError::new_err(format!("method: {e}"))),
    }
}

/// What Python says of a Gymnasium env: `(id, like, packages, obs_dim,
/// goal_dim, action_dim, episode_len, threshold)`.
type EnvArg = (
    String,
    Option<String>,
    Vec<(String, String)>,
    usize,
    usize,
    usize,
    usize,
    f32,
);

/// Trains (or resumes) a run in a Gymnasium env; the JSON line `qmp train`
/// ends with. `env` is `(id, like, packages, obs_dim, goal_dim, action_dim,
/// episode_len, threshold)`; `train_envs` and `test_envs` are batches of
/// `n_train` and `n_test` environments; HGG and G-HGG read their target
/// pairs off the resets of `pair_envs`, a batch of one.
#[pyfunction]
#[pyo3(signature = (env, train_envs, n_train, test_envs, n_test, pair_envs, method, cycles, seed, out, resume, config, set, primitives, primitives_dir, stop_at))]
#[allow(clippy::too_many_arguments)]
pub fn train(
    py: Python<'_>,
    env: EnvArg,
    train_envs: Py<PyAny>,
    n_train: usize,
    test_envs: Py<PyAny>,
    n_test: usize,
    pair_envs: Py<PyAny>,
    method: &str,
    cycles: Option<u64>,
    seed: u64,
    out: Option<PathBuf>,
    resume: Option<PathBuf>,
    config: Option<PathBuf>,
    set: Vec<String>,
    primitives: Vec<String>,
    primitives_dir: PathBuf,
    stop_at: Option<f64>,
) -> PyResult<String> {
    let (id, like, packages, obs_dim, goal_dim, action_dim, episode_len, threshold) = env;
    let shape = EnvShape {
        obs_dim,
        goal_dim,
        action_dim,
        episode_len,
        threshold,
    };
    shape.check().map_err(PyValueError::new_err)?;
    let gym = GymEnv {
        id,
        shape,
        like,
        packages,
    };
    let args = TrainArgs {
        task: None,
        method: method_arg(method)?,
        config,
        set,
        cycles,
        stop_at,
        seed,
        out,
        resume,
        continue_run: false,
        primitives,
        primitives_dir,
    };
    let raised: Raised = Arc::default();
    let envs = |batch: Py<PyAny>, n: usize| PyEnvs {
        batch,
        shape,
        n,
        raised: raised.clone(),
    };
    let (train_envs, tests) = (envs(train_envs, n_train), PyTests(envs(test_envs, n_test)));
    let pairs = ResetPairs(envs(pair_envs, 1));
    let result = py.detach(move || -> anyhow::Result<String> {
        let opened = qmp::run_dir::open_gym(gym, &args)?;
        let target = opened.target;
        let mut embedded = Embedded::with_envs(opened, Box::new(train_envs), Box::new(tests));
        embedded.run.plan_from(Box::new(pairs))?;
        let dir = embedded.run.dir().to_path_buf();
        let mut obs = CliObserver::new(&dir);
        embedded.train(target, stop_at, &mut obs)?;
        obs.finish();
        Ok(qmp::wiring::summary(&embedded.run.state, &dir).to_string())
    });
    if let Some(e) = raised.lock().expect("not poisoned").take() {
        return Err(e);
    }
    result.map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))
}
