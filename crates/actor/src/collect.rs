//! Running episodes in lock-step over a batch of environments, any
//! [`GoalEnvs`]: qmp's simulator or environments stepped from Python.

use qmp_proto::Episode;
use qmp_sim::GoalObs;
use rand::Rng;

use crate::Result;
use crate::behaviour::Behaviour;
use crate::envs::GoalEnvs;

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
pub fn run_episodes<E: GoalEnvs + ?Sized, R: Rng>(
    envs: &mut E,
    seeds: &[u64],
    behaviour: &Behaviour,
    rng: &mut R,
) -> Result<Vec<EpisodeResult>> {
    run_episodes_toward(envs, seeds, &[], behaviour, rng)
}

/// [`run_episodes`], with environment `i`'s desired goal replaced by
/// `goals[i]` after its reset where there is one (HGG's intermediate goals):
/// the episode explores toward it, and it is the goal the episode records.
/// Actions are clipped to [-1, 1] before they are stepped and recorded.
pub fn run_episodes_toward<E: GoalEnvs + ?Sized, R: Rng>(
    envs: &mut E,
    seeds: &[u64],
    goals: &[[f32; 3]],
    behaviour: &Behaviour,
    rng: &mut R,
) -> Result<Vec<EpisodeResult>> {
    let shape = envs.shape();
    let (od, gd, ad, len) = (shape.obs_dim, shape.goal_dim, shape.action_dim, shape.episode_len);
    let n = envs.len();
    let mut frame = envs.reset(seeds)?;
    frame.check(&shape, n, "reset")?;
    for (i, g) in goals.iter().enumerate().take(n) {
        envs.set_goal(i, g)?;
        frame.desired[i * gd..(i + 1) * gd].copy_from_slice(&g[..gd]);
    }
    let mut eps: Vec<Episode> = (0..n)
        .map(|i| {
            let mut e = Episode::with_capacity(od, gd, ad, len);
            e.goal.extend(&frame.desired[i * gd..(i + 1) * gd]);
            e.obs.extend(&frame.obs[i * od..(i + 1) * od]);
            e.achieved.extend(&frame.achieved[i * gd..(i + 1) * gd]);
            e
        })
        .collect();
    // The episode's goal stays what it was after the reset (and HGG's
    // replacement): environments report it again every step.
    let desired = frame.desired.clone();
    let mut success = vec![false; n];
    for t in 0..len {
        let (mut actions, sources) = behaviour.actions(t, &frame.obs, &desired, (gd, ad), rng)?;
        for a in &mut actions {
            *a = a.clamp(-1.0, 1.0);
        }
        frame = envs.step(&actions)?;
        frame.check(&shape, n, "step")?;
        for (i, e) in eps.iter_mut().enumerate() {
            // Record the executed (clipped) action and where it came from.
            e.actions.extend(&actions[i * ad..(i + 1) * ad]);
            e.sources.extend(sources.get(i));
            e.obs.extend(&frame.obs[i * od..(i + 1) * od]);
            e.achieved.extend(&frame.achieved[i * gd..(i + 1) * gd]);
            e.len += 1;
        }
        success.copy_from_slice(&frame.success);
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

/// Success rate of `behaviour` over one episode per seed, run `envs.len()`
/// at a time. A last chunk shorter than the batch runs on the whole batch,
/// its spare environments repeating its last seed, and counts its own.
pub fn evaluate<E: GoalEnvs + ?Sized, R: Rng>(
    envs: &mut E,
    seeds: &[u64],
    behaviour: &Behaviour,
    rng: &mut R,
) -> Result<f64> {
    let n = envs.len();
    let mut ok = 0usize;
    for chunk in seeds.chunks(n.max(1)) {
        let mut padded = chunk.to_vec();
        padded.resize(n, *chunk.last().expect("chunks are not empty"));
        ok += run_episodes(envs, &padded, behaviour, rng)?
            .iter()
            .take(chunk.len())
            .filter(|r| r.success)
            .count();
    }
    Ok(ok as f64 / seeds.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::Frame;
    use qmp_proto::EnvShape;
    use qmp_sim::{Task, VecEnv};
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

    /// An environment of its own shape, not qmp's: a point on a line that
    /// moves by its action, the goal at 1.0; goals and actions of width 1.
    struct Line {
        pos: Vec<f32>,
    }

    impl GoalEnvs for Line {
        fn shape(&self) -> EnvShape {
            EnvShape {
                obs_dim: 2,
                goal_dim: 1,
                action_dim: 1,
                episode_len: 5,
                threshold: 0.1,
            }
        }
        fn len(&self) -> usize {
            self.pos.len()
        }
        fn reset(&mut self, seeds: &[u64]) -> Result<Frame> {
            self.pos = seeds.iter().map(|&s| s as f32 * 0.1).collect();
            Ok(self.frame())
        }
        fn set_goal(&mut self, _: usize, _: &[f32]) -> Result<()> {
            Err(crate::ActError::Env("no goals".into()))
        }
        fn step(&mut self, actions: &[f32]) -> Result<Frame> {
            for (p, a) in self.pos.iter_mut().zip(actions) {
                *p += a * 0.5;
            }
            Ok(self.frame())
        }
    }

    impl Line {
        fn frame(&self) -> Frame {
            Frame {
                obs: self.pos.iter().flat_map(|&p| [p, 1.0 - p]).collect(),
                achieved: self.pos.clone(),
                desired: vec![1.0; self.pos.len()],
                success: self.pos.iter().map(|p| (p - 1.0).abs() <= 0.1).collect(),
            }
        }
    }

    #[test]
    fn episodes_run_against_any_goal_envs_of_any_shape() {
        let mut line = Line { pos: vec![0.0; 3] };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let out = run_episodes(&mut line, &[0, 1, 2], &Behaviour::Random, &mut rng).unwrap();
        for (r, seed) in out.iter().zip([0u64, 1, 2]) {
            let e = &r.episode;
            assert!(e.is_consistent() && e.len == 5);
            assert_eq!((e.obs_dim, e.goal_dim, e.action_dim), (2, 1, 1));
            assert_eq!(e.goal, vec![1.0]);
            // The recorded actions replay the line from its start.
            let mut p = seed as f32 * 0.1;
            for t in 0..5 {
                assert!((-1.0..=1.0).contains(&e.actions[t]));
                p += e.actions[t] * 0.5;
                assert_eq!(e.achieved_at(t + 1), &[p]);
            }
            assert_eq!(r.success, (p - 1.0).abs() <= 0.1);
        }
    }

    /// A frame that does not fit the shape is refused with the field named.
    #[test]
    fn a_frame_of_the_wrong_width_or_with_nan_is_refused() {
        struct Bad(Line, bool);
        impl GoalEnvs for Bad {
            fn shape(&self) -> EnvShape {
                self.0.shape()
            }
            fn len(&self) -> usize {
                self.0.len()
            }
            fn reset(&mut self, seeds: &[u64]) -> Result<Frame> {
                let mut f = self.0.reset(seeds)?;
                if self.1 {
                    f.obs.pop();
                } else {
                    f.achieved[0] = f32::NAN;
                }
                Ok(f)
            }
            fn set_goal(&mut self, i: usize, g: &[f32]) -> Result<()> {
                self.0.set_goal(i, g)
            }
            fn step(&mut self, a: &[f32]) -> Result<Frame> {
                self.0.step(a)
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for (short, want) in [
            (true, "observation holds 3 numbers"),
            (false, "achieved_goal of environment 0 is not finite"),
        ] {
            let mut bad = Bad(Line { pos: vec![0.0; 2] }, short);
            let e = run_episodes(&mut bad, &[0, 1], &Behaviour::Random, &mut rng)
                .err()
                .unwrap()
                .to_string();
            assert!(e.contains(want), "{e}");
        }
    }

    /// A last chunk shorter than the batch counts its own episodes only, as
    /// a batch of its size would.
    #[test]
    fn evaluation_of_a_short_last_chunk_matches_a_batch_of_its_size() {
        let seeds: Vec<u64> = (0..7).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        // The shipped reach primitive: it succeeds on most seeds, not all.
        let saved = qmp_nets::SavedPolicy::load(std::path::Path::new("../../primitives/reach")).unwrap();
        let b = Behaviour::Deterministic(&saved.policy);
        let one_by_one: f64 = seeds
            .iter()
            .map(|&s| evaluate(&mut VecEnv::new(Task::Reach, 1), &[s], &b, &mut rng).unwrap())
            .sum::<f64>()
            / seeds.len() as f64;
        let batched = evaluate(&mut VecEnv::new(Task::Reach, 4), &seeds, &b, &mut rng).unwrap();
        assert_eq!(one_by_one, batched);
    }
}
