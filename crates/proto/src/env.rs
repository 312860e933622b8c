//! The environment a run trains in when it is not one of qmp's own Fetch
//! tasks: a Gymnasium goal environment stepped from Python
//! (`qmp_fetch.train`), named and shaped so that its checkpoint, record and
//! tables say what it was.

use serde::{Deserialize, Serialize};

/// What a learner needs to know of a goal environment: its widths, its
/// episode length and the distance under which an achieved goal succeeds
/// (the sparse reward `-(d > threshold)` HER recomputes on relabelled goals).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvShape {
    /// Length of the observation vector.
    pub obs_dim: usize,
    /// Length of achieved and desired goals.
    pub goal_dim: usize,
    /// Length of the action vector (each entry in [-1, 1]).
    pub action_dim: usize,
    /// Steps per episode.
    pub episode_len: usize,
    /// Success distance between achieved and desired goal.
    pub threshold: f32,
}

impl EnvShape {
    /// Why this shape cannot be trained, if it cannot.
    pub fn check(&self) -> Result<(), String> {
        for (name, v, max) in [
            ("observation width", self.obs_dim, 4096),
            ("goal width", self.goal_dim, 64),
            ("action width", self.action_dim, 64),
            ("episode length", self.episode_len, 100_000),
        ] {
            if v == 0 || v > max {
                return Err(format!("{name} {v} is out of range (1 to {max})"));
            }
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(format!(
                "success threshold {} must be a positive number",
                self.threshold
            ));
        }
        Ok(())
    }
}

/// A Gymnasium goal environment, as a run records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GymEnv {
    /// Its registered id (`FetchPush-v4`), or the name of the factory that made it.
    pub id: String,
    /// Its widths, episode length and success distance.
    pub shape: EnvShape,
    /// The qmp task whose observation layout, primitives and shipped
    /// configuration it shares (`push` for `FetchPush-v4`), where there is one.
    pub like: Option<String>,
    /// Versions of the Python packages that stepped it (`gymnasium`,
    /// `gymnasium-robotics`, `mujoco`, ...), as `(name, version)`.
    pub packages: Vec<(String, String)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_out_of_range_are_refused_with_the_field_named() {
        let ok = EnvShape {
            obs_dim: 25,
            goal_dim: 3,
            action_dim: 4,
            episode_len: 50,
            threshold: 0.05,
        };
        assert!(ok.check().is_ok());
        let e = EnvShape { goal_dim: 0, ..ok }.check().unwrap_err();
        assert!(e.contains("goal width"), "{e}");
        let e = EnvShape {
            threshold: f32::NAN,
            ..ok
        }
        .check()
        .unwrap_err();
        assert!(e.contains("threshold"), "{e}");
    }
}
