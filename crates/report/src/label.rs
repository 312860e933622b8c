//! A run's label in figures and tables, from what the run was (its record
//! `run.json` and its configuration `config.toml`), never from its
//! directory's name: runs that differ in method, exploration aid, replay
//! sampling, switch kernel or primitives are different series.

use std::path::Path;

use qmp_proto::record::{PrimitiveRecord, RECORD_FILE, RunRecord, switch};
use serde::Deserialize;
use sha2::{Digest, Sha256};

use crate::{Error, Result, io_error};

/// The run's resolved configuration, beside its record.
const CONFIG_FILE: &str = "config.toml";
/// A primitive's provenance file, whose digest a record keeps.
const MANIFEST_FILE: &str = "manifest.json";
/// The primitives directory a run names when it used the shipped primitives.
const SHIPPED_DIR: &str = "primitives";

/// The keys of a run's configuration that change its label; the others are
/// ignored, and these two take the learner's defaults when absent.
#[derive(Deserialize)]
struct RunConfig {
    #[serde(default)]
    prioritization: Prioritization,
    #[serde(default)]
    grasped_starts: f64,
    /// Absent in runs made before the key existed: the original physics.
    #[serde(default)]
    physics: Option<qmp_sim::Physics>,
    /// Absent in runs made before the key existed: DDPG.
    #[serde(default)]
    agent: qmp_proto::AgentKind,
}

/// How replay episodes are sampled.
#[derive(Default, Deserialize, PartialEq)]
#[serde(rename_all = "lowercase")]
enum Prioritization {
    #[default]
    Energy,
    Uniform,
}

/// The first 16 hex digits of the SHA-256 of the file at `path` (a
/// primitive's `manifest.json`), as a run record keeps it.
pub fn manifest_digest(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(io_error(path))?;
    let hash = Sha256::digest(&bytes);
    Ok(hash[..8].iter().map(|b| format!("{b:02x}")).collect())
}

/// The run's record, or an error that says how to make one.
fn read_record(dir: &Path) -> Result<RunRecord> {
    let path = dir.join(RECORD_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && dir.is_dir() => {
            return Err(Error::NoRecord { dir: dir.to_path_buf() });
        }
        Err(e) => return Err(io_error(&path)(e)),
    };
    serde_json::from_str(&text).map_err(|e| Error::Bad {
        path,
        reason: format!("not a run record: {e}"),
    })
}

fn read_config(dir: &Path) -> Result<RunConfig> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    toml::from_str(&text).map_err(|e| Error::Bad {
        path,
        reason: format!("not a run configuration: {e}"),
    })
}

/// The label of the run in `dir`: the method's name in the paper
/// (`QMP-HER`, `HER`, `PickPlace&HER`, `HGG`, `G-HGG`; with another agent
/// than DDPG its name too: `QMP-TD3`, `TD3+HER`, `HGG, TD3`), " in ENV" for a run
/// in a Gymnasium env (`in FetchPush-v4`), then each of ", grasped starts",
/// ", uniform replay", ", original physics" (the physics of every run before
/// 2026-12-24, and of runs whose configuration has no `physics`), ",
/// calibrated physics without lag" (the default of 2026-12-25 before the
/// gripper's lag), ", calibrated physics without floor" (the default after
/// the lag, before the floor) or ", custom physics", the switch kernel (", AMX int8 switch", ", AMX bf16
/// switch", ", mixed switch kernels") and, per primitive, ", earlier NAME"
/// (its manifest's digest is not that of
/// `shipped_primitives/NAME/manifest.json`), ", unrecorded NAME" (no digest
/// recorded) or ", NAME from DIR" (loaded from another directory), where
/// they apply.
pub fn label(dir: &Path, shipped_primitives: &Path) -> Result<String> {
    let record = read_record(dir)?;
    let config = read_config(dir)?;
    let mut label = config.agent.label(record.method);
    // A run in a Gymnasium env (the Python trainer) says which.
    let gym = record.task.parse::<qmp_sim::Task>().is_err();
    if gym {
        label += &format!(" in {}", record.task);
    }
    if config.grasped_starts > 0.0 {
        label += ", grasped starts";
    }
    if config.prioritization == Prioritization::Uniform {
        label += ", uniform replay";
    }
    // A Gymnasium env's physics is its own: the key is qmp's simulator's.
    match config.physics.unwrap_or_else(qmp_sim::Physics::original) {
        _ if gym => {}
        p if p == qmp_sim::Physics::default() => {}
        p if p == qmp_sim::Physics::original() => label += ", original physics",
        p if p == qmp_sim::Physics::calibrated() => label += ", calibrated physics without lag",
        p if p == qmp_sim::Physics::calibrated_lag() => label += ", calibrated physics without floor",
        _ => label += ", custom physics",
    }
    label += match record.switch.as_str() {
        switch::AMX_INT8 => ", AMX int8 switch",
        switch::AMX_BF16 => ", AMX bf16 switch",
        switch::MIXED => ", mixed switch kernels",
        _ => "",
    };
    for primitive in &record.primitives {
        label += &primitive_note(&record.primitives_dir, primitive, shipped_primitives)?;
    }
    Ok(label)
}

/// What sets a run's primitive apart from the shipped one; empty if nothing.
fn primitive_note(dir: &str, primitive: &PrimitiveRecord, shipped: &Path) -> Result<String> {
    let name = &primitive.name;
    if Path::new(dir) != Path::new(SHIPPED_DIR) {
        return Ok(format!(", {name} from {dir}"));
    }
    let Some(digest) = &primitive.digest else {
        return Ok(format!(", unrecorded {name}"));
    };
    let current = manifest_digest(&shipped.join(name).join(MANIFEST_FILE))?;
    Ok(if *digest == current {
        String::new()
    } else {
        format!(", earlier {name}")
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use qmp_proto::Method;
    use std::path::PathBuf;

    struct Fixture {
        root: PathBuf,
        shipped: PathBuf,
        reach: String,
    }

    impl Fixture {
        /// A shipped primitives directory with a `reach` primitive.
        fn new(name: &str) -> Fixture {
            let root = std::env::temp_dir().join(format!("qmp-report-label-{name}-{}", std::process::id()));
            let shipped = root.join("primitives");
            std::fs::create_dir_all(shipped.join("reach")).unwrap();
            let manifest = shipped.join("reach").join(MANIFEST_FILE);
            std::fs::write(&manifest, "{\"name\": \"reach\"}\n").unwrap();
            let reach = manifest_digest(&manifest).unwrap();
            Fixture { root, shipped, reach }
        }

        /// The label of a run with `record` (edited from a plain QMP-HER run) and `config`.
        fn run(&self, name: &str, edit: impl FnOnce(&mut RunRecord), config: &str) -> String {
            label(&self.write(name, edit, config), &self.shipped).unwrap()
        }

        fn write(&self, name: &str, edit: impl FnOnce(&mut RunRecord), config: &str) -> PathBuf {
            let mut record = RunRecord {
                task: "push".into(),
                method: Method::Qmp,
                seed: 0,
                switch: switch::F32.into(),
                primitives_dir: "primitives".into(),
                primitives: vec![PrimitiveRecord {
                    name: "reach".into(),
                    digest: Some(self.reach.clone()),
                }],
                commits: vec!["abc".into()],
            };
            edit(&mut record);
            let dir = self.root.join(name);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join(RECORD_FILE), serde_json::to_string(&record).unwrap()).unwrap();
            std::fs::write(dir.join(CONFIG_FILE), config).unwrap();
            dir
        }
    }

    impl Drop for Fixture {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.root);
        }
    }

    /// A configuration as a run writes it, with other keys around the two that matter.
    /// Its `[physics]` table names only the floor, the others at their
    /// defaults: the default physics.
    const ENERGY: &str = "gamma = 0.98\nprioritization = \"energy\"\ngrasped_starts = 0.0\n[physics]\nfloor = true\n[qmp]\nprimitives = []\n";

    #[test]
    fn methods_and_configuration() {
        let f = Fixture::new("config");
        assert_eq!(f.run("qmp", |_| {}, ENERGY), "QMP-HER");
        // A run made before the `physics` key existed ran the original physics.
        assert_eq!(f.run("defaults", |_| {}, "gamma = 0.98\n"), "QMP-HER, original physics");
        let none = |r: &mut RunRecord| (r.switch, r.primitives) = (switch::NONE.into(), vec![]);
        assert_eq!(f.run("her", |r| (none(r), r.method = Method::Her).1, ENERGY), "HER");
        let curriculum = |r: &mut RunRecord| r.method = Method::Curriculum;
        assert_eq!(f.run("curriculum", curriculum, ENERGY), "PickPlace&HER");
        let g_hgg = |r: &mut RunRecord| (none(r), r.method = Method::GHgg).1;
        assert_eq!(f.run("g-hgg", g_hgg, ENERGY), "G-HGG");
        let td3 = format!("agent = \"td3\"\n{ENERGY}");
        assert_eq!(f.run("td3", |_| {}, &td3), "QMP-TD3");
        let grasped = ENERGY.replace("grasped_starts = 0.0", "grasped_starts = 0.5");
        assert_eq!(f.run("grasped", |_| {}, &grasped), "QMP-HER, grasped starts");
        let uniform = ENERGY.replace("energy", "uniform");
        assert_eq!(f.run("uniform", |_| {}, &uniform), "QMP-HER, uniform replay");
        let both = grasped.replace("energy", "uniform");
        assert_eq!(f.run("both", |_| {}, &both), "QMP-HER, grasped starts, uniform replay");
        let physics = |p: qmp_sim::Physics| {
            let table = toml::Table::from_iter([("physics".to_string(), toml::Value::try_from(p).unwrap())]);
            format!(
                "{}{}",
                ENERGY.replace("[physics]\n", ""),
                toml::to_string(&table).unwrap()
            )
        };
        let default = physics(qmp_sim::Physics::default());
        assert_eq!(f.run("default-physics", |_| {}, &default), "QMP-HER");
        let original = physics(qmp_sim::Physics::original());
        assert_eq!(f.run("original", |_| {}, &original), "QMP-HER, original physics");
        let no_lag = physics(qmp_sim::Physics::calibrated());
        assert_eq!(
            f.run("no-lag", |_| {}, &no_lag),
            "QMP-HER, calibrated physics without lag"
        );
        let no_floor = physics(qmp_sim::Physics::calibrated_lag());
        assert_eq!(
            f.run("no-floor", |_| {}, &no_floor),
            "QMP-HER, calibrated physics without floor"
        );
        let custom = physics(qmp_sim::Physics {
            substeps: 6,
            ..qmp_sim::Physics::default()
        });
        assert_eq!(f.run("custom", |_| {}, &custom), "QMP-HER, custom physics");
        let mujoco = |r: &mut RunRecord| r.task = "FetchPush-v4".into();
        assert_eq!(
            f.run("mujoco", mujoco, &uniform),
            "QMP-HER in FetchPush-v4, uniform replay"
        );
    }

    #[test]
    fn switch_kernels() {
        let f = Fixture::new("switch");
        let kernel = |k: &'static str| move |r: &mut RunRecord| r.switch = k.into();
        assert_eq!(
            f.run("int8", kernel(switch::AMX_INT8), ENERGY),
            "QMP-HER, AMX int8 switch"
        );
        assert_eq!(
            f.run("bf16", kernel(switch::AMX_BF16), ENERGY),
            "QMP-HER, AMX bf16 switch"
        );
        assert_eq!(
            f.run("mixed", kernel(switch::MIXED), ENERGY),
            "QMP-HER, mixed switch kernels"
        );
        assert_eq!(f.run("actors", kernel(switch::ACTORS), ENERGY), "QMP-HER");
    }

    #[test]
    fn primitives_by_digest_and_directory() {
        let f = Fixture::new("primitives");
        let digest = |d: Option<&'static str>| move |r: &mut RunRecord| r.primitives[0].digest = d.map(String::from);
        let earlier = digest(Some("0123456789abcdef"));
        assert_eq!(f.run("earlier", earlier, ENERGY), "QMP-HER, earlier reach");
        assert_eq!(f.run("unrecorded", digest(None), ENERGY), "QMP-HER, unrecorded reach");
        let elsewhere = |r: &mut RunRecord| r.primitives_dir = "lab/prims".into();
        assert_eq!(f.run("elsewhere", elsewhere, ENERGY), "QMP-HER, reach from lab/prims");
        // Notes follow one another in the order of the label's rules.
        let all = |r: &mut RunRecord| {
            r.switch = switch::AMX_INT8.into();
            r.primitives[0].digest = None;
        };
        let uniform = ENERGY.replace("energy", "uniform");
        assert_eq!(
            f.run("all", all, &uniform),
            "QMP-HER, uniform replay, AMX int8 switch, unrecorded reach"
        );
        // The shipped primitive changes: the same record now names an earlier one.
        std::fs::write(f.shipped.join("reach").join(MANIFEST_FILE), "{}\n").unwrap();
        assert_eq!(f.run("changed", |_| {}, ENERGY), "QMP-HER, earlier reach");
    }

    #[test]
    fn a_digest_is_sixteen_hex_digits_of_sha256() {
        let f = Fixture::new("digest");
        let path = f.root.join("abc");
        std::fs::write(&path, "abc").unwrap();
        assert_eq!(manifest_digest(&path).unwrap(), "ba7816bf8f01cfea");
    }

    #[test]
    fn missing_or_bad_files_say_what_to_do() {
        let f = Fixture::new("errors");
        let dir = f.root.join("old");
        std::fs::create_dir_all(&dir).unwrap();
        let e = label(&dir, &f.shipped).unwrap_err().to_string();
        assert!(
            e.contains("no run.json") && e.contains("python3 lab/scripts/write_run_records.py"),
            "{e}"
        );
        let e = label(&f.root.join("absent"), &f.shipped).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e}");
        std::fs::write(dir.join(RECORD_FILE), "{}").unwrap();
        let e = label(&dir, &f.shipped).unwrap_err().to_string();
        assert!(e.contains("run.json: not a run record"), "{e}");
        let bad = ENERGY.replace("energy", "greedy");
        let e = label(&f.write("bad", |_| {}, &bad), &f.shipped)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("config.toml: not a run configuration") && e.contains("greedy"),
            "{e}"
        );
    }
}
