//! Scripted experts: one hand-written controller per task.
//!
//! Each sees only the observation and the goal (no simulator state) and is
//! stateless: the phase of the manoeuvre is read off the observation. They
//! prove the tasks are solvable with this physics and give renders to look at.

use crate::env::GoalObs;
use crate::task::*;

/// Where the fields the experts read start in the block tasks' observation.
mod idx {
    use crate::task::{BLOCK_OBSERVATION as OBS, field_offset as at};

    pub const GRIP: usize = at(OBS, "grip_pos");
    pub const BLOCK: usize = at(OBS, "block_pos");
    pub const FINGERS: usize = at(OBS, "finger_pos");
    pub const BLOCK_VEL_REL: usize = at(OBS, "block_velp");
    pub const FINGER_VEL: usize = at(OBS, "finger_vel");
    pub const GRIP_VEL: usize = at(OBS, "grip_velp");
}

/// Gravity used for throw predictions, m/s².
const G: f32 = 9.81;
/// Grip height for pushing with closed fingers.
const PUSH_Z: f32 = BLOCK_REST_Z - 0.005;
/// Height that carries a block over the PickObstacle wall.
const OVER_WALL_Z: f32 = WALL_CENTRE[2] + WALL_HALF[2] + BLOCK_HALF_SIZE + 0.06;
/// Largest action component while carrying a block.
const CARRY_SPEED: f32 = 0.8;
/// Swing direction (x, z action components): a lob, so that the block drops
/// into the bin steeply instead of sliding into its far wall.
const SWING_NEAR: Swing = Swing { x: 0.5, z: 0.6 };
/// The same for the far row of bins.
const SWING_FAR: Swing = Swing { x: 1.0, z: 0.6 };
/// How far short of the bin centre the throw aims: the block slides on landing.
const THROW_AIM_SHORT: f32 = 0.035;
/// Where a throw starts (x) and at what height.
const THROW_START: [f32; 2] = [1.2, 0.55];

/// The scripted expert of a task.
#[derive(Clone, Copy, Debug)]
pub struct Expert {
    task: Task,
}

fn v3(o: &[f32], i: usize) -> [f32; 3] {
    [o[i], o[i + 1], o[i + 2]]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm_xy(a: [f32; 3]) -> f32 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

/// Action that moves the gripper from `grip` toward `target`, fingers `f`.
fn move_to(grip: [f32; 3], target: [f32; 3], f: f32) -> [f32; 4] {
    let d = sub(target, grip);
    let c = |x: f32| (x / ACTION_SCALE).clamp(-1.0, 1.0);
    [c(d[0]), c(d[1]), c(d[2]), f]
}

impl Expert {
    /// The expert for `task`.
    pub fn new(task: Task) -> Self {
        Expert { task }
    }

    /// The action for the current observation and goal.
    pub fn act(&self, obs: &GoalObs) -> [f32; 4] {
        let o = &obs.observation;
        let goal = obs.desired_goal;
        match self.task {
            Task::Reach => move_to(v3(o, 0), goal, 0.0),
            Task::Push => push(o, goal),
            Task::PickAndPlace => pick(o).unwrap_or_else(|| carry(v3(o, idx::GRIP), goal)),
            Task::PickObstacle => pick(o).unwrap_or_else(|| over_wall(o, goal)),
            Task::PickAndThrow => pick(o).unwrap_or_else(|| throw(o, goal)),
        }
    }
}

/// Push with closed fingers: get behind the block on the goal line, then push.
fn push(o: &[f32], goal: [f32; 3]) -> [f32; 4] {
    let grip = v3(o, idx::GRIP);
    let block = v3(o, idx::BLOCK);
    let to_goal = sub(goal, block);
    let dist = norm_xy(to_goal).max(1e-6);
    let d = [to_goal[0] / dist, to_goal[1] / dist];
    let rel = sub(grip, block);
    let along = rel[0] * d[0] + rel[1] * d[1];
    let across = -rel[0] * d[1] + rel[1] * d[0];
    let standoff = BLOCK_HALF_SIZE + 0.025;
    let behind = [block[0] - d[0] * standoff, block[1] - d[1] * standoff, PUSH_Z];
    let aligned = across.abs() < 0.012 && along < -0.02 && along > -0.07;
    if aligned && grip[2] < PUSH_Z + 0.01 {
        // Push along the goal line, slowing near the goal so the block does
        // not slide past it, and steer out the lateral error.
        if dist < 0.01 {
            return [0.0; 4];
        }
        let speed = (dist / ACTION_SCALE * 0.6).clamp(0.1, 0.5);
        let steer = (-across / ACTION_SCALE).clamp(-0.3, 0.3);
        let dz = ((PUSH_Z - grip[2]) / ACTION_SCALE).clamp(-1.0, 1.0);
        return [d[0] * speed - d[1] * steer, d[1] * speed + d[0] * steer, dz, 0.0];
    }
    let clear_z = BLOCK_REST_Z + BLOCK_HALF_SIZE + 0.04;
    if norm_xy(sub(grip, behind)) > 0.012 {
        // Travel above the block's height, then come down behind it.
        if grip[2] < clear_z - 0.01 {
            return move_to(grip, [grip[0], grip[1], clear_z], 0.0);
        }
        return move_to(grip, [behind[0], behind[1], clear_z], 0.0);
    }
    move_to(grip, behind, 0.0)
}

/// Whether the fingers are closed on the block.
fn grasped(o: &[f32]) -> bool {
    let rel = sub(v3(o, idx::BLOCK), v3(o, idx::GRIP));
    let width = o[idx::FINGERS] + o[idx::FINGERS + 1];
    let block_w = 2.0 * BLOCK_HALF_SIZE;
    width < block_w + 0.015 && width > block_w - 0.01 && norm_xy(rel) < 0.015 && rel[2].abs() < 0.015
}

/// Whether the fingers are still closing (the squeeze has not built up yet).
fn fingers_closing(o: &[f32]) -> bool {
    (o[idx::FINGER_VEL] + o[idx::FINGER_VEL + 1]) / STEP_DT < -0.04
}

/// Grasp the block and wait for the grip to settle; `None` once it is held.
fn pick(o: &[f32]) -> Option<[f32; 4]> {
    let grip = v3(o, idx::GRIP);
    let block = v3(o, idx::BLOCK);
    if grasped(o) {
        return fingers_closing(o).then_some([0.0, 0.0, 0.0, -1.0]);
    }
    let rel = sub(block, grip);
    if norm_xy(rel) > 0.006 {
        // Approach from above with open fingers.
        let hover = block[2] + 0.05;
        let z = if norm_xy(rel) > 0.02 {
            hover.max(grip[2].min(hover + 0.05))
        } else {
            grip[2]
        };
        return Some(move_to(grip, [block[0], block[1], z], 1.0));
    }
    if rel[2].abs() > 0.005 {
        return Some(move_to(grip, block, 1.0));
    }
    Some(move_to(grip, block, -1.0))
}

/// Moves a held block toward `target` gently enough that it does not slip.
fn carry(grip: [f32; 3], target: [f32; 3]) -> [f32; 4] {
    let mut a = move_to(grip, target, -1.0);
    for x in &mut a[..3] {
        *x = x.clamp(-CARRY_SPEED, CARRY_SPEED);
    }
    a
}

/// Carry a held block over the wall, then lower it onto the goal.
fn over_wall(o: &[f32], goal: [f32; 3]) -> [f32; 4] {
    let grip = v3(o, idx::GRIP);
    let block = v3(o, idx::BLOCK);
    let wall_near = WALL_CENTRE[1] + WALL_HALF[1] + BLOCK_HALF_SIZE + 0.01;
    let wall_far = WALL_CENTRE[1] - WALL_HALF[1] - BLOCK_HALF_SIZE - 0.01;
    let place = [goal[0], goal[1], BLOCK_REST_Z + 0.002];
    if block[1] > wall_far {
        if grip[2] < OVER_WALL_Z - 0.02 && block[1] > wall_near - 0.02 {
            let y = grip[1].max(wall_near + 0.01);
            return carry(grip, [grip[0], y, OVER_WALL_Z]);
        }
        return carry(grip, [goal[0], goal[1], OVER_WALL_Z]);
    }
    let over_goal = norm_xy(sub(block, place)) < 0.015;
    let stalled = o[idx::GRIP_VEL + 2].abs() < 0.0005 && grip[2] > place[2] + 0.01;
    if over_goal && stalled {
        // The palm rests on the wall top (goals close to the wall): let go.
        return [0.0, 0.0, 0.0, 1.0];
    }
    carry(grip, place)
}

struct Swing {
    x: f32,
    z: f32,
}

impl Swing {
    fn with_fingers(&self, dy: f32, f: f32) -> [f32; 4] {
        [self.x, dy, self.z, f]
    }
}

/// Landing x of a block released at `p` with velocity `v`, crossing height `z`.
fn landing_x(p: [f32; 3], v: [f32; 3], z: f32) -> f32 {
    // p.z + v.z t - g t^2 / 2 = z, the later root.
    let (a, b, c) = (0.5 * G, -v[2], z - p[2]);
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return p[0];
    }
    let t = (-b + disc.sqrt()) / (2.0 * a);
    p[0] + v[0] * t
}

/// Swing a held block toward the goal bin and let go at the right moment.
fn throw(o: &[f32], goal: [f32; 3]) -> [f32; 4] {
    let grip = v3(o, idx::GRIP);
    let block = v3(o, idx::BLOCK);
    let gv = v3(o, idx::GRIP_VEL).map(|x| x / STEP_DT);
    let bv_rel = v3(o, idx::BLOCK_VEL_REL).map(|x| x / STEP_DT);
    let bv = [gv[0] + bv_rel[0], gv[1] + bv_rel[1], gv[2] + bv_rel[2]];
    let dy = ((goal[1] - grip[1]) / ACTION_SCALE).clamp(-1.0, 1.0);
    let swing = if goal[0] > BIN_WALLS_X[1] {
        SWING_FAR
    } else {
        SWING_NEAR
    };
    if gv[0] > 0.3 {
        // In the swing: let go once the block would land at the bin centre.
        // Keep swinging while the fingers open so that they do not drag the block back.
        let land = landing_x(block, bv, BLOCK_REST_Z);
        if land >= goal[0] - THROW_AIM_SHORT || grip[0] > 1.47 {
            return swing.with_fingers(dy, 1.0);
        }
        return swing.with_fingers(dy, -1.0);
    }
    let start = [THROW_START[0], goal[1], THROW_START[1]];
    let d = sub(start, grip);
    if d.iter().all(|x| x.abs() < 0.015) {
        return swing.with_fingers(dy, -1.0);
    }
    if grip[2] < THROW_START[1] - 0.05 {
        return move_to(grip, [grip[0], grip[1], THROW_START[1]], -1.0);
    }
    move_to(grip, start, -1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::FetchEnv;
    use crate::rollout::run_episode;

    fn success_rate(task: Task, episodes: u64) -> f32 {
        let mut env = FetchEnv::new(task);
        let expert = Expert::new(task);
        let ok = (0..episodes)
            .filter(|&s| {
                run_episode(&mut env, 1000 + s, |o| expert.act(o), |_| {})
                    .unwrap()
                    .success
            })
            .count();
        ok as f32 / episodes as f32
    }

    /// One test per task (they run in parallel): the expert's success rate
    /// over 100 seeds reaches the task's bar.
    macro_rules! expert_bars {
        ($($name:ident: $task:ident >= $bar:literal;)*) => {$(
            #[test]
            fn $name() {
                assert!(success_rate(Task::$task, 100) >= $bar);
            }
        )*};
    }

    // The bars over 200 episodes; here 100 seeds not used by the CLI default.
    expert_bars! {
        reach_expert: Reach >= 0.99;
        push_expert: Push >= 0.90;
        pick_and_place_expert: PickAndPlace >= 0.95;
        pick_obstacle_expert: PickObstacle >= 0.90;
        pick_and_throw_expert: PickAndThrow >= 0.40;
    }

    /// The offsets, as they were written out before they came from the field table.
    #[test]
    fn fields_are_where_they_were() {
        use idx::*;
        assert_eq!(
            [GRIP, BLOCK, FINGERS, BLOCK_VEL_REL, FINGER_VEL, GRIP_VEL],
            [0, 3, 9, 14, 23, 20]
        );
    }

    #[test]
    fn pick_and_place_expert_solves_goals_in_the_air() {
        let mut env = FetchEnv::new(Task::PickAndPlace);
        let expert = Expert::new(Task::PickAndPlace);
        let (mut air, mut ok) = (0, 0);
        for s in 0..100 {
            if env.reset(s).desired_goal[2] > BLOCK_REST_Z + 0.1 {
                air += 1;
                ok += run_episode(&mut env, s, |o| expert.act(o), |_| {}).unwrap().success as usize;
            }
        }
        assert!(air > 20 && ok as f32 >= 0.95 * air as f32, "{ok}/{air}");
    }

    #[test]
    fn grasped_block_is_carried_by_friction_and_dropped_on_release() {
        let mut env = FetchEnv::new(Task::PickAndPlace);
        let mut obs = env.reset(3);
        // Grasp with the expert's own routine.
        for _ in 0..40 {
            match pick(&obs.observation) {
                Some(a) => obs = env.step(&a).unwrap().obs,
                None => break,
            }
        }
        assert!(grasped(&obs.observation), "expert failed to grasp");
        let start = env.snapshot().unwrap().grip;
        let lift_to = [start[0], start[1], start[2] + 0.2];
        let mut worst: f32 = 0.0;
        for _ in 0..50 {
            let s = env.snapshot().unwrap();
            obs = env.step(&move_to(s.grip, lift_to, -1.0)).unwrap().obs;
            let s = env.snapshot().unwrap();
            let b = s.block.unwrap();
            let gap = ((b[0] - s.grip[0]).powi(2) + (b[1] - s.grip[1]).powi(2) + (b[2] - s.grip[2]).powi(2)).sqrt();
            worst = worst.max(gap);
        }
        let s = env.snapshot().unwrap();
        assert!((s.grip[2] - lift_to[2]).abs() < 0.005, "lifted to {:?}", s.grip);
        eprintln!("held block: at most {worst:.4} m from the grip over 50 steps");
        assert!(worst <= 0.01, "block drifted {worst} m from the grip");
        for _ in 0..15 {
            obs = env.step(&[0.0, 0.0, 0.0, 1.0]).unwrap().obs;
        }
        assert!(
            obs.achieved_goal[2] < BLOCK_REST_Z + 0.005,
            "block did not drop: {:?}",
            obs.achieved_goal
        );
    }
}
