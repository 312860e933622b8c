//! Running episodes in lock-step over a batch of environments.

use qmp_proto::Episode;
use qmp_sim::{GoalObs, VecEnv};
use rand::Rng;

use crate::Result;
use crate::behaviour::Behaviour;

/// One finished episode and how it ended.
pub struct EpisodeResult {
    /// The recorded episode.
    pub episode: Episode,
    /// Success at the last step.
    pub success: bool,
}

/// The observations and desired goals of a batch as the two row-major
/// inputs a behaviour takes.
pub fn rows(obs: &[GoalObs]) -> (Vec<f32>, Vec<f32>) {
    let o = obs.iter().flat_map(|g| g.observation.iter().copied()).collect();
    let g = obs.iter().flat_map(|g| g.desired_goal).collect();
    (o, g)
}

/// Runs one episode in every environment of `envs` (environment `i` reset
/// with `seeds[i]`), choosing actions with `behaviour`, and records them.
pub fn run_episodes<R: Rng>(
    envs: &mut VecEnv,
    seeds: &[u64],
    behaviour: &Behaviour,
    rng: &mut R,
) -> Result<Vec<EpisodeResult>> {
    run_episodes_toward(envs, seeds, &[], behaviour, rng)
}

/// [`run_episodes`], with environment `i`'s desired goal replaced by
/// `goals[i]` after its reset where there is one (HGG's intermediate goals):
/// the episode explores toward it, and it is the goal the episode records.
pub fn run_episodes_toward<R: Rng>(
    envs: &mut VecEnv,
    seeds: &[u64],
    goals: &[[f32; 3]],
    behaviour: &Behaviour,
    rng: &mut R,
) -> Result<Vec<EpisodeResult>> {
    let spec = envs.spec().expect("at least one environment");
    let (od, gd, ad, len) = (spec.obs_dim, spec.goal_dim, spec.action_dim, spec.episode_len);
    let mut obs = envs.reset_all(seeds);
    for (i, g) in goals.iter().enumerate().take(obs.len()) {
        obs[i] = envs.set_goal(i, *g)?;
    }
    let mut eps: Vec<Episode> = obs
        .iter()
        .map(|o| {
            let mut e = Episode::with_capacity(od, gd, ad, len);
            e.goal.extend(o.desired_goal);
            e.obs.extend(&o.observation);
            e.achieved.extend(o.achieved_goal);
            e
        })
        .collect();
    let mut success = vec![false; obs.len()];
    for t in 0..len {
        let (o, g) = rows(&obs);
        let (actions, sources) = behaviour.actions(t, &o, &g, ad, rng)?;
        let batch: Vec<[f32; 4]> = actions
            .chunks_exact(ad)
            .map(|a| std::array::from_fn(|i| a[i]))
            .collect();
        let steps = envs.step(&batch)?;
        for (i, ((e, s), a)) in eps.iter_mut().zip(&steps).zip(&batch).enumerate() {
            // Record the executed (clipped) action and where it came from.
            e.actions.extend(a.iter().map(|x| x.clamp(-1.0, 1.0)));
            e.sources.extend(sources.get(i));
            e.obs.extend(&s.obs.observation);
            e.achieved.extend(s.obs.achieved_goal);
            e.len += 1;
        }
        for (ok, s) in success.iter_mut().zip(&steps) {
            *ok = s.is_success;
        }
        obs = steps.into_iter().map(|s| s.obs).collect();
    }
    Ok(eps
        .into_iter()
        .zip(success)
        .map(|(mut episode, success)| {
            episode.success = success;
            EpisodeResult { episode, success }
        })
        .collect())
}

/// Success rate of `behaviour` over one episode per seed, run `envs.len()` at a time.
pub fn evaluate<R: Rng>(envs: &mut VecEnv, seeds: &[u64], behaviour: &Behaviour, rng: &mut R) -> Result<f64> {
    let n = envs.len();
    let mut ok = 0usize;
    for chunk in seeds.chunks(n) {
        let mut sub = if chunk.len() == n {
            None
        } else {
            let task = envs.spec().expect("non-empty").task;
            Some(VecEnv::new(task, chunk.len()).with_physics(envs.physics())?)
        };
        let target = sub.as_mut().unwrap_or(envs);
        ok += run_episodes(target, chunk, behaviour, rng)?
            .iter()
            .filter(|r| r.success)
            .count();
    }
    Ok(ok as f64 / seeds.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use qmp_sim::Task;
    use rand::SeedableRng;

    #[test]
    fn recorded_episodes_replay_the_environment() {
        let mut envs = VecEnv::new(Task::Push, 2);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let out = run_episodes(&mut envs, &[4, 5], &Behaviour::Random, &mut rng).unwrap();
        assert_eq!(out.len(), 2);
        for (r, seed) in out.iter().zip([4, 5]) {
            let e = &r.episode;
            assert!(e.is_consistent() && e.len == 50);
            // Replaying the recorded actions reproduces the recorded observations.
            let mut env = qmp_sim::FetchEnv::new(Task::Push);
            let first = env.reset(seed);
            assert_eq!(e.obs_at(0), &first.observation[..]);
            for t in 0..e.len {
                let s = env.step(&e.actions[t * 4..(t + 1) * 4]).unwrap();
                assert_eq!(e.obs_at(t + 1), &s.obs.observation[..]);
                assert_eq!(e.achieved_at(t + 1), &s.obs.achieved_goal[..]);
            }
            assert_eq!(e.goal, first.desired_goal.to_vec());
        }
    }
}
