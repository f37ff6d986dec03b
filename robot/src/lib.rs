//! Slimdog as math: its geometry from the configuration, 3-DOF leg kinematics and the servo
//! calibration (pulse width <-> joint angle). The controller, the simulator and the viewer
//! bridge all use this one copy.
//!
//! Frames and conventions:
//! - Body frame: origin at the body centre, which is also the height of the hip axes; x forward,
//!   y left, z up. Metres and radians.
//! - Joint index: `3 * leg + joint`, legs FL, FR, RL, RR, joints hip roll, hip pitch, knee.
//! - Hip roll `a` turns the leg about the body x axis (positive: foot towards +y). The leg plane
//!   sits `hip_offset` outwards of the roll axis. Hip pitch `b` turns the upper leg about the
//!   leg's y axis (positive: foot backwards), knee `c` turns the lower leg the same way relative
//!   to the upper leg. With the leg straight down all three angles are 0; a standing leg has
//!   `b < 0` and `c > 0` (knee forward).

use slimdog_config::{Joint, Leg, RobotConfig, SERVO_COUNT, ServoCalibration};

/// A 3-vector in metres.
pub type Vec3 = [f64; 3];

/// Joint angles of one leg: hip roll, hip pitch, knee, rad.
pub type LegAngles = [f64; 3];

/// The robot's fixed geometry, taken from [`RobotConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// Hip-roll axis position of each leg in the body frame, m.
    pub hip: [Vec3; 4],
    /// +1 for left legs, -1 for right legs.
    pub side: [f64; 4],
    /// Hip-roll axis to leg plane, m.
    pub hip_offset: f64,
    /// Upper leg length, m.
    pub upper: f64,
    /// Lower leg length (knee to foot centre), m.
    pub lower: f64,
    /// Foot radius, m.
    pub foot_radius: f64,
}

/// Result of inverse kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint angles, rad.
    pub angles: LegAngles,
    /// Whether the target was outside the reachable workspace and was moved onto its edge.
    pub clamped: bool,
}

/// The sign of a leg's side: +1 left, -1 right.
pub fn side_of(leg: Leg) -> f64 {
    match leg {
        Leg::FL | Leg::RL => 1.0,
        Leg::FR | Leg::RR => -1.0,
    }
}

/// Index of `leg`/`joint` in the 12-joint arrays ([`joint_at`] of their indices).
pub fn joint_index(leg: Leg, joint: Joint) -> usize {
    joint_at(leg.index(), joint.index())
}

/// Index in the 12-joint arrays of joint `joint` (0 hip roll, 1 hip pitch, 2 knee, as
/// [`Joint::index`]) of leg `leg` (0 FL, 1 FR, 2 RL, 3 RR, as [`Leg::index`]): `3 * leg + joint`.
/// The one place that states the layout; [`joint_index`] is its typed form.
pub const fn joint_at(leg: usize, joint: usize) -> usize {
    3 * leg + joint
}

/// The indices in the 12-joint arrays of leg `leg`'s three joints (hip roll, hip pitch, knee):
/// `joint_at(leg, 0)..joint_at(leg + 1, 0)`, for slicing one leg out of a 12-joint array.
pub const fn leg_joints(leg: usize) -> std::ops::Range<usize> {
    joint_at(leg, 0)..joint_at(leg + 1, 0)
}

impl Geometry {
    /// The geometry of a robot description.
    pub fn new(robot: &RobotConfig) -> Self {
        let g = &robot.geometry;
        let mut hip = [[0.0; 3]; 4];
        let mut side = [0.0; 4];
        for leg in Leg::ALL {
            let i = leg.index();
            let front = match leg {
                Leg::FL | Leg::FR => 1.0,
                Leg::RL | Leg::RR => -1.0,
            };
            side[i] = side_of(leg);
            hip[i] = [front * g.hip_x_m, side[i] * g.hip_y_m, 0.0];
        }
        Self {
            hip,
            side,
            hip_offset: g.hip_offset_m,
            upper: g.upper_leg_m,
            lower: g.lower_leg_m,
            foot_radius: g.foot_radius_m,
        }
    }

    /// The longest hip-pitch-to-foot distance the leg can reach, m.
    pub fn max_reach(&self) -> f64 {
        self.upper + self.lower
    }

    /// The shortest hip-pitch-to-foot distance (knee folded as far as a straight fold allows), m.
    pub fn min_reach(&self) -> f64 {
        (self.upper - self.lower).abs()
    }

    /// Positions of the hip-pitch joint, the knee and the foot centre of `leg` in the body frame.
    pub fn leg_points(&self, leg: usize, q: LegAngles) -> [Vec3; 3] {
        let [a, b, c] = q;
        let s = self.side[leg];
        let d = self.hip_offset;
        let h = self.hip[leg];
        let knee_l = [-self.upper * b.sin(), s * d, -self.upper * b.cos()];
        let foot_l = [
            knee_l[0] - self.lower * (b + c).sin(),
            s * d,
            knee_l[2] - self.lower * (b + c).cos(),
        ];
        let pitch_l = [0.0, s * d, 0.0];
        let to_body = |p: Vec3| -> Vec3 {
            let (sa, ca) = a.sin_cos();
            [
                h[0] + p[0],
                h[1] + p[1] * ca - p[2] * sa,
                h[2] + p[1] * sa + p[2] * ca,
            ]
        };
        [to_body(pitch_l), to_body(knee_l), to_body(foot_l)]
    }

    /// Forward kinematics: the foot centre of `leg` in the body frame, m.
    pub fn foot_position(&self, leg: usize, q: LegAngles) -> Vec3 {
        self.leg_points(leg, q)[2]
    }

    /// Inverse kinematics: joint angles that put the foot centre of `leg` at `target` (body
    /// frame, m), with the knee forward (`c >= 0`). A target outside the reachable workspace is
    /// moved to the nearest reachable point on the same ray from the hip and `clamped` is set;
    /// the result is never NaN for finite input. Non-finite input gives the leg straight down,
    /// clamped.
    pub fn inverse(&self, leg: usize, target: Vec3) -> IkSolution {
        if !target.iter().all(|v| v.is_finite()) {
            return IkSolution {
                angles: [0.0, 0.0, 0.0],
                clamped: true,
            };
        }
        let s = self.side[leg];
        let d = self.hip_offset;
        let h = self.hip[leg];
        let v = [target[0] - h[0], target[1] - h[1], target[2] - h[2]];
        let mut clamped = false;

        // Hip roll: in the y-z plane the foot sits at distance r from the roll axis, of which d
        // is the fixed sideways offset and the rest, -zl, lies along the leg.
        let mut r = v[1].hypot(v[2]);
        let (mut vy, mut vz) = (v[1], v[2]);
        let r_min = d + 1e-9;
        if r < r_min {
            // Too close to the roll axis: push the target straight down to the minimum.
            clamped = true;
            if r < 1e-12 {
                vy = 0.0;
                vz = -r_min;
            } else {
                vy *= r_min / r;
                vz *= r_min / r;
            }
            r = r_min;
        }
        let zl = -(r * r - d * d).max(0.0).sqrt();
        let a = wrap(vz.atan2(vy) - zl.atan2(s * d));

        // Hip pitch and knee: a planar two-link leg reaching (x, zl) in the leg plane, written as
        // (X, Z) = (-x, -zl) with angles measured from +Z towards +X.
        let mut big_x = -v[0];
        let mut big_z = -zl;
        let mut dist = big_x.hypot(big_z);
        let lo = self.min_reach() + 1e-9;
        let hi = self.max_reach();
        let want = dist.clamp(lo, hi);
        if (want - dist).abs() > 1e-12 {
            clamped = true;
            if dist < 1e-12 {
                big_x = 0.0;
                big_z = want;
            } else {
                big_x *= want / dist;
                big_z *= want / dist;
            }
            dist = want;
        }
        let (l1, l2) = (self.upper, self.lower);
        let cos_c = ((dist * dist - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let c = cos_c.acos();
        let gamma = big_x.atan2(big_z);
        let beta = (l2 * c.sin()).atan2(l1 + l2 * c.cos());
        let b = wrap(gamma - beta);
        IkSolution {
            angles: [a, b, c],
            clamped,
        }
    }

    /// The foot target of the standing pose of `leg`: below the hip-pitch joint, the hip axes
    /// `stance_height` above the ground, m (body frame).
    pub fn standing_foot(&self, leg: usize, stance_height: f64) -> Vec3 {
        let h = self.hip[leg];
        [
            h[0],
            h[1] + self.side[leg] * self.hip_offset,
            -(stance_height - self.foot_radius),
        ]
    }

    /// The standing pose of all legs (hips at `stance_height` above the ground), rad.
    pub fn standing_pose(&self, stance_height: f64) -> [f64; SERVO_COUNT] {
        let mut q = [0.0; SERVO_COUNT];
        for leg in 0..4 {
            let sol = self.inverse(leg, self.standing_foot(leg, stance_height));
            q[leg_joints(leg)].copy_from_slice(&sol.angles);
        }
        q
    }
}

/// Wrap an angle to (-pi, pi].
fn wrap(angle: f64) -> f64 {
    let mut a = angle % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// The servo calibration of all twelve joints, indexed by joint (3 * leg + joint), with the
/// channel of each, and the servos' accepted pulse range.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoMap {
    /// Calibration per joint index.
    pub joints: [ServoCalibration; SERVO_COUNT],
    /// Shortest pulse a servo accepts, µs.
    pub pulse_min_us: f64,
    /// Longest pulse a servo accepts, µs.
    pub pulse_max_us: f64,
}

/// Why a servo map cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ServoMapError {
    /// The robot description lacks the calibration of a joint (a validated description never
    /// does).
    #[error("servo map: no calibration for leg {leg:?} joint {joint:?}")]
    Missing {
        /// The leg.
        leg: Leg,
        /// The joint.
        joint: Joint,
    },
}

impl ServoMap {
    /// The map of a (validated) robot description.
    pub fn new(robot: &RobotConfig) -> Result<Self, ServoMapError> {
        let mut joints: Vec<ServoCalibration> = Vec::with_capacity(SERVO_COUNT);
        for leg in Leg::ALL {
            for joint in Joint::ALL {
                let cal = robot
                    .servo(leg, joint)
                    .ok_or(ServoMapError::Missing { leg, joint })?;
                joints.push(cal.clone());
            }
        }
        let joints: [ServoCalibration; SERVO_COUNT] =
            joints.try_into().map_err(|_| ServoMapError::Missing {
                leg: Leg::FL,
                joint: Joint::HipRoll,
            })?;
        Ok(Self {
            joints,
            pulse_min_us: robot.servo_model.pulse_min_us,
            pulse_max_us: robot.servo_model.pulse_max_us,
        })
    }

    /// Clamp `angle` of joint `j` to its limits; a NaN angle becomes the neutral angle clamped
    /// to the limits.
    pub fn clamp_angle(&self, j: usize, angle: f64) -> f64 {
        let cal = &self.joints[j];
        let a = if angle.is_nan() {
            cal.neutral_rad
        } else {
            angle
        };
        a.clamp(cal.min_rad, cal.max_rad)
    }

    /// Pulse width of joint `j` at `angle`, µs: the angle is clamped to the joint limits and the
    /// pulse to the servo range, so the result is always a pulse the servo accepts.
    pub fn pulse_us(&self, j: usize, angle: f64) -> f64 {
        let cal = &self.joints[j];
        let a = self.clamp_angle(j, angle);
        let p = cal.neutral_us + f64::from(cal.direction) * cal.us_per_rad * (a - cal.neutral_rad);
        p.clamp(self.pulse_min_us, self.pulse_max_us)
    }

    /// [`ServoMap::pulse_us`] rounded to whole microseconds for the wire.
    pub fn pulse_us_u16(&self, j: usize, angle: f64) -> u16 {
        // The pulse is within the servo range (400..=2600 µs by validation), so it fits u16.
        self.pulse_us(j, angle).round() as u16
    }

    /// The joint angle a servo turns to for `pulse_us`, rad (the inverse of
    /// [`ServoMap::pulse_us`]; the pulse is first clamped to the servo range).
    pub fn angle_rad(&self, j: usize, pulse_us: f64) -> f64 {
        let cal = &self.joints[j];
        let p = if pulse_us.is_nan() {
            cal.neutral_us
        } else {
            pulse_us.clamp(self.pulse_min_us, self.pulse_max_us)
        };
        cal.neutral_rad + (p - cal.neutral_us) / (f64::from(cal.direction) * cal.us_per_rad)
    }

    /// The channel of joint `j` in the command frame.
    pub fn channel(&self, j: usize) -> usize {
        usize::from(self.joints[j].channel)
    }

    /// The pulses of a command frame (indexed by channel) for 12 joint angles (indexed by joint).
    pub fn pulses_for(&self, angles: &[f64; SERVO_COUNT]) -> [u16; SERVO_COUNT] {
        let mut pulses = [0u16; SERVO_COUNT];
        for (j, a) in angles.iter().enumerate() {
            pulses[self.channel(j)] = self.pulse_us_u16(j, *a);
        }
        pulses
    }

    /// The joint angles (indexed by joint) that the pulses of a command frame (indexed by
    /// channel) ask for.
    pub fn angles_for(&self, pulses: &[u16; SERVO_COUNT]) -> [f64; SERVO_COUNT] {
        let mut angles = [0.0; SERVO_COUNT];
        for (j, a) in angles.iter_mut().enumerate() {
            *a = self.angle_rad(j, f64::from(pulses[self.channel(j)]));
        }
        angles
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> RobotConfig {
        RobotConfig::embedded_default().unwrap()
    }

    fn dist(a: Vec3, b: Vec3) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    #[test]
    fn ik_then_fk_returns_the_target_over_the_workspace() {
        let geo = Geometry::new(&robot());
        let mut checked = 0;
        for leg in 0..4 {
            let h = geo.hip[leg];
            let s = geo.side[leg];
            for ix in -6..=6 {
                for iy in -4..=4 {
                    for iz in 1..=12 {
                        let target = [
                            h[0] + 0.04 * f64::from(ix),
                            h[1] + s * geo.hip_offset + 0.02 * f64::from(iy),
                            -0.045 * f64::from(iz),
                        ];
                        let sol = geo.inverse(leg, target);
                        if sol.clamped {
                            continue;
                        }
                        let back = geo.foot_position(leg, sol.angles);
                        assert!(
                            dist(back, target) < 1e-6,
                            "leg {leg} target {target:?} -> {:?} -> {back:?}",
                            sol.angles
                        );
                        assert!(sol.angles[2] >= 0.0, "knee forward");
                        checked += 1;
                    }
                }
            }
        }
        assert!(
            checked > 2000,
            "the grid covers the workspace ({checked} points)"
        );
    }

    #[test]
    fn unreachable_targets_are_clamped_never_nan() {
        let geo = Geometry::new(&robot());
        let far = [0.19, 0.18, -5.0];
        let sol = geo.inverse(0, far);
        assert!(sol.clamped);
        assert!(sol.angles.iter().all(|a| a.is_finite()));
        let foot = geo.foot_position(0, sol.angles);
        // On the edge of the workspace: the leg straight.
        assert!((sol.angles[2]).abs() < 1e-3, "{:?}", sol.angles);
        assert!(foot[2] < -0.5);
        for bad in [
            [f64::NAN, 0.0, 0.0],
            [0.0, f64::INFINITY, 0.0],
            [0.19, 0.13, 0.0], // on the roll axis
            [0.19, 0.18, 0.0], // at the hip-pitch joint
        ] {
            let sol = geo.inverse(0, bad);
            assert!(sol.clamped, "{bad:?}");
            assert!(sol.angles.iter().all(|a| a.is_finite()), "{bad:?}");
        }
    }

    #[test]
    fn standing_pose_puts_the_hips_at_stance_height() {
        let r = robot();
        let geo = Geometry::new(&r);
        let q = geo.standing_pose(r.controller.stance_height_m);
        for leg in 0..4 {
            let angles: LegAngles = std::array::from_fn(|k| q[joint_at(leg, k)]);
            let foot = geo.foot_position(leg, angles);
            assert!((foot[2] + r.controller.stance_height_m - geo.foot_radius).abs() < 1e-9);
            assert!(angles[0].abs() < 1e-9, "no roll standing");
            assert!(
                angles[1] < 0.0 && angles[2] > 0.0,
                "knee forward: {angles:?}"
            );
        }
    }

    #[test]
    fn servo_mapping_round_trips_and_stays_in_range() {
        let r = robot();
        let map = ServoMap::new(&r).unwrap();
        for j in 0..SERVO_COUNT {
            let cal = &map.joints[j];
            for k in 0..=20 {
                let a = cal.min_rad + (cal.max_rad - cal.min_rad) * f64::from(k) / 20.0;
                let p = map.pulse_us(j, a);
                assert!((map.angle_rad(j, p) - a).abs() < 1e-9);
            }
            for a in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -100.0, 100.0] {
                let p = map.pulse_us(j, a);
                assert!(
                    (map.pulse_min_us..=map.pulse_max_us).contains(&p),
                    "{a} -> {p}"
                );
                let lo = map
                    .pulse_us(j, cal.min_rad)
                    .min(map.pulse_us(j, cal.max_rad));
                let hi = map
                    .pulse_us(j, cal.min_rad)
                    .max(map.pulse_us(j, cal.max_rad));
                assert!(
                    (lo..=hi).contains(&p),
                    "{a} -> {p} outside the joint's calibrated range"
                );
            }
        }
        let q = Geometry::new(&r).standing_pose(r.controller.stance_height_m);
        let pulses = map.pulses_for(&q);
        let back = map.angles_for(&pulses);
        for j in 0..SERVO_COUNT {
            // One microsecond of rounding is 1/636.6 rad.
            assert!((back[j] - q[j]).abs() < 1.0 / 636.0, "joint {j}");
        }
    }
}
