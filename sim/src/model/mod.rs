//! Slimdog on its rig as a rapier3d world: a body and four 3-joint legs as one multibody
//! (reduced coordinates: exact joint limits, the servos' reflected rotor inertia and gear-train
//! friction per joint), driven like geared hobby position servos; capsule colliders on every link
//! against the ground and against each other; elastic rope lines from the gauge's hook to the
//! body that wrap the robot where a straight line would pass through it (`crate::rope`).
//!
//! World frame: z up, ground at z = 0, the rig's centre at x = y = 0, the robot facing +x. The
//! body frame and joint conventions are those of `slimdog_robot` (all link frames line up with
//! the body when every joint angle is 0, legs straight down).
//!
//! The world is built in `build`, its servos driven in `servo`, the rope lines' attachment and
//! pulls computed in `support`, the operator's and the self-test's hands applied in `hands`, what
//! a step did to the robot for the wear meter in `loads`, and what is read back from it in
//! `probes`.

mod build;
mod hands;
mod loads;
mod probes;
mod servo;
mod support;

use rapier3d::prelude::*;
use slimdog_config::SERVO_COUNT;
use slimdog_robot::{Geometry, ServoMap};

use crate::operator::Hold;

pub use build::ModelError;
pub use probes::BodyState;
pub use servo::ServoState;
pub use support::Rope;
use support::{Line, Obstacle, RopeParts};

/// One leg's bodies and colliders.
#[derive(Debug, Clone)]
struct LegParts {
    links: [RigidBodyHandle; 3],
    colliders: [ColliderHandle; 3],
    foot: ColliderHandle,
}

/// The simulated robot and rig.
pub struct World {
    physics: PhysicsWorld,
    body: RigidBodyHandle,
    ground: ColliderHandle,
    body_collider: ColliderHandle,
    legs: Vec<LegParts>,
    /// Any joint of the multibody (they all share it).
    multibody: MultibodyJointHandle,
    /// Index of each joint's degree of freedom in the multibody (joint index order).
    dof: [usize; SERVO_COUNT],
    geometry: Geometry,
    servo_map: ServoMap,
    servos: [ServoState; SERVO_COUNT],
    servo_gain: f64,
    stall_torque: f64,
    back_emf_damping: f64,
    limp_damping: f64,
    deadband_rad: [f64; SERVO_COUNT],
    rope: Rope,
    lines: Vec<Line>,
    /// Each line's path around the robot, kept from step to step.
    paths: Vec<crate::rope::LinePath>,
    /// What the lines wrap.
    obstacles: Vec<Obstacle>,
    ropes: Vec<RopeParts>,
    body_half_extents: [f64; 3],
    dt: f64,
    time_s: f64,
    steps: u64,
    last_velocity: [f64; 3],
    last_acceleration: [f64; 3],
    prev_angular_velocity: [f64; 3],
    prev_orientation: Rotation,
    /// The body and the twelve links.
    all_bodies: [RigidBodyHandle; 1 + SERVO_COUNT],
    /// A push for the next step: force (world, N) at a point (body frame, m).
    pending_push: Option<([f64; 3], [f64; 3])>,
    /// A torque on the body for the next step, world, N·m (a self-test's hands turning it).
    pending_twist: Option<[f64; 3]>,
    /// The operator's grip on the body (the calibration bench), while they hold it.
    hold: Option<Hold>,
    /// A test mass hanging on the gauge's hook, its weight, N (the calibration's known load).
    hook_load_n: f64,
    /// The bench the operator works on.
    bench: slimdog_config::BenchConfig,
    /// The body's length and width, m (the grip's inertia).
    body_plan_m: [f64; 2],
    /// The robot's weight, N.
    weight_n: f64,
    /// Each servo's drive torque in the last step, N·m (0 in the dead band and unpowered).
    drive_nm: [f64; SERVO_COUNT],
    /// Whether each servo's drive was at its limit in the last step.
    drive_saturated: [bool; SERVO_COUNT],
    /// Whether each servo was powered (had a target) in the last step.
    powered: [bool; SERVO_COUNT],
    /// The wear meter.
    wear: crate::wear::WearMeter,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("time_s", &self.time_s)
            .field("steps", &self.steps)
            .field("rope", &self.rope)
            .finish_non_exhaustive()
    }
}

fn v3(v: Vector) -> [f64; 3] {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

fn vec(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

/// The joint axes of a leg in the parent link's frame: hip roll about x, hip pitch and knee
/// about y.
const JOINT_AXES: [Vector; 3] = [Vector::X, Vector::Y, Vector::Y];

impl World {
    /// The servo map in use.
    pub fn servo_map(&self) -> &ServoMap {
        &self.servo_map
    }

    /// The robot's geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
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

    /// Go on from another world's clock (a re-stood robot keeps the device time running).
    pub fn continue_clock(&mut self, time_s: f64, steps: u64) {
        self.time_s = time_s;
        self.steps = steps;
    }

    /// Go on from `old` (a re-stand builds a new world): its clock and its wear counters.
    pub fn continue_from(&mut self, old: &World) {
        self.continue_clock(old.time_s, old.steps);
        self.wear = old.wear.clone();
        self.hold = old.hold;
        self.hook_load_n = old.hook_load_n;
    }

    /// A support command arrived (a trial starts), or the servos went off: the wear meter marks
    /// a new segment.
    pub fn mark_wear_segment(&mut self) {
        self.wear.mark_segment();
    }

    /// The wear counters now.
    pub fn wear(&self) -> slimdog_protocol::shm::WearCounters {
        self.wear.counters()
    }

    /// Advance the world by one physics step.
    pub fn step(&mut self) {
        for h in self.all_bodies {
            if let Some(b) = self.physics.bodies.get_mut(h) {
                b.reset_forces(false);
                b.reset_torques(false);
            }
        }
        if let Some(body) = self.physics.bodies.get(self.body) {
            self.prev_angular_velocity = v3(body.angvel());
            self.prev_orientation = *body.rotation();
        }
        self.apply_servos();
        self.apply_rope();
        self.apply_hold();
        self.apply_pushes();
        self.physics.step();
        self.steps += 1;
        self.time_s = self.steps as f64 * self.dt;
        let loads = self.step_loads();
        self.wear.step(&loads);
        if let Some(body) = self.physics.bodies.get(self.body) {
            let v = v3(body.linvel());
            for ((a, new), old) in self
                .last_acceleration
                .iter_mut()
                .zip(v)
                .zip(self.last_velocity)
            {
                *a = (new - old) / self.dt;
            }
            self.last_velocity = v;
        }
    }

    /// rapier's own timing counters (enable with [`World::enable_counters`]).
    pub fn counters(&self) -> &rapier3d::counters::Counters {
        &self.physics.physics_pipeline.counters
    }

    /// Switch rapier's profiler counters on.
    pub fn enable_counters(&mut self) {
        self.physics.physics_pipeline.counters.enable();
    }
}
