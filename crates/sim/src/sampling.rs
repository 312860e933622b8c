//! Start and goal sampling of each task (SPEC section 2).

use rand::Rng;

use crate::task::*;

fn uniform<R: Rng>(rng: &mut R, half: f32) -> f32 {
    rng.random_range(-half..=half)
}

/// Where the block starts, resting on the table.
pub fn block_start<R: Rng>(task: Task, rng: &mut R) -> [f32; 3] {
    let g = task.gripper_start();
    match task {
        Task::Push | Task::PickAndPlace => loop {
            let (dx, dy) = (uniform(rng, 0.15), uniform(rng, 0.15));
            if (dx * dx + dy * dy).sqrt() >= 0.1 {
                return [g[0] + dx, g[1] + dy, BLOCK_REST_Z];
            }
        },
        _ => [g[0] + uniform(rng, 0.06), g[1] + uniform(rng, 0.06), BLOCK_REST_Z],
    }
}

/// The episode goal.
pub fn goal<R: Rng>(task: Task, rng: &mut R) -> [f32; 3] {
    let g = task.gripper_start();
    match task {
        Task::Reach => [g[0] + uniform(rng, 0.15), g[1] + uniform(rng, 0.15), g[2] + uniform(rng, 0.15)],
        Task::Push => [g[0] + uniform(rng, 0.15), g[1] + uniform(rng, 0.15), BLOCK_REST_Z],
        Task::PickAndPlace => {
            let (x, y) = (g[0] + uniform(rng, 0.15), g[1] + uniform(rng, 0.15));
            let lift = if rng.random_bool(0.5) { rng.random_range(0.0..0.45) } else { 0.0 };
            [x, y, BLOCK_REST_Z + lift]
        }
        Task::PickObstacle => [1.3 + uniform(rng, 0.2), 0.55 + uniform(rng, 0.1), FLOOR_GOAL_Z],
        Task::PickAndThrow => {
            let i = rng.random_range(0..BIN_CENTRES_X.len() * BIN_CENTRES_Y.len());
            [BIN_CENTRES_X[i % 2], BIN_CENTRES_Y[i / 2], FLOOR_GOAL_Z]
        }
    }
}
