//! The servo model: each joint driven like a geared hobby position servo (a proportional drive
//! saturated at the stall torque, a dead band, the back-EMF as joint damping while powered, the
//! gear train's drag when limp), and the joints' angles and rates read back from the bodies.

use rapier3d::prelude::*;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::{ServoMap, joint_at};

use super::{JOINT_AXES, World};

/// The servo drive of one joint, as the device last set it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoState {
    /// The target angle latched at the last pulse refresh, rad (None: no pulse, limp).
    pub target_rad: Option<f64>,
}

/// Each joint's dead band, rad: the servo model's, in µs of pulse, through the joint's
/// calibration.
pub(super) fn deadbands(robot: &RobotConfig, servo_map: &ServoMap) -> [f64; SERVO_COUNT] {
    let model = &robot.servo_model;
    let mut deadband_rad = [0.0; SERVO_COUNT];
    for (j, d) in deadband_rad.iter_mut().enumerate() {
        *d = model.deadband_us / servo_map.joints[j].us_per_rad;
    }
    deadband_rad
}

/// Each joint's calibrated range, rad (min, max).
pub(super) fn limits(servo_map: &ServoMap) -> [(f64, f64); SERVO_COUNT] {
    std::array::from_fn(|j| (servo_map.joints[j].min_rad, servo_map.joints[j].max_rad))
}

impl World {
    /// Set the servo targets: Some(angle) per joint drives it, None makes it limp. A servo's
    /// motor brakes by its back-EMF while powered; unpowered (motor open), only the gear train
    /// drags.
    pub fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]) {
        let powered_before = self.servos.map(|s| s.target_rad.is_some());
        for (s, t) in self.servos.iter_mut().zip(targets) {
            s.target_rad = *t;
        }
        let powered = self.servos.map(|s| s.target_rad.is_some());
        if powered == powered_before && self.steps > 0 {
            return;
        }
        let (emf, limp) = (self.back_emf_damping as f32, self.limp_damping as f32);
        if let Some((mb, _)) = self
            .physics
            .multibody_joints
            .get_mut_internal(self.multibody)
        {
            for (j, on) in powered.iter().enumerate() {
                mb.damping_mut()[self.dof[j]] = if *on { emf } else { limp };
            }
        }
    }

    /// The current servo targets.
    pub fn servo_targets(&self) -> [Option<f64>; SERVO_COUNT] {
        self.servos.map(|s| s.target_rad)
    }

    /// Angle and rate of each joint, rad and rad/s (joint index order).
    pub fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]) {
        let mut angles = [0.0; SERVO_COUNT];
        let mut rates = [0.0; SERVO_COUNT];
        let bodies = &self.physics.bodies;
        for (leg, parts) in self.legs.iter().enumerate() {
            let chain = [self.body, parts.links[0], parts.links[1], parts.links[2]];
            for k in 0..3 {
                let (Some(parent), Some(child)) = (bodies.get(chain[k]), bodies.get(chain[k + 1]))
                else {
                    continue;
                };
                let rel = parent.rotation().inverse() * *child.rotation();
                let axial = JOINT_AXES[k].dot(Vector::new(rel.x, rel.y, rel.z));
                let angle = 2.0 * f64::from(axial).atan2(f64::from(rel.w));
                let wrapped = if angle > std::f64::consts::PI {
                    angle - std::f64::consts::TAU
                } else if angle < -std::f64::consts::PI {
                    angle + std::f64::consts::TAU
                } else {
                    angle
                };
                let axis_world = *parent.rotation() * JOINT_AXES[k];
                let rate = (child.angvel() - parent.angvel()).dot(axis_world);
                angles[joint_at(leg, k)] = wrapped;
                rates[joint_at(leg, k)] = f64::from(rate);
            }
        }
        (angles, rates)
    }

    /// The servos' drive torques for this step: `gain × error`, saturated at the stall torque,
    /// off inside the dead band and when unpowered. The back-EMF (`stall / no-load speed` per
    /// rad/s, applied implicitly by the multibody's joint damping) completes the torque-speed
    /// line: at speed ω the drive nets `stall − b·ω` forwards and up to `stall + b·ω` braking.
    /// Each torque acts on the child link and, opposite, on its parent.
    pub(super) fn apply_servos(&mut self) {
        let (angles, _) = self.joint_states();
        self.drive_nm = [0.0; SERVO_COUNT];
        self.drive_saturated = [false; SERVO_COUNT];
        self.powered = self.servos.map(|s| s.target_rad.is_some());
        for (leg, parts) in self.legs.iter().enumerate() {
            let chain = [self.body, parts.links[0], parts.links[1], parts.links[2]];
            for k in 0..3 {
                let j = joint_at(leg, k);
                let Some(target) = self.servos[j].target_rad else {
                    continue;
                };
                let target = self.servo_map.clamp_angle(j, target);
                let error = target - angles[j];
                if error.abs() <= self.deadband_rad[j] {
                    continue;
                }
                let drive = self.servo_gain * error;
                let torque = drive.clamp(-self.stall_torque, self.stall_torque);
                self.drive_nm[j] = torque;
                self.drive_saturated[j] = drive.abs() >= self.stall_torque;
                let Some(parent) = self.physics.bodies.get(chain[k]) else {
                    continue;
                };
                let axis = (*parent.rotation() * JOINT_AXES[k]) * torque as f32;
                if let Some(p) = self.physics.bodies.get_mut(chain[k]) {
                    p.add_torque(-axis, false);
                }
                if let Some(c) = self.physics.bodies.get_mut(chain[k + 1]) {
                    c.add_torque(axis, false);
                }
            }
        }
    }

    /// Whether each servo was powered (had a target) in the last step, joint order.
    pub fn powered(&self) -> [bool; SERVO_COUNT] {
        self.powered
    }
}
