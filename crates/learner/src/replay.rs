//! Episodic replay with hindsight relabelling at sample time.
//!
//! Episodes are stored whole, in a ring of fixed capacity. [`ReplayBuffer::sample`]
//! draws episodes (uniformly or by trajectory energy), a time step in each,
//! and with probability `relabel_prob` replaces the goal by an achieved goal
//! of a later step of the same episode (HER's "future" strategy); the reward
//! is then recomputed with the task's `compute_reward`.

use qmp_proto::Episode;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::Prioritization;

/// Gravity and step time used by the trajectory energy (Zhao & Tresp's EBP).
const G: f32 = 9.81;
const DT: f32 = 0.04;

/// A batch of transitions, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Observations `o_t`.
    pub obs: Vec<f32>,
    /// Goals (relabelled or not).
    pub goals: Vec<f32>,
    /// Actions `a_t`.
    pub actions: Vec<f32>,
    /// Next observations `o_{t+1}`.
    pub next_obs: Vec<f32>,
    /// Rewards `compute_reward(ag_{t+1}, goal)`.
    pub rewards: Vec<f32>,
}

impl Batch {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// Errors storing an episode.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReplayError {
    /// The episode's shape differs from the buffer's.
    #[error("episode has widths obs {obs}, goal {goal}, action {action} and {len} steps; this buffer holds {expected}")]
    Shape {
        /// Observation width.
        obs: usize,
        /// Goal width.
        goal: usize,
        /// Action width.
        action: usize,
        /// Steps.
        len: usize,
        /// What the buffer expects.
        expected: String,
    },
}

/// The replay buffer.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReplayBuffer {
    obs_dim: usize,
    goal_dim: usize,
    action_dim: usize,
    /// Steps per episode.
    horizon: usize,
    capacity: usize,
    /// Episodes held (≤ capacity).
    stored: usize,
    /// Slot the next episode goes to.
    next: usize,
    /// Episodes ever stored.
    total: u64,
    obs: Vec<f32>,
    achieved: Vec<f32>,
    goals: Vec<f32>,
    actions: Vec<f32>,
    energy: Vec<f32>,
    /// Cumulative energies of slots `0..stored` (energy prioritisation).
    #[serde(skip)]
    cumulative: Vec<f64>,
}

impl ReplayBuffer {
    /// An empty buffer for episodes of `horizon` steps, holding `capacity` of them.
    pub fn new(obs_dim: usize, goal_dim: usize, action_dim: usize, horizon: usize, capacity: usize) -> Self {
        ReplayBuffer {
            obs_dim,
            goal_dim,
            action_dim,
            horizon,
            capacity,
            stored: 0,
            next: 0,
            total: 0,
            obs: vec![0.0; capacity * (horizon + 1) * obs_dim],
            achieved: vec![0.0; capacity * (horizon + 1) * goal_dim],
            goals: vec![0.0; capacity * goal_dim],
            actions: vec![0.0; capacity * horizon * action_dim],
            energy: vec![0.0; capacity],
            cumulative: Vec::new(),
        }
    }

    /// Episodes held.
    pub fn len(&self) -> usize {
        self.stored
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.stored == 0
    }

    /// Episodes ever stored (older ones may have been overwritten).
    pub fn total_stored(&self) -> u64 {
        self.total
    }

    /// Bytes of episode storage.
    pub fn bytes(&self) -> usize {
        4 * (self.obs.len() + self.achieved.len() + self.goals.len() + self.actions.len() + self.energy.len())
    }

    /// Stores an episode, overwriting the oldest when full. Returns its slot.
    pub fn store(&mut self, ep: &Episode, energy_clip: f32) -> Result<usize, ReplayError> {
        if !ep.is_consistent()
            || (ep.obs_dim, ep.goal_dim, ep.action_dim, ep.len)
                != (self.obs_dim, self.goal_dim, self.action_dim, self.horizon)
        {
            return Err(ReplayError::Shape {
                obs: ep.obs_dim,
                goal: ep.goal_dim,
                action: ep.action_dim,
                len: ep.len,
                expected: format!(
                    "obs {}, goal {}, action {} and {} steps",
                    self.obs_dim, self.goal_dim, self.action_dim, self.horizon
                ),
            });
        }
        let i = self.next;
        let (t1, h) = (self.horizon + 1, self.horizon);
        self.obs[i * t1 * self.obs_dim..(i + 1) * t1 * self.obs_dim].copy_from_slice(&ep.obs);
        self.achieved[i * t1 * self.goal_dim..(i + 1) * t1 * self.goal_dim].copy_from_slice(&ep.achieved);
        self.goals[i * self.goal_dim..(i + 1) * self.goal_dim].copy_from_slice(&ep.goal);
        self.actions[i * h * self.action_dim..(i + 1) * h * self.action_dim].copy_from_slice(&ep.actions);
        self.energy[i] = trajectory_energy(&ep.achieved, self.goal_dim, energy_clip);
        self.next = (i + 1) % self.capacity;
        self.stored = (self.stored + 1).min(self.capacity);
        self.total += 1;
        self.cumulative.clear();
        Ok(i)
    }

    /// Slots of the stored episodes, newest first.
    pub fn newest_first(&self) -> impl Iterator<Item = usize> + '_ {
        (1..=self.stored).map(|k| (self.next + self.capacity - k) % self.capacity)
    }

    /// The achieved goals of the episode in `slot`, at reset and after each
    /// step (`(horizon + 1) * goal_dim` numbers).
    pub fn achieved_trajectory(&self, slot: usize) -> &[f32] {
        let n = (self.horizon + 1) * self.goal_dim;
        &self.achieved[slot * n..(slot + 1) * n]
    }

    /// The observation at reset of the episode in `slot`.
    pub fn first_obs(&self, slot: usize) -> &[f32] {
        self.obs_at(slot, 0)
    }

    fn achieved_at(&self, ep: usize, t: usize) -> &[f32] {
        let base = (ep * (self.horizon + 1) + t) * self.goal_dim;
        &self.achieved[base..base + self.goal_dim]
    }

    fn obs_at(&self, ep: usize, t: usize) -> &[f32] {
        let base = (ep * (self.horizon + 1) + t) * self.obs_dim;
        &self.obs[base..base + self.obs_dim]
    }

    fn pick_episode<R: Rng>(&mut self, prio: Prioritization, rng: &mut R) -> usize {
        match prio {
            Prioritization::Uniform => rng.random_range(0..self.stored),
            Prioritization::Energy => {
                if self.cumulative.len() != self.stored {
                    let mut acc = 0.0;
                    // A tiny floor keeps episodes whose block never moved reachable
                    // when nothing else is stored yet.
                    self.cumulative = self.energy[..self.stored]
                        .iter()
                        .map(|&e| {
                            acc += e as f64 + 1e-6;
                            acc
                        })
                        .collect();
                }
                let total = *self.cumulative.last().expect("not empty");
                let u = rng.random_range(0.0..total);
                self.cumulative.partition_point(|&c| c <= u).min(self.stored - 1)
            }
        }
    }

    /// Samples `n` transitions with HER relabelling; `reward(achieved, goal)`
    /// recomputes each reward. Panics if the buffer is empty.
    pub fn sample<R: Rng>(
        &mut self,
        n: usize,
        relabel_prob: f32,
        prio: Prioritization,
        reward: impl Fn(&[f32], &[f32]) -> f32,
        rng: &mut R,
    ) -> Batch {
        assert!(!self.is_empty(), "sample from an empty replay buffer");
        let mut b = Batch::default();
        b.obs.reserve(n * self.obs_dim);
        b.next_obs.reserve(n * self.obs_dim);
        b.goals.reserve(n * self.goal_dim);
        b.actions.reserve(n * self.action_dim);
        b.rewards.reserve(n);
        for _ in 0..n {
            let ep = self.pick_episode(prio, rng);
            self.push_transition(ep, relabel_prob, &reward, rng, &mut b);
        }
        b
    }

    /// Samples `n` relabelled transitions from one stored episode (normaliser updates).
    pub fn sample_episode<R: Rng>(
        &self,
        slot: usize,
        n: usize,
        relabel_prob: f32,
        reward: impl Fn(&[f32], &[f32]) -> f32,
        rng: &mut R,
    ) -> Batch {
        let mut b = Batch::default();
        for _ in 0..n {
            self.push_transition(slot, relabel_prob, &reward, rng, &mut b);
        }
        b
    }

    fn push_transition<R: Rng>(
        &self,
        ep: usize,
        relabel_prob: f32,
        reward: &impl Fn(&[f32], &[f32]) -> f32,
        rng: &mut R,
        b: &mut Batch,
    ) {
        let t = rng.random_range(0..self.horizon);
        let goal = if rng.random::<f32>() < relabel_prob {
            // "future": an achieved goal of a step after t, up to the last.
            let future = rng.random_range(t + 1..=self.horizon);
            self.achieved_at(ep, future)
        } else {
            &self.goals[ep * self.goal_dim..(ep + 1) * self.goal_dim]
        };
        b.obs.extend_from_slice(self.obs_at(ep, t));
        b.next_obs.extend_from_slice(self.obs_at(ep, t + 1));
        b.goals.extend_from_slice(goal);
        let a = (ep * self.horizon + t) * self.action_dim;
        b.actions.extend_from_slice(&self.actions[a..a + self.action_dim]);
        b.rewards.push(reward(self.achieved_at(ep, t + 1), goal));
    }

    /// The stored energy of a slot (tests and diagnostics).
    pub fn energy(&self, slot: usize) -> f32 {
        self.energy[slot]
    }
}

/// Trajectory energy of an achieved-goal path (potential + kinetic, the
/// per-transition increase clipped to `[0, clip]`, summed).
pub fn trajectory_energy(achieved: &[f32], goal_dim: usize, clip: f32) -> f32 {
    let rows: Vec<&[f32]> = achieved.chunks_exact(goal_dim).collect();
    if rows.len() < 2 || goal_dim < 3 {
        return 0.0;
    }
    let z0 = rows[0][2];
    let total = |t: usize| -> f32 {
        let potential = G * (rows[t][2] - z0);
        let kinetic = if t == 0 {
            0.0
        } else {
            0.5 * rows[t]
                .iter()
                .zip(rows[t - 1])
                .map(|(a, b)| ((a - b) / DT).powi(2))
                .sum::<f32>()
        };
        potential + kinetic
    };
    (1..rows.len())
        .map(|t| (total(t) - total(t - 1)).clamp(0.0, clip))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const H: usize = 10;

    /// An episode whose achieved goal at step t is (t, id, 0) and whose
    /// observation row t starts with t.
    fn episode(id: f32) -> Episode {
        let mut e = Episode::with_capacity(2, 3, 1, H);
        for t in 0..=H {
            e.obs.extend([t as f32, id]);
            e.achieved.extend([t as f32, id, 0.0]);
        }
        e.goal.extend([100.0, id, 0.0]);
        e.actions.extend((0..H).map(|t| t as f32 * 0.1));
        e.len = H;
        e
    }

    fn reward(a: &[f32], g: &[f32]) -> f32 {
        qmp_sim::compute_reward(&[a[0], a[1], a[2]], &[g[0], g[1], g[2]], 0.05)
    }

    #[test]
    fn relabelled_goals_are_later_achieved_goals_of_the_same_episode() {
        let mut buf = ReplayBuffer::new(2, 3, 1, H, 8);
        for id in 0..5 {
            buf.store(&episode(id as f32), 0.5).unwrap();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let b = buf.sample(4000, 0.8, Prioritization::Uniform, reward, &mut rng);
        let mut relabelled = 0;
        for i in 0..b.len() {
            let (t, id) = (b.obs[2 * i], b.obs[2 * i + 1]);
            let g = &b.goals[3 * i..3 * i + 3];
            assert_eq!(g[1], id, "goal from the same episode");
            assert_eq!(b.next_obs[2 * i], t + 1.0);
            assert_eq!(b.actions[i], t * 0.1);
            if g[0] != 100.0 {
                relabelled += 1;
                assert!(g[0] > t && g[0] <= H as f32, "future step: t={t}, goal step {}", g[0]);
            }
            let achieved_next = [t + 1.0, id, 0.0];
            assert_eq!(b.rewards[i], reward(&achieved_next, g));
        }
        let share = relabelled as f32 / b.len() as f32;
        assert!((share - 0.8).abs() < 0.03, "relabelled share {share}");
        // Relabelling to the next step's achieved goal gives reward 0.
        assert!(b.rewards.contains(&0.0) && b.rewards.contains(&-1.0));
    }

    #[test]
    fn ring_overwrites_the_oldest_episode() {
        let mut buf = ReplayBuffer::new(2, 3, 1, H, 3);
        for id in 0..5 {
            buf.store(&episode(id as f32), 0.5).unwrap();
        }
        assert_eq!((buf.len(), buf.total_stored()), (3, 5));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let b = buf.sample(300, 0.0, Prioritization::Uniform, reward, &mut rng);
        let ids: std::collections::BTreeSet<u32> = b.obs.chunks(2).map(|r| r[1] as u32).collect();
        assert_eq!(ids.into_iter().collect::<Vec<_>>(), vec![2, 3, 4]);
    }

    #[test]
    fn wrong_shapes_are_refused() {
        let mut buf = ReplayBuffer::new(2, 3, 1, H + 1, 3);
        assert!(matches!(buf.store(&episode(0.0), 0.5), Err(ReplayError::Shape { .. })));
    }

    #[test]
    fn energy_counts_lifting_and_motion_with_clipping() {
        // A block at rest has no energy; one lifted by 1 cm per step gains
        // g * 0.01 of potential and 0.5 * 0.25^2 of kinetic energy at the first step.
        let still: Vec<f32> = (0..5).flat_map(|_| [1.0, 1.0, 0.4]).collect();
        assert_eq!(trajectory_energy(&still, 3, 0.5), 0.0);
        let lift: Vec<f32> = (0..5).flat_map(|t| [1.0, 1.0, 0.4 + 0.01 * t as f32]).collect();
        let e = trajectory_energy(&lift, 3, 0.5);
        let first = G * 0.01 + 0.5 * (0.01f32 / DT).powi(2);
        let expected = first + 3.0 * G * 0.01;
        assert!((e - expected).abs() < 1e-4, "{e} vs {expected}");
        // Each transition's increase is clipped at 0.5.
        let jump: Vec<f32> = [0.4, 1.4].iter().flat_map(|&z| [1.0, 1.0, z]).collect();
        assert_eq!(trajectory_energy(&jump, 3, 0.5), 0.5);
    }

    #[test]
    fn energy_prioritisation_prefers_energetic_episodes() {
        let mut buf = ReplayBuffer::new(3, 3, 1, 4, 4);
        let make = |dz: f32, id: f32| {
            let mut e = Episode::with_capacity(3, 3, 1, 4);
            for t in 0..=4 {
                e.obs.extend([id, 0.0, 0.0]);
                e.achieved.extend([0.0, 0.0, 0.4 + dz * t as f32]);
            }
            e.goal.extend([0.0, 0.0, 0.0]);
            e.actions.extend([0.0; 4]);
            e.len = 4;
            e
        };
        buf.store(&make(0.0, 0.0), 0.5).unwrap();
        buf.store(&make(0.01, 1.0), 0.5).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let b = buf.sample(1000, 0.0, Prioritization::Energy, |_, _| 0.0, &mut rng);
        let energetic = b.obs.chunks(3).filter(|r| r[0] == 1.0).count();
        assert!(energetic > 990, "{energetic}");
    }
}
