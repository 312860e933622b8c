//! The goal-conditioned environment: reset, step, reward, observation.
//!
//! The API follows Gymnasium's goal environments: [`FetchEnv::reset`] returns a
//! [`GoalObs`], [`FetchEnv::step`] the next one with the sparse reward and the
//! success flag, and [`compute_reward`] is a pure function that HER calls on
//! relabelled goals.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use crate::physics::{Physics, PhysicsError};
use crate::sampling;
use crate::scene::{self, Bodies};
use crate::task::*;

/// Steps run with a zero action after reset so that the scene is at rest.
const SETTLE_STEPS: usize = 2;

/// Observation, achieved goal and desired goal, as Gymnasium's goal environments return.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalObs {
    /// The observation vector, in SPEC order.
    pub observation: Vec<f32>,
    /// The achieved goal: block position, or gripper position for Reach.
    pub achieved_goal: [f32; 3],
    /// The episode goal.
    pub desired_goal: [f32; 3],
}

/// Result of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: GoalObs,
    /// Sparse reward: 0 on success, -1 otherwise.
    pub reward: f32,
    /// Whether the achieved goal is within the threshold of the goal.
    pub is_success: bool,
    /// Whether the episode has reached its length.
    pub done: bool,
}

/// Errors a caller can cause.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimError {
    /// The action has NaN or infinite entries.
    #[error("action {0:?} has a non-finite entry; actions must be finite numbers (they are clipped to [-1, 1])")]
    NonFiniteAction(Vec<f32>),
    /// The action does not have 4 entries.
    #[error("action has {0} entries; every task takes 4 (dx, dy, dz, fingers)")]
    WrongActionLength(usize),
    /// `step` before `reset`.
    #[error("step called before reset")]
    NotReset,
}

/// Sparse reward of the paper: `-(distance > threshold)`. Pure, for HER.
pub fn compute_reward(achieved: &[f32; 3], desired: &[f32; 3], threshold: f32) -> f32 {
    -((goal_distance(achieved, desired) > threshold) as u8 as f32)
}

/// Euclidean distance between two goals.
pub fn goal_distance(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

struct Episode {
    world: PhysicsWorld,
    bodies: Bodies,
    target: Vector,
    goal: [f32; 3],
    t: usize,
    /// Grip point and finger joints before the last step: the driven parts'
    /// velocities are finite differences over one step.
    prev_grip: Vector,
    prev_fingers: [f32; 2],
}

impl Episode {
    fn grip(&self) -> Vector {
        self.world.bodies[self.bodies.palm].translation()
    }

    fn fingers(&self) -> [f32; 2] {
        let b = &self.world.bodies;
        let y = |h: RigidBodyHandle| b[h].translation().y;
        let palm = y(self.bodies.palm);
        [y(self.bodies.finger_left) - palm, palm - y(self.bodies.finger_right)]
    }
}

/// One Fetch environment.
pub struct FetchEnv {
    task: Task,
    spec: TaskSpec,
    physics: Physics,
    episode: Option<Episode>,
}

impl FetchEnv {
    /// A new environment with the shipped physics; call [`FetchEnv::reset`] before stepping.
    pub fn new(task: Task) -> Self {
        FetchEnv {
            task,
            spec: task.spec(),
            physics: Physics::default(),
            episode: None,
        }
    }

    /// A new environment with other contact and drive parameters (calibration).
    pub fn with_physics(task: Task, physics: Physics) -> Result<Self, PhysicsError> {
        physics.validate()?;
        Ok(FetchEnv {
            physics,
            ..FetchEnv::new(task)
        })
    }

    /// The contact and drive parameters it runs with.
    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.task
    }

    /// Dimensions, length and threshold.
    pub fn spec(&self) -> TaskSpec {
        self.spec
    }

    /// Starts a new episode; the same seed gives the same episode bit for bit.
    pub fn reset(&mut self, seed: u64) -> GoalObs {
        self.reset_with(seed, 0.0)
    }

    /// [`FetchEnv::reset`], except that with probability `grasped` (decided
    /// by the seed, for tasks with free fingers and a block) the episode
    /// starts with the block held between the fingers, lifted 0-20 cm above
    /// its start: the HER paper's aid for exploring pick-and-place, for
    /// training episodes only. `grasped = 0` is exactly [`FetchEnv::reset`].
    pub fn reset_with(&mut self, seed: u64, grasped: f32) -> GoalObs {
        let mut start = self.task.gripper_start();
        let (mut block, goal) = sampling::start_and_goal(self.task, seed);
        let mut finger_q = if self.task.fingers_locked() { 0.0 } else { FINGER_TRAVEL };
        let mut settle = [0.0; 4];
        if grasped > 0.0
            && !self.task.fingers_locked()
            && let Some(b) = block.as_mut()
        {
            // A stream of its own, so that the seed's block and goal stay what `reset` gives.
            let mut side = ChaCha8Rng::seed_from_u64(seed ^ 0x6772_6173_7065_6421);
            if side.random::<f32>() < grasped {
                b[2] += side.random_range(0.0..0.2);
                start = *b;
                finger_q = BLOCK_HALF_SIZE;
                settle = [0.0, 0.0, 0.0, -1.0];
            }
        }
        let (world, bodies) = scene::build(self.task, &self.physics, start, finger_q, block);
        self.episode = Some(Episode {
            world,
            bodies,
            target: Vector::from(start),
            goal,
            t: 0,
            prev_grip: Vector::from(start),
            prev_fingers: [finger_q; 2],
        });
        for _ in 0..SETTLE_STEPS {
            self.physics_step(&settle);
        }
        let ep = self.episode.as_mut().expect("just set");
        ep.t = 0;
        self.observe()
    }

    /// Replaces the episode's desired goal (HGG's intermediate goals): the
    /// observations, rewards and success from now on are against `goal`.
    /// The next reset draws the task's own goal again.
    pub fn set_goal(&mut self, goal: [f32; 3]) -> Result<GoalObs, SimError> {
        let ep = self.episode.as_mut().ok_or(SimError::NotReset)?;
        ep.goal = goal;
        Ok(self.observe())
    }

    /// Applies one action (clipped to [-1, 1]) for 0.04 s of simulated time.
    pub fn step(&mut self, action: &[f32]) -> Result<Step, SimError> {
        if action.len() != 4 {
            return Err(SimError::WrongActionLength(action.len()));
        }
        if action.iter().any(|a| !a.is_finite()) {
            return Err(SimError::NonFiniteAction(action.to_vec()));
        }
        if self.episode.is_none() {
            return Err(SimError::NotReset);
        }
        let a: [f32; 4] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.physics_step(&a);
        let ep = self.episode.as_mut().expect("checked");
        ep.t += 1;
        let t = ep.t;
        let obs = self.observe();
        let d = goal_distance(&obs.achieved_goal, &obs.desired_goal);
        Ok(Step {
            reward: compute_reward(&obs.achieved_goal, &obs.desired_goal, self.spec.threshold),
            is_success: d < self.spec.threshold,
            done: t >= self.spec.episode_len,
            obs,
        })
    }

    fn physics_step(&mut self, a: &[f32; 4]) {
        let (task, ph) = (self.task, self.physics);
        let ep = self.episode.as_mut().expect("reset first");
        let [lo, hi] = ph.workspace(task);
        let grip = ep.grip();
        ep.prev_grip = grip;
        ep.prev_fingers = ep.fingers();
        let delta = Vector::new(a[0], a[1], a[2]) * (ACTION_SCALE * ph.servo_gain);
        // The target is re-based on the gripper each step: a gripper held up by
        // the table or a wall does not wind the target up behind the obstacle.
        let from = grip;
        ep.target = (grip + delta).clamp(Vector::from(lo), Vector::from(hi));
        let sub_dt = ep.world.integration_parameters.dt;

        // As with the reference's position actuators, `a[3]` moves the
        // fingers' target `a[3]` metres from where they are, so a small action
        // already closes them (the actor's action penalty keeps its actions
        // small); the drive reaches that target at most at its top speed.
        let (finger_vel, finger_force) = if task.fingers_locked() {
            (0.0, ph.finger_close_force)
        } else if a[3] >= 0.0 {
            ((a[3] / STEP_DT).min(ph.finger_open_speed), ph.finger_open_force)
        } else {
            ((a[3] / STEP_DT).max(-ph.finger_close_speed), ph.finger_close_force)
        };
        for &h in &ep.bodies.finger_joints {
            if let Some(j) = ep.world.impulse_joints.get_mut(h, true) {
                j.data.set_motor_velocity(JointAxis::LinX, finger_vel, 1.0e4);
                j.data.set_motor_max_force(JointAxis::LinX, finger_force);
            }
        }

        let substeps = ph.substeps;
        for k in 0..substeps {
            // Deadbeat servo toward a setpoint that slides from the old target
            // to the new one over the step: smooth motion, no jerk per substep.
            let setpoint = from.lerp(ep.target, (k + 1) as f32 / substeps as f32);
            let palm = &ep.world.bodies[ep.bodies.palm];
            let old = palm.linvel();
            let gap = setpoint - palm.translation();
            // Fastest speed from which the palm can still stop at the setpoint.
            let speed = (gap.length() / sub_dt)
                .min((2.0 * ph.servo_max_accel * gap.length()).sqrt())
                .min(ph.servo_max_speed);
            let wanted = gap.normalize_or_zero() * speed;
            let v = old + (wanted - old).clamp_length_max(ph.servo_max_accel * sub_dt);
            ep.world.bodies[ep.bodies.palm].set_linvel(v, true);
            // The fingers ride with the palm; only their sliding along y is
            // theirs, and it is kept symmetric, as in a parallel gripper whose
            // fingers share one drive: the drive force closes the pair, the
            // linkage keeps them centred on the palm.
            let (fl, fr) = (ep.bodies.finger_left, ep.bodies.finger_right);
            let q = ep.fingers();
            let b = &ep.world.bodies;
            let (open_l, open_r) = (b[fl].linvel().y - old.y, old.y - b[fr].linvel().y);
            let mean = 0.5 * (open_l + open_r);
            let skew = 0.5 * (q[0] - q[1]) / sub_dt;
            let b = &mut ep.world.bodies;
            b[fl].set_linvel(Vector::new(v.x, v.y + mean - skew, v.z), true);
            b[fr].set_linvel(Vector::new(v.x, v.y - (mean + skew), v.z), true);
            ep.world.step();
        }
    }

    /// The current observation (valid after reset).
    pub fn observe(&self) -> GoalObs {
        let ep = self.episode.as_ref().expect("reset first");
        let b = &ep.world.bodies;
        let grip = ep.grip();
        let grip_vel = grip - ep.prev_grip;
        let fingers = ep.fingers();
        let finger_vel = [fingers[0] - ep.prev_fingers[0], fingers[1] - ep.prev_fingers[1]];
        let mut o = Vec::with_capacity(self.spec.obs_dim);
        o.extend_from_slice(&grip.to_array());
        let achieved = match ep.bodies.block {
            Some(h) => {
                let blk = &b[h];
                let p = blk.translation();
                let (ex, ey, ez) = blk.rotation().to_euler(rapier3d::glamx::EulerRot::XYZ);
                o.extend_from_slice(&p.to_array());
                o.extend_from_slice(&(p - grip).to_array());
                o.extend_from_slice(&fingers);
                o.extend_from_slice(&[ex, ey, ez]);
                o.extend_from_slice(&(blk.linvel() * STEP_DT - grip_vel).to_array());
                o.extend_from_slice(&(blk.angvel() * STEP_DT).to_array());
                o.extend_from_slice(&grip_vel.to_array());
                o.extend_from_slice(&finger_vel);
                p.to_array()
            }
            None => {
                o.extend_from_slice(&fingers);
                o.extend_from_slice(&grip_vel.to_array());
                o.extend_from_slice(&finger_vel);
                grip.to_array()
            }
        };
        debug_assert_eq!(o.len(), self.spec.obs_dim);
        GoalObs {
            observation: o,
            achieved_goal: achieved,
            desired_goal: ep.goal,
        }
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> usize {
        self.episode.as_ref().map_or(0, |e| e.t)
    }

    /// Positions of the moving parts, for rendering and tests.
    pub fn snapshot(&self) -> Option<Snapshot> {
        let ep = self.episode.as_ref()?;
        let b = &ep.world.bodies;
        let pos = |h: RigidBodyHandle| b[h].translation().to_array();
        Some(Snapshot {
            grip: pos(ep.bodies.palm),
            target: ep.target.to_array(),
            finger_left: pos(ep.bodies.finger_left),
            finger_right: pos(ep.bodies.finger_right),
            block: ep.bodies.block.map(pos),
            goal: ep.goal,
        })
    }
}

/// Where the moving parts are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    /// Grip point (palm body origin).
    pub grip: [f32; 3],
    /// The palm's position target.
    pub target: [f32; 3],
    /// Origin (inner face centre, grip height) of the +y finger.
    pub finger_left: [f32; 3],
    /// Origin of the -y finger.
    pub finger_right: [f32; 3],
    /// Block centre.
    pub block: Option<[f32; 3]>,
    /// The episode goal.
    pub goal: [f32; 3],
}

#[cfg(test)]
mod tests {

    #[test]
    fn grasped_starts_hold_the_block_and_leave_other_resets_alone() {
        let mut env = FetchEnv::new(Task::PickAndPlace);
        let mut plain = FetchEnv::new(Task::PickAndPlace);
        let mut held = 0;
        for seed in 0..40 {
            let o = env.reset_with(seed, 0.5);
            let p = plain.reset(seed);
            assert_eq!(o.desired_goal, p.desired_goal, "the goal does not depend on the start");
            if o.observation == p.observation {
                continue;
            }
            held += 1;
            // Keep the fingers closed: the block stays in the air with the gripper.
            let mut s = None;
            for _ in 0..20 {
                s = Some(env.step(&[0.0, 0.0, 0.5, -1.0]).unwrap());
            }
            let obs = s.unwrap().obs.observation;
            let (grip, block) = (&obs[0..3], &obs[3..6]);
            assert!(block[2] > BLOCK_REST_Z + 0.05, "seed {seed}: block at {block:?}");
            assert!(
                (grip[2] - block[2]).abs() < 0.01,
                "seed {seed}: grip {grip:?} block {block:?}"
            );
        }
        assert!((10..=30).contains(&held), "{held} of 40 starts grasped");
        // Tasks with locked fingers never start grasped.
        let mut push = FetchEnv::new(Task::Push);
        assert_eq!(push.reset_with(3, 1.0), FetchEnv::new(Task::Push).reset(3));
    }

    use super::*;
    use rand::Rng;

    fn random_actions(seed: u64, n: usize) -> Vec<[f32; 4]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..=1.0)))
            .collect()
    }

    fn bits(o: &GoalObs) -> Vec<u32> {
        o.observation
            .iter()
            .chain(&o.achieved_goal)
            .chain(&o.desired_goal)
            .map(|x| x.to_bits())
            .collect()
    }

    #[test]
    fn the_workspace_margin_lets_the_gripper_past_the_table_box_where_the_task_allows() {
        // Driven straight up for 40 steps (1 m at full speed): the table's box
        // stops it at 0.90; a 0.5 m margin lets it rise to 1.40 in the tasks
        // of Gymnasium-Robotics, not in pick-obstacle or pick-and-throw.
        let margin = Physics {
            workspace_margin: [0.0, 0.0, 0.0, 0.0, 0.5],
            ..Physics::default()
        };
        let top = |task: Task, physics: Physics| {
            let mut env = FetchEnv::with_physics(task, physics).unwrap();
            env.reset(3);
            let mut z = 0.0f32;
            for _ in 0..40 {
                z = z.max(env.step(&[0.0, 0.0, 1.0, 0.0]).unwrap().obs.observation[2]);
            }
            z
        };
        for task in [Task::Reach, Task::PickAndPlace] {
            assert!((top(task, Physics::default()) - 0.90).abs() < 0.005, "{task}");
            let z = top(task, margin);
            assert!(z > 1.3 && z < 1.405, "{task}: {z}");
        }
        for task in [Task::PickObstacle, Task::PickAndThrow] {
            assert!(top(task, margin) < 0.905, "{task}");
        }
    }

    #[test]
    fn same_seed_gives_bit_identical_episodes() {
        for task in Task::ALL {
            let actions = random_actions(7, task.spec().episode_len);
            let run = |seed| {
                let mut env = FetchEnv::new(task);
                let mut trace = bits(&env.reset(seed));
                for a in &actions {
                    trace.extend(bits(&env.step(a).unwrap().obs));
                }
                trace
            };
            assert_eq!(run(3), run(3), "{task}");
            assert_ne!(run(3), run(4), "{task}: seeds must matter");
        }
    }

    #[test]
    fn reset_is_independent_of_history() {
        let mut env = FetchEnv::new(Task::PickAndPlace);
        let first = bits(&env.reset(11));
        env.reset(12);
        for a in random_actions(1, 20) {
            env.step(&a).unwrap();
        }
        assert_eq!(bits(&env.reset(11)), first);
    }

    #[test]
    fn non_finite_action_is_rejected_and_state_kept() {
        let mut env = FetchEnv::new(Task::Push);
        env.reset(0);
        env.step(&[0.3, 0.2, 0.0, 0.0]).unwrap();
        let before = (bits(&env.observe()), env.snapshot(), env.elapsed());
        for bad in [[f32::NAN, 0.0, 0.0, 0.0], [0.0, f32::INFINITY, 0.0, 0.0]] {
            assert!(matches!(env.step(&bad), Err(SimError::NonFiniteAction(_))));
        }
        assert_eq!(env.step(&[0.0; 3]), Err(SimError::WrongActionLength(3)));
        assert_eq!((bits(&env.observe()), env.snapshot(), env.elapsed()), before);
        assert_eq!(FetchEnv::new(Task::Push).step(&[0.0; 4]), Err(SimError::NotReset));
    }

    #[test]
    fn out_of_range_actions_are_clipped() {
        let (mut a, mut b) = (FetchEnv::new(Task::PickAndPlace), FetchEnv::new(Task::PickAndPlace));
        a.reset(5);
        b.reset(5);
        let sa = a.step(&[7.0, -3.0, 1.5, -9.0]).unwrap();
        let sb = b.step(&[1.0, -1.0, 1.0, -1.0]).unwrap();
        assert_eq!(bits(&sa.obs), bits(&sb.obs));
    }

    #[test]
    fn observation_layout_follows_spec() {
        let mut env = FetchEnv::new(Task::PickAndPlace);
        env.reset(2);
        let s = env.step(&[0.5, -0.5, 0.2, 1.0]).unwrap();
        let o = &s.obs.observation;
        assert_eq!(o.len(), 25);
        assert_eq!(&o[3..6], &s.obs.achieved_goal);
        for i in 0..3 {
            assert!((o[6 + i] - (o[3 + i] - o[i])).abs() < 1e-6, "block_rel_pos");
        }
        let snap = env.snapshot().unwrap();
        assert_eq!(&o[0..3], &snap.grip);
        // Gripper velocity times dt is the displacement over the step.
        assert!(o[20] > 0.0 && o[21] < 0.0, "moved +x, -y: {:?}", &o[20..23]);

        let mut reach = FetchEnv::new(Task::Reach);
        let r = reach.reset(2);
        assert_eq!(r.observation.len(), 10);
        assert_eq!(&r.observation[0..3], &r.achieved_goal);
    }

    #[test]
    fn reward_is_sparse_and_pure() {
        let g = [1.0, 1.0, 1.0];
        assert_eq!(compute_reward(&[1.0, 1.0, 1.04], &g, 0.05), 0.0);
        assert_eq!(compute_reward(&[1.0, 1.0, 1.06], &g, 0.05), -1.0);
        assert_eq!(compute_reward(&[1.0, 1.06, 1.0], &g, 0.05), -1.0);
        let mut env = FetchEnv::new(Task::Reach);
        env.reset(0);
        let s = env.step(&[0.0; 4]).unwrap();
        let r = compute_reward(&s.obs.achieved_goal, &s.obs.desired_goal, 0.05);
        assert_eq!(s.reward, r);
        assert_eq!(s.is_success, r == 0.0);
    }

    #[test]
    fn episodes_end_at_their_length() {
        for task in Task::ALL {
            let mut env = FetchEnv::new(task);
            env.reset(0);
            let n = task.spec().episode_len;
            for t in 1..=n {
                assert_eq!(env.step(&[0.0; 4]).unwrap().done, t == n, "{task} step {t}");
            }
        }
    }
}
