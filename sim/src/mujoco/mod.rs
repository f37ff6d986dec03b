//! The robot in MuJoCo (feature `mujoco`): the MJCF of [`crate::mjcf`] with torque motors on the
//! joints, loaded through mujoco-rs, each joint driven by the same servo model as the rapier
//! world's (`crate::model`, servo.rs): a proportional drive saturated at the stall torque, off
//! in the dead band, the back-EMF as damping while powered (the file's joint damping is the
//! gear train's limp drag; powered, the difference is added, explicitly), limp when the servo
//! has no target. One MuJoCo step a physics step of the robot file's `physics_dt_s`.
//!
//! It reads back what the device, its sensors, the ground truth and the wear meter read from
//! the rapier world — the body's state and what an IMU on it feels, the joints, the feet's
//! contacts, the centre of gravity, the rope lines' tensions and the gauge's pull, each step's
//! loads — so that the device ([`crate::physics::Physics`]) stands it behind the serial link
//! (`slimdog-sim --physics mujoco`). What it does not model: the operator's calibration bench
//! (`--operator-stdin` is refused with MuJoCo). Its tendons wrap the body's rounded sides, not the
//! legs: how deep a line's path runs into the frame or a leg is measured (`hands`), not
//! prevented.
//!
//! The parts: this file builds the world and steps it with the servo model; `probes` reads the
//! body, the IMU, the contacts and each step's loads; `rig` the support height and the lines;
//! `hands` the self-test's pushes and its penetration probes; `physics` is the device's view of
//! it.

use mujoco_rs::prelude::*;
use slimdog_config::{MAX_ROPE_LINES, RobotConfig, SERVO_COUNT};
use slimdog_robot::{ServoMap, ServoMapError};

use crate::mjcf::{Drive, MjcfError, mjcf};
use crate::model::Rope;
use crate::wear::WearMeter;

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

/// MuJoCo's mark of a pulley in a tendon's path (`wrap_obj`).
const PULLEY: i32 = -2;

/// The rig as the world reads it: its tendons (one a line, or one through pulleys for a
/// sliding rope) with the lines of each, and each line's anchor (world) and eyelet (body
/// frame), m.
#[derive(Debug, Clone)]
struct RopeTendons {
    /// (tendon id, first line, number of lines).
    tendons: Vec<(usize, usize, usize)>,
    /// (anchor, eyelet) of each line, rig order.
    lines: Vec<([f64; 3], [f64; 3])>,
}

/// The robot and its rig in MuJoCo.
pub struct MjWorld {
    data: MjData<Box<MjModel>>,
    servo_map: ServoMap,
    targets: [Option<f64>; SERVO_COUNT],
    gain_nm_per_rad: f64,
    stall_nm: f64,
    back_emf_damping: f64,
    /// Back-EMF damping over the limp drag, added while powered, N·m·s/rad.
    powered_extra_damping: f64,
    deadband_rad: [f64; SERVO_COUNT],
    ground: usize,
    feet: [usize; 4],
    /// Every geom of the robot (for its contacts with the ground).
    robot_geoms: Vec<usize>,
    body: usize,
    dt: f64,
    steps: u64,
    time_s: f64,
    /// Each line's rest length at the support height (its tendon's, or its share of a sliding
    /// rope's), m; the rig's ropes.
    ropes: RopeTendons,
    rope: Rope,
    weight_n: f64,
    last_velocity: [f64; 3],
    last_acceleration: [f64; 3],
    prev_orientation_wxyz: [f64; 4],
    prev_angular_velocity: [f64; 3],
    drive_nm: [f64; SERVO_COUNT],
    drive_saturated: [bool; SERVO_COUNT],
    wear: WearMeter,
    robot: RobotConfig,
    /// The self-test's push (force, world, N; point, body frame, m) and twist (world, N·m) for
    /// the next step.
    pending_push: Option<([f64; 3], [f64; 3])>,
    pending_twist: Option<[f64; 3]>,
    /// The frame's box geom, and for each line whether it runs through a hole in the frame
    /// (its eyelet under the plan: it does not wrap the frame, as in the rapier world).
    frame_geom: usize,
    through_frame: Vec<bool>,
}

impl std::fmt::Debug for MjWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MjWorld")
            .field("steps", &self.steps)
            .field("rope", &self.rope)
            .finish_non_exhaustive()
    }
}

mod hands;
mod physics;
mod probes;
mod rig;

impl MjWorld {
    /// The world of `robot`, standing in its configured pose (the file's keyframe), no rope,
    /// the servos limp.
    pub fn new(robot: &RobotConfig) -> Result<Self, MujocoError> {
        let text = mjcf(robot, None, Drive::TorqueMotors)?;
        let model =
            MjModel::from_xml_string(&text).map_err(|e| MujocoError::Load(e.to_string()))?;
        let id = |kind, name: &str, what| {
            model
                .name_to_id(kind, name)
                .ok_or(MujocoError::Missing(what))
        };
        let ground = id(MjtObjBase::mjOBJ_GEOM, "ground", "ground geom")?;
        let frame_geom = id(MjtObjBase::mjOBJ_GEOM, "frame", "frame geom")?;
        let body = id(MjtObjBase::mjOBJ_BODY, "body", "body named body")?;
        let mut feet = [0; 4];
        for (leg, f) in feet.iter_mut().enumerate() {
            let name = format!("{:?}_foot", slimdog_config::Leg::ALL[leg]);
            *f = id(MjtObjBase::mjOBJ_GEOM, &name, "foot geom")?;
        }
        // The robot's own colliding geoms: every geom of a body below the world but the
        // wrapping sides (no contact).
        let robot_geoms = (0..model.ngeom() as usize)
            .filter(|g| model.geom_bodyid()[*g] != 0 && model.geom_contype()[*g] != 0)
            .collect();
        let mut tendons = Vec::with_capacity(robot.rig.ropes.len());
        let mut first = 0;
        for rope in &robot.rig.ropes {
            let n = rope.lines.len();
            if rope.sliding {
                let t = id(MjtObjBase::mjOBJ_TENDON, &rope.name, "rope tendon")?;
                tendons.push((t, first, n));
            } else {
                for k in 0..n {
                    let name = format!("{}_{k}", rope.name);
                    let t = id(MjtObjBase::mjOBJ_TENDON, &name, "line tendon")?;
                    tendons.push((t, first + k, 1));
                }
            }
            first += n;
        }
        let dt = model.opt().timestep;
        let mut data = MjData::new(Box::new(model));
        data.reset_keyframe(0)
            .map_err(|e| MujocoError::Load(e.to_string()))?;
        data.forward();
        let servo_map = ServoMap::new(robot)?;
        let m = &robot.servo_model;
        let deadband_rad = std::array::from_fn(|j| m.deadband_us / servo_map.joints[j].us_per_rad);
        let limits =
            std::array::from_fn(|j| (servo_map.joints[j].min_rad, servo_map.joints[j].max_rad));
        let line_count = robot.rig.line_count();
        let back_emf = m.stall_torque_nm / m.no_load_speed_rad_s;
        let mut world = Self {
            servo_map,
            targets: [None; SERVO_COUNT],
            gain_nm_per_rad: m.position_gain_nm_per_rad,
            stall_nm: m.stall_torque_nm,
            back_emf_damping: back_emf,
            powered_extra_damping: back_emf - m.limp_damping_nm_s_per_rad,
            deadband_rad,
            ground,
            feet,
            robot_geoms,
            body,
            dt,
            steps: 0,
            time_s: 0.0,
            ropes: RopeTendons {
                tendons,
                lines: robot
                    .rig
                    .lines()
                    .map(|(_, l)| (robot.rig.anchor_world_m(l), l.attach_m))
                    .collect(),
            },
            rope: Rope {
                support_height_m: None,
                tension_n: 0.0,
                line_tension_n: [0.0; MAX_ROPE_LINES],
                line_count,
                line_contacts_m: [[[0.0; 3]; slimdog_protocol::MAX_LINE_CONTACTS]; MAX_ROPE_LINES],
                line_contact_count: [0; MAX_ROPE_LINES],
                line_penetration_m: 0.0,
            },
            weight_n: robot.weight_n(),
            last_velocity: [0.0; 3],
            last_acceleration: [0.0; 3],
            prev_orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            prev_angular_velocity: [0.0; 3],
            drive_nm: [0.0; SERVO_COUNT],
            drive_saturated: [false; SERVO_COUNT],
            wear: WearMeter::new(&robot.wear, limits),
            robot: robot.clone(),
            pending_push: None,
            pending_twist: None,
            frame_geom,
            through_frame: robot
                .rig
                .lines()
                .map(|(_, l)| crate::mjcf::wrap_side(robot, l.attach_m).is_none())
                .collect(),
            data,
        };
        world.prev_orientation_wxyz = world.orientation_wxyz();
        world.set_support(None);
        Ok(world)
    }

    /// Stand the robot at joint angles `q0`, rad, its body level at the rig's centre with the
    /// hips `hip_height_m` up, at rest.
    pub fn pose(&mut self, q0: &[f64; SERVO_COUNT], hip_height_m: f64) {
        let q = self.data.qpos_mut();
        q[..QPOS_JOINTS].copy_from_slice(&[0.0, 0.0, hip_height_m, 1.0, 0.0, 0.0, 0.0]);
        q[QPOS_JOINTS..QPOS_JOINTS + SERVO_COUNT].copy_from_slice(q0);
        self.data.qvel_mut().fill(0.0);
        self.data.forward();
        self.prev_orientation_wxyz = self.orientation_wxyz();
        self.prev_angular_velocity = [0.0; 3];
        self.last_velocity = [0.0; 3];
        self.last_acceleration = [0.0; 3];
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

    /// One physics step: the servo model's torques, MuJoCo's step, then the rope's and the
    /// wear meter's reading of it.
    pub fn step(&mut self) {
        let (angles, rates) = self.joint_states();
        self.prev_orientation_wxyz = self.orientation_wxyz();
        self.prev_angular_velocity = self.angular_velocity();
        let mut ctrl = [0.0; SERVO_COUNT];
        let mut damping = [0.0; SERVO_COUNT];
        self.drive_nm = [0.0; SERVO_COUNT];
        self.drive_saturated = [false; SERVO_COUNT];
        for j in 0..SERVO_COUNT {
            let Some(target) = self.targets[j] else {
                continue;
            };
            damping[j] = -self.powered_extra_damping * rates[j];
            let error = self.servo_map.clamp_angle(j, target) - angles[j];
            if error.abs() > self.deadband_rad[j] {
                let drive = self.gain_nm_per_rad * error;
                ctrl[j] = drive.clamp(-self.stall_nm, self.stall_nm);
                self.drive_nm[j] = ctrl[j];
                self.drive_saturated[j] = drive.abs() >= self.stall_nm;
            }
        }
        self.data.ctrl_mut().copy_from_slice(&ctrl);
        self.data.qfrc_applied_mut()[QVEL_JOINTS..].copy_from_slice(&damping);
        let handled = self.apply_hands();
        self.data.step();
        if handled {
            self.data.xfrc_applied_mut()[self.body] = [0.0; 6];
        }
        self.steps += 1;
        self.time_s = self.steps as f64 * self.dt;
        let v = self.velocity();
        self.last_acceleration = [0, 1, 2].map(|i| (v[i] - self.last_velocity[i]) / self.dt);
        self.last_velocity = v;
        self.read_rope();
        let loads = self.step_loads();
        self.wear.step(&loads);
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Physics steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The physics time step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Go on from another world's clock and wear counters (a re-stand builds a new world).
    pub fn continue_from(&mut self, old: &MjWorld) {
        self.time_s = old.time_s;
        self.steps = old.steps;
        self.wear = old.wear.clone();
    }

    /// A support command arrived, or the servos went off: the wear meter marks a new segment.
    pub fn mark_wear_segment(&mut self) {
        self.wear.mark_segment();
    }

    /// The wear counters now.
    pub fn wear(&self) -> slimdog_protocol::shm::WearCounters {
        self.wear.counters()
    }

    /// The world z of the body's up axis (1 upright).
    pub fn up_z(&self) -> f64 {
        self.data.xmat()[self.body][8]
    }

    /// The body's centre, world, m.
    pub fn body_position_m(&self) -> [f64; 3] {
        self.data.xpos()[self.body]
    }
}
