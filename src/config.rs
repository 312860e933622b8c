//! A run's configuration: one TOML file (a task's shipped `configs/<task>.toml`
//! or `--config FILE`) holds the learner's keys and the actor's side by side;
//! this module layers it (file, the method's `[method.<name>]` table,
//! `--set key=value`), refuses unknown keys by name, and gives each role its
//! own part.

use std::path::Path;

use qmp_actor::{ActorConfig, Method};
use qmp_learner::LearnerConfig;
use qmp_sim::Task;
use serde::Serialize;

/// Both roles' parts of a run's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct RunConfig {
    /// The learner's hyperparameters and protocol.
    pub learner: LearnerConfig,
    /// Exploration and QMP's set-up.
    pub actor: ActorConfig,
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
        /// What is wrong (naming the key).
        message: String,
    },
    /// A value outside its range.
    #[error(transparent)]
    Invalid(#[from] qmp_proto::InvalidKey),
}

/// The shipped configuration of a task (`configs/<task>.toml`, built in).
fn task_config(task: Task) -> &'static str {
    match task {
        Task::Reach => include_str!("../configs/reach.toml"),
        Task::Push => include_str!("../configs/push.toml"),
        Task::PickAndPlace => include_str!("../configs/pick-and-place.toml"),
        Task::PickObstacle => include_str!("../configs/pick-obstacle.toml"),
        Task::PickAndThrow => include_str!("../configs/pick-and-throw.toml"),
    }
}

impl RunConfig {
    /// A task's configuration for `method`: `file`, or else the task's
    /// shipped one, with the method's `[method.<name>]` keys, then `set`.
    pub fn for_task(
        task: Task,
        file: Option<&Path>,
        method: Option<Method>,
        set: &[String],
    ) -> Result<RunConfig, ConfigError> {
        let base_name = format!("configs/{task}.toml (built in)");
        Self::load_over(task_config(task), &base_name, file, method, set)
    }

    /// Reads `file` (or else the TOML text `base`, named `base_name` in
    /// errors), applies the keys of its `[method.<method>]` table (if any),
    /// then `overrides` (`key=value`, TOML values), validates. The tables of
    /// other methods are checked too and left out.
    pub fn load_over(
        base: &str,
        base_name: &str,
        file: Option<&Path>,
        method: Option<Method>,
        overrides: &[String],
    ) -> Result<RunConfig, ConfigError> {
        let source = file.map_or(base_name.to_string(), |p| p.display().to_string());
        let text = match file {
            Some(path) => std::fs::read_to_string(path).map_err(|cause| ConfigError::Read {
                path: source.clone(),
                cause,
            })?,
            None => base.to_string(),
        };
        let mut table = parse_table(&text, &source)?;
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
            let (key, value) = parse_override(o)?;
            table.insert(key, value);
        }
        let origin = if file.is_some() {
            source
        } else {
            format!("{base_name} or --set")
        };
        from_table(table, &origin)
    }

    /// Both parts as one TOML document (a run's `config.toml`, which
    /// `--config` reads back).
    pub fn to_toml(&self) -> String {
        let mut table = toml_table(&self.learner);
        table.extend(toml_table(&self.actor));
        toml::to_string_pretty(&table).expect("config serialises")
    }
}

fn toml_table(part: &impl Serialize) -> toml::Table {
    toml::Table::try_from(part).expect("config serialises")
}

/// One `--set key=value`; the value is TOML, or else a bare string.
fn parse_override(o: &str) -> Result<(String, toml::Value), ConfigError> {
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
    Ok((key.trim().to_string(), parsed["v"].clone()))
}

/// The configuration a TOML table holds, split between the roles and
/// validated; errors name the key.
fn from_table(mut table: toml::Table, origin: &str) -> Result<RunConfig, ConfigError> {
    let actor_table: toml::Table = ActorConfig::KEYS
        .iter()
        .filter_map(|k| table.remove(*k).map(|v| (k.to_string(), v)))
        .collect();
    let actor: ActorConfig = typed(actor_table, origin)?;
    let learner: LearnerConfig = typed(table, origin)?;
    learner.validate()?;
    actor.validate()?;
    Ok(RunConfig { learner, actor })
}

/// `table` as `T`; serde names unknown keys but not the key of a mistyped
/// value, so that one is found by trying each key alone.
fn typed<T: serde::de::DeserializeOwned>(table: toml::Table, origin: &str) -> Result<T, ConfigError> {
    table.clone().try_into().map_err(|e: toml::de::Error| {
        let key = table.iter().find(|(k, v)| {
            let single = toml::Table::from_iter([((*k).clone(), (*v).clone())]);
            single.try_into::<T>().is_err()
        });
        let message = match key {
            Some((k, v)) => format!("key `{k}` = {v}: {}", e.message()),
            None => e.message().to_string(),
        };
        ConfigError::Parse {
            origin: origin.to_string(),
            message,
        }
    })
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
    use qmp_learner::Prioritization;

    use super::*;

    fn load(file: Option<&Path>, set: &[&str]) -> Result<RunConfig, ConfigError> {
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        RunConfig::load_over("", "defaults", file, None, &set)
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = load(None, &[]).unwrap();
        assert_eq!(c.learner, LearnerConfig::default());
        assert_eq!(c.actor, ActorConfig::default());
        assert_eq!((c.actor.random_eps, c.actor.noise_eps), (0.3, 0.2));
    }

    #[test]
    fn file_and_overrides_apply_in_order_to_each_role() {
        let path = std::env::temp_dir().join(format!("qmp-config-{}.toml", std::process::id()));
        std::fs::write(
            &path,
            "batch_size = 64\nprioritization = \"uniform\"\nrandom_eps = 0.1\n",
        )
        .unwrap();
        let c = load(Some(&path), &["batch_size=128", "hidden=[64, 64]", "noise_eps=0.5"]).unwrap();
        assert_eq!(
            (c.learner.batch_size, c.learner.prioritization, c.learner.hidden.clone()),
            (128, Prioritization::Uniform, vec![64, 64])
        );
        assert_eq!((c.actor.random_eps, c.actor.noise_eps), (0.1, 0.5));
        let c = load(None, &["prioritization=energy"]).unwrap();
        assert_eq!(c.learner.prioritization, Prioritization::Energy);
        std::fs::remove_file(path).unwrap();
    }

    #[test]
    fn a_written_config_reads_back_the_same() {
        let c = RunConfig::for_task(Task::Push, None, Some(Method::Qmp), &[]).unwrap();
        let back = RunConfig::load_over(&c.to_toml(), "written", None, None, &[]).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn method_tables_apply_to_their_method_only_and_before_overrides() {
        let base = "batch_size = 64\n[method.qmp]\nprioritization = \"uniform\"\nbatch_size = 32\n";
        let load = |method, set: &[&str]| {
            let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
            RunConfig::load_over(base, "test", None, method, &set).unwrap().learner
        };
        let c = load(Some(Method::Qmp), &[]);
        assert_eq!((c.prioritization, c.batch_size), (Prioritization::Uniform, 32));
        let c = load(Some(Method::Her), &[]);
        assert_eq!((c.prioritization, c.batch_size), (Prioritization::Energy, 64));
        assert_eq!(load(None, &[]).batch_size, 64);
        let c = load(Some(Method::Qmp), &["prioritization=energy"]);
        assert_eq!((c.prioritization, c.batch_size), (Prioritization::Energy, 32));
        let bad = |text: &str| {
            RunConfig::load_over(text, "test", None, Some(Method::Her), &[])
                .unwrap_err()
                .to_string()
        };
        // Unknown methods and keys, and mistyped or impossible values, even
        // in a table of a method not run now, are refused, naming them.
        let cases: [(&str, &[&str]); 7] = [
            ("[method.qmpp]\nbatch_size = 1\n", &["qmpp", "no such method"]),
            ("[method.qmp]\nbatchsize = 1\n", &["[method.qmp]", "batchsize"]),
            ("method = 3\n", &["[method.qmp]"]),
            ("[method.qmp]\nbatch_size = \"x\"\n", &["[method.qmp]", "`batch_size`"]),
            ("[method.qmp]\ngamma = 1.5\n", &["`gamma`", "[0, 1)"]),
            ("[method.qmp]\nrandom_eps = 1.5\n", &["`random_eps`", "[0, 1]"]),
            ("[method.qmp.qmp]\nactor_in_warmup = true\n", &["shared by all methods"]),
        ];
        for (text, wants) in cases {
            let e = bad(text);
            assert!(wants.iter().all(|w| e.contains(w)), "{text}: {e}");
        }
        let e = RunConfig::load_over("", "test", None, None, &["method=qmp".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--method"), "{e}");
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = |set: &str| load(None, &[set]).unwrap_err().to_string();
        assert!(e("batchsize=3").contains("batchsize"));
        let g = e("gamma=1.5");
        assert!(g.contains("`gamma`") && g.contains("[0, 1)"), "{g}");
        assert!(e("batch_size=-4").contains("batch_size"));
        assert!(e("novalue").contains("key=value"));
        assert!(e("noise_eps=\"a\"").contains("noise_eps"));
    }

    /// Every shipped configuration loads for every method; on push QMP-HER
    /// samples replay uniformly and HER by energy (configs/push.toml).
    #[test]
    fn shipped_configs_load_per_method() {
        for task in Task::ALL {
            for m in Method::ALL {
                let c = RunConfig::for_task(task, None, Some(m), &[]);
                let c = c.unwrap_or_else(|e| panic!("{task} {}: {e}", m.name()));
                let want = if task == Task::Push && m == Method::Qmp {
                    Prioritization::Uniform
                } else {
                    Prioritization::Energy
                };
                assert_eq!(c.learner.prioritization, want, "{task} {}", m.name());
            }
        }
    }
}
