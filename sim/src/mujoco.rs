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
//! (`--operator-stdin` is refused with MuJoCo) and a rope line's penetration of the robot (its
//! tendons wrap the body's rounded sides and never pass through it; the legs' brackets are not
//! wrapped).

use mujoco_rs::prelude::*;
use slimdog_config::{MAX_ROPE_LINES, RobotConfig, SERVO_COUNT};
use slimdog_robot::{ServoMap, ServoMapError};

use crate::device::DeviceError;
use crate::mjcf::{Drive, MjcfError, mjcf};
use crate::model::{BodyState, Rope};
use crate::operator::OperatorAction;
use crate::physics::Physics;
use crate::wear::{StepLoads, WearMeter};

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
}

impl std::fmt::Debug for MjWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MjWorld")
            .field("steps", &self.steps)
            .field("rope", &self.rope)
            .finish_non_exhaustive()
    }
}

/// `q` (w, x, y, z) applied to `v`.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    // v + 2 w (u × v) + 2 u × (u × v), u = (x, y, z).
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
}

/// The inverse of a unit quaternion (w, x, y, z).
fn conjugate(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Spherical interpolation from `a` to `b` (unit quaternions, w x y z) at `f` in 0..=1.
fn slerp(a: [f64; 4], b: [f64; 4], f: f64) -> [f64; 4] {
    let mut dot: f64 = (0..4).map(|i| a[i] * b[i]).sum();
    let b = if dot < 0.0 {
        dot = -dot;
        b.map(|c| -c)
    } else {
        b
    };
    if dot > 0.9995 {
        let q = [0, 1, 2, 3].map(|i| a[i] + f * (b[i] - a[i]));
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        return q.map(|c| c / n);
    }
    let theta = dot.clamp(-1.0, 1.0).acos();
    let s = theta.sin();
    let (wa, wb) = (((1.0 - f) * theta).sin() / s, (f * theta).sin() / s);
    [0, 1, 2, 3].map(|i| wa * a[i] + wb * b[i])
}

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
        self.data.step();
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

    fn orientation_wxyz(&self) -> [f64; 4] {
        self.data.xquat()[self.body]
    }

    /// The body's linear velocity, world, m/s (the free joint's).
    fn velocity(&self) -> [f64; 3] {
        let v = self.data.qvel();
        [v[0], v[1], v[2]]
    }

    /// The body's angular velocity, world, rad/s (the free joint's is in the body frame).
    fn angular_velocity(&self) -> [f64; 3] {
        let v = self.data.qvel();
        rotate(self.orientation_wxyz(), [v[3], v[4], v[5]])
    }

    /// The body's state.
    pub fn body_state(&self) -> BodyState {
        let p = self.data.xpos()[self.body];
        let [w, x, y, z] = self.orientation_wxyz();
        BodyState {
            position: p,
            orientation_xyzw: [x, y, z, w],
            velocity: self.velocity(),
            angular_velocity: self.angular_velocity(),
            acceleration: self.last_acceleration,
        }
    }

    /// What a body-mounted IMU measures at a fraction `frac` (0..=1) of the last step (as the
    /// rapier world's `imu_at`): specific force and angular velocity in the body frame, m/s²
    /// and rad/s.
    pub fn imu_at(&self, frac: f64) -> ([f64; 3], [f64; 3]) {
        let f = frac.clamp(0.0, 1.0);
        let q = conjugate(slerp(
            self.prev_orientation_wxyz,
            self.orientation_wxyz(),
            f,
        ));
        let w1 = self.angular_velocity();
        let w0 = self.prev_angular_velocity;
        let omega = [0, 1, 2].map(|i| w0[i] + (w1[i] - w0[i]) * f);
        let a = self.last_acceleration;
        let specific = [a[0], a[1], a[2] + slimdog_config::GRAVITY_M_S2];
        (rotate(q, specific), rotate(q, omega))
    }

    /// The whole robot's centre of gravity above the ground, m.
    pub fn cog_height_m(&self) -> f64 {
        self.data.subtree_com()[self.body][2]
    }

    /// The ground's force on `geom` in the last step, world, N (summed over its contacts).
    fn ground_force_on(&self, geom: usize) -> Option<[f64; 3]> {
        let mut total = None;
        for (i, c) in self.data.contact().iter().enumerate() {
            let pair = [c.geom[0] as usize, c.geom[1] as usize];
            if !(pair.contains(&self.ground) && pair.contains(&geom)) {
                continue;
            }
            let f = self.data.contact_force(i);
            // The contact frame's rows (normal, then the tangents) in world coordinates.
            let world: [f64; 3] =
                [0, 1, 2].map(|axis| (0..3).map(|k| f[k] * c.frame[3 * k + axis]).sum());
            let t = total.get_or_insert([0.0; 3]);
            for k in 0..3 {
                t[k] += world[k];
            }
        }
        total
    }

    /// Whether each foot touches the ground.
    pub fn foot_contacts(&self) -> [bool; 4] {
        self.feet.map(|f| self.ground_force_on(f).is_some())
    }

    /// The ground's vertical push on the feet in the last step, N.
    pub fn foot_vertical_force_n(&self) -> f64 {
        self.feet
            .iter()
            .filter_map(|f| self.ground_force_on(*f))
            .map(|v| v[2].abs())
            .sum()
    }

    /// Whether any part but the feet touched the ground in the last step, and the ground's
    /// impulse on those parts, N·s.
    fn link_ground_impulse(&self) -> (bool, f64) {
        let mut on_ground = false;
        let mut impulse = 0.0;
        for g in &self.robot_geoms {
            if self.feet.contains(g) {
                continue;
            }
            if let Some(f) = self.ground_force_on(*g) {
                let n = f.iter().map(|c| c * c).sum::<f64>().sqrt();
                if n > 1e-9 {
                    on_ground = true;
                    impulse += n * self.dt;
                }
            }
        }
        (on_ground, impulse)
    }

    /// Whether any part of the robot but the feet touches the ground (a fall).
    pub fn body_or_link_on_ground(&self) -> bool {
        self.link_ground_impulse().0
    }

    /// Set the support height (the body's bottom at which the lines go taut, body level at the
    /// rig's centre), or remove the rope (None): each tendon's dead band ends at its rest
    /// length there.
    pub fn set_support(&mut self, height_m: Option<f64>) {
        self.rope.support_height_m = height_m;
        let rest: Vec<(usize, f64)> = self
            .ropes
            .tendons
            .iter()
            .map(|&(t, first, n)| {
                let length: f64 = self.ropes.lines[first..first + n]
                    .iter()
                    .map(|&(anchor, attach)| match height_m {
                        Some(h) => crate::mjcf::rest_length_m(&self.robot, anchor, attach, h),
                        None => crate::mjcf::NO_SUPPORT_REST_M,
                    })
                    .sum();
                (t, length)
            })
            .collect();
        // SAFETY: only the tendons' spring rest lengths change; no size, index or address of
        // the model does, so the data stays valid for it.
        let model = unsafe { self.data.model_mut() };
        let springs = model.tendon_lengthspring_mut();
        for (t, length) in rest {
            springs[t] = [0.0, length];
        }
    }

    /// The rig.
    pub fn rope(&self) -> Rope {
        self.rope
    }

    /// Each line's tension and the gauge's pull after a step: a tendon pulls with its spring
    /// past its rest length and its damping (MuJoCo's passive force), never pushes; the hook
    /// feels each line along its path's first segment.
    fn read_rope(&mut self) {
        let model = self.data.model();
        let lengths = self.data.ten_length();
        let rates = self.data.ten_velocity();
        let adr = self.data.ten_wrapadr();
        let num = self.data.ten_wrapnum();
        let points = self.data.wrap_xpos();
        let objects = self.data.wrap_obj();
        let point = |p: usize| {
            let pair = points[p / 2];
            let o = (p % 2) * 3;
            [pair[o], pair[o + 1], pair[o + 2]]
        };
        let mut tensions = [0.0; MAX_ROPE_LINES];
        let mut hook = 0.0;
        for &(t, first, n) in &self.ropes.tendons {
            let rest = model.tendon_lengthspring()[t][1];
            let k = model.tendon_stiffness()[t];
            let c = model.tendon_damping()[t];
            let stretch = lengths[t] - rest;
            let tension = if stretch > 0.0 {
                (k * stretch + c * rates[t]).max(0.0)
            } else {
                0.0
            };
            tensions[first..first + n].fill(tension);
            // The path's points; a pulley (its marker in the path) starts a new branch, each
            // from its anchor on the hook: the hook feels each branch along its first segment.
            let (start, end) = (adr[t] as usize, adr[t] as usize + num[t] as usize);
            let mut branch_start = true;
            for p in start..end {
                if objects[p][0] == PULLEY {
                    branch_start = true;
                    continue;
                }
                if branch_start && p + 1 < end && objects[p + 1][0] != PULLEY {
                    let (a, b) = (point(p), point(p + 1));
                    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                    let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if len > 1e-12 {
                        hook += tension * (-d[2] / len);
                    }
                }
                branch_start = false;
            }
        }
        self.rope.line_tension_n = tensions;
        self.rope.tension_n = hook;
    }

    /// What the last step did to the robot, for the wear meter (as the rapier world's).
    fn step_loads(&self) -> StepLoads {
        let (angles, rates) = self.joint_states();
        let foot: f64 = self.foot_vertical_force_n() * self.dt;
        let (on_ground, link) = self.link_ground_impulse();
        StepLoads {
            dt_s: self.dt,
            foot_vertical_impulse_n_s: foot,
            static_load_n: (self.weight_n - self.rope.tension_n).max(0.0),
            link_impulse_n_s: link,
            link_on_ground: on_ground,
            motor_torque_nm: std::array::from_fn(|j| {
                if self.targets[j].is_some() {
                    self.drive_nm[j] - self.back_emf_damping * rates[j]
                } else {
                    0.0
                }
            }),
            rate_rad_s: rates,
            saturated: self.drive_saturated,
            angle_rad: angles,
            target_rad: std::array::from_fn(|j| {
                self.targets[j].map(|t| self.servo_map.clamp_angle(j, t))
            }),
            rope_force_n: self.rope.tension_n,
        }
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

impl Physics for MjWorld {
    fn build(
        robot: &RobotConfig,
        _servo_map: ServoMap,
        q0: &[f64; SERVO_COUNT],
        hip_height_m: f64,
    ) -> Result<Self, DeviceError> {
        let mut world = MjWorld::new(robot)?;
        world.pose(q0, hip_height_m);
        Ok(world)
    }
    fn continue_from(&mut self, old: &Self) {
        MjWorld::continue_from(self, old);
    }
    fn time_s(&self) -> f64 {
        MjWorld::time_s(self)
    }
    fn steps(&self) -> u64 {
        MjWorld::steps(self)
    }
    fn dt(&self) -> f64 {
        MjWorld::dt(self)
    }
    fn step(&mut self) {
        MjWorld::step(self);
    }
    fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]) {
        MjWorld::set_servo_targets(self, targets);
    }
    fn mark_wear_segment(&mut self) {
        MjWorld::mark_wear_segment(self);
    }
    fn wear(&self) -> slimdog_protocol::shm::WearCounters {
        MjWorld::wear(self)
    }
    fn set_support(&mut self, height_m: Option<f64>) {
        MjWorld::set_support(self, height_m);
    }
    fn rope(&self) -> Rope {
        MjWorld::rope(self)
    }
    fn body_state(&self) -> BodyState {
        MjWorld::body_state(self)
    }
    fn imu_at(&self, frac: f64) -> ([f64; 3], [f64; 3]) {
        MjWorld::imu_at(self, frac)
    }
    fn cog_height_m(&self) -> f64 {
        MjWorld::cog_height_m(self)
    }
    fn foot_contacts(&self) -> [bool; 4] {
        MjWorld::foot_contacts(self)
    }
    fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]) {
        MjWorld::joint_states(self)
    }
    fn operate(&mut self, action: OperatorAction) {
        // The calibration bench is the rapier world's (slimdog-sim refuses --operator-stdin
        // with --physics mujoco): told, not acted on.
        tracing::warn!(
            "slimdog-sim (mujoco): the operator's bench is not modelled in MuJoCo; {action:?} ignored"
        );
    }
}
