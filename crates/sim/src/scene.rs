//! The physical scene of a task: fixed geometry, the block and the gripper.
//!
//! The gripper is a dynamic palm with two dynamic fingers on force-limited
//! prismatic drives. The palm follows its position target through a velocity
//! servo that the solver can overrule, so contacts with the table, the wall
//! and the bins stop it; the block is moved only by contact forces.

use rapier3d::prelude::*;

use crate::physics::Physics;
use crate::task::*;

/// Half extents of the palm box, which sits above the fingers.
pub const PALM_HALF: [f32; 3] = [0.02, 0.07, 0.012];
/// Height of the palm centre above the grip point.
pub const PALM_OFFSET_Z: f32 = 0.044;
/// Half extents of a finger pad (x, thickness, height); this and the
/// finger constants below are [`Physics::default`]'s values.
pub const FINGER_HALF: [f32; 3] = [0.014, 0.008, 0.022];
/// Height of a finger centre above the grip point.
pub const FINGER_OFFSET_Z: f32 = 0.01;
/// Mass of the palm, kg.
pub const PALM_MASS: f32 = 4.0;
/// Mass of one finger, kg.
pub const FINGER_MASS: f32 = 1.0;
/// Largest force a finger drive exerts, N.
pub const FINGER_MAX_FORCE: f32 = 150.0;
/// Friction coefficient of the finger pads.
pub const FINGER_FRICTION: f32 = 1.5;
/// Friction coefficient of the block.
pub const BLOCK_FRICTION: f32 = 1.0;
/// Friction coefficient of the table, wall and bins.
pub const TABLE_FRICTION: f32 = 1.0;
/// Half thickness of the floor's box, whose top is z 0 ([`Physics::floor`]), m.
const FLOOR_HALF_THICKNESS: f32 = 0.5;

/// An axis-aligned fixed box of the scene (for drawing and tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedBox {
    /// Centre, world frame.
    pub centre: [f32; 3],
    /// Half extents.
    pub half: [f32; 3],
}

/// The fixed geometry of a task: table parts, wall, bin walls.
pub fn fixed_boxes(task: Task) -> Vec<FixedBox> {
    let table_thickness = 0.2;
    let mut boxes = vec![FixedBox {
        centre: [TABLE_CENTRE[0], TABLE_CENTRE[1], TABLE_TOP_Z - table_thickness],
        half: [TABLE_HALF[0], TABLE_HALF[1], table_thickness],
    }];
    match task {
        Task::PickObstacle => boxes.push(FixedBox {
            centre: WALL_CENTRE,
            half: WALL_HALF,
        }),
        Task::PickAndThrow => {
            boxes.push(FixedBox {
                centre: [THROW_TABLE_EXT[0], TABLE_CENTRE[1], TABLE_TOP_Z - table_thickness],
                half: [THROW_TABLE_EXT[1], TABLE_HALF[1], table_thickness],
            });
            let (t, h) = (0.005, BIN_WALL_HEIGHT / 2.0);
            let z = TABLE_TOP_Z + h;
            let (y0, y1) = (BIN_WALLS_Y[0], BIN_WALLS_Y[BIN_WALLS_Y.len() - 1]);
            let (x0, x1) = (BIN_WALLS_X[0], BIN_WALLS_X[BIN_WALLS_X.len() - 1]);
            for &x in &BIN_WALLS_X {
                boxes.push(FixedBox {
                    centre: [x, (y0 + y1) / 2.0, z],
                    half: [t, (y1 - y0) / 2.0 + t, h],
                });
            }
            for &y in &BIN_WALLS_Y {
                boxes.push(FixedBox {
                    centre: [(x0 + x1) / 2.0, y, z],
                    half: [(x1 - x0) / 2.0 + t, t, h],
                });
            }
        }
        _ => {}
    }
    boxes
}

/// Handles of the moving bodies.
#[derive(Clone, Copy, Debug)]
pub struct Bodies {
    /// The palm; its origin is the grip point between the finger pads.
    pub palm: RigidBodyHandle,
    /// Finger on the +y side.
    pub finger_left: RigidBodyHandle,
    /// Finger on the -y side.
    pub finger_right: RigidBodyHandle,
    /// Finger drive joints (left, right).
    pub finger_joints: [ImpulseJointHandle; 2],
    /// The block, if the task has one.
    pub block: Option<RigidBodyHandle>,
}

const GRIPPER_GROUP: Group = Group::GROUP_1;
const WORLD_GROUP: Group = Group::GROUP_2;

/// Solver settings: `physics.substeps` world steps per environment step
/// (4 of 0.01 s by default), each solved with `physics.solver_iterations`
/// internal substeps.
fn integration_parameters(physics: &Physics) -> IntegrationParameters {
    let [hz, damping] = physics.contact_softness;
    let [static_hz, static_damping] = physics.static_contact_softness;
    IntegrationParameters {
        dt: STEP_DT / physics.substeps as f32,
        num_solver_iterations: physics.solver_iterations,
        // Recycling keeps contact points until a pair moves 5 cm: far too coarse
        // for a 5 cm block between fingers, whose stale normals then jam the gripper.
        contact_recycling: false,
        // One friction constraint per contact point. Measured with the experts
        // over 200 episodes: throw success 0.745 against 0.66 with the default
        // simplified model, the other tasks unchanged, same speed.
        friction_model: FrictionModel::Coulomb,
        contact_softness: SpringCoefficients::new(hz, damping),
        static_contact_softness: SpringCoefficients::new(static_hz, static_damping),
        ..Default::default()
    }
}

/// Builds the world with the gripper at `grip` (fingers at `finger_q`) and the block at `block`.
pub fn build(
    task: Task,
    physics: &Physics,
    grip: [f32; 3],
    finger_q: f32,
    block: Option<[f32; 3]>,
) -> (PhysicsWorld, Bodies) {
    let mut world = PhysicsWorld {
        gravity: Vector::new(0.0, 0.0, -9.81),
        integration_parameters: integration_parameters(physics),
        ..Default::default()
    };

    let world_groups = InteractionGroups::new(WORLD_GROUP, Group::ALL, InteractionTestMode::And);
    let gripper_groups = InteractionGroups::new(GRIPPER_GROUP, WORLD_GROUP, InteractionTestMode::And);

    // MuJoCo's floor0 is a plane at z 0; a box 20 m across is one for
    // anything that falls off the table.
    let floor = FixedBox {
        centre: [TABLE_CENTRE[0], TABLE_CENTRE[1], -FLOOR_HALF_THICKNESS],
        half: [10.0, 10.0, FLOOR_HALF_THICKNESS],
    };
    for b in fixed_boxes(task).into_iter().chain(physics.floor.then_some(floor)) {
        world.insert(
            RigidBodyBuilder::fixed().translation(Vector::from(b.centre)),
            ColliderBuilder::cuboid(b.half[0], b.half[1], b.half[2])
                .friction(physics.table_friction)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(world_groups),
        );
    }

    let block = block.map(|p| {
        world
            .insert(
                RigidBodyBuilder::dynamic().translation(Vector::from(p)),
                ColliderBuilder::cuboid(BLOCK_HALF_SIZE, BLOCK_HALF_SIZE, BLOCK_HALF_SIZE)
                    .mass(BLOCK_MASS)
                    .friction(physics.block_friction)
                    .collision_groups(world_groups),
            )
            .0
    });

    let grip_v = Vector::from(grip);
    let (palm, _) = world.insert(
        RigidBodyBuilder::dynamic()
            .translation(grip_v)
            .gravity_scale(0.0)
            .lock_rotations(),
        ColliderBuilder::cuboid(PALM_HALF[0], PALM_HALF[1], PALM_HALF[2])
            .translation(Vector::new(0.0, 0.0, PALM_OFFSET_Z))
            .mass(PALM_MASS)
            .friction(TABLE_FRICTION)
            .collision_groups(gripper_groups),
    );
    let fingers = Fingers {
        task,
        physics,
        palm,
        grip: grip_v,
        opening: finger_q,
        groups: gripper_groups,
    };
    let (finger_left, jl) = fingers.add(&mut world, 1.0);
    let (finger_right, jr) = fingers.add(&mut world, -1.0);
    (
        world,
        Bodies {
            palm,
            finger_left,
            finger_right,
            finger_joints: [jl, jr],
            block,
        },
    )
}

/// What a finger pad and its prismatic joint on the palm are built from.
struct Fingers<'a> {
    task: Task,
    physics: &'a Physics,
    palm: RigidBodyHandle,
    grip: Vector,
    opening: f32,
    groups: InteractionGroups,
}

impl Fingers<'_> {
    /// The pad on `side` (+1 left, -1 right) and its joint.
    fn add(&self, world: &mut PhysicsWorld, side: f32) -> (RigidBodyHandle, ImpulseJointHandle) {
        let (physics, pad) = (self.physics, self.physics.pad_half);
        let (body, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(self.grip + Vector::new(0.0, side * self.opening, 0.0))
                .gravity_scale(0.0)
                .lock_rotations(),
            ColliderBuilder::cuboid(pad[0], pad[1], pad[2])
                .translation(Vector::new(0.0, side * pad[1], physics.pad_offset_z))
                .mass(physics.finger_mass)
                .friction(physics.pad_friction)
                .friction_combine_rule(CoefficientCombineRule::Max)
                .collision_groups(self.groups),
        );
        let limit = if self.task.fingers_locked() { 0.0 } else { FINGER_TRAVEL };
        let joint = PrismaticJointBuilder::new(Vector::new(0.0, side, 0.0))
            .limits([0.0, limit])
            .motor_velocity(0.0, 1.0e4)
            .motor_max_force(physics.finger_close_force);
        (body, world.insert_impulse_joint(self.palm, body, joint))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::FetchEnv;

    /// Lowest point of the gripper (finger pads), in the default physics.
    fn gripper_bottom(grip: [f32; 3]) -> f32 {
        grip[2] - crate::Physics::default().pad_bottom_below_grip()
    }

    #[test]
    fn gripper_driven_into_table_stops_on_it() {
        for task in [Task::Reach, Task::Push, Task::PickAndPlace] {
            let mut env = FetchEnv::new(task);
            env.reset(1);
            let mut lowest = f32::MAX;
            for _ in 0..40 {
                env.step(&[0.0, 0.0, -1.0, 0.0]).unwrap();
                lowest = lowest.min(gripper_bottom(env.snapshot().unwrap().grip));
            }
            stopped_at(TABLE_TOP_Z - lowest, &format!("{task}: the table"));
        }
    }

    /// A gripper driven into a surface went at most 5 mm into it
    /// (`penetration` metres) and came within 1 cm of it.
    fn stopped_at(penetration: f32, surface: &str) {
        eprintln!("{surface}: gripper {penetration:+.4} m into it");
        assert!(penetration <= 0.005, "{surface}: {penetration} m into it");
        assert!(penetration > -0.01, "{surface}: never reached it ({penetration} m)");
    }

    #[test]
    fn gripper_driven_into_wall_stops_at_it() {
        let mut env = FetchEnv::new(Task::PickObstacle);
        env.reset(2);
        let wall_face = WALL_CENTRE[1] + WALL_HALF[1];
        let mut nearest = f32::MAX;
        for t in 0..40 {
            // Stay below the wall top, then push toward -y into the wall.
            let a = if t < 2 {
                [0.0, 0.0, 0.0, 1.0]
            } else {
                [0.0, -1.0, -0.1, 1.0]
            };
            env.step(&a).unwrap();
            let s = env.snapshot().unwrap();
            let palm = s.grip[1] - PALM_HALF[1];
            let finger = s.finger_right[1] - 2.0 * crate::Physics::default().pad_half[1];
            nearest = nearest.min(palm.min(finger));
        }
        stopped_at(wall_face - nearest, "the wall");
    }

    #[test]
    fn resting_block_stays_put() {
        for task in [Task::Push, Task::PickAndPlace, Task::PickObstacle, Task::PickAndThrow] {
            let mut env = FetchEnv::new(task);
            let start = env.reset(4).achieved_goal;
            // PickObstacle and PickAndThrow start the gripper above the block: lift it off.
            for _ in 0..50 {
                env.step(&[0.0, 0.0, 0.3, 0.0]).unwrap();
            }
            let end = env.observe().achieved_goal;
            let drift = crate::env::goal_distance(&start, &end);
            eprintln!("{task}: resting block drifted {drift:.6} m in 50 steps");
            assert!(drift <= 0.001, "{task}: block drifted {drift} m");
        }
    }

    /// A block beside the table lands on the floor and rests there, as in
    /// MuJoCo; without the floor it falls on.
    #[test]
    fn block_off_the_table_lands_on_the_floor() {
        for floor in [true, false] {
            let physics = Physics {
                floor,
                ..Physics::default()
            };
            let off = [
                TABLE_CENTRE[0],
                TABLE_CENTRE[1] - TABLE_HALF[1] - 0.1,
                TABLE_TOP_Z + 0.1,
            ];
            let (mut world, bodies) = build(Task::Push, &physics, [1.3, 0.75, 0.6], 0.0, Some(off));
            let block = bodies.block.expect("a block");
            for _ in 0..100 {
                world.step();
            }
            let z = world.bodies[block].translation().z;
            eprintln!("floor {floor}: block at z {z:.4} after 1 s");
            if floor {
                assert!(
                    (z - BLOCK_HALF_SIZE).abs() < 0.003,
                    "the block rests on the floor: z {z}"
                );
            } else {
                assert!(z < -1.0, "the block falls on: z {z}");
            }
        }
    }

    #[test]
    fn throw_bins_are_out_of_reach() {
        let mut env = FetchEnv::new(Task::PickAndThrow);
        env.reset(0);
        for _ in 0..60 {
            env.step(&[1.0, 0.0, 0.2, 0.0]).unwrap();
        }
        let s = env.snapshot().unwrap();
        assert!(s.grip[0] + PALM_HALF[0] < BIN_WALLS_X[0], "gripper at {:?}", s.grip);
    }

    #[test]
    fn fixed_geometry_matches_spec() {
        assert_eq!(fixed_boxes(Task::Push).len(), 1);
        assert_eq!(fixed_boxes(Task::PickObstacle).len(), 2);
        // Two table parts plus 3 + 5 bin walls.
        let throw = fixed_boxes(Task::PickAndThrow);
        assert_eq!(throw.len(), 10);
        let far = throw.iter().map(|b| b.centre[0] + b.half[0]).fold(0.0, f32::max);
        assert!((far - 1.90).abs() < 0.006, "table ends at {far}");
    }
}
