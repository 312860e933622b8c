//! Start and goal sampling of each task (SPEC section 2).

use rand::Rng;

use crate::task::*;

fn uniform<R: Rng>(rng: &mut R, half: f32) -> f32 {
    rng.random_range(-half..=half)
}

/// The block's start (tasks with a block) and the goal of the episode
/// seeded `seed`: what [`crate::FetchEnv::reset`] draws, without building
/// the scene (HGG samples many).
pub fn start_and_goal(task: Task, seed: u64) -> (Option<[f32; 3]>, [f32; 3]) {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let block = task.has_block().then(|| block_start(task, &mut rng));
    (block, goal(task, &mut rng))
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
        Task::Reach => [
            g[0] + uniform(rng, 0.15),
            g[1] + uniform(rng, 0.15),
            g[2] + uniform(rng, 0.15),
        ],
        Task::Push => [g[0] + uniform(rng, 0.15), g[1] + uniform(rng, 0.15), BLOCK_REST_Z],
        Task::PickAndPlace => {
            let (x, y) = (g[0] + uniform(rng, 0.15), g[1] + uniform(rng, 0.15));
            let lift = if rng.random_bool(0.5) {
                rng.random_range(0.0..0.45)
            } else {
                0.0
            };
            [x, y, BLOCK_REST_Z + lift]
        }
        Task::PickObstacle => [1.3 + uniform(rng, 0.2), 0.55 + uniform(rng, 0.1), FLOOR_GOAL_Z],
        Task::PickAndThrow => {
            let i = rng.random_range(0..BIN_CENTRES_X.len() * BIN_CENTRES_Y.len());
            [BIN_CENTRES_X[i % 2], BIN_CENTRES_Y[i / 2], FLOOR_GOAL_Z]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn starts_and_goals_lie_in_spec_ranges() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..2000 {
            for task in Task::ALL {
                let g = task.gripper_start();
                let goal = goal(task, &mut rng);
                match task {
                    Task::Reach => (0..3).for_each(|i| assert!((goal[i] - g[i]).abs() <= 0.15)),
                    Task::Push | Task::PickAndPlace => {
                        (0..2).for_each(|i| assert!((goal[i] - g[i]).abs() <= 0.15));
                        assert!(goal[2] >= BLOCK_REST_Z && goal[2] <= BLOCK_REST_Z + 0.45);
                        if task == Task::Push {
                            assert_eq!(goal[2], BLOCK_REST_Z);
                        }
                    }
                    Task::PickObstacle => {
                        assert!((goal[0] - 1.3).abs() <= 0.2 && (goal[1] - 0.55).abs() <= 0.1);
                        assert_eq!(goal[2], FLOOR_GOAL_Z);
                    }
                    Task::PickAndThrow => {
                        assert!(BIN_CENTRES_X.contains(&goal[0]) && BIN_CENTRES_Y.contains(&goal[1]));
                    }
                }
                if task.has_block() {
                    let b = block_start(task, &mut rng);
                    let (dx, dy) = (b[0] - g[0], b[1] - g[1]);
                    assert_eq!(b[2], BLOCK_REST_Z);
                    if matches!(task, Task::Push | Task::PickAndPlace) {
                        assert!((dx * dx + dy * dy).sqrt() >= 0.1 && dx.abs() <= 0.15 && dy.abs() <= 0.15);
                    } else {
                        assert!(dx.abs() <= 0.06 && dy.abs() <= 0.06);
                    }
                }
            }
        }
    }

    #[test]
    fn pick_and_place_lifts_half_its_goals() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let lifted = (0..4000)
            .filter(|_| goal(Task::PickAndPlace, &mut rng)[2] > BLOCK_REST_Z)
            .count();
        assert!((1800..2200).contains(&lifted), "{lifted}");
    }

    #[test]
    fn throw_goals_cover_all_bins() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut seen = std::collections::HashSet::new();
        for _ in 0..400 {
            let g = goal(Task::PickAndThrow, &mut rng);
            seen.insert((g[0].to_bits(), g[1].to_bits()));
        }
        assert_eq!(seen.len(), 8);
    }
}
