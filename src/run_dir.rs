//! Opening a run directory: a new run from a task's configuration, or a
//! resumed one from its checkpoint, with the record of what made it.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use qmp_actor::agent::{local_switch, primitive_specs};
use qmp_actor::{ActorConfig, Method, QmpSwitch};
use qmp_learner::checkpoint::RunEnv;
use qmp_learner::{Run, StartOptions};
use qmp_proto::record::switch;
use qmp_proto::{GymEnv, PrimitiveRecord, RunRecord};
use qmp_sim::Task;

use crate::config::RunConfig;

/// `--method`'s values: each [`Method`]'s name, with its summary in `--help`.
pub fn method_parser() -> impl clap::builder::TypedValueParser<Value = Method> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(Method::ALL.map(|m| PossibleValue::new(m.name()).help(m.summary())))
        .map(|s| s.parse::<Method>().expect("a possible value is a method's name"))
}

/// Arguments of `qmp train` (and of `qmp learner`).
#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// reach, push, pick-and-place, pick-obstacle or pick-and-throw.
    #[arg(env = "QMP_TASK")]
    pub task: Option<Task>,
    /// Training method [default: qmp when the task's config lists primitives, else her].
    #[arg(long, env = "QMP_METHOD", value_parser = method_parser())]
    pub method: Option<Method>,
    /// TOML file of hyperparameters and QMP set-up, replacing the task's
    /// shipped configs/<task>.toml (keys: crates/learner/src/config.rs and
    /// crates/actor/src/config.rs).
    #[arg(long, env = "QMP_CONFIG")]
    pub config: Option<PathBuf>,
    /// Override one hyperparameter, e.g. --set batch_size=64 (repeatable;
    /// QMP_SET takes several separated by `;`).
    #[arg(long = "set", env = "QMP_SET", value_name = "KEY=VALUE", value_delimiter = ';')]
    pub set: Vec<String>,
    /// Train until this many cycles are complete (default 50; on resume, the run's last cycle).
    #[arg(long, env = "QMP_CYCLES")]
    pub cycles: Option<u64>,
    /// Stop after the first cycle whose test success rate reaches this (for
    /// example 0.9: a run to its first 90%), even before --cycles.
    #[arg(long, value_name = "SUCCESS", value_parser = success_rate)]
    pub stop_at: Option<f64>,
    /// Run seed.
    #[arg(long, env = "QMP_SEED", default_value_t = 0)]
    pub seed: u64,
    /// Run directory (default runs/<task>-<method>-s<seed>).
    #[arg(long, env = "QMP_OUT")]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "seed"])]
    pub resume: Option<PathBuf>,
    /// Continue the run in --out if it holds one, else start it there (what
    /// a restarted container wants); the run's own configuration then applies.
    #[arg(long = "continue", env = "QMP_CONTINUE", conflicts_with = "resume")]
    pub continue_run: bool,
    /// QMP / curriculum: use this primitive (repeatable; default: the task config's list).
    #[arg(
        long = "primitive",
        env = "QMP_PRIMITIVES",
        value_name = "NAME",
        value_delimiter = ','
    )]
    pub primitives: Vec<String>,
    /// Where primitives live: DIR/<name>/policy.json.
    #[arg(long, env = "QMP_PRIMITIVES_DIR", default_value = "primitives")]
    pub primitives_dir: PathBuf,
}

impl TrainArgs {
    /// `qmp train TASK`'s arguments, every option at its default: the
    /// task's shipped configuration and method, 50 cycles, seed 0, the run
    /// in `runs/<task>-<method>-s0`, primitives from `primitives/`. Change
    /// fields with struct update syntax (see [`crate::train`]).
    pub fn new(task: Task) -> TrainArgs {
        TrainArgs {
            task: Some(task),
            method: None,
            config: None,
            set: Vec::new(),
            cycles: None,
            stop_at: None,
            seed: 0,
            out: None,
            resume: None,
            continue_run: false,
            primitives: Vec::new(),
            primitives_dir: PathBuf::from("primitives"),
        }
    }
}

/// Who acts for a run: this process (with this switch kernel), or actors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Acting {
    /// The embedded run.
    Here,
    /// The distributed learner: its actors choose their kernels.
    Actors,
}

/// An opened run, with what acting needs of it.
pub struct Opened {
    /// The learner's side.
    pub run: Run,
    /// The qmp task the run trains, or whose layout and configuration its
    /// Gymnasium env shares; `None` for an env of its own.
    pub task: Option<Task>,
    /// Train until this cycle.
    pub target: u64,
    /// The run's method.
    pub method: Method,
    /// The actor's configuration.
    pub actor: ActorConfig,
    /// The switch over primitives loaded into this process (QMP and
    /// curriculum acting here).
    pub switch: Option<QmpSwitch>,
}

/// Opens the run `args` describe (new or resumed) and records this invocation.
pub fn open(args: &TrainArgs, acting: Acting) -> Result<Opened> {
    let held = args
        .out
        .as_ref()
        .filter(|d| args.continue_run && d.join(qmp_learner::checkpoint::STATE_FILE).exists());
    let resumed = args.resume.as_ref().or(held);
    let mut opened = match resumed {
        Some(dir) if held.is_some() => {
            eprintln!(
                "{} holds a run: continuing it with its own configuration",
                dir.display()
            );
            let continuing = TrainArgs {
                config: None,
                set: Vec::new(),
                primitives: Vec::new(),
                ..args.clone()
            };
            resume(&continuing, dir, acting, false)?
        }
        Some(dir) => resume(args, dir, acting, false)?,
        None => start(args, acting)?,
    };
    invoked(&mut opened, resumed.is_some(), acting)?;
    Ok(opened)
}

/// Selects the switch kernel of a run acting here, and records this
/// invocation (its kernel and commit, and the command line).
fn invoked(opened: &mut Opened, resumed: bool, acting: Acting) -> Result<()> {
    if acting == Acting::Here {
        qmp_nets::amx::select(opened.actor.switch_kernel)?;
    }
    let kernel = match acting {
        _ if !opened.method.uses_primitives() => switch::NONE,
        Acting::Here => qmp_nets::amx::kernel_name(),
        Acting::Actors => switch::ACTORS,
    };
    let run = &mut opened.run;
    if resumed {
        run.state.record.invoked(kernel, &git_commit());
    } else {
        run.state.record.switch = kernel.to_string();
    }
    run.state.save_record(run.dir())?;
    record_command(run.dir())
}

fn resume(args: &TrainArgs, dir: &Path, acting: Acting, gym: bool) -> Result<Opened> {
    if args.config.is_some() || !args.set.is_empty() || !args.primitives.is_empty() {
        bail!("--resume continues with the run's own configuration; --config, --set and --primitive do not apply");
    }
    let run = Run::resume(dir, args.task).with_context(|| format!("cannot resume {}", dir.display()))?;
    if let RunEnv::Gym(g) = &run.state.env
        && !gym
    {
        bail!(
            "{} trained in the Gymnasium env `{}` from Python: continue it with qmp_fetch.train(..., resume=\"{}\")",
            dir.display(),
            g.id,
            dir.display()
        );
    }
    let task = run.state.env.task();
    let record = &run.state.record;
    let method = record.method;
    let actor = ActorConfig::from_saved(&run.state.actor_config)
        .with_context(|| format!("{}: the checkpoint's actor configuration", dir.display()))?;
    let switch = match acting {
        Acting::Here => {
            let prims = Path::new(&record.primitives_dir);
            switch_for(method, &actor, task, prims, &run.state.primitive_choices)?
        }
        Acting::Actors => None,
    };
    let target = args.cycles.unwrap_or(run.state.cycle.max(1));
    Ok(Opened {
        run,
        task,
        target,
        method,
        actor,
        switch,
    })
}

fn start(args: &TrainArgs, acting: Acting) -> Result<Opened> {
    let task = args
        .task
        .context("name a task (e.g. `qmp train push`), or continue a run with --resume DIR")?;
    start_in(RunEnv::Fetch(task), args, acting)
}

/// Starts a run in `env` as `args` describe it (`args.task` is not read):
/// its configuration is the shipped one of the qmp task it is or shares a
/// layout with, or else the defaults, under `--config` and `--set`.
fn start_in(env: RunEnv, args: &TrainArgs, acting: Acting) -> Result<Opened> {
    let task = env.task();
    let load = |method| match task {
        Some(task) => RunConfig::for_task(task, args.config.as_deref(), method, &args.set),
        // Energy prioritisation reads heights off a block's path: an env
        // of its own samples its replay uniformly unless told otherwise.
        None => RunConfig::load_over(
            "prioritization = \"uniform\"\n",
            "the defaults",
            args.config.as_deref(),
            method,
            &args.set,
        ),
    };
    let method = match args.method {
        Some(m) => m,
        None if load(None)?.actor.qmp.primitives.is_empty() => Method::Her,
        None => Method::Qmp,
    };
    let config = load(Some(method))?;
    if let RunEnv::Gym(g) = &env {
        gym_fits(g, method, &config)?;
    }
    // Primitives that cannot be loaded are refused before a run is made of them.
    let switch = match acting {
        Acting::Here => switch_for(method, &config.actor, task, &args.primitives_dir, &args.primitives)?,
        Acting::Actors => None,
    };
    let specs = match task {
        Some(task) => primitive_specs(method, &config.actor, task, &args.primitives)?,
        None => Vec::new(),
    };
    let dir = &args.primitives_dir;
    let record = RunRecord {
        task: env.name(),
        method,
        seed: args.seed,
        switch: switch::NONE.to_string(),
        primitives_dir: dir.display().to_string(),
        primitives: specs
            .iter()
            .map(|s| PrimitiveRecord {
                name: s.name.clone(),
                digest: qmp_report::manifest_digest(&dir.join(&s.name).join("manifest.json")).ok(),
            })
            .collect(),
        commits: vec![git_commit()],
    };
    let out = args.out.clone().unwrap_or_else(|| {
        let name = env.name().replace(['/', ' '], "-");
        PathBuf::from(format!("runs/{name}-{}-s{}", method.name(), args.seed))
    });
    let run = Run::start(&StartOptions {
        env,
        config: config.learner.clone(),
        actor_config: toml::to_string(&config.actor).expect("config serialises"),
        record,
        primitive_choices: args.primitives.clone(),
        out: out.clone(),
    })?;
    let path = out.join("config.toml");
    std::fs::write(&path, config.to_toml()).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(Opened {
        run,
        task,
        target: args.cycles.unwrap_or(50),
        method,
        actor: config.actor,
        switch,
    })
}

/// The switch over primitives for `method` acting here; a run in an env of
/// its own (no qmp task's layout) has no primitives to read it.
fn switch_for(
    method: Method,
    actor: &ActorConfig,
    task: Option<Task>,
    dir: &Path,
    only: &[String],
) -> Result<Option<QmpSwitch>> {
    match task {
        Some(task) => Ok(local_switch(method, actor, task, dir, only)?),
        None if method.uses_primitives() => bail!(
            "--method {} needs primitives, and they read the observation fields of qmp's Fetch tasks (grip_pos, block_pos, ...): an env of its own has none of them; train it with her",
            method.name()
        ),
        None => Ok(None),
    }
}

/// Refuses what a Gymnasium env cannot do: HGG on goals that are not
/// points, G-HGG without the geometry of a qmp task, and settings of qmp's
/// simulator.
fn gym_fits(env: &GymEnv, method: Method, config: &RunConfig) -> Result<()> {
    if matches!(method, Method::Hgg | Method::GHgg) && env.shape.goal_dim != 3 {
        bail!(
            "--method {} plans goals that are points in space; `{}` has goals of {} values: train it with her",
            method.name(),
            env.id,
            env.shape.goal_dim
        );
    }
    if method == Method::GHgg && env.like.is_none() {
        bail!(
            "--method g-hgg measures goal distances around the walls of one of qmp's tasks, and `{}` is none of them: train it with hgg (straight-line distances) or her",
            env.id
        );
    }
    if config.actor.physics != qmp_sim::Physics::default() || config.actor.grasped_starts != 0.0 {
        bail!(
            "`physics` and `grasped_starts` set qmp's simulator; `{}` is stepped from Python: configure it where it is made",
            env.id
        );
    }
    Ok(())
}

/// Opens a run in a Gymnasium env (the Python trainer, `qmp_fetch.train`):
/// a new one in `args.out` when `args.resume` is `None`, else the run in
/// `args.resume`, which must have trained in an env of the same id and shape.
pub fn open_gym(env: GymEnv, args: &TrainArgs) -> Result<Opened> {
    let mut opened = match &args.resume {
        Some(dir) => {
            let opened = resume(args, dir, Acting::Here, true)?;
            match &opened.run.state.env {
                RunEnv::Gym(g) if g.id == env.id && g.shape == env.shape => {}
                other => bail!(
                    "{} trained in `{other}`, not in `{}` of this shape: resume it with the env it trained in",
                    dir.display(),
                    env.id
                ),
            }
            opened
        }
        None => start_in(RunEnv::Gym(env), args, Acting::Here)?,
    };
    invoked(&mut opened, args.resume.is_some(), Acting::Here)?;
    Ok(opened)
}

/// The commit this binary was built from (`+dirty` when it had uncommitted
/// changes; `unknown` when built outside a git checkout), captured at build
/// time by `build.rs`, so it is right wherever the binary runs.
pub fn git_commit() -> String {
    env!("QMP_BUILD_COMMIT").to_string()
}

/// Appends this invocation to DIR/commands.txt (commit and command line),
/// so that a run's provenance travels with it.
fn record_command(dir: &Path) -> Result<()> {
    use std::io::Write;
    let path = dir.join("commands.txt");
    let line = format!("{}\t{}\n", git_commit(), std::env::args().collect::<Vec<_>>().join(" "));
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(line.as_bytes()))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// A success rate in (0, 1].
fn success_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("`{s}` is not a success rate in (0, 1], e.g. 0.9")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `qmp train push` (and `qmp learner push`) resolve the method's table
    /// of the shipped config: the default method (QMP-HER) samples replay
    /// uniformly, HER by energy, and `--set` wins over the table; the run
    /// records what made it.
    #[test]
    fn a_run_takes_its_methods_keys_and_records_them() {
        use qmp_learner::Prioritization;
        let root = std::env::temp_dir().join(format!("qmp-method-keys-{}", std::process::id()));
        let open = |name: &str, method: Option<Method>, set: &[&str]| {
            let args = TrainArgs {
                task: Some(Task::Push),
                method,
                config: None,
                set: set.iter().map(|s| s.to_string()).collect(),
                cycles: Some(0),
                stop_at: None,
                seed: 0,
                out: Some(root.join(name)),
                resume: None,
                continue_run: false,
                primitives: Vec::new(),
                primitives_dir: PathBuf::from("primitives"),
            };
            let o = super::open(&args, Acting::Actors).unwrap();
            let saved = std::fs::read_to_string(root.join(name).join("config.toml")).unwrap();
            assert!(!saved.contains("[method"), "{saved}");
            let record: RunRecord =
                serde_json::from_str(&std::fs::read_to_string(root.join(name).join("run.json")).unwrap()).unwrap();
            assert_eq!(record, o.run.state.record);
            (o.method, o.run.learner.config.prioritization, record)
        };
        let (m, p, r) = open("default", None, &[]);
        assert_eq!((m, p), (Method::Qmp, Prioritization::Uniform));
        assert_eq!((r.method, r.switch.as_str()), (Method::Qmp, switch::ACTORS));
        assert_eq!(r.primitives.len(), 1);
        assert_eq!(r.primitives[0].name, "reach");
        assert!(r.primitives[0].digest.is_some(), "the shipped manifest is digested");
        let (m, p, r) = open("her", Some(Method::Her), &[]);
        assert_eq!(
            (m, p, r.switch.as_str()),
            (Method::Her, Prioritization::Energy, switch::NONE)
        );
        assert!(r.primitives.is_empty());
        let (m, p, _) = open("set", Some(Method::Qmp), &["prioritization=energy"]);
        assert_eq!((m, p), (Method::Qmp, Prioritization::Energy));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
