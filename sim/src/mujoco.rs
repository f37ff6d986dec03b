//! The robot in MuJoCo (feature `mujoco`): the MJCF of [`crate::mjcf`] with torque motors on the
//! joints, loaded through mujoco-rs, each joint driven by the same servo model as the rapier
//! world's (`crate::model`, servo.rs): a proportional drive saturated at the stall torque, off
//! in the dead band, the back-EMF as damping while powered (the file's joint damping is the
//! gear train's limp drag; powered, the difference is added, explicitly), limp when the servo
//! has no target. One MuJoCo step a physics step of the robot file's `physics_dt_s`.
//!
//! This is the engine side only: what the scripted trot and the benches compare. It is not yet
//! behind the serial link (`slimdog-sim --physics mujoco`, issue 26): the device, the
//! sensors, the ground truth and the wear meter still run on the rapier world alone.

use mujoco_rs::prelude::*;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::{ServoMap, ServoMapError};

use crate::mjcf::{Drive, MjcfError, mjcf};

/// Why the MuJoCo world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    /// The model could not be written.
    #[error(transparent)]
    Mjcf(#[from] MjcfError),
    /// The servo calibration is incomplete.
    #[error("slimdog-sim (mujoco): {0}")]
    ServoMap(#[from] ServoMapError),
    /// MuJoCo refused the model (a bug of the writer).
    #[error("slimdog-sim (mujoco): MuJoCo refused the MJCF model: {0}")]
    Load(String),
    /// The model lacks a named part the world reads.
    #[error("slimdog-sim (mujoco): the MJCF model has no {0}")]
    Missing(&'static str),
}

/// Offsets of the joints in MuJoCo's state: the free joint's 7 positions and 6 velocities
/// first, then the twelve hinges in joint index order (the order the file writes them).
const QPOS_JOINTS: usize = 7;
const QVEL_JOINTS: usize = 6;

/// The robot and its rig in MuJoCo.
pub struct MjWorld {
    data: MjData<Box<MjModel>>,
    servo_map: ServoMap,
    targets: [Option<f64>; SERVO_COUNT],
    gain_nm_per_rad: f64,
    stall_nm: f64,
    /// Back-EMF damping over the limp drag, added while powered, N·m·s/rad.
    powered_extra_damping: f64,
    deadband_rad: [f64; SERVO_COUNT],
    ground: usize,
    feet: [usize; 4],
    body: usize,
    steps: u64,
}

impl std::fmt::Debug for MjWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MjWorld")
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl MjWorld {
    /// The world of `robot`, standing in its configured pose (the file's keyframe), the rope at
    /// `support_m` (None: no rope), the servos limp.
    pub fn new(robot: &RobotConfig, support_m: Option<f64>) -> Result<Self, MujocoError> {
        let text = mjcf(robot, support_m, Drive::TorqueMotors)?;
        let model =
            MjModel::from_xml_string(&text).map_err(|e| MujocoError::Load(e.to_string()))?;
        let id = |kind, name: &str, what| {
            model
                .name_to_id(kind, name)
                .ok_or(MujocoError::Missing(what))
        };
        let ground = id(MjtObjBase::mjOBJ_GEOM, "ground", "ground geom")?;
        let body = id(MjtObjBase::mjOBJ_BODY, "body", "body named body")?;
        let mut feet = [0; 4];
        for (leg, f) in feet.iter_mut().enumerate() {
            let name = format!("{:?}_foot", slimdog_config::Leg::ALL[leg]);
            *f = id(MjtObjBase::mjOBJ_GEOM, &name, "foot geom")?;
        }
        let mut data = MjData::new(Box::new(model));
        data.reset_keyframe(0)
            .map_err(|e| MujocoError::Load(e.to_string()))?;
        data.forward();
        let servo_map = ServoMap::new(robot)?;
        let m = &robot.servo_model;
        let deadband_rad = std::array::from_fn(|j| m.deadband_us / servo_map.joints[j].us_per_rad);
        Ok(Self {
            data,
            servo_map,
            targets: [None; SERVO_COUNT],
            gain_nm_per_rad: m.position_gain_nm_per_rad,
            stall_nm: m.stall_torque_nm,
            powered_extra_damping: m.stall_torque_nm / m.no_load_speed_rad_s
                - m.limp_damping_nm_s_per_rad,
            deadband_rad,
            ground,
            feet,
            body,
            steps: 0,
        })
    }

    /// Set the servo targets, rad (None: limp).
    pub fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]) {
        self.targets = *targets;
    }

    /// Angle and rate of each joint, rad and rad/s (joint index order).
    pub fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]) {
        let q = self.data.qpos();
        let v = self.data.qvel();
        (
            std::array::from_fn(|j| q[QPOS_JOINTS + j]),
            std::array::from_fn(|j| v[QVEL_JOINTS + j]),
        )
    }

    /// One physics step: the servo model's torques, then MuJoCo's step.
    pub fn step(&mut self) {
        let (angles, rates) = self.joint_states();
        let mut ctrl = [0.0; SERVO_COUNT];
        let mut damping = [0.0; SERVO_COUNT];
        for j in 0..SERVO_COUNT {
            let Some(target) = self.targets[j] else {
                continue;
            };
            damping[j] = -self.powered_extra_damping * rates[j];
            let error = self.servo_map.clamp_angle(j, target) - angles[j];
            if error.abs() > self.deadband_rad[j] {
                ctrl[j] = (self.gain_nm_per_rad * error).clamp(-self.stall_nm, self.stall_nm);
            }
        }
        self.data.ctrl_mut().copy_from_slice(&ctrl);
        self.data.qfrc_applied_mut()[QVEL_JOINTS..].copy_from_slice(&damping);
        self.data.step();
        self.steps += 1;
    }

    /// Physics steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The body's centre, world, m.
    pub fn body_position_m(&self) -> [f64; 3] {
        let p = &self.data.xpos()[self.body];
        [p[0], p[1], p[2]]
    }

    /// The world z of the body's up axis (1 upright).
    pub fn up_z(&self) -> f64 {
        self.data.xmat()[self.body][8]
    }

    /// The ground's vertical push on the feet in the last step, N.
    pub fn foot_vertical_force_n(&self) -> f64 {
        let mut total = 0.0;
        for (i, c) in self.data.contact().iter().enumerate() {
            let pair = [c.geom[0] as usize, c.geom[1] as usize];
            let on_ground = pair.contains(&self.ground);
            let foot = self.feet.iter().any(|f| pair.contains(f));
            if !(on_ground && foot) {
                continue;
            }
            let f = self.data.contact_force(i);
            // The contact frame's rows (normal, then the tangents) in world coordinates.
            let z: f64 = (0..3).map(|k| f[k] * c.frame[3 * k + 2]).sum();
            total += z.abs();
        }
        total
    }
}
