//! What the last step did to the robot, for the wear meter: the ground's impulses on the feet
//! and on any other part, the motors' torques and the joints' motion.

use super::World;

impl World {
    /// The ground's vertical impulse on the four feet over the last step, N·s.
    pub(super) fn foot_vertical_impulse_n_s(&self) -> f64 {
        self.legs
            .iter()
            .filter_map(|leg| {
                self.physics
                    .narrow_phase
                    .contact_pair(leg.foot, self.ground)
            })
            .map(|pair| f64::from(pair.total_impulse().z).abs())
            .sum()
    }

    /// What the last step did to the robot, for the wear meter.
    pub(super) fn step_loads(&self) -> crate::wear::StepLoads {
        let (angles, rates) = self.joint_states();
        let foot = self.foot_vertical_impulse_n_s();
        let (on_ground, link) = self.link_ground_impulse();
        // The motor's torque: the drive (duty x stall) less the back-EMF, which flows in the
        // dead band too (the motor braking); none unpowered (the motor open).
        let motor_torque_nm = std::array::from_fn(|j| {
            if self.powered[j] {
                self.drive_nm[j] - self.back_emf_damping * rates[j]
            } else {
                0.0
            }
        });
        crate::wear::StepLoads {
            dt_s: self.dt,
            foot_vertical_impulse_n_s: foot,
            static_load_n: (self.weight_n - self.rope.tension_n).max(0.0),
            link_impulse_n_s: link,
            link_on_ground: on_ground,
            motor_torque_nm,
            rate_rad_s: rates,
            saturated: self.drive_saturated,
            angle_rad: angles,
            target_rad: std::array::from_fn(|j| {
                self.servos[j]
                    .target_rad
                    .map(|t| self.servo_map.clamp_angle(j, t))
            }),
            rope_force_n: self.rope.tension_n,
        }
    }

    /// Whether any part but the feet touched the ground in the last step, and the impulse of
    /// those touches, N·s. A touch is a contact the solver pushed on (its speculative contacts
    /// within the prediction distance are "active" without touching).
    pub(super) fn link_ground_impulse(&self) -> (bool, f64) {
        let mut link = 0.0;
        let mut on_ground = false;
        let colliders =
            std::iter::once(self.body_collider).chain(self.legs.iter().flat_map(|l| l.colliders));
        for c in colliders {
            if let Some(pair) = self.physics.narrow_phase.contact_pair(c, self.ground) {
                let j = f64::from(pair.total_impulse().length());
                if j > 1e-9 {
                    on_ground = true;
                    link += j;
                }
            }
        }
        (on_ground, link)
    }
}
