//! What is read back from MuJoCo after a step, as the rapier world's probes read it: the body's
//! state and what an IMU on it feels, the centre of gravity, the ground's contacts with the feet
//! and the other parts, and each step's loads for the wear meter.

use super::MjWorld;
use crate::model::BodyState;
use crate::wear::StepLoads;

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
    pub(super) fn orientation_wxyz(&self) -> [f64; 4] {
        self.data.xquat()[self.body]
    }

    /// The body's linear velocity, world, m/s (the free joint's).
    pub(super) fn velocity(&self) -> [f64; 3] {
        let v = self.data.qvel();
        [v[0], v[1], v[2]]
    }

    /// The body's angular velocity, world, rad/s (the free joint's is in the body frame).
    pub(super) fn angular_velocity(&self) -> [f64; 3] {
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
    pub(super) fn ground_force_on(&self, geom: usize) -> Option<[f64; 3]> {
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
    pub(super) fn link_ground_impulse(&self) -> (bool, f64) {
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

    /// What the last step did to the robot, for the wear meter (as the rapier world's).
    pub(super) fn step_loads(&self) -> StepLoads {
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
}
