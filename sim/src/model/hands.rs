//! The hands on the robot: the operator's on the calibration bench (holding the body level in
//! the air, letting go, hanging a test mass on the gauge's hook) and the self-test's (a push or
//! a twist of the body), each applied as forces in the next physics step.

use rapier3d::prelude::*;

use super::{World, v3, vec};
use crate::operator::{Hold, OperatorAction};

impl World {
    /// The operator acts on the bench: holds the body level in the air, lets go, or hangs a
    /// mass on the gauge's hook.
    pub fn operate(&mut self, action: OperatorAction) {
        match action {
            OperatorAction::Hold => {
                let Some(body) = self.physics.bodies.get(self.body) else {
                    return;
                };
                let q = body.rotation();
                let (w, x, y, z) = (
                    f64::from(q.w),
                    f64::from(q.x),
                    f64::from(q.y),
                    f64::from(q.z),
                );
                let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
                self.hold = Some(Hold::new(
                    &self.bench,
                    self.time_s,
                    v3(body.translation()),
                    yaw,
                    self.weight_n / slimdog_config::GRAVITY_M_S2,
                    self.body_plan_m[0],
                    self.body_plan_m[1],
                ));
            }
            OperatorAction::Release => self.hold = None,
            OperatorAction::Hang(kg) => self.hook_load_n = kg * slimdog_config::GRAVITY_M_S2,
        }
    }

    /// Whether the operator holds the body.
    pub fn held(&self) -> bool {
        self.hold.is_some()
    }

    /// The operator's grip for this step.
    pub(super) fn apply_hold(&mut self) {
        let Some(hold) = self.hold else {
            return;
        };
        let Some(body) = self.physics.bodies.get_mut(self.body) else {
            return;
        };
        let target = Rotation::from_rotation_z(hold.yaw_rad() as f32);
        let mut error = target * body.rotation().inverse();
        if error.w < 0.0 {
            error = -error;
        }
        let (force, torque) = hold.wrench(
            self.time_s,
            v3(body.translation()),
            v3(body.linvel()),
            v3(error.to_scaled_axis()),
            v3(body.angvel()),
        );
        body.add_force(vec(force), false);
        body.add_torque(vec(torque), false);
    }

    /// Push the body: an impulse (world, N·s) at a point of its own frame (m), delivered as a
    /// force over the next physics step (the multibody takes forces, not velocity changes).
    pub fn push_body(&mut self, impulse_world: [f64; 3], point_body: [f64; 3]) {
        self.pending_push = Some((impulse_world.map(|j| j / self.dt), point_body));
    }

    /// Turn the body: a torque (world, N·m) over the next physics step.
    pub fn twist_body(&mut self, torque_world_nm: [f64; 3]) {
        self.pending_twist = Some(torque_world_nm);
    }

    /// The self-test's twist and push for this step, if any (each once).
    pub(super) fn apply_pushes(&mut self) {
        if let Some(torque) = self.pending_twist.take()
            && let Some(body) = self.physics.bodies.get_mut(self.body)
        {
            body.add_torque(vec(torque), false);
        }
        if let Some((force, point)) = self.pending_push.take()
            && let Some(body) = self.physics.bodies.get_mut(self.body)
        {
            let p = body.position().transform_point(vec(point));
            body.add_force_at_point(vec(force), p, false);
        }
    }
}
