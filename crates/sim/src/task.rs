//! The five tasks: their names, dimensions, thresholds and geometry constants.
//!
//! Every number of SPEC section 2 lives here, named, so that scene building,
//! sampling, rewards and rendering read one source.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Simulated time of one environment step, seconds (SPEC: 0.04 s).
pub const STEP_DT: f32 = 0.04;
/// Metres the gripper target moves per unit of action and step.
pub const ACTION_SCALE: f32 = 0.05;
/// Height of the table top, metres.
pub const TABLE_TOP_Z: f32 = 0.4;
/// Centre of the main table in the horizontal plane.
pub const TABLE_CENTRE: [f32; 2] = [1.3, 0.75];
/// Half extents of the main table top in x and y.
pub const TABLE_HALF: [f32; 2] = [0.25, 0.35];
/// Centre x and half-x of the PickAndThrow table extension.
pub const THROW_TABLE_EXT: [f32; 2] = [1.725, 0.175];
/// Half size of the cubic block, metres.
pub const BLOCK_HALF_SIZE: f32 = 0.025;
/// Block mass, kg.
pub const BLOCK_MASS: f32 = 2.0;
/// Block centre height when it rests on the table.
pub const BLOCK_REST_Z: f32 = TABLE_TOP_Z + BLOCK_HALF_SIZE;
/// Finger joint travel: 0 (closed) to this many metres (open), per finger.
pub const FINGER_TRAVEL: f32 = 0.05;
/// PickObstacle wall: centre and half size.
pub const WALL_CENTRE: [f32; 3] = [1.3, 0.75, 0.475];
/// PickObstacle wall half size.
pub const WALL_HALF: [f32; 3] = [0.25, 0.04, 0.075];
/// PickAndThrow bin wall planes along x.
pub const BIN_WALLS_X: [f32; 3] = [1.56, 1.725, 1.89];
/// PickAndThrow bin wall planes along y.
pub const BIN_WALLS_Y: [f32; 5] = [0.41, 0.58, 0.75, 0.92, 1.09];
/// Height of the bin walls above the table.
pub const BIN_WALL_HEIGHT: f32 = 0.1;
/// PickAndThrow goal x coordinates (bin centres).
pub const BIN_CENTRES_X: [f32; 2] = [1.6375, 1.8125];
/// PickAndThrow goal y coordinates (bin centres).
pub const BIN_CENTRES_Y: [f32; 4] = [0.4875, 0.6625, 0.8375, 1.0125];
/// Goal height of PickObstacle and PickAndThrow (table top level).
pub const FLOOR_GOAL_Z: f32 = 0.40;

/// The observation of the tasks with a block, field by field: names and
/// widths, in order (SPEC section 2).
pub const BLOCK_OBSERVATION: &[(&str, usize)] = &[
    ("grip_pos", 3),
    ("block_pos", 3),
    ("block_rel_pos", 3),
    ("finger_pos", 2),
    ("block_rot", 3),
    ("block_velp", 3),
    ("block_velr", 3),
    ("grip_velp", 3),
    ("finger_vel", 2),
];
/// The observation of Reach, as [`BLOCK_OBSERVATION`].
pub const REACH_OBSERVATION: &[(&str, usize)] =
    &[("grip_pos", 3), ("finger_pos", 2), ("grip_velp", 3), ("finger_vel", 2)];

/// Where field `name` starts in an observation of `fields`. A name not
/// among them is a compile error where a constant asks (a panic elsewhere).
pub const fn field_offset(fields: &[(&str, usize)], name: &str) -> usize {
    let mut i = 0;
    let mut start = 0;
    while i < fields.len() {
        if same_bytes(fields[i].0.as_bytes(), name.as_bytes()) {
            return start;
        }
        start += fields[i].1;
        i += 1;
    }
    panic!("no such observation field");
}

/// `a == b`, in a constant.
const fn same_bytes(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// One of the five Fetch tasks of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Move the gripper to a point in the air (FetchReach).
    Reach,
    /// Push the block to a point on the table, fingers closed (FetchPush).
    Push,
    /// Pick the block up and place it, possibly in the air (FetchPickAndPlace).
    PickAndPlace,
    /// Lift the block over a wall across the table (G-HGG's obstacle task).
    PickObstacle,
    /// Throw the block into one of eight out-of-reach bins (G-HGG's throw task).
    PickAndThrow,
}

/// Dimensions and protocol constants of a task.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    /// The task.
    pub task: Task,
    /// Length of the observation vector.
    pub obs_dim: usize,
    /// Length of achieved and desired goals.
    pub goal_dim: usize,
    /// Length of the action vector.
    pub action_dim: usize,
    /// Steps per episode.
    pub episode_len: usize,
    /// Success distance, metres.
    pub threshold: f32,
}

impl TaskSpec {
    /// What a learner needs of it: widths, episode length and threshold.
    pub fn shape(&self) -> qmp_proto::EnvShape {
        qmp_proto::EnvShape {
            obs_dim: self.obs_dim,
            goal_dim: self.goal_dim,
            action_dim: self.action_dim,
            episode_len: self.episode_len,
            threshold: self.threshold,
        }
    }
}

impl Task {
    /// All tasks, in the paper's order.
    pub const ALL: [Task; 5] = [
        Task::Reach,
        Task::Push,
        Task::PickAndPlace,
        Task::PickObstacle,
        Task::PickAndThrow,
    ];

    /// The command-line name (`pick-and-place`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Task::Reach => "reach",
            Task::Push => "push",
            Task::PickAndPlace => "pick-and-place",
            Task::PickObstacle => "pick-obstacle",
            Task::PickAndThrow => "pick-and-throw",
        }
    }

    /// Dimensions, episode length and threshold.
    pub fn spec(self) -> TaskSpec {
        let (obs_dim, episode_len, threshold) = match self {
            Task::Reach => (10, 50, 0.05),
            Task::Push | Task::PickAndPlace => (25, 50, 0.05),
            Task::PickObstacle => (25, 120, 0.05),
            Task::PickAndThrow => (25, 100, 0.06),
        };
        TaskSpec {
            task: self,
            obs_dim,
            goal_dim: 3,
            action_dim: 4,
            episode_len,
            threshold,
        }
    }

    /// Names and widths of the observation's fields, in order (SPEC section 2).
    pub fn observation_fields(self) -> &'static [(&'static str, usize)] {
        if self.has_block() {
            BLOCK_OBSERVATION
        } else {
            REACH_OBSERVATION
        }
    }

    /// Whether the task has a block (all but Reach).
    pub fn has_block(self) -> bool {
        self != Task::Reach
    }

    /// Whether the fingers are locked closed (Reach and Push).
    pub fn fingers_locked(self) -> bool {
        matches!(self, Task::Reach | Task::Push)
    }

    /// Gripper start position (the gripper settles near it during reset).
    pub fn gripper_start(self) -> [f32; 3] {
        match self {
            Task::Reach | Task::PickAndPlace => [1.342, 0.749, 0.535],
            Task::Push => [1.346, 0.749, 0.414],
            Task::PickObstacle => [1.3, 0.95, 0.5],
            Task::PickAndThrow => [1.3, 0.75, 0.5],
        }
    }

    /// Bounds `[min, max]` of the gripper position target: the reachable workspace.
    pub fn workspace(self) -> [[f32; 3]; 2] {
        let x_max = match self {
            // The bins start at x = 1.56: the gripper stays out of them.
            Task::PickAndThrow => 1.50,
            _ => TABLE_CENTRE[0] + TABLE_HALF[0],
        };
        [
            [
                TABLE_CENTRE[0] - TABLE_HALF[0],
                TABLE_CENTRE[1] - TABLE_HALF[1],
                TABLE_TOP_Z,
            ],
            [x_max, TABLE_CENTRE[1] + TABLE_HALF[1], 0.90],
        ]
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error for an unknown task name.
#[derive(Debug, thiserror::Error)]
#[error("unknown task `{0}`: expected one of reach, push, pick-and-place, pick-obstacle, pick-and-throw")]
pub struct UnknownTask(pub String);

impl FromStr for Task {
    type Err = UnknownTask;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Task::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| UnknownTask(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for t in Task::ALL {
            assert_eq!(t.name().parse::<Task>().unwrap(), t);
        }
        assert!("pick".parse::<Task>().is_err());
    }

    #[test]
    fn observation_fields_add_up() {
        for t in Task::ALL {
            let total: usize = t.observation_fields().iter().map(|f| f.1).sum();
            assert_eq!(total, t.spec().obs_dim, "{t}");
        }
    }

    #[test]
    fn fields_are_found_where_they_start() {
        assert_eq!(field_offset(BLOCK_OBSERVATION, "grip_pos"), 0);
        assert_eq!(field_offset(BLOCK_OBSERVATION, "block_velp"), 14);
        assert_eq!(field_offset(BLOCK_OBSERVATION, "finger_vel"), 23);
        assert_eq!(field_offset(REACH_OBSERVATION, "grip_velp"), 5);
        assert!(std::panic::catch_unwind(|| field_offset(REACH_OBSERVATION, "grip")).is_err());
    }

    #[test]
    fn dimensions_match_spec() {
        assert_eq!(Task::Reach.spec().obs_dim, 10);
        assert_eq!(Task::PickObstacle.spec().episode_len, 120);
        assert_eq!(Task::PickAndThrow.spec().threshold, 0.06);
    }
}
