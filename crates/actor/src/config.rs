//! The actor's configuration: exploration, the start of training episodes,
//! QMP's primitives and objectives. Its keys sit at the top level of a
//! task's TOML file, next to the learner's.

use serde::{Deserialize, Serialize};

use qmp_nets::SwitchKernel;
use qmp_proto::InvalidKey;
use qmp_proto::invalid::check;
use qmp_sim::Physics;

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
    /// The simulator's contact and finger model, for training and test
    /// episodes alike: a preset's name (`physics = "calibrated"`, see
    /// [`Physics::PRESETS`]) or a table of [`Physics`] fields over the
    /// defaults, which may name its base (`physics = { preset =
    /// "calibrated", pad_friction = 1.8 }`). A run's config.toml holds
    /// every field.
    #[serde(deserialize_with = "physics_setting")]
    pub physics: Physics,
}

/// A [`Physics`] from a preset's name or a table of fields over a base.
fn physics_setting<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Physics, D::Error> {
    use serde::de::Error;
    let known = || Physics::PRESETS.join(", ");
    let preset = |name: &str| {
        Physics::preset(name)
            .ok_or_else(|| D::Error::custom(format!("no physics preset `{name}` (known: {})", known())))
    };
    match toml::Value::deserialize(d)? {
        toml::Value::String(name) => preset(&name),
        toml::Value::Table(mut fields) => {
            let base = match fields.remove("preset") {
                None => Physics::default(),
                Some(toml::Value::String(name)) => preset(&name)?,
                Some(v) => return Err(D::Error::custom(format!("physics.preset must be a name, not {v}"))),
            };
            let mut table = toml::Table::try_from(base).map_err(D::Error::custom)?;
            // A run's saved table names every field; one saved before the
            // floor existed names all but it, and ran without one.
            if !fields.contains_key("floor") && table.keys().all(|k| k == "floor" || fields.contains_key(k)) {
                fields.insert("floor".into(), toml::Value::Boolean(false));
            }
            table.extend(fields);
            table
                .try_into()
                .map_err(|e: toml::de::Error| D::Error::custom(format!("physics: {}", e.message())))
        }
        v => Err(D::Error::custom(format!(
            "physics must be a preset's name ({}) or a table of its fields, not {v}",
            known()
        ))),
    }
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            random_eps: 0.3,
            noise_eps: 0.2,
            grasped_starts: 0.0,
            switch_kernel: SwitchKernel::F32,
            qmp: QmpConfig::default(),
            physics: Physics::default(),
        }
    }
}

impl ActorConfig {
    /// A run's saved actor configuration (its checkpoint's, as a run's
    /// `config.toml` holds it). One saved before the `physics` key existed
    /// ran [`Physics::original`], and is read so; a configuration a user
    /// writes takes the default physics where it names none.
    pub fn from_saved(text: &str) -> Result<ActorConfig, toml::de::Error> {
        let mut table: toml::Table = toml::from_str(text)?;
        table
            .entry("physics")
            .or_insert_with(|| toml::Value::String("original".into()));
        table.try_into()
    }

    /// The top-level keys this configuration reads.
    pub const KEYS: [&'static str; 6] = [
        "random_eps",
        "noise_eps",
        "grasped_starts",
        "switch_kernel",
        "qmp",
        "physics",
    ];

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
        )?;
        self.physics.validate().map_err(|e| InvalidKey {
            key: "physics",
            value: e.to_string(),
            rule: "every field in its range",
        })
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
    fn a_saved_configuration_without_physics_ran_the_original_one() {
        let old = ActorConfig::from_saved("random_eps = 0.3\n").unwrap();
        assert_eq!(old.physics, Physics::original());
        let saved = toml::to_string(&ActorConfig::default()).unwrap();
        assert_eq!(ActorConfig::from_saved(&saved).unwrap(), ActorConfig::default());
        let written: ActorConfig = toml::from_str("random_eps = 0.3\n").unwrap();
        assert_eq!(written.physics, Physics::default());
    }

    #[test]
    fn physics_is_a_preset_or_a_table_over_one() {
        let read = |text: &str| toml::from_str::<ActorConfig>(text).map(|c| c.physics);
        assert_eq!(read("").unwrap(), Physics::default());
        assert_eq!(read("physics = \"calibrated\"").unwrap(), Physics::calibrated());
        assert_eq!(read("physics = \"calibrated-floor\"").unwrap(), Physics::default());
        assert_eq!(read("physics = \"calibrated-lag\"").unwrap(), Physics::calibrated_lag());
        let p = read("physics = { preset = \"calibrated\", pad_friction = 1.8 }").unwrap();
        assert_eq!(
            (p.pad_friction, p.block_friction),
            (1.8, Physics::calibrated().block_friction)
        );
        let p = read("[physics]\nsubsteps = 6").unwrap();
        assert_eq!(
            p,
            Physics {
                substeps: 6,
                ..Physics::default()
            }
        );
        let e = read("physics = \"mujoco\"").unwrap_err().to_string();
        assert!(e.contains("mujoco") && e.contains("calibrated"), "{e}");
        let e = read("physics = { pad_frict = 1.0 }").unwrap_err().to_string();
        assert!(e.contains("pad_frict"), "{e}");
        // A run's config.toml holds every field, and reads back the same.
        let c = ActorConfig {
            physics: Physics::calibrated(),
            ..ActorConfig::default()
        };
        let back: ActorConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        // One saved before the floor existed (every field but it) ran without one.
        let saved = toml::to_string(&ActorConfig {
            physics: Physics::calibrated_lag(),
            ..ActorConfig::default()
        })
        .unwrap()
        .replace("floor = false\n", "");
        assert!(!saved.contains("floor"), "{saved}");
        let back: ActorConfig = toml::from_str(&saved).unwrap();
        assert_eq!(back.physics, Physics::calibrated_lag());
        let c = ActorConfig {
            physics: Physics {
                substeps: 0,
                ..Physics::default()
            },
            ..ActorConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("substeps"));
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
