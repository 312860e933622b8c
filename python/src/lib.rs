//! `qmp_fetch._native`: the Python face of the Fetch tasks (`qmp-sim`), of
//! saved policies (`qmp-nets`) and of qmp's trainer (the `qmp` library).
//!
//! What it is: thin pyo3 classes over [`qmp_sim::FetchEnv`], a batch of
//! them stepped in Rust per call, the scripted experts and policy files, and
//! [`train::train`], qmp's embedded run over environments stepped by Python.
//! Arrays cross as native-endian `float32` bytes (numpy's `tobytes` and
//! `frombuffer` on the Python side), so the module needs no numpy headers
//! and builds as one abi3 wheel. What it is not: the Gymnasium API; the
//! spaces, seeding, checks and autoreset are in the `qmp_fetch` package.
//! All physics stays in `qmp-sim`.

mod envs;
mod policies;
mod train;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyByteArray;
use qmp_sim::{GoalObs, Task};

/// `task` parsed, or a ValueError that names the argument and the choices.
fn parse_task(task: &str) -> PyResult<Task> {
    task.parse()
        .map_err(|e: qmp_sim::task::UnknownTask| PyValueError::new_err(format!("task: {e}")))
}

/// `bytes` as `f32`s; `what` names the argument in the error.
fn floats(bytes: &[u8], what: &str) -> PyResult<Vec<f32>> {
    if !bytes.len().is_multiple_of(4) {
        return Err(PyValueError::new_err(format!(
            "{what}: {} bytes is not a whole number of float32 values",
            bytes.len()
        )));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// `values` as a Python bytearray of native-endian `f32`s.
fn float_bytes<'py>(py: Python<'py>, values: &[f32]) -> PyResult<Bound<'py, PyByteArray>> {
    PyByteArray::new_with(py, values.len() * 4, |out| {
        for (dst, v) in out.chunks_exact_mut(4).zip(values) {
            dst.copy_from_slice(&v.to_ne_bytes());
        }
        Ok(())
    })
}

/// Appends one observation row: observation ++ achieved goal ++ desired goal.
fn push_row(obs: &GoalObs, out: &mut Vec<f32>) {
    out.extend_from_slice(&obs.observation);
    out.extend_from_slice(&obs.achieved_goal);
    out.extend_from_slice(&obs.desired_goal);
}

/// The task's dimensions and protocol constants, for building spaces:
/// `(obs_dim, goal_dim, action_dim, episode_len, threshold)`.
#[pyfunction]
fn task_spec(task: &str) -> PyResult<(usize, usize, usize, usize, f32)> {
    let s = parse_task(task)?.spec();
    Ok((s.obs_dim, s.goal_dim, s.action_dim, s.episode_len, s.threshold))
}

/// The command-line names of the five tasks, in the paper's order.
#[pyfunction]
fn task_names() -> Vec<&'static str> {
    Task::ALL.iter().map(|t| t.name()).collect()
}

/// The size of a rendered frame, `(height, width)`.
#[pyfunction]
fn frame_shape() -> (usize, usize) {
    (qmp_sim::render::FRAME_HEIGHT, qmp_sim::render::FRAME_WIDTH)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<envs::Env>()?;
    m.add_class::<envs::VecEnv>()?;
    m.add_class::<policies::Expert>()?;
    m.add_class::<policies::Policy>()?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(task_spec, m)?)?;
    m.add_function(wrap_pyfunction!(task_names, m)?)?;
    m.add_function(wrap_pyfunction!(frame_shape, m)?)?;
    m.add_function(wrap_pyfunction!(policies::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(policies::shipped_policy, m)?)?;
    m.add_function(wrap_pyfunction!(policies::shipped_names, m)?)?;
    Ok(())
}
