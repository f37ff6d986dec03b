//! What the device, its sensors, the rig's SetSupport answer and the ground truth need of a
//! physics engine ([`Physics`]), so that the same device stands behind the serial link whichever
//! engine moves the robot: rapier3d's [`World`] (the default) or, with the feature `mujoco`,
//! MuJoCo's (`crate::mujoco::MjWorld`). Neither the controller nor the optimizer can tell which
//! answers.

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::WearCounters;
use slimdog_robot::ServoMap;

use crate::model::{BodyState, ModelError, Rope, World};
use crate::operator::OperatorAction;

/// The robot and its rig in one engine, as the device drives and reads it.
pub trait Physics: Sized + std::fmt::Debug {
    /// Why the world could not be built.
    type Error: std::error::Error + Send + Sync + 'static;
    /// The robot of `robot` standing at joint angles `q0`, rad, the hips `hip_height_m` above
    /// the ground at the rig's centre, at rest, servos limp, no rope.
    fn build(
        robot: &RobotConfig,
        servo_map: ServoMap,
        q0: &[f64; SERVO_COUNT],
        hip_height_m: f64,
    ) -> Result<Self, Self::Error>;
    /// Go on from `old` (a re-stand builds a new world): its clock and wear counters.
    fn continue_from(&mut self, old: &Self);
    /// Simulated time, s.
    fn time_s(&self) -> f64;
    /// Physics steps taken.
    fn steps(&self) -> u64;
    /// The physics step, s.
    fn dt(&self) -> f64;
    /// One physics step.
    fn step(&mut self);
    /// Each servo's target, rad (None: limp).
    fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]);
    /// The wear meter starts a new segment.
    fn mark_wear_segment(&mut self);
    /// The wear counters now.
    fn wear(&self) -> WearCounters;
    /// The support height (the body's bottom at which the lines go taut), None: no rope.
    fn set_support(&mut self, height_m: Option<f64>);
    /// The rig's state after the last step.
    fn rope(&self) -> Rope;
    /// The body's state.
    fn body_state(&self) -> BodyState;
    /// What a body-mounted IMU feels at a fraction of the last step: specific force, m/s², and
    /// angular velocity, rad/s, body frame.
    fn imu_at(&self, frac: f64) -> ([f64; 3], [f64; 3]);
    /// The robot's centre of gravity above the ground, m.
    fn cog_height_m(&self) -> f64;
    /// Whether each foot touches the ground.
    fn foot_contacts(&self) -> [bool; 4];
    /// Each joint's angle and rate, rad and rad/s.
    fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]);
    /// The operator acts on the calibration bench.
    fn operate(&mut self, action: OperatorAction);
}

impl Physics for World {
    type Error = ModelError;
    fn build(
        robot: &RobotConfig,
        servo_map: ServoMap,
        q0: &[f64; SERVO_COUNT],
        hip_height_m: f64,
    ) -> Result<Self, ModelError> {
        World::new(robot, servo_map, q0, hip_height_m)
    }
    fn continue_from(&mut self, old: &Self) {
        World::continue_from(self, old);
    }
    fn time_s(&self) -> f64 {
        World::time_s(self)
    }
    fn steps(&self) -> u64 {
        World::steps(self)
    }
    fn dt(&self) -> f64 {
        World::dt(self)
    }
    fn step(&mut self) {
        World::step(self);
    }
    fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]) {
        World::set_servo_targets(self, targets);
    }
    fn mark_wear_segment(&mut self) {
        World::mark_wear_segment(self);
    }
    fn wear(&self) -> WearCounters {
        World::wear(self)
    }
    fn set_support(&mut self, height_m: Option<f64>) {
        World::set_support(self, height_m);
    }
    fn rope(&self) -> Rope {
        World::rope(self)
    }
    fn body_state(&self) -> BodyState {
        World::body_state(self)
    }
    fn imu_at(&self, frac: f64) -> ([f64; 3], [f64; 3]) {
        World::imu_at(self, frac)
    }
    fn cog_height_m(&self) -> f64 {
        World::cog_height_m(self)
    }
    fn foot_contacts(&self) -> [bool; 4] {
        World::foot_contacts(self)
    }
    fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]) {
        World::joint_states(self)
    }
    fn operate(&mut self, action: OperatorAction) {
        World::operate(self, action);
    }
}

/// What the self-test (`crate::selftest`) reads of an engine beyond the device's needs, and the
/// hands it puts on the robot, so that the same checks run on each engine.
pub trait Probes: Physics {
    /// Push the body: an impulse (world, N·s) at a point (body frame, m) over the next step.
    fn push_body(&mut self, impulse_world_n_s: [f64; 3], point_body_m: [f64; 3]);
    /// Turn the body: a torque (world, N·m) over the next step.
    fn twist_body(&mut self, torque_world_nm: [f64; 3]);
    /// The ground's vertical push on the feet in the last step, N.
    fn foot_vertical_force_n(&self) -> f64;
    /// How deep each foot is in the ground, m (0 when above it).
    fn foot_penetrations_m(&self) -> [f64; 4];
    /// The deepest penetration of any contact of the robot's colliders in the last step, m.
    fn max_penetration_m(&self) -> f64;
    /// How deep any rope line's path ran inside a part of the robot in the last step, m.
    fn rope_line_penetration_m(&self) -> f64;
    /// Whether any part of the robot but the feet touches the ground (a fall).
    fn body_or_link_on_ground(&self) -> bool;
}

impl Probes for World {
    fn push_body(&mut self, impulse_world_n_s: [f64; 3], point_body_m: [f64; 3]) {
        World::push_body(self, impulse_world_n_s, point_body_m);
    }
    fn twist_body(&mut self, torque_world_nm: [f64; 3]) {
        World::twist_body(self, torque_world_nm);
    }
    fn foot_vertical_force_n(&self) -> f64 {
        World::foot_vertical_force_n(self)
    }
    fn foot_penetrations_m(&self) -> [f64; 4] {
        World::foot_penetrations_m(self)
    }
    fn max_penetration_m(&self) -> f64 {
        World::max_penetration_m(self)
    }
    fn rope_line_penetration_m(&self) -> f64 {
        World::rope_line_penetration_m(self)
    }
    fn body_or_link_on_ground(&self) -> bool {
        World::body_or_link_on_ground(self)
    }
}
