//! `qmp eval` and `qmp export-primitive`: a trained policy, measured or
//! exported for reuse as a primitive.

use std::path::Path;

use anyhow::{Context, Result};
use qmp_actor::Behaviour;
use qmp_learner::checkpoint::{RunEnv, TrainState};
use qmp_nets::{Policy, SavedPolicy};
use qmp_sim::{Physics, Task, VecEnv};
use rand::SeedableRng;

/// A trained policy, loaded to act.
pub struct LoadedPolicy {
    /// The task it acts in.
    pub task: Task,
    /// The deterministic actor with its input normaliser.
    pub policy: Policy,
    /// What was loaded, for messages ("run DIR after cycle N", "policy DIR").
    pub what: String,
    /// The physics it was trained in: a run's config's `physics`, the
    /// default one for a policy directory.
    pub physics: Physics,
}

/// A policy from a run directory (its checkpoint) or a policy directory
/// (`policy.json`, as `qmp export-primitive` writes and `primitives/`
/// ships).
///
/// ```
/// let reach = qmp::load_policy("primitives/reach".as_ref())?;
/// assert_eq!(reach.task, qmp::Task::Reach);
/// # Ok::<(), anyhow::Error>(())
/// ```
pub fn load_policy(dir: &Path) -> Result<LoadedPolicy> {
    if dir.join(qmp_nets::policy::META_FILE).exists() {
        let saved = SavedPolicy::load(dir)?;
        return Ok(LoadedPolicy {
            task: saved.meta.task.parse()?,
            policy: saved.policy,
            what: format!("policy {}", dir.display()),
            physics: Physics::default(),
        });
    }
    let state = TrainState::load(dir, None)
        .with_context(|| format!("{} is neither a run nor a policy directory", dir.display()))?;
    let actor = qmp_actor::ActorConfig::from_saved(&state.actor_config)
        .with_context(|| format!("{}: the run's actor configuration", dir.display()))?;
    let task = state.env.task().with_context(|| {
        format!(
            "{} trained in `{}`, which is none of qmp's tasks: qmp's simulator cannot act it",
            dir.display(),
            state.env
        )
    })?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let spec = state.env.shape();
    let mut agent = qmp_learner::agent::build(spec.obs_dim, spec.goal_dim, spec.action_dim, &state.config, &mut rng)?;
    state.agent.restore(agent.as_mut(), dir)?;
    Ok(LoadedPolicy {
        task,
        policy: agent.policy(),
        what: format!("run {} after cycle {}", dir.display(), state.cycle),
        physics: actor.physics,
    })
}

/// What [`evaluate`] measured: the deterministic policy's success, split
/// by goal height (a goal more than the success threshold above the
/// resting block cannot be reached by pushing; pick-and-place lifts half
/// its goals), which tells pushing from lifting.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// The task.
    pub task: String,
    /// Episodes run.
    pub episodes: u64,
    /// Share of them that succeeded.
    pub success_rate: f64,
    /// Episodes whose goal was raised.
    pub raised_goals: u64,
    /// Success on those; `None` without any.
    pub success_raised_goals: Option<f64>,
    /// Success on the others; `None` without any.
    pub success_other_goals: Option<f64>,
}

/// `policy`'s success over `episodes` episodes of its task, episode `i`
/// reset with seed `seed + i`, in `physics` (the policy's own with `None`).
///
/// ```
/// let reach = qmp::load_policy("primitives/reach".as_ref())?;
/// let e = qmp::evaluate(&reach, 20, 0, None)?;
/// assert_eq!(e.episodes, 20);
/// assert!(e.success_rate >= 0.9, "the shipped reach primitive: {e:?}");
/// # Ok::<(), anyhow::Error>(())
/// ```
pub fn evaluate(policy: &LoadedPolicy, episodes: u64, seed: u64, physics: Option<Physics>) -> Result<Evaluation> {
    anyhow::ensure!(episodes > 0, "at least one episode to evaluate");
    let (task, physics) = (policy.task, physics.unwrap_or(policy.physics));
    let seeds: Vec<u64> = (0..episodes).map(|i| seed + i).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut ok, mut raised, mut raised_ok) = (0u64, 0u64, 0u64);
    for chunk in seeds.chunks(100) {
        let mut envs = VecEnv::new(task, chunk.len()).with_physics(physics)?;
        let acting = Behaviour::Deterministic(&policy.policy);
        for r in qmp_actor::run_episodes(&mut envs, chunk, &acting, &mut rng)? {
            let high = r.episode.goal[2] > qmp_sim::task::BLOCK_REST_Z + task.spec().threshold;
            ok += r.success as u64;
            raised += high as u64;
            raised_ok += (high && r.success) as u64;
        }
    }
    let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
    Ok(Evaluation {
        task: task.name().to_string(),
        episodes,
        success_rate: ok as f64 / episodes as f64,
        raised_goals: raised,
        success_raised_goals: ratio(raised_ok, raised),
        success_other_goals: ratio(ok - raised_ok, episodes - raised),
    })
}

/// Runs `qmp eval`: in the physics `preset`, else the run's own; ends with
/// the [`Evaluation`] as one JSON line.
pub fn eval(dir: &Path, episodes: u64, seed: u64, preset: Option<&str>) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let loaded = load_policy(dir)?;
    let physics = match preset {
        Some(name) => Physics::preset(name).with_context(|| {
            format!(
                "--physics {name}: no such preset (known: {})",
                Physics::PRESETS.join(", ")
            )
        })?,
        None => loaded.physics,
    };
    let named = Physics::PRESETS
        .into_iter()
        .find(|n| Physics::preset(n) == Some(physics));
    eprintln!(
        "evaluating {} on {}, {episodes} episodes, physics {}",
        loaded.what,
        loaded.task,
        named.unwrap_or("custom")
    );
    let e = evaluate(&loaded, episodes, seed, Some(physics))?;
    // Through a JSON value: its keys in the order `qmp eval` always printed.
    println!("{}", serde_json::to_value(&e)?);
    Ok(())
}

/// Runs `qmp export-primitive`.
pub fn export_primitive(dir: &Path, out: &Path) -> Result<()> {
    let state = TrainState::load(dir, None).with_context(|| format!("{} is not a run directory", dir.display()))?;
    let loaded = load_policy(dir)?;
    // Measure what is exported, on the seeds `qmp eval` uses by default.
    let (episodes, first_seed) = (100u64, 1_000_000u64);
    let success = evaluate(&loaded, episodes, first_seed, None)?.success_rate;
    let task = loaded.task;
    let meta = qmp_learner::run::policy_meta(&RunEnv::Fetch(task), &state.config, true);
    let saved = SavedPolicy {
        meta,
        policy: loaded.policy,
    };
    saved.save(out)?;
    let commands = std::fs::read_to_string(dir.join("commands.txt")).unwrap_or_default();
    // The physics the success was measured in (the run's): a stable preset
    // name where it is one (not `default`, whose meaning changed on
    // 2026-12-25), else every field. A manifest without it was measured in
    // the original physics.
    let physics = match Physics::PRESETS
        .into_iter()
        .filter(|&name| name != "default")
        .find(|name| Physics::preset(name) == Some(loaded.physics))
    {
        Some(name) => serde_json::json!(name),
        None => serde_json::to_value(loaded.physics)?,
    };
    let manifest = serde_json::json!({
        "name": out.file_name().map(|n| n.to_string_lossy().to_string()),
        "task": task.name(),
        "method": state.record.method,
        "seed": state.record.seed,
        "cycles": state.cycle,
        "primitives": state.record.primitives.iter().map(|p| p.name.clone()).collect::<Vec<_>>(),
        "training_commands": commands.lines().collect::<Vec<_>>(),
        "export_commit": crate::run_dir::git_commit(),
        "eval": {"episodes": episodes, "first_seed": first_seed, "success_rate": success, "physics": physics},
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
