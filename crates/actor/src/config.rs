//! The actor's configuration: exploration, the start of training episodes,
//! QMP's primitives and objectives. Its keys sit at the top level of a
//! task's TOML file, next to the learner's.

use serde::{Deserialize, Serialize};

use qmp_nets::SwitchKernel;
use qmp_proto::InvalidKey;
use qmp_proto::invalid::check;

use crate::qmp::QmpConfig;

/// How an actor explores; the defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// Exploration: probability of a uniform random action.
    pub random_eps: f32,
    /// Exploration: standard deviation of the Gaussian action noise.
    pub noise_eps: f32,
    /// Probability that a training episode starts with the block already
    /// grasped and lifted (the HER paper's exploration aid for
    /// pick-and-place; test episodes never do). 0: every episode starts as
    /// the task defines.
    pub grasped_starts: f32,
    /// What the Q-switch's candidate and critic passes run on: `f32` on
    /// every CPU (the default), or opt in to `amx-int8` or `amx-bf16` on CPUs
    /// with AMX (faster; a run's numbers then depend on the CPU).
    pub switch_kernel: SwitchKernel,
    /// QMP's primitives and objectives, the curriculum baseline's schedule.
    pub qmp: QmpConfig,
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            random_eps: 0.3,
            noise_eps: 0.2,
            grasped_starts: 0.0,
            switch_kernel: SwitchKernel::F32,
            qmp: QmpConfig::default(),
        }
    }
}

impl ActorConfig {
    /// The top-level keys this configuration reads.
    pub const KEYS: [&'static str; 5] = ["random_eps", "noise_eps", "grasped_starts", "switch_kernel", "qmp"];

    /// Checks every value against its range.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        let unit = "must be in [0, 1]";
        check(
            (0.0..=1.0).contains(&self.random_eps),
            "random_eps",
            self.random_eps,
            unit,
        )?;
        check(self.noise_eps >= 0.0, "noise_eps", self.noise_eps, "must be >= 0")?;
        check(
            (0.0..=1.0).contains(&self.grasped_starts),
            "grasped_starts",
            self.grasped_starts,
            unit,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_serialised_fields() {
        let table = toml::Table::try_from(ActorConfig::default()).unwrap();
        let mut keys: Vec<&str> = table.keys().map(String::as_str).collect();
        let mut want = ActorConfig::KEYS.to_vec();
        keys.sort();
        want.sort();
        assert_eq!(keys, want);
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        let c = ActorConfig {
            random_eps: 1.5,
            ..ActorConfig::default()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("`random_eps`") && e.contains("[0, 1]"), "{e}");
    }
}
