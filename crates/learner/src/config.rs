//! Every hyperparameter in one struct; the defaults are the paper's.
//!
//! Loaded from TOML (unknown keys are refused, naming the key), then
//! overridden by `key=value` pairs from the command line, then validated.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::trainer::Method;

/// How episodes are drawn from replay.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prioritization {
    /// Every stored episode equally likely.
    Uniform,
    /// Episodes in proportion to the block's trajectory energy (the reference default).
    Energy,
}

/// DDPG + HER hyperparameters and the training protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Hidden layer widths of actor and critic.
    pub hidden: Vec<usize>,
    /// Actor learning rate (Adam).
    pub actor_lr: f32,
    /// Critic learning rate (Adam).
    pub critic_lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Target networks: `target = polyak * target + (1 - polyak) * online`.
    pub polyak: f32,
    /// Weight of the mean squared action in the actor loss.
    pub action_l2: f32,
    /// Clip TD targets to `[-1 / (1 - gamma), 0]`.
    pub clip_target: bool,
    /// Transitions per gradient batch.
    pub batch_size: usize,
    /// Replay capacity, in episodes.
    pub buffer_episodes: usize,
    /// Probability that a sampled transition's goal is replaced by a future achieved goal.
    pub relabel_prob: f32,
    /// Episode prioritisation.
    pub prioritization: Prioritization,
    /// Per-transition clip of the energy increase (energy prioritisation).
    pub energy_clip: f32,
    /// Episodes per cycle (the paper's "policy update").
    pub episodes_per_cycle: usize,
    /// Gradient batches after each stored episode.
    pub batches_per_episode: usize,
    /// Environment steps of uniform random actions before training starts.
    pub warmup_steps: usize,
    /// Deterministic test episodes after each cycle.
    pub test_episodes: usize,
    /// Exploration: probability of a uniform random action.
    pub random_eps: f32,
    /// Exploration: standard deviation of the Gaussian action noise.
    pub noise_eps: f32,
    /// Threads for an update: 2 computes critic and actor gradients in parallel
    /// (right when nothing else runs during updates, as in the embedded trainer);
    /// 1 keeps the learner on one core next to actors.
    pub threads: usize,
    /// Probability that a training episode starts with the block already
    /// grasped and lifted (the HER paper's exploration aid for
    /// pick-and-place; test episodes never do). 0: every episode starts as
    /// the task defines.
    pub grasped_starts: f32,
    /// QMP's primitives and objectives, the curriculum baseline's schedule.
    pub qmp: qmp_actor::QmpConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            hidden: vec![256, 256, 256],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            gamma: 0.98,
            polyak: 0.95,
            action_l2: 1.0,
            clip_target: true,
            batch_size: 256,
            buffer_episodes: 10_000,
            relabel_prob: 0.8,
            prioritization: Prioritization::Energy,
            energy_clip: 0.5,
            episodes_per_cycle: 50,
            batches_per_episode: 20,
            warmup_steps: 10_000,
            test_episodes: 100,
            random_eps: 0.3,
            noise_eps: 0.2,
            threads: 2,
            grasped_starts: 0.0,
            qmp: qmp_actor::QmpConfig::default(),
        }
    }
}

/// A configuration the user got wrong.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {cause}")]
    Read {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// TOML syntax error or unknown key.
    #[error("config {origin}: {message}")]
    Parse {
        /// File name or `--set`.
        origin: String,
        /// What is wrong (serde names unknown keys).
        message: String,
    },
    /// A value outside its range.
    #[error("config key `{key}` = {value}: {rule}")]
    Invalid {
        /// The key.
        key: &'static str,
        /// The offending value.
        value: String,
        /// What it must be.
        rule: &'static str,
    },
}

impl Config {
    /// Reads `file` (if any), applies `overrides` (`key=value`, TOML values), validates.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> Result<Config, ConfigError> {
        Self::load_over("", "defaults", file, None, overrides)
    }

    /// As [`Config::load`], but without `file` the TOML text `base` (named
    /// `base_name` in errors) is read instead: a task's shipped configuration.
    /// With `method`, the keys of the file's `[method.<method>]` table (if
    /// any) replace the top-level ones, before `overrides`; the tables of
    /// other methods are checked and left out.
    pub fn load_over(
        base: &str,
        base_name: &str,
        file: Option<&Path>,
        method: Option<Method>,
        overrides: &[String],
    ) -> Result<Config, ConfigError> {
        let source = file.map_or(base_name.to_string(), |p| p.display().to_string());
        let mut table = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|cause| ConfigError::Read {
                    path: source.clone(),
                    cause,
                })?;
                parse_table(&text, &source)?
            }
            None => parse_table(base, base_name)?,
        };
        let methods = method_tables(&mut table, &source)?;
        // Every method's configuration is built and checked, so that a
        // mistake in a table of a method not run now shows at once.
        for (name, keys) in &methods {
            let mut merged = table.clone();
            merged.extend(keys.clone());
            from_table(merged, &format!("{source}, [method.{name}]"))?;
        }
        if let Some((_, keys)) = methods
            .into_iter()
            .find(|(name, _)| method.map(Method::name) == Some(name.as_str()))
        {
            table.extend(keys);
        }
        for o in overrides {
            let (key, value) = o.split_once('=').ok_or_else(|| ConfigError::Parse {
                origin: format!("--set {o}"),
                message: "expected key=value, e.g. --set batch_size=64".into(),
            })?;
            if key.trim() == "method" {
                return Err(ConfigError::Parse {
                    origin: format!("--set {o}"),
                    message: "the method is chosen with --method, not --set".into(),
                });
            }
            let parsed = parse_table(&format!("v = {value}"), &format!("--set {o}"))
                .or_else(|_| parse_table(&format!("v = \"{value}\""), &format!("--set {o}")))?;
            table.insert(key.trim().to_string(), parsed["v"].clone());
        }
        let origin = if file.is_some() {
            source
        } else {
            format!("{base_name} or --set")
        };
        from_table(table, &origin)
    }

    /// Checks every value against its range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn check(ok: bool, key: &'static str, value: impl ToString, rule: &'static str) -> Result<(), ConfigError> {
            if ok {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    key,
                    value: value.to_string(),
                    rule,
                })
            }
        }
        check(
            !self.hidden.is_empty() && self.hidden.iter().all(|&h| h > 0),
            "hidden",
            format!("{:?}", self.hidden),
            "at least one layer, every width > 0",
        )?;
        check(
            self.actor_lr > 0.0 && self.actor_lr.is_finite(),
            "actor_lr",
            self.actor_lr,
            "must be > 0",
        )?;
        check(
            self.critic_lr > 0.0 && self.critic_lr.is_finite(),
            "critic_lr",
            self.critic_lr,
            "must be > 0",
        )?;
        check(
            (0.0..1.0).contains(&self.gamma),
            "gamma",
            self.gamma,
            "must be in [0, 1)",
        )?;
        check(
            (0.0..=1.0).contains(&self.polyak),
            "polyak",
            self.polyak,
            "must be in [0, 1]",
        )?;
        check(
            self.action_l2 >= 0.0 && self.action_l2.is_finite(),
            "action_l2",
            self.action_l2,
            "must be >= 0",
        )?;
        check(self.batch_size > 0, "batch_size", self.batch_size, "must be > 0")?;
        check(
            self.buffer_episodes > 0,
            "buffer_episodes",
            self.buffer_episodes,
            "must be > 0",
        )?;
        check(
            (0.0..=1.0).contains(&self.relabel_prob),
            "relabel_prob",
            self.relabel_prob,
            "must be in [0, 1]",
        )?;
        check(self.energy_clip > 0.0, "energy_clip", self.energy_clip, "must be > 0")?;
        check(
            self.episodes_per_cycle > 0,
            "episodes_per_cycle",
            self.episodes_per_cycle,
            "must be > 0",
        )?;
        check(
            self.test_episodes > 0,
            "test_episodes",
            self.test_episodes,
            "must be > 0",
        )?;
        check(
            (0.0..=1.0).contains(&self.random_eps),
            "random_eps",
            self.random_eps,
            "must be in [0, 1]",
        )?;
        check(self.noise_eps >= 0.0, "noise_eps", self.noise_eps, "must be >= 0")?;
        check(self.threads > 0, "threads", self.threads, "must be > 0")?;
        check(
            (0.0..=1.0).contains(&self.grasped_starts),
            "grasped_starts",
            self.grasped_starts,
            "must be in [0, 1]",
        )?;
        Ok(())
    }
}

/// The configuration a TOML table holds, validated; errors name the key.
fn from_table(table: toml::Table, origin: &str) -> Result<Config, ConfigError> {
    let config: Config = table.clone().try_into().map_err(|e: toml::de::Error| {
        // serde names unknown keys but not the key of a mistyped value: find it.
        let key = table.iter().find(|(k, v)| {
            let single = toml::Table::from_iter([((*k).clone(), (*v).clone())]);
            single.try_into::<Config>().is_err()
        });
        let message = match key {
            Some((k, v)) => format!("key `{k}` = {v}: {}", e.message()),
            None => e.message().to_string(),
        };
        ConfigError::Parse {
            origin: origin.to_string(),
            message,
        }
    })?;
    config.validate()?;
    Ok(config)
}

/// Takes the `[method.<name>]` tables out of `table`, refusing unknown
/// methods and the QMP set-up, which all methods share (a method's `qmp`
/// key would replace the whole table).
fn method_tables(table: &mut toml::Table, origin: &str) -> Result<Vec<(String, toml::Table)>, ConfigError> {
    let parse_error = |message: String| ConfigError::Parse {
        origin: origin.to_string(),
        message,
    };
    let Some(value) = table.remove("method") else {
        return Ok(Vec::new());
    };
    let toml::Value::Table(methods) = value else {
        return Err(parse_error(format!(
            "`method` must be tables of keys per method, e.g. [method.qmp], not {value}"
        )));
    };
    let names = Method::ALL.map(Method::name);
    let mut out = Vec::new();
    for (name, keys) in methods {
        if !names.contains(&name.as_str()) {
            return Err(parse_error(format!(
                "[method.{name}]: no such method (one of {})",
                names.join(", ")
            )));
        }
        let toml::Value::Table(keys) = keys else {
            return Err(parse_error(format!(
                "[method.{name}] must be a table of keys, not {keys}"
            )));
        };
        if keys.contains_key("qmp") {
            return Err(parse_error(format!(
                "[method.{name}]: the [qmp] set-up is shared by all methods and cannot be set per method"
            )));
        }
        out.push((name, keys));
    }
    Ok(out)
}

fn parse_table(text: &str, origin: &str) -> Result<toml::Table, ConfigError> {
    text.parse::<toml::Table>().map_err(|e| ConfigError::Parse {
        origin: origin.to_string(),
        message: e.message().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let c = Config::load(None, &[]).unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(
            (c.gamma, c.polyak, c.relabel_prob, c.batch_size),
            (0.98, 0.95, 0.8, 256)
        );
        assert_eq!(
            (
                c.episodes_per_cycle,
                c.batches_per_episode,
                c.warmup_steps,
                c.test_episodes
            ),
            (50, 20, 10_000, 100)
        );
    }

    #[test]
    fn file_and_overrides_apply_in_order() {
        let path = std::env::temp_dir().join(format!("qmp-config-{}.toml", std::process::id()));
        std::fs::write(&path, "batch_size = 64\nprioritization = \"uniform\"\n").unwrap();
        let c = Config::load(Some(&path), &["batch_size=128".into(), "hidden=[64, 64]".into()]).unwrap();
        assert_eq!(
            (c.batch_size, c.prioritization, c.hidden.clone()),
            (128, Prioritization::Uniform, vec![64, 64])
        );
        let c = Config::load(None, &["prioritization=energy".into()]).unwrap();
        assert_eq!(c.prioritization, Prioritization::Energy);
        std::fs::remove_file(path).unwrap();
    }

    #[test]
    fn method_tables_apply_to_their_method_only_and_before_overrides() {
        let base = "batch_size = 64\n[method.qmp]\nprioritization = \"uniform\"\nbatch_size = 32\n";
        let load = |method, set: &[&str]| {
            let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
            Config::load_over(base, "test", None, method, &set).unwrap()
        };
        let c = load(Some(Method::Qmp), &[]);
        assert_eq!((c.prioritization, c.batch_size), (Prioritization::Uniform, 32));
        let c = load(Some(Method::Her), &[]);
        assert_eq!((c.prioritization, c.batch_size), (Prioritization::Energy, 64));
        assert_eq!(load(None, &[]).batch_size, 64);
        let c = load(Some(Method::Qmp), &["prioritization=energy"]);
        assert_eq!((c.prioritization, c.batch_size), (Prioritization::Energy, 32));
        let bad = |text: &str| {
            Config::load_over(text, "test", None, Some(Method::Her), &[])
                .unwrap_err()
                .to_string()
        };
        // Unknown methods and keys, and mistyped or impossible values, even
        // in a table of a method not run now, are refused, naming them.
        let cases: [(&str, &[&str]); 6] = [
            ("[method.qmpp]\nbatch_size = 1\n", &["qmpp", "no such method"]),
            ("[method.qmp]\nbatchsize = 1\n", &["[method.qmp]", "batchsize"]),
            ("method = 3\n", &["[method.qmp]"]),
            ("[method.qmp]\nbatch_size = \"x\"\n", &["[method.qmp]", "`batch_size`"]),
            ("[method.qmp]\ngamma = 1.5\n", &["`gamma`", "[0, 1)"]),
            ("[method.qmp.qmp]\nactor_in_warmup = true\n", &["shared by all methods"]),
        ];
        for (text, wants) in cases {
            let e = bad(text);
            assert!(wants.iter().all(|w| e.contains(w)), "{text}: {e}");
        }
        let e = Config::load_over("", "test", None, None, &["method=qmp".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--method"), "{e}");
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = Config::load(None, &["batchsize=3".into()]).unwrap_err().to_string();
        assert!(e.contains("batchsize"), "{e}");
        let e = Config::load(None, &["gamma=1.5".into()]).unwrap_err().to_string();
        assert!(e.contains("`gamma`") && e.contains("[0, 1)"), "{e}");
        let e = Config::load(None, &["batch_size=-4".into()]).unwrap_err().to_string();
        assert!(e.contains("batch_size"), "{e}");
        let e = Config::load(None, &["novalue".into()]).unwrap_err().to_string();
        assert!(e.contains("key=value"), "{e}");
    }
}
