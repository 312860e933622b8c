//! One environment and a batch of them, as Python classes.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyBytes};
use qmp_sim::render::Renderer;
use qmp_sim::{FetchEnv, Physics, SimError, Snapshot, Step, Task, TaskSpec};

use crate::{float_bytes, floats, parse_task, push_row};

/// A simulator error as the Python exception a caller can act on.
fn sim_error(e: SimError) -> PyErr {
    match e {
        SimError::NotReset => PyRuntimeError::new_err("call reset() before step()"),
        other => PyValueError::new_err(format!("action: {other}")),
    }
}

/// An environment of `task` in the physics preset `physics` (`default`, the
/// same `calibrated-floor`, `calibrated-lag`, `calibrated` or `original`:
/// `qmp_sim::Physics::PRESETS`).
fn make_env(task: Task, physics: &str) -> PyResult<FetchEnv> {
    let p = Physics::preset(physics).ok_or_else(|| {
        PyValueError::new_err(format!(
            "physics: no preset {physics:?} (known: {})",
            Physics::PRESETS.join(", ")
        ))
    })?;
    FetchEnv::with_physics(task, p).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// One Fetch environment; with `record`, the snapshots of the current
/// episode are kept for `render`.
#[pyclass(module = "qmp_fetch._native")]
pub struct Env {
    env: FetchEnv,
    history: Option<Vec<Snapshot>>,
    renderer: Option<Renderer>,
}

impl Env {
    fn record(&mut self) {
        if let (Some(h), Some(s)) = (self.history.as_mut(), self.env.snapshot()) {
            h.push(s);
        }
    }
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (task, record=false, physics="default"))]
    fn new(task: &str, record: bool, physics: &str) -> PyResult<Self> {
        let task = parse_task(task)?;
        Ok(Env {
            env: make_env(task, physics)?,
            history: record.then(Vec::new),
            renderer: record.then(|| Renderer::new(task)),
        })
    }

    /// Starts the episode of `seed`; returns observation ++ achieved ++ desired goal.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyByteArray>> {
        let obs = self.env.reset(seed);
        if let Some(h) = self.history.as_mut() {
            h.clear();
        }
        self.record();
        let mut row = Vec::with_capacity(obs.observation.len() + 6);
        push_row(&obs, &mut row);
        float_bytes(py, &row)
    }

    /// Applies one action (4 float32 bytes each); returns the new row,
    /// the reward, whether the goal is reached and whether the episode's
    /// length is reached.
    fn step<'py>(&mut self, py: Python<'py>, action: &[u8]) -> PyResult<(Bound<'py, PyByteArray>, f32, bool, bool)> {
        let a = floats(action, "action")?;
        let Step {
            obs,
            reward,
            is_success,
            done,
        } = self.env.step(&a).map_err(sim_error)?;
        self.record();
        let mut row = Vec::with_capacity(obs.observation.len() + 6);
        push_row(&obs, &mut row);
        Ok((float_bytes(py, &row)?, reward, is_success, done))
    }

    /// The current frame as RGB bytes (height x width x 3), trails of the episode so far included.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let (Some(history), Some(renderer)) = (&self.history, &self.renderer) else {
            return Err(PyRuntimeError::new_err(
                "this environment does not record frames: create it with render_mode=\"rgb_array\"",
            ));
        };
        if history.is_empty() {
            return Err(PyRuntimeError::new_err("call reset() before render()"));
        }
        let frame = renderer.draw(history, self.env.spec().episode_len + 1);
        Ok(PyBytes::new(py, &frame.rgb()))
    }

    /// Steps taken in the current episode.
    #[getter]
    fn elapsed(&self) -> usize {
        self.env.elapsed()
    }
}

/// `n` environments of one task stepped together in Rust, split over
/// `threads` threads (the GIL released meanwhile).
#[pyclass(module = "qmp_fetch._native")]
pub struct VecEnv {
    envs: Vec<FetchEnv>,
    spec: TaskSpec,
    threads: usize,
    reset_once: bool,
}

/// Writes observation ++ achieved goal ++ desired goal into `row`.
fn write_row(obs: &qmp_sim::GoalObs, row: &mut [f32]) {
    let (o, goals) = row.split_at_mut(obs.observation.len());
    let (achieved, desired) = goals.split_at_mut(obs.achieved_goal.len());
    o.copy_from_slice(&obs.observation);
    achieved.copy_from_slice(&obs.achieved_goal);
    desired.copy_from_slice(&obs.desired_goal);
}

/// What one environment gave back from a batch step.
#[derive(Clone, Copy, Default)]
struct Outcome {
    reward: f32,
    success: bool,
}

/// A run of consecutive environments of a batch step, with their parts of
/// the actions, the reset plan and the outputs: what one thread steps.
struct Slice<'a> {
    envs: &'a mut [FetchEnv],
    actions: &'a [f32],
    plan: &'a [Option<u64>],
    rows: &'a mut [f32],
    outcomes: &'a mut [Outcome],
}

impl<'a> Slice<'a> {
    /// Consecutive slices of `per_slice` environments (the last may be shorter).
    fn split(self, per_slice: usize) -> Vec<Slice<'a>> {
        let n = self.envs.len();
        let (width, row_len) = (self.actions.len() / n, self.rows.len() / n);
        let parts = self
            .envs
            .chunks_mut(per_slice)
            .zip(self.actions.chunks(per_slice * width))
            .zip(self.plan.chunks(per_slice))
            .zip(self.rows.chunks_mut(per_slice * row_len))
            .zip(self.outcomes.chunks_mut(per_slice));
        parts
            .map(|((((envs, actions), plan), rows), outcomes)| Slice {
                envs,
                actions,
                plan,
                rows,
                outcomes,
            })
            .collect()
    }

    /// Steps, or resets where the plan says so, each environment, writing its row and outcome.
    fn run(self) {
        let n = self.envs.len();
        let (width, row_len) = (self.actions.len() / n, self.rows.len() / n);
        let per_env = self
            .envs
            .iter_mut()
            .zip(self.actions.chunks_exact(width))
            .zip(self.plan)
            .zip(self.rows.chunks_exact_mut(row_len).zip(self.outcomes.iter_mut()));
        for (((env, action), reset), (row, outcome)) in per_env {
            let obs = match reset {
                Some(seed) => {
                    *outcome = Outcome::default();
                    env.reset(*seed)
                }
                None => {
                    let s = env.step(action).expect("actions are checked before a batch step");
                    *outcome = Outcome {
                        reward: s.reward,
                        success: s.is_success,
                    };
                    s.obs
                }
            };
            write_row(&obs, row);
        }
    }
}

impl VecEnv {
    /// `actions` as one finite row of `action_dim` floats per environment.
    fn checked_actions(&self, actions: &[u8]) -> PyResult<Vec<f32>> {
        let a = floats(actions, "actions")?;
        let width = self.spec.action_dim;
        if a.len() != self.envs.len() * width {
            return Err(PyValueError::new_err(format!(
                "actions: {} values for {} environments of {width}",
                a.len(),
                self.envs.len()
            )));
        }
        if let Some(bad) = a.chunks_exact(width).position(|r| r.iter().any(|x| !x.is_finite())) {
            return Err(PyValueError::new_err(format!(
                "actions: row {bad} has a NaN or infinite entry; actions must be finite (they are clipped to [-1, 1])"
            )));
        }
        Ok(a)
    }

    fn row_len(&self) -> usize {
        self.spec.obs_dim + 2 * self.spec.goal_dim
    }

    /// Every environment's current row, in order.
    fn rows<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyByteArray>> {
        let mut out = Vec::with_capacity(self.envs.len() * self.row_len());
        for e in &self.envs {
            push_row(&e.observe(), &mut out);
        }
        float_bytes(py, &out)
    }

    /// Which environments a call resets, checked: one seed each, indices in range.
    fn resets(&self, indices: &[usize], seeds: &[u64]) -> PyResult<Vec<Option<u64>>> {
        if indices.len() != seeds.len() {
            return Err(PyValueError::new_err(format!(
                "seeds: {} seeds for {} environments to reset",
                seeds.len(),
                indices.len()
            )));
        }
        let mut plan = vec![None; self.envs.len()];
        for (&i, &s) in indices.iter().zip(seeds) {
            *plan.get_mut(i).ok_or_else(|| {
                PyValueError::new_err(format!("index {i} out of range for {} environments", self.envs.len()))
            })? = Some(s);
        }
        Ok(plan)
    }
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (task, num_envs, threads=1, physics="default"))]
    fn new(task: &str, num_envs: usize, threads: usize, physics: &str) -> PyResult<Self> {
        let task = parse_task(task)?;
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs: must be at least 1"));
        }
        if threads == 0 {
            return Err(PyValueError::new_err("num_threads: must be at least 1"));
        }
        Ok(VecEnv {
            envs: (0..num_envs)
                .map(|_| make_env(task, physics))
                .collect::<PyResult<_>>()?,
            spec: task.spec(),
            threads: threads.min(num_envs),
            reset_once: false,
        })
    }

    /// Resets environment `indices[k]` with `seeds[k]`; returns every environment's row.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        indices: Vec<usize>,
        seeds: Vec<u64>,
    ) -> PyResult<Bound<'py, PyByteArray>> {
        let plan = self.resets(&indices, &seeds)?;
        if !self.reset_once && plan.iter().any(Option::is_none) {
            return Err(PyValueError::new_err("the first reset must reset every environment"));
        }
        for (e, s) in self.envs.iter_mut().zip(&plan) {
            if let Some(s) = s {
                e.reset(*s);
            }
        }
        self.reset_once = true;
        self.rows(py)
    }

    /// Steps every environment with its row of `actions` (num_envs x 4
    /// float32 bytes), except those in `reset_indices`, which start the
    /// episode of their seed instead (their action is ignored, their reward
    /// is 0). Returns the rows, the rewards (float32 bytes) and whether
    /// each goal is reached (one byte each).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &[u8],
        reset_indices: Vec<usize>,
        reset_seeds: Vec<u64>,
    ) -> PyResult<(Bound<'py, PyByteArray>, Bound<'py, PyByteArray>, Bound<'py, PyBytes>)> {
        if !self.reset_once {
            return Err(PyRuntimeError::new_err("call reset() before step()"));
        }
        let a = self.checked_actions(actions)?;
        let plan = self.resets(&reset_indices, &reset_seeds)?;
        let per_thread = self.envs.len().div_ceil(self.threads);
        let mut rows = vec![0.0f32; self.envs.len() * self.row_len()];
        let mut outcomes = vec![Outcome::default(); self.envs.len()];
        let batch = Slice {
            envs: &mut self.envs,
            actions: &a,
            plan: &plan,
            rows: &mut rows,
            outcomes: &mut outcomes,
        };
        py.detach(|| {
            if per_thread == batch.envs.len() {
                return batch.run();
            }
            std::thread::scope(|scope| {
                for part in batch.split(per_thread) {
                    scope.spawn(move || part.run());
                }
            });
        });
        let rewards: Vec<f32> = outcomes.iter().map(|o| o.reward).collect();
        let success: Vec<u8> = outcomes.iter().map(|o| o.success as u8).collect();
        Ok((
            float_bytes(py, &rows)?,
            float_bytes(py, &rewards)?,
            PyBytes::new(py, &success),
        ))
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Threads a step is split over.
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }
}
