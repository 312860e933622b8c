//! `qmp train`, `qmp eval`, `qmp export-primitive`: CLI glue over `qmp-learner`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;
use qmp_actor::{Behaviour, evaluate};
use qmp_learner::checkpoint::{ProgressRow, TrainState};
use qmp_learner::trainer::{Observer, Phase, Run, TrainOptions};
use qmp_learner::{Config, Ddpg, Prioritization};
use qmp_nets::{Policy, SavedPolicy};
use qmp_sim::{Task, VecEnv};
use rand::SeedableRng;

use crate::plot::{Chart, Series};

/// Training methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// DDPG + HER, the paper's baseline.
    Her,
    /// QMP-HER: the critic picks among primitive candidates and its own actor.
    Qmp,
    /// "PickPlace&HER": a fixed schedule of primitive stages, then HER.
    Curriculum,
}

impl From<Method> for qmp_learner::trainer::Method {
    fn from(m: Method) -> Self {
        match m {
            Method::Her => Self::Her,
            Method::Qmp => Self::Qmp,
            Method::Curriculum => Self::Curriculum,
        }
    }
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

/// A task's configuration for `method`: `file`, or else the task's shipped
/// one, with the method's `[method.<name>]` keys, then `set`.
pub fn load_config(
    task: Task,
    file: Option<&Path>,
    method: Option<qmp_learner::Method>,
    set: &[String],
) -> Result<Config, qmp_learner::ConfigError> {
    let base_name = format!("configs/{task}.toml (built in)");
    Config::load_over(task_config(task), &base_name, file, method, set)
}

/// Progress bar and per-cycle outputs.
pub struct CliObserver {
    bar: ProgressBar,
    dir: PathBuf,
    last_success: Option<f64>,
}

impl Observer for CliObserver {
    fn episode(&mut self, phase: Phase, done: u64, total: u64) {
        if done == 1 {
            self.bar.set_length(total);
            self.bar.set_position(0);
            match phase {
                Phase::Warmup => self.bar.set_prefix("warm-up"),
                Phase::Cycle(n) => self.bar.set_prefix(format!("cycle {n}")),
            }
        }
        self.bar.set_position(done);
        if let Some(s) = self.last_success {
            self.bar.set_message(format!("success {s:.2}"));
        }
    }

    fn cycle(&mut self, row: &ProgressRow, state: &TrainState) {
        self.last_success = Some(row.success_rate);
        self.say(format!(
            "cycle {:>4}  success {:.3}  q_loss {:.4}  mean_q {:>7.3}  env_steps {:>8}  {:.1} s",
            row.cycle, row.success_rate, row.q_loss, row.mean_q, row.env_steps, row.seconds
        ));
        if let Err(e) = success_chart(state).write_png(&self.dir.join("success.png")) {
            self.say(format!("warning: could not draw success.png: {e:#}"));
        }
    }
}

impl CliObserver {
    /// An observer drawing DIR/success.png every cycle.
    pub fn new(dir: &Path) -> CliObserver {
        CliObserver {
            bar: crate::progress(1, "warm-up"),
            dir: dir.to_path_buf(),
            last_success: None,
        }
    }

    /// Removes the progress bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }

    /// A line above the bar on a terminal; a plain line in logs (the bar is hidden there).
    fn say(&self, line: String) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }
}

fn success_chart(state: &TrainState) -> Chart {
    Chart {
        title: format!("{} ({}): test success", state.task, state.method),
        x_label: "cycle".into(),
        y_label: "success rate".into(),
        series: vec![Series {
            label: format!("{} seed {}", state.method, state.seed),
            points: state
                .progress
                .iter()
                .map(|r| (r.cycle as f64, r.success_rate))
                .collect(),
            band: Vec::new(),
        }],
        y_range: Some((0.0, 1.0)),
    }
}

/// Arguments of `qmp train` (and of `qmp learner`).
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// reach, push, pick-and-place, pick-obstacle or pick-and-throw.
    pub task: Option<Task>,
    /// Training method [default: qmp when the task's config lists primitives, else her].
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// TOML file of hyperparameters and QMP set-up, replacing the task's
    /// shipped configs/<task>.toml (keys: crates/learner/src/config.rs).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one hyperparameter, e.g. --set batch_size=64 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Train until this many cycles are complete (default 50; on resume, the run's last cycle).
    #[arg(long)]
    pub cycles: Option<u64>,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run directory (default runs/<task>-<method>-s<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "seed"])]
    pub resume: Option<PathBuf>,
    /// QMP / curriculum: use this primitive (repeatable; default: the task config's list).
    #[arg(long = "primitive", value_name = "NAME")]
    pub primitives: Vec<String>,
    /// Where primitives live: DIR/<name>/policy.json.
    #[arg(long, default_value = "primitives")]
    pub primitives_dir: PathBuf,
}

/// Opens the run `args` describe (new or resumed) and the cycle to train
/// to; without `acting`, no primitives are loaded (the distributed learner).
pub fn open_run(args: &TrainArgs, acting: bool) -> Result<(Run, u64)> {
    let run = match &args.resume {
        Some(dir) => {
            if args.config.is_some() || !args.set.is_empty() || !args.primitives.is_empty() {
                bail!(
                    "--resume continues with the run's own configuration; --config, --set and --primitive do not apply"
                );
            }
            Run::resume_with(dir, args.task, acting).with_context(|| format!("cannot resume {}", dir.display()))?
        }
        None => {
            let task = args
                .task
                .context("name a task (e.g. `qmp train push`), or continue a run with --resume DIR")?;
            let load = |method| load_config(task, args.config.as_deref(), method, &args.set);
            let method: qmp_learner::trainer::Method = match args.method {
                Some(m) => m.into(),
                None if load(None)?.qmp.primitives.is_empty() => qmp_learner::trainer::Method::Her,
                None => qmp_learner::trainer::Method::Qmp,
            };
            let config = load(Some(method))?;
            let out = args
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("runs/{task}-{}-s{}", method.name(), args.seed)));
            let opts = TrainOptions {
                task,
                config,
                cycles: 0,
                seed: args.seed,
                out,
                method,
                primitives_dir: args.primitives_dir.clone(),
                primitives: args.primitives.clone(),
            };
            Run::start_with(&opts, acting)?
        }
    };
    let target = args.cycles.unwrap_or(if args.resume.is_some() {
        run.state.cycle.max(1)
    } else {
        50
    });
    Ok((run, target))
}

/// Runs `qmp train`.
pub fn train(args: TrainArgs) -> Result<()> {
    let (mut run, target) = open_run(&args, true)?;
    let dir = run.dir().to_path_buf();
    // The switch's kernel changes a run's numbers (docs/qmp.md): say which.
    let kernel = (run.method != qmp_learner::Method::Her).then(qmp_nets::amx::kernel_name);
    record_command(&dir, kernel)?;
    let switch = kernel.map_or(String::new(), |k| format!(", switch {k}"));
    eprintln!(
        "training {} with {} into {} (cycles {}..={target}{switch})",
        run.state.task,
        run.state.method,
        dir.display(),
        run.state.cycle + 1
    );
    let mut obs = CliObserver::new(&dir);
    run.warmup(&mut obs)?;
    while run.state.cycle < target {
        run.cycle(&mut obs)?;
    }
    obs.finish();
    let last = run.state.progress.last().map_or(0.0, |r| r.success_rate);
    println!(
        "{}",
        serde_json::json!({
            "task": run.state.task.name(), "method": run.state.method, "cycles": run.state.cycle,
            "success_rate": last, "run": dir.display().to_string(),
        })
    );
    Ok(())
}

/// The current commit of the source tree, if it is a git checkout (`+dirty` with uncommitted changes).
pub fn git_commit() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let mut commit = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let dirty = std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .is_ok_and(|o| !o.stdout.is_empty());
    if dirty {
        commit.push_str("+dirty");
    }
    Some(commit)
}

/// The switch kernel a run was made with, from the `switch=` field of each
/// invocation in its commands.txt; an invocation from before that field was
/// recorded (2026-12-15) counts as `amx-bf16` where the run's name says it
/// ran after the bf16 switch became the default on AMX (`amx`, `pp150`,
/// `chain2`; experiments/plan.txt), else `f32`. `mixed` where its
/// invocations (a run resumed on another kernel) differ, `actors` for a
/// distributed run.
fn switch_kernel(dir: &Path, name: &str) -> &'static str {
    let commands = std::fs::read_to_string(dir.join("commands.txt")).unwrap_or_default();
    let before = if name.split('-').any(|p| ["amx", "pp150", "chain2"].contains(&p)) {
        "amx-bf16"
    } else {
        "f32"
    };
    let mut kernels = commands.lines().filter(|l| !l.trim().is_empty()).map(|l| {
        let recorded = l.split('\t').find_map(|f| f.strip_prefix("switch="));
        recorded.map_or(before, |k| {
            ["amx-int8", "amx-bf16", "actors"]
                .into_iter()
                .find(|&known| known == k)
                .unwrap_or("f32")
        })
    });
    let first = kernels.next().unwrap_or(before);
    if kernels.all(|k| k == first) { first } else { "mixed" }
}

/// Appends this invocation to DIR/commands.txt (commit, command line, and
/// where `switch` is given, the kernel the behaviour policy's switch runs
/// on: `switch=f32`, `amx-bf16`, `amx-int8`, or `actors` for a distributed
/// learner, whose actors choose), so that a run's provenance travels with it.
pub fn record_command(dir: &Path, switch: Option<&str>) -> Result<()> {
    use std::io::Write;
    let path = dir.join("commands.txt");
    let line = format!(
        "{}\t{}{}\n",
        git_commit().unwrap_or_else(|| "unknown-commit".into()),
        std::env::args().collect::<Vec<_>>().join(" "),
        switch.map_or(String::new(), |k| format!("\tswitch={k}"))
    );
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(line.as_bytes()))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// A policy from a run directory (its checkpoint) or a policy directory (`policy.json`).
pub fn load_policy(dir: &Path) -> Result<(Task, Policy, String)> {
    if dir.join(qmp_nets::policy::META_FILE).exists() {
        let saved = SavedPolicy::load(dir)?;
        let task: Task = saved.meta.task.parse()?;
        return Ok((task, saved.policy, format!("policy {}", dir.display())));
    }
    let state = TrainState::load(dir, None)
        .with_context(|| format!("{} is neither a run nor a policy directory", dir.display()))?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let spec = state.task.spec();
    let mut agent = Ddpg::new(spec.obs_dim, spec.goal_dim, spec.action_dim, &state.config, &mut rng)?;
    state.agent.restore(&mut agent, dir)?;
    Ok((
        state.task,
        agent.policy(),
        format!("run {} after cycle {}", dir.display(), state.cycle),
    ))
}

/// Runs `qmp eval`.
pub fn eval(dir: &Path, episodes: u64, seed: u64) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let (task, policy, what) = load_policy(dir)?;
    eprintln!("evaluating {what} on {task}, {episodes} episodes");
    let seeds: Vec<u64> = (0..episodes).map(|i| seed + i).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    // Split by goal height: a goal more than the success threshold above the
    // resting block cannot be reached by pushing (pick-and-place lifts half
    // its goals), so this tells pushing from lifting.
    let (mut ok, mut raised, mut raised_ok) = (0u64, 0u64, 0u64);
    for chunk in seeds.chunks(100) {
        let mut envs = VecEnv::new(task, chunk.len());
        for r in qmp_actor::run_episodes(&mut envs, chunk, &Behaviour::Deterministic(&policy), &mut rng)? {
            let high = r.episode.goal[2] > qmp_sim::task::BLOCK_REST_Z + task.spec().threshold;
            ok += r.success as u64;
            raised += high as u64;
            raised_ok += (high && r.success) as u64;
        }
    }
    let rate = ok as f64 / episodes as f64;
    let ratio = |a: u64, b: u64| {
        if b == 0 {
            serde_json::Value::Null
        } else {
            (a as f64 / b as f64).into()
        }
    };
    println!(
        "{}",
        serde_json::json!({
            "task": task.name(), "episodes": episodes, "success_rate": rate,
            "raised_goals": raised, "success_raised_goals": ratio(raised_ok, raised),
            "success_other_goals": ratio(ok - raised_ok, episodes - raised),
        })
    );
    Ok(())
}

/// Runs `qmp export-primitive`.
pub fn export_primitive(dir: &Path, out: &Path) -> Result<()> {
    let state = TrainState::load(dir, None).with_context(|| format!("{} is not a run directory", dir.display()))?;
    let (task, policy, _) = load_policy(dir)?;
    let meta = qmp_learner::trainer::policy_meta(task, &state.config, true);
    let saved = SavedPolicy { meta, policy };
    saved.save(out)?;
    // Measure what was exported, on the seeds `qmp eval` uses by default.
    let episodes = 100u64;
    let seeds: Vec<u64> = (0..episodes).map(|i| 1_000_000 + i).collect();
    let mut envs = VecEnv::new(task, 100);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1_000_000);
    let success = evaluate(&mut envs, &seeds, &Behaviour::Deterministic(&saved.policy), &mut rng)?;
    let commands = std::fs::read_to_string(dir.join("commands.txt")).unwrap_or_default();
    let manifest = serde_json::json!({
        "name": out.file_name().map(|n| n.to_string_lossy().to_string()),
        "task": task.name(),
        "method": state.method,
        "seed": state.seed,
        "cycles": state.cycle,
        "primitives": if state.method == "her" {
            Vec::new()
        } else if state.primitive_names.is_empty() {
            state.config.qmp.primitives.iter().map(|p| p.name.clone()).collect()
        } else {
            state.primitive_names.clone()
        },
        "training_commands": commands.lines().collect::<Vec<_>>(),
        "export_commit": git_commit(),
        "eval": {"episodes": episodes, "first_seed": 1_000_000, "success_rate": success},
        "check": format!("qmp eval {} --episodes 100", out.display()),
    });
    let path = out.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&manifest)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!(
        "exported {} (cycle {}) to {}: success {success:.2} over {episodes} episodes",
        dir.display(),
        state.cycle,
        out.display()
    );
    Ok(())
}

/// (cycle, success rate) points of one run.
type Curve = Vec<(u64, f64)>;

/// Success per cycle from a run's progress.csv.
fn read_success(dir: &Path) -> Result<Curve> {
    let path = dir.join("progress.csv");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "success_rate")
        .with_context(|| format!("{}: no success_rate column", path.display()))?;
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Ok((f[0].parse()?, f[col].parse()?))
        })
        .collect()
}

/// Runs `qmp plot`: groups runs by method (from their checkpoints), draws mean and min-max band,
/// and prints a markdown table of cycles to 80/90/95% success per run.
pub fn plot_runs(runs: &[PathBuf], out: &Path, title: &str) -> Result<()> {
    println!("| run | method | cycles | first cycle >= 0.80 | >= 0.90 | >= 0.95 | final success |");
    println!("|---|---|---|---|---|---|---|");
    let mut groups: Vec<(String, Vec<Curve>)> = Vec::new();
    for dir in runs {
        // The method and configuration from the checkpoint; a committed
        // table has no checkpoint, so then the method comes from a default
        // run name `<task>-<method>-s<seed>` and the configuration from its
        // config.toml.
        let name = dir
            .file_name()
            .map_or("run".into(), |n| n.to_string_lossy().to_string());
        let (method, config) = match TrainState::load(dir, None) {
            Ok(s) => (s.method, Some(s.config)),
            Err(_) => (
                name.split('-')
                    .find(|p| ["her", "qmp", "curriculum"].contains(p))
                    .unwrap_or(&name)
                    .to_string(),
                Config::load(Some(&dir.join("config.toml")), &[]).ok(),
            ),
        };
        let mut label = match method.as_str() {
            "qmp" => "QMP-HER".to_string(),
            "her" => "HER".to_string(),
            "curriculum" => "PickPlace&HER".to_string(),
            _ => name.clone(),
        };
        // Runs with the HER paper's exploration aid, runs with an AMX
        // switch (docs/qmp.md) and runs with the current primitive chain are
        // their own series.
        if config.as_ref().is_some_and(|c| c.grasped_starts > 0.0) {
            label += ", grasped starts";
        }
        // QMP-HER on push samples replay uniformly since 2026-12-15
        // (configs/push.toml); a run's sampling is its own series.
        if config
            .as_ref()
            .is_some_and(|c| c.prioritization == Prioritization::Uniform)
        {
            label += ", uniform replay";
        }
        if ["qmp", "curriculum"].contains(&method.as_str()) {
            match switch_kernel(dir, &name) {
                "amx-int8" => label += ", AMX int8 switch",
                "amx-bf16" => label += ", AMX bf16 switch",
                "mixed" => label += ", mixed switch kernels",
                _ => {}
            }
        }
        // Pick-obstacle and pick-and-throw take the pick-and-place primitive,
        // which the shipped chain replaced on 2026-12-14 (docs/qmp.md): runs
        // named `pp150` or `chain2` have the current one.
        let reuses_pick_and_place = ["pick-obstacle-", "pick-and-throw-"]
            .iter()
            .any(|t| name.starts_with(t))
            && ["qmp", "curriculum"].contains(&method.as_str());
        if name.split('-').any(|p| p == "pp150" || p == "chain2") {
            label += ", current primitives";
        } else if reuses_pick_and_place {
            label += ", earlier primitives";
        }
        // The push trial with a Reach primitive trained for 20 cycles
        // (docs/results.md, "Push") is not the shipped primitive's series.
        if name.split('-').any(|p| p == "reachc20") {
            label += ", 20-cycle Reach";
        }
        let curve = read_success(dir)?;
        let first = |t: f64| {
            curve
                .iter()
                .find(|p| p.1 >= t)
                .map_or("-".to_string(), |p| p.0.to_string())
        };
        println!(
            "| {} | {label} | {} | {} | {} | {} | {:.2} |",
            dir.display(),
            curve.len(),
            first(0.8),
            first(0.9),
            first(0.95),
            curve.last().map_or(0.0, |p| p.1)
        );
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, c)) => c.push(curve),
            None => groups.push((label, vec![curve])),
        }
    }
    let series = groups
        .into_iter()
        .map(|(label, curves)| {
            // Past the shortest run the curve goes on over the runs that are
            // longer, and the label says where the seed count drops.
            let ends: Vec<u64> = curves.iter().filter_map(|c| c.last().map(|p| p.0)).collect();
            let (all_to, max_cycle) = (
                ends.iter().copied().min().unwrap_or(0),
                ends.iter().copied().max().unwrap_or(0),
            );
            let (mut points, mut band) = (Vec::new(), Vec::new());
            for cycle in 1..=max_cycle {
                let vals: Vec<f64> = curves
                    .iter()
                    .filter_map(|c| c.iter().find(|p| p.0 == cycle).map(|p| p.1))
                    .collect();
                if !vals.is_empty() && (vals.len() == curves.len() || cycle > all_to) {
                    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
                    let (lo, hi) = vals
                        .iter()
                        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
                    points.push((cycle as f64, mean));
                    if vals.len() > 1 {
                        band.push((cycle as f64, lo, hi));
                    }
                }
            }
            Series {
                label: match curves.len() {
                    1 => format!("{label} (1 seed)"),
                    n if all_to < max_cycle => format!("{label} ({n} seeds to cycle {all_to}, fewer after)"),
                    n => format!("{label} ({n} seeds)"),
                },
                points,
                band,
            }
        })
        .collect();
    Chart {
        title: title.to_string(),
        x_label: "cycle".into(),
        y_label: "success rate".into(),
        series,
        y_range: Some((0.0, 1.0)),
    }
    .write_png(out)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `qmp train push` (and `qmp learner push`) resolve the method's table
    /// of the shipped config: the default method (QMP-HER) samples replay
    /// uniformly, HER by energy, and `--set` wins over the table.
    #[test]
    fn a_run_takes_its_methods_keys() {
        use qmp_learner::Prioritization;
        let root = std::env::temp_dir().join(format!("qmp-method-keys-{}", std::process::id()));
        let open = |name: &str, method: Option<Method>, set: &[&str]| {
            let args = TrainArgs {
                task: Some(Task::Push),
                method,
                config: None,
                set: set.iter().map(|s| s.to_string()).collect(),
                cycles: Some(0),
                seed: 0,
                out: Some(root.join(name)),
                resume: None,
                primitives: Vec::new(),
                primitives_dir: PathBuf::from("primitives"),
            };
            let (run, _) = open_run(&args, false).unwrap();
            let saved = std::fs::read_to_string(root.join(name).join("config.toml")).unwrap();
            assert!(!saved.contains("[method"), "{saved}");
            (run.method, run.learner.config.prioritization)
        };
        use qmp_learner::Method as M;
        assert_eq!(open("default", None, &[]), (M::Qmp, Prioritization::Uniform));
        assert_eq!(open("her", Some(Method::Her), &[]), (M::Her, Prioritization::Energy));
        let set = ["prioritization=energy"];
        assert_eq!(open("set", Some(Method::Qmp), &set), (M::Qmp, Prioritization::Energy));
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// Every shipped configuration loads for every method; on push QMP-HER
    /// samples replay uniformly and HER by energy (configs/push.toml).
    #[test]
    fn shipped_configs_load_per_method() {
        use qmp_learner::{Method, Prioritization};
        for task in Task::ALL {
            for m in Method::ALL {
                let c = load_config(task, None, Some(m), &[]);
                let c = c.unwrap_or_else(|e| panic!("{task} {}: {e}", m.name()));
                let want = if task == Task::Push && m == Method::Qmp {
                    Prioritization::Uniform
                } else {
                    Prioritization::Energy
                };
                assert_eq!(c.prioritization, want, "{task} {}", m.name());
            }
        }
    }

    /// The kernel a plot names comes from each invocation's `switch=` field,
    /// from the run's name where it predates the field, and says so where a
    /// run was resumed on another kernel.
    #[test]
    fn switch_kernel_reads_commands_and_names() {
        let root = std::env::temp_dir().join(format!("qmp-switch-kernel-{}", std::process::id()));
        let case = |name: &str, commands: &str| {
            let dir = root.join(name);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("commands.txt"), commands).unwrap();
            switch_kernel(&dir, name)
        };
        assert_eq!(case("push-qmp-s0", "abc\tqmp train push\n"), "f32");
        assert_eq!(case("push-qmp-amx-s0", "abc\tqmp train push\n"), "amx-bf16");
        assert_eq!(case("pick-obstacle-qmp-pp150-s0", "abc\tqmp train\n"), "amx-bf16");
        assert_eq!(
            case("push-qmp-int8-s0", "abc\tqmp train\tswitch=amx-int8\n"),
            "amx-int8"
        );
        let resumed = "abc\tqmp train push\ndef\tqmp train --resume\tswitch=amx-int8\n";
        assert_eq!(case("push-qmp-s1", resumed), "mixed");
        let same = "abc\tqmp train\tswitch=amx-bf16\ndef\tqmp train --resume\tswitch=amx-bf16\n";
        assert_eq!(case("push-qmp-s2", same), "amx-bf16");
        assert_eq!(case("push-qmp-s3", "abc\tqmp learner\tswitch=actors\n"), "actors");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
