//! The MuJoCo world as the device's engine ([`Physics`]).

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::ServoMap;

use super::{MjWorld, MujocoError};
use crate::model::{BodyState, Rope};
use crate::operator::OperatorAction;
use crate::physics::{Physics, Probes};

impl Physics for MjWorld {
    type Error = MujocoError;
    fn build(
        robot: &RobotConfig,
        _servo_map: ServoMap,
        q0: &[f64; SERVO_COUNT],
        hip_height_m: f64,
    ) -> Result<Self, MujocoError> {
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

impl Probes for MjWorld {
    fn push_body(&mut self, impulse_world_n_s: [f64; 3], point_body_m: [f64; 3]) {
        MjWorld::push_body(self, impulse_world_n_s, point_body_m);
    }
    fn twist_body(&mut self, torque_world_nm: [f64; 3]) {
        MjWorld::twist_body(self, torque_world_nm);
    }
    fn foot_vertical_force_n(&self) -> f64 {
        MjWorld::foot_vertical_force_n(self)
    }
    fn foot_penetrations_m(&self) -> [f64; 4] {
        MjWorld::foot_penetrations_m(self)
    }
    fn max_penetration_m(&self) -> f64 {
        MjWorld::max_penetration_m(self)
    }
    fn rope_line_penetration_m(&self) -> f64 {
        MjWorld::rope_line_penetration_m(self)
    }
    fn body_or_link_on_ground(&self) -> bool {
        MjWorld::body_or_link_on_ground(self)
    }
}
