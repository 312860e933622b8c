//! `qmp eval` and `qmp export-primitive`: a trained policy, measured or
//! exported for reuse as a primitive.

use std::path::Path;

use anyhow::{Context, Result};
use qmp_actor::{Behaviour, evaluate};
use qmp_learner::checkpoint::{RunEnv, TrainState};
use qmp_nets::{Policy, SavedPolicy};
use qmp_sim::{Physics, Task, VecEnv};
use rand::SeedableRng;

/// A policy from a run directory (its checkpoint) or a policy directory
/// (`policy.json`), with the physics it was trained in (a run's config's
/// `physics`; the default one for a policy directory).
pub fn load_policy(dir: &Path) -> Result<(Task, Policy, String, Physics)> {
    if dir.join(qmp_nets::policy::META_FILE).exists() {
        let saved = SavedPolicy::load(dir)?;
        let task: Task = saved.meta.task.parse()?;
        return Ok((
            task,
            saved.policy,
            format!("policy {}", dir.display()),
            Physics::default(),
        ));
    }
    let state = TrainState::load(dir, None)
        .with_context(|| format!("{} is neither a run nor a policy directory", dir.display()))?;
    let actor: qmp_actor::ActorConfig = toml::from_str(&state.actor_config)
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
    Ok((
        task,
        agent.policy(),
        format!("run {} after cycle {}", dir.display(), state.cycle),
        actor.physics,
    ))
}

/// Runs `qmp eval`: in the physics `preset`, else the run's own.
pub fn eval(dir: &Path, episodes: u64, seed: u64, preset: Option<&str>) -> Result<()> {
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let (task, policy, what, own) = load_policy(dir)?;
    let physics = match preset {
        Some(name) => Physics::preset(name).with_context(|| {
            format!(
                "--physics {name}: no such preset (known: {})",
                Physics::PRESETS.join(", ")
            )
        })?,
        None => own,
    };
    let named = Physics::PRESETS
        .into_iter()
        .find(|n| Physics::preset(n) == Some(physics));
    eprintln!(
        "evaluating {what} on {task}, {episodes} episodes, physics {}",
        named.unwrap_or("custom")
    );
    let seeds: Vec<u64> = (0..episodes).map(|i| seed + i).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    // Split by goal height: a goal more than the success threshold above the
    // resting block cannot be reached by pushing (pick-and-place lifts half
    // its goals), so this tells pushing from lifting.
    let (mut ok, mut raised, mut raised_ok) = (0u64, 0u64, 0u64);
    for chunk in seeds.chunks(100) {
        let mut envs = VecEnv::new(task, chunk.len()).with_physics(physics)?;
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
    let (task, policy, _, physics) = load_policy(dir)?;
    let meta = qmp_learner::run::policy_meta(&RunEnv::Fetch(task), &state.config, true);
    let saved = SavedPolicy { meta, policy };
    saved.save(out)?;
    // Measure what was exported, on the seeds `qmp eval` uses by default.
    let episodes = 100u64;
    let seeds: Vec<u64> = (0..episodes).map(|i| 1_000_000 + i).collect();
    let mut envs = VecEnv::new(task, 100).with_physics(physics)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1_000_000);
    let success = evaluate(&mut envs, &seeds, &Behaviour::Deterministic(&saved.policy), &mut rng)?;
    let commands = std::fs::read_to_string(dir.join("commands.txt")).unwrap_or_default();
    let manifest = serde_json::json!({
        "name": out.file_name().map(|n| n.to_string_lossy().to_string()),
        "task": task.name(),
        "method": state.record.method,
        "seed": state.record.seed,
        "cycles": state.cycle,
        "primitives": state.record.primitives.iter().map(|p| p.name.clone()).collect::<Vec<_>>(),
        "training_commands": commands.lines().collect::<Vec<_>>(),
        "export_commit": crate::run_dir::git_commit(),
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
