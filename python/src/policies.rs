//! Things that act: the scripted experts and saved policies (the shipped
//! primitives among them).

use std::path::PathBuf;

use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyByteArray;
use qmp_nets::{FieldMismatch, ObsAdapter, SavedPolicy};
use qmp_sim::{GoalObs, Task};

use crate::{float_bytes, floats, parse_task};

/// The primitives shipped in `primitives/`, compiled in: (name, weights file).
const SHIPPED: [(&str, &[u8]); 3] = [
    ("reach", include_bytes!("../../primitives/reach/policy.safetensors")),
    (
        "pick-and-place",
        include_bytes!("../../primitives/pick-and-place/policy.safetensors"),
    ),
    (
        "pick-obstacle",
        include_bytes!("../../primitives/pick-obstacle/policy.safetensors"),
    ),
];

/// Rows of observations and goals, checked against the widths they must have.
fn rows(obs: &[u8], goals: &[u8], obs_dim: usize, goal_dim: usize) -> PyResult<(Vec<f32>, Vec<f32>, usize)> {
    let (o, g) = (floats(obs, "observation")?, floats(goals, "desired_goal")?);
    let n = o.len() / obs_dim;
    if o.len() != n * obs_dim || o.is_empty() {
        return Err(PyValueError::new_err(format!(
            "observation: {} values are not rows of {obs_dim}",
            o.len()
        )));
    }
    if g.len() != n * goal_dim {
        return Err(PyValueError::new_err(format!(
            "desired_goal: {} values for {n} observations of {goal_dim}-d goals",
            g.len()
        )));
    }
    Ok((o, g, n))
}

/// A task's scripted expert.
#[pyclass(module = "qmp_fetch._native", frozen)]
pub struct Expert {
    expert: qmp_sim::expert::Expert,
    task: Task,
}

#[pymethods]
impl Expert {
    #[new]
    fn new(task: &str) -> PyResult<Self> {
        let task = parse_task(task)?;
        Ok(Expert {
            expert: qmp_sim::expert::Expert::new(task),
            task,
        })
    }

    /// Actions (rows of 4 float32) for rows of observations and desired goals.
    fn act<'py>(&self, py: Python<'py>, observation: &[u8], desired_goal: &[u8]) -> PyResult<Bound<'py, PyByteArray>> {
        let spec = self.task.spec();
        let (o, g, _) = rows(observation, desired_goal, spec.obs_dim, spec.goal_dim)?;
        let mut out = Vec::with_capacity(o.len() / spec.obs_dim * spec.action_dim);
        for (obs, goal) in o.chunks_exact(spec.obs_dim).zip(g.chunks_exact(spec.goal_dim)) {
            let obs = GoalObs {
                observation: obs.to_vec(),
                // Experts read the observation and the goal only.
                achieved_goal: [0.0; 3],
                desired_goal: [goal[0], goal[1], goal[2]],
            };
            out.extend_from_slice(&self.expert.act(&obs));
        }
        float_bytes(py, &out)
    }

    /// The task's command-line name.
    #[getter]
    fn task(&self) -> &'static str {
        self.task.name()
    }
}

/// A saved policy's deterministic actor, reading the observation of `task`:
/// its own task's, or another's that has every field it reads.
#[pyclass(module = "qmp_fetch._native", frozen)]
pub struct Policy {
    saved: SavedPolicy,
    task: Task,
    /// Cuts the fields the policy reads out of `task`'s observation.
    fields: ObsAdapter,
}

impl Policy {
    fn new(saved: SavedPolicy, task: Option<&str>) -> PyResult<Self> {
        let trained: Task = parse_task(&saved.meta.task)?;
        let task = match task {
            Some(t) => parse_task(t)?,
            None => trained,
        };
        let fields = ObsAdapter::new(&saved.meta, task.observation_fields()).map_err(|e| {
            let (name, width) = match e {
                FieldMismatch::Missing { field, width } => (field, width),
                FieldMismatch::Width { field, reads, .. } => (field, reads),
            };
            PyValueError::new_err(format!(
                "task: the policy (trained on {trained}) reads `{name}` ({width} numbers), which {task} does not observe"
            ))
        })?;
        Ok(Policy { saved, task, fields })
    }
}

#[pymethods]
impl Policy {
    /// Actions (rows of 4 float32) for rows of `task`'s observations and desired goals.
    fn act<'py>(&self, py: Python<'py>, observation: &[u8], desired_goal: &[u8]) -> PyResult<Bound<'py, PyByteArray>> {
        let spec = self.task.spec();
        let (o, g, _) = rows(observation, desired_goal, spec.obs_dim, self.saved.meta.goal_dim)?;
        let mut cut = Vec::with_capacity(o.len());
        for row in o.chunks_exact(spec.obs_dim) {
            self.fields.cut(row, &mut cut);
        }
        let actions = self
            .saved
            .policy
            .act(&cut, &g)
            .map_err(|e| PyValueError::new_err(format!("policy: {e}")))?;
        float_bytes(py, &actions)
    }

    /// The task whose observations `act` reads.
    #[getter]
    fn task(&self) -> &'static str {
        self.task.name()
    }

    /// The task the policy was trained on.
    #[getter]
    fn trained_on(&self) -> String {
        self.saved.meta.task.clone()
    }
}

/// Loads a policy directory (`policy.json` + `policy.safetensors`), to read
/// `task`'s observations (default: the task it was trained on).
#[pyfunction]
#[pyo3(signature = (path, task=None))]
pub fn load_policy(path: PathBuf, task: Option<&str>) -> PyResult<Policy> {
    let saved = SavedPolicy::load(&path).map_err(|e| PyOSError::new_err(format!("path: {e}")))?;
    Policy::new(saved, task)
}

/// A shipped primitive by name, to read `task`'s observations (default:
/// the task it was trained on).
#[pyfunction]
#[pyo3(signature = (name, task=None))]
pub fn shipped_policy(name: &str, task: Option<&str>) -> PyResult<Policy> {
    let (_, bytes) = SHIPPED.iter().find(|(n, _)| *n == name).ok_or_else(|| {
        PyValueError::new_err(format!(
            "name: no shipped primitive `{name}`; shipped: {}",
            shipped_names().join(", ")
        ))
    })?;
    let saved = SavedPolicy::from_bytes(bytes, name).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Policy::new(saved, task)
}

/// The names of the shipped primitives.
#[pyfunction]
pub fn shipped_names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(n, _)| *n).collect()
}
