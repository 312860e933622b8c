//! The tunable part of the physics: the gripper's servo, the finger drive,
//! the pads, friction, contact softness and the solver.
//!
//! [`Physics::default`] is what every task runs with: since 2026-12-25 the
//! model calibrated against MuJoCo's Fetch (`lab/examples/calibrate.rs`,
//! docs/sim.md) with a gripper that lags its commands as MuJoCo's does and
//! a floor under the table ([`Physics::calibrated_floor`]),
//! [`Physics::original`] before. The fields exist so that
//! the contact and finger model can be calibrated without a rebuild per
//! candidate. The geometry that SPEC fixes (table, block, wall, bins) is not
//! here: it lives in [`crate::task`].

use serde::{Deserialize, Serialize};

use crate::task::Task;

use crate::scene::{
    BLOCK_FRICTION, FINGER_FRICTION, FINGER_HALF, FINGER_MASS, FINGER_MAX_FORCE, FINGER_OFFSET_Z, TABLE_FRICTION,
};

/// Contact and drive parameters of the scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Physics {
    /// Share of the step `a[0..3] * 0.05` m that the palm's target moves
    /// (1: the whole step; MuJoCo's Fetch covers about 0.64 of it per step,
    /// its soft weld lagging the mocap target).
    pub servo_gain: f32,
    /// Top speed of the palm servo, m/s.
    pub servo_max_speed: f32,
    /// Largest acceleration of the palm servo, m/s²: an arm is not infinitely
    /// stiff, and a held block would slip out of force-limited fingers.
    pub servo_max_accel: f32,
    /// Fastest opening of each finger, m/s. As with the reference's position
    /// actuators, `a[3]` moves the fingers' target `a[3]` metres from where
    /// they are; the drive reaches it at most this fast.
    pub finger_open_speed: f32,
    /// Fastest closing of each finger, m/s.
    pub finger_close_speed: f32,
    /// Largest force of a finger drive while opening, N.
    pub finger_open_force: f32,
    /// Largest force of a finger drive while closing (the squeeze), N.
    pub finger_close_force: f32,
    /// Mass of one finger, kg.
    pub finger_mass: f32,
    /// Half extents of a finger pad: along x, thickness along y, height.
    pub pad_half: [f32; 3],
    /// Height of a pad's centre above the grip point, m.
    pub pad_offset_z: f32,
    /// Friction coefficient of the pads (combined with the block's by max).
    pub pad_friction: f32,
    /// Friction coefficient of the block.
    pub block_friction: f32,
    /// Friction coefficient of the table, wall and bins (combined by min).
    pub table_friction: f32,
    /// Natural frequency (Hz) and damping ratio of contacts between moving bodies.
    pub contact_softness: [f32; 2],
    /// The same for contacts with fixed geometry (table, wall, bins).
    pub static_contact_softness: [f32; 2],
    /// World steps per 0.04 s environment step.
    pub substeps: usize,
    /// Solver iterations per world step.
    pub solver_iterations: usize,
    /// How far the gripper may go beyond the table's box in reach, push and
    /// pick-and-place, m: x below 1.05 and above 1.55, y below 0.40 and
    /// above 1.10, z above 0.90. Zero keeps it over the table; MuJoCo's Fetch
    /// clamps nothing, its arm reaching x 0.62-1.78, y -0.31-1.75 and z 1.59
    /// from the start. Pick-obstacle and pick-and-throw keep the table's box
    /// whatever this says: their wall spans the table and their bins must
    /// stay out of reach.
    pub workspace_margin: [f32; 5],
    /// A floor at z 0 under the table, as MuJoCo's Fetch has: a block pushed
    /// off the table lands 0.4 m down and stays. Without it (every preset
    /// before `calibrated-floor`, and a saved configuration without the
    /// key) the block falls without end, and its observations grow to
    /// metres within an episode.
    #[serde(default)]
    pub floor: bool,
}

impl Default for Physics {
    /// The calibrated physics with the gripper's lag and a floor
    /// ([`Physics::calibrated_floor`]), the default since 2026-12-25.
    fn default() -> Self {
        Physics::calibrated_floor()
    }
}

/// Why a [`Physics`] cannot run.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("physics: {0}")]
pub struct PhysicsError(String);

impl Physics {
    /// The names [`Physics::preset`] knows.
    pub const PRESETS: [&'static str; 5] = [
        "default",
        "calibrated-floor",
        "calibrated-lag",
        "calibrated",
        "original",
    ];

    /// A named parameter set: `default` and `calibrated-floor` (the same,
    /// [`Physics::calibrated_floor`]), `calibrated-lag`
    /// ([`Physics::calibrated_lag`], the default on 2026-12-25 before the
    /// floor), `calibrated` ([`Physics::calibrated`], before the lag) or
    /// `original` ([`Physics::original`], what every run used before
    /// 2026-12-24).
    pub fn preset(name: &str) -> Option<Physics> {
        match name {
            "default" | "calibrated-floor" => Some(Physics::calibrated_floor()),
            "calibrated-lag" => Some(Physics::calibrated_lag()),
            "calibrated" => Some(Physics::calibrated()),
            "original" => Some(Physics::original()),
            _ => None,
        }
    }

    /// The physics every run used until the calibration: fingers driven at
    /// 0.4 m/s and 150 N both ways, block friction 1.0, pads 1.2 cm below
    /// the grip point, stiffer and more damped contacts. The default until
    /// 2026-12-25; a saved run configuration without a `physics` key was made
    /// with it.
    pub fn original() -> Physics {
        Physics {
            servo_gain: 1.0,
            servo_max_speed: 2.0,
            servo_max_accel: 40.0,
            finger_open_speed: 0.4,
            finger_close_speed: 0.4,
            finger_open_force: FINGER_MAX_FORCE,
            finger_close_force: FINGER_MAX_FORCE,
            finger_mass: FINGER_MASS,
            pad_half: FINGER_HALF,
            pad_offset_z: FINGER_OFFSET_Z,
            pad_friction: FINGER_FRICTION,
            block_friction: BLOCK_FRICTION,
            table_friction: TABLE_FRICTION,
            // Less damped than rapier's defaults (60 Hz, damping 10 for fixed
            // bodies, 30 Hz for others): a held block sits 0.5 mm from the grip
            // point instead of 0.9 mm.
            contact_softness: [60.0, 5.0],
            static_contact_softness: [60.0, 5.0],
            substeps: 4,
            solver_iterations: 4,
            workspace_margin: [0.0; 5],
            floor: false,
        }
    }

    /// The candidate of the calibration against MuJoCo's exploration
    /// fingerprint (`lab/examples/calibrate.rs`, docs/sim.md): a slicker
    /// block, grippier and taller pads that reach 1.7 cm below the grip
    /// point, light fingers that open with kilonewtons as MuJoCo's position
    /// servos do and close faster and harder, softer less damped contacts.
    /// Every scripted expert stays above its bar with it. Its gripper covers
    /// the whole commanded step.
    pub fn calibrated() -> Physics {
        Physics {
            block_friction: 0.747,
            contact_softness: [58.7, 1.19],
            finger_close_force: 362.0,
            finger_close_speed: 0.62,
            finger_mass: 0.5,
            finger_open_force: 3000.0,
            finger_open_speed: 0.84,
            pad_friction: 2.0,
            pad_half: [FINGER_HALF[0], FINGER_HALF[1], 0.0247],
            pad_offset_z: 0.0073,
            static_contact_softness: [33.2, 3.39],
            ..Physics::original()
        }
    }

    /// [`Physics::calibrated`] with a gripper that covers 0.9 of each
    /// commanded step, as MuJoCo's lags its mocap target (it covers 0.64):
    /// the one lag found whose exploration fingerprint agrees with MuJoCo's
    /// on every row, a competent policy still holding its lifts (docs/sim.md).
    /// Without a floor.
    pub fn calibrated_lag() -> Physics {
        Physics {
            servo_gain: 0.9,
            ..Physics::calibrated()
        }
    }

    /// [`Physics::calibrated_lag`] with a floor at z 0 under the table, as
    /// MuJoCo's Fetch has. The default.
    pub fn calibrated_floor() -> Physics {
        Physics {
            floor: true,
            ..Physics::calibrated_lag()
        }
    }

    /// Checks that every value is finite and in a range the solver can run:
    /// positive speeds, forces, masses, sizes and frequencies; 1-64 substeps
    /// and solver iterations.
    pub fn validate(&self) -> Result<(), PhysicsError> {
        let positive = [
            ("servo_gain", self.servo_gain),
            ("servo_max_speed", self.servo_max_speed),
            ("servo_max_accel", self.servo_max_accel),
            ("finger_open_speed", self.finger_open_speed),
            ("finger_close_speed", self.finger_close_speed),
            ("finger_open_force", self.finger_open_force),
            ("finger_close_force", self.finger_close_force),
            ("finger_mass", self.finger_mass),
            ("pad_half[0]", self.pad_half[0]),
            ("pad_half[1]", self.pad_half[1]),
            ("pad_half[2]", self.pad_half[2]),
            ("contact_softness[0]", self.contact_softness[0]),
            ("static_contact_softness[0]", self.static_contact_softness[0]),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(PhysicsError(format!("{name} is {v}; it must be a positive number")));
            }
        }
        let non_negative = [
            ("pad_friction", self.pad_friction),
            ("block_friction", self.block_friction),
            ("table_friction", self.table_friction),
            ("contact_softness[1]", self.contact_softness[1]),
            ("static_contact_softness[1]", self.static_contact_softness[1]),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PhysicsError(format!("{name} is {v}; it must be a number >= 0")));
            }
        }
        for (i, m) in self.workspace_margin.iter().enumerate() {
            if !(m.is_finite() && (0.0..=2.0).contains(m)) {
                return Err(PhysicsError(format!("workspace_margin[{i}] is {m}; use 0 to 2 m")));
            }
        }
        if !self.pad_offset_z.is_finite() {
            return Err(PhysicsError(format!("pad_offset_z is {}", self.pad_offset_z)));
        }
        for (name, n) in [
            ("substeps", self.substeps),
            ("solver_iterations", self.solver_iterations),
        ] {
            if !(1..=64).contains(&n) {
                return Err(PhysicsError(format!("{name} is {n}; use 1 to 64")));
            }
        }
        Ok(())
    }

    /// Bounds `[min, max]` of the gripper's position target in `task`: its
    /// [`Task::workspace`] grown by [`Physics::workspace_margin`] where the
    /// task allows it.
    pub fn workspace(&self, task: Task) -> [[f32; 3]; 2] {
        let [mut lo, mut hi] = task.workspace();
        if matches!(task, Task::Reach | Task::Push | Task::PickAndPlace) {
            let m = self.workspace_margin;
            lo[0] -= m[0];
            hi[0] += m[1];
            lo[1] -= m[2];
            hi[1] += m[3];
            hi[2] += m[4];
        }
        [lo, hi]
    }

    /// How far below the grip point the pads reach, m.
    pub fn pad_bottom_below_grip(&self) -> f32 {
        self.pad_half[2] - self.pad_offset_z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        Physics::default().validate().unwrap();
        let bad = Physics {
            finger_close_speed: f32::NAN,
            ..Physics::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("finger_close_speed"), "{e}");
        let bad = Physics {
            substeps: 0,
            ..Physics::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("substeps"));
        let bad = Physics {
            workspace_margin: [0.0, 0.0, -0.1, 0.0, 0.0],
            ..Physics::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("workspace_margin[2]"));
    }

    #[test]
    fn every_preset_is_valid_and_named() {
        for name in Physics::PRESETS {
            Physics::preset(name).unwrap().validate().unwrap();
        }
        assert_eq!(Physics::preset("default"), Some(Physics::default()));
        assert_eq!(Physics::preset("calibrated-floor"), Some(Physics::default()));
        assert_eq!(Physics::preset("calibrated-lag"), Some(Physics::calibrated_lag()));
        // The lag and the floor are the fields the default adds to the calibrated physics.
        assert_eq!(
            Physics {
                servo_gain: 0.9,
                floor: true,
                ..Physics::calibrated()
            },
            Physics::default()
        );
        assert!(!Physics::calibrated_lag().floor && !Physics::original().floor);
        assert_ne!(Physics::calibrated(), Physics::default());
        assert_ne!(Physics::original(), Physics::default());
        assert_eq!(Physics::preset("mujoco"), None);
    }

    #[test]
    fn reads_partial_json_and_refuses_unknown_keys() {
        let p: Physics = serde_json::from_str(r#"{"finger_close_speed": 1.5}"#).unwrap();
        assert_eq!(p.finger_close_speed, 1.5);
        assert_eq!(p.finger_open_speed, Physics::default().finger_open_speed);
        // The floor is off unless named: what a table saved before it existed ran.
        assert!(!p.floor);
        assert!(serde_json::from_str::<Physics>(r#"{"floor": true}"#).unwrap().floor);
        assert!(serde_json::from_str::<Physics>(r#"{"finger_speed": 1.5}"#).is_err());
    }
}
