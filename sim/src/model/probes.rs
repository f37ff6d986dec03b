//! What is measured and read back from the world after a step: the body's state, what a
//! body-mounted IMU feels, the centre of gravity, the feet's and the other parts' contacts with
//! the ground, how deep the colliders overlap, the robot's mass.

use rapier3d::prelude::*;

use super::{World, v3, vec};

/// Figures of the world after a step (for the sensors and the ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyState {
    /// Body centre in the world, m.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w.
    pub orientation_xyzw: [f64; 4],
    /// Linear velocity, world, m/s.
    pub velocity: [f64; 3],
    /// Angular velocity, world, rad/s.
    pub angular_velocity: [f64; 3],
    /// Linear acceleration of the body centre over the last step, world, m/s².
    pub acceleration: [f64; 3],
}

impl World {
    /// The body's state.
    pub fn body_state(&self) -> BodyState {
        let Some(body) = self.physics.bodies.get(self.body) else {
            return BodyState::default();
        };
        let q = body.rotation();
        BodyState {
            position: v3(body.translation()),
            orientation_xyzw: [
                f64::from(q.x),
                f64::from(q.y),
                f64::from(q.z),
                f64::from(q.w),
            ],
            velocity: v3(body.linvel()),
            angular_velocity: v3(body.angvel()),
            acceleration: self.last_acceleration,
        }
    }

    /// What a body-mounted IMU measures at a fraction `frac` (0..=1) of the last step: specific
    /// force (the step's acceleration minus gravity) and angular velocity (interpolated), both
    /// in the body frame at the interpolated orientation, m/s² and rad/s.
    pub fn imu_at(&self, frac: f64) -> ([f64; 3], [f64; 3]) {
        let Some(body) = self.physics.bodies.get(self.body) else {
            return ([0.0; 3], [0.0; 3]);
        };
        let f = frac.clamp(0.0, 1.0);
        let rot = self
            .prev_orientation
            .slerp(*body.rotation(), f as f32)
            .inverse();
        let w1 = v3(body.angvel());
        let w0 = self.prev_angular_velocity;
        let omega = [0, 1, 2].map(|i| w0[i] + (w1[i] - w0[i]) * f);
        let a = self.last_acceleration;
        let specific = [a[0], a[1], a[2] + slimdog_config::GRAVITY_M_S2];
        (v3(rot * vec(specific)), v3(rot * vec(omega)))
    }

    /// Rotate a world vector into the body frame.
    pub fn to_body_frame(&self, v: [f64; 3]) -> [f64; 3] {
        match self.physics.bodies.get(self.body) {
            Some(body) => v3(body.rotation().inverse() * vec(v)),
            None => v,
        }
    }

    /// The height of the whole robot's centre of gravity above the ground, m.
    pub fn cog_height_m(&self) -> f64 {
        self.cog_m()[2]
    }

    /// The whole robot's centre of gravity in the world, m.
    pub fn cog_m(&self) -> [f64; 3] {
        let mut mass = 0.0;
        let mut moment = [0.0; 3];
        for h in self.all_bodies {
            if let Some(b) = self.physics.bodies.get(h) {
                let m = f64::from(b.mass());
                mass += m;
                let c = v3(b.center_of_mass());
                for i in 0..3 {
                    moment[i] += m * c[i];
                }
            }
        }
        if mass > 0.0 {
            moment.map(|v| v / mass)
        } else {
            [0.0; 3]
        }
    }

    /// Whether each foot touches the ground.
    pub fn foot_contacts(&self) -> [bool; 4] {
        let mut out = [false; 4];
        for (o, leg) in out.iter_mut().zip(&self.legs) {
            *o = self
                .physics
                .narrow_phase
                .contact_pair(leg.foot, self.ground)
                .is_some_and(|p| p.has_any_active_contact());
        }
        out
    }

    /// The vertical force the ground pushes up on the feet over the last step, N (from the
    /// contact impulses the solver applied).
    pub fn foot_vertical_force_n(&self) -> f64 {
        self.foot_vertical_impulse_n_s() / self.dt
    }

    /// Whether any part of the robot but the feet touches the ground (a fall).
    pub fn body_or_link_on_ground(&self) -> bool {
        self.link_ground_impulse().0
    }

    /// The deepest penetration of any contact of the robot's colliders (with the ground or with
    /// each other) in the last step, m (0 when nothing overlaps).
    pub fn max_penetration_m(&self) -> f64 {
        let mut deepest = 0.0f64;
        let colliders = std::iter::once(self.body_collider).chain(
            self.legs
                .iter()
                .flat_map(|l| l.colliders.into_iter().chain(std::iter::once(l.foot))),
        );
        for c in colliders {
            for pair in self.physics.narrow_phase.contact_pairs_with(c) {
                if let PairContacts::Rigid(rigid) = &pair.contacts {
                    for m in &rigid.manifolds {
                        for p in &m.points {
                            deepest = deepest.max(-f64::from(p.dist));
                        }
                    }
                }
            }
        }
        deepest
    }

    /// How far each foot sinks into the ground, m (0 when above it).
    pub fn foot_penetrations_m(&self) -> [f64; 4] {
        let mut out = [0.0; 4];
        let radius = self.geometry.foot_radius;
        for (o, leg) in out.iter_mut().zip(&self.legs) {
            if let Some(c) = self.physics.colliders.get(leg.foot) {
                let z = f64::from(c.position().translation.z);
                *o = (radius - z).max(0.0);
            }
        }
        out
    }

    /// Total mass of the robot's bodies, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.all_bodies
            .iter()
            .filter_map(|h| self.physics.bodies.get(*h))
            .map(|b| f64::from(b.mass()))
            .sum()
    }
}
