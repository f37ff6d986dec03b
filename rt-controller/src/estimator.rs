//! The body's attitude from the accelerometer and gyro: a quaternion (Mahony) filter that holds
//! any orientation and learns the gyro's bias; roll and pitch with their rates for the stance
//! law, the up axis for the fall watch. A NaN, infinite or saturated sample is rejected and
//! counted; the estimate then holds.

use nalgebra::{UnitQuaternion, Vector3};
use slimdog_config::{GRAVITY_M_S2, ImuConfig, RobotConfig};

/// The body attitude the stance law uses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Attitude {
    /// Roll about body x, rad (positive: left side up).
    pub roll_rad: f64,
    /// Pitch about body y, rad (positive: nose down).
    pub pitch_rad: f64,
    /// Angular rate about body x, rad/s.
    pub roll_rate_rad_s: f64,
    /// Angular rate about body y, rad/s.
    pub pitch_rate_rad_s: f64,
}

/// One IMU sample in physical units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Specific force, body frame, m/s².
    pub accel_m_s2: [f64; 3],
    /// Angular rate, body frame, rad/s.
    pub gyro_rad_s: [f64; 3],
}

/// Converts raw MPU6050 counts to physical units and says whether any axis saturated.
#[derive(Debug, Clone, Copy)]
pub struct ImuScale {
    accel_per_count: f64,
    gyro_per_count: f64,
    /// The calibrated gyro reading at rest, rad/s (`imu.gyro_offset_rad_s`), subtracted.
    gyro_offset_rad_s: [f64; 3],
}

impl ImuScale {
    /// The scale of the configured ranges.
    pub fn new(imu: &ImuConfig) -> Self {
        Self {
            accel_per_count: 1.0 / imu.accel_counts_per_m_s2(),
            gyro_per_count: 1.0 / imu.gyro_counts_per_rad_s(),
            gyro_offset_rad_s: imu.gyro_offset_rad_s,
        }
    }

    /// Physical units of a raw sample, and whether any axis sits at the end of its range.
    pub fn convert(&self, accel_raw: [i16; 3], gyro_raw: [i16; 3]) -> (ImuSample, bool) {
        let saturated = accel_raw
            .iter()
            .chain(gyro_raw.iter())
            .any(|v| *v == i16::MAX || *v == i16::MIN);
        let mut s = ImuSample::default();
        for i in 0..3 {
            s.accel_m_s2[i] = f64::from(accel_raw[i]) * self.accel_per_count;
            s.gyro_rad_s[i] =
                f64::from(gyro_raw[i]) * self.gyro_per_count - self.gyro_offset_rad_s[i];
        }
        (s, saturated)
    }
}

/// Below this share of g off 1 g the accelerometer is taken as the gravity direction; beyond it
/// (a landing, a free fall, a shove) only the gyro is integrated.
const GRAVITY_TRUST_SHARE: f64 = 0.3;

/// The attitude filter: a Mahony filter on the unit quaternion (nalgebra), which holds any
/// orientation (a nose-over, the robot upside down on its rope), with an integral term that
/// learns the gyro's residual bias. The gyro is integrated for the fast part; the accelerometer,
/// low-passed, pulls the estimated gravity direction towards the measured one with time constant
/// `tau_s`. Roll and pitch are the quaternion's (Z-Y-X) angles, relative to the calibrated
/// level; the up axis' world z tells upright (1) from on its side (0) from inverted (< 0).
#[derive(Debug, Clone)]
pub struct Estimator {
    /// Proportional gain, 1/s (1 / `tau_s`).
    kp: f64,
    /// Integral gain, 1/s² (`kp` / the bias' time constant).
    ki: f64,
    /// The accelerometer's low-pass time constant, s (0: none).
    accel_tau_s: f64,
    /// Roll and pitch the IMU reads with the body level, rad (`imu.level_rad`).
    level: UnitQuaternion<f64>,
    /// Body to world.
    q: UnitQuaternion<f64>,
    /// The gyro's residual bias, rad/s.
    bias: Vector3<f64>,
    accel_lp: Vector3<f64>,
    rates: [f64; 2],
    initialised: bool,
    rejected: u64,
}

impl Estimator {
    /// A filter with time constant `tau_s` (the accelerometer's pull), learning the gyro bias
    /// over 30 s, with no low-pass on the accelerometer.
    pub fn new(tau_s: f64) -> Self {
        Self {
            kp: 1.0 / tau_s.max(1e-3),
            ki: 1.0 / tau_s.max(1e-3) / 30.0,
            accel_tau_s: 0.0,
            level: UnitQuaternion::identity(),
            q: UnitQuaternion::identity(),
            bias: Vector3::zeros(),
            accel_lp: Vector3::zeros(),
            rates: [0.0; 2],
            initialised: false,
            rejected: 0,
        }
    }

    /// The filter of `robot`'s controller: `attitude_filter_tau_s`, `gyro_bias_tau_s`,
    /// `accel_lowpass_s`, and its IMU's calibrated level.
    pub fn for_robot(robot: &RobotConfig) -> Self {
        let c = &robot.controller;
        let mut e = Self::new(c.attitude_filter_tau_s).with_level(robot.imu.level_rad);
        e.ki = e.kp / c.gyro_bias_tau_s.max(1e-3);
        e.accel_tau_s = c.accel_lowpass_s.max(0.0);
        e
    }

    /// The IMU reads `level_rad` (roll, pitch) with the body level (its mounting, as
    /// calibrated): the attitude is told relative to it.
    pub fn with_level(mut self, level_rad: [f64; 2]) -> Self {
        self.level = UnitQuaternion::from_euler_angles(level_rad[0], level_rad[1], 0.0);
        self
    }

    /// The body's orientation (body to world), relative to the calibrated level.
    fn body(&self) -> UnitQuaternion<f64> {
        self.q * self.level.inverse()
    }

    /// The current estimate (the body's, relative to the calibrated level).
    pub fn attitude(&self) -> Attitude {
        let (roll, pitch, _) = self.body().euler_angles();
        Attitude {
            roll_rad: roll,
            pitch_rad: pitch,
            roll_rate_rad_s: self.rates[0],
            pitch_rate_rad_s: self.rates[1],
        }
    }

    /// The world z of the body's up axis: 1 upright, 0 on its side, below 0 upside down.
    pub fn up_z(&self) -> f64 {
        (self.body() * Vector3::z()).z
    }

    /// The body's tilt from upright, rad (0..π).
    pub fn tilt_rad(&self) -> f64 {
        self.up_z().clamp(-1.0, 1.0).acos()
    }

    /// The gyro bias learnt so far, rad/s.
    pub fn gyro_bias_rad_s(&self) -> [f64; 3] {
        [self.bias.x, self.bias.y, self.bias.z]
    }

    /// Take the attitude afresh from the next sample's gravity direction (the gyro bias learnt
    /// is kept): the robot has just been stood up (a trial starts).
    pub fn reacquire(&mut self) {
        self.initialised = false;
    }

    /// Samples rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Update with a sample `dt_s` after the previous one. Returns false (and counts) when the
    /// sample is rejected: any non-finite value, or `saturated`.
    pub fn update(&mut self, sample: &ImuSample, saturated: bool, dt_s: f64) -> bool {
        let finite = sample
            .accel_m_s2
            .iter()
            .chain(sample.gyro_rad_s.iter())
            .all(|v| v.is_finite());
        if !finite || saturated || !dt_s.is_finite() || dt_s < 0.0 {
            self.rejected += 1;
            return false;
        }
        let a = Vector3::from(sample.accel_m_s2);
        let w = Vector3::from(sample.gyro_rad_s);
        if !self.initialised {
            // The first sample with a gravity direction sets the attitude.
            if a.norm() > 1e-3 {
                let roll = a.y.atan2(a.z);
                let pitch = (-a.x).atan2(a.y.hypot(a.z));
                self.q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
                self.accel_lp = a;
                self.initialised = true;
            }
            let r = w - self.bias;
            self.rates = [r.x, r.y];
            return true;
        }
        let k = if self.accel_tau_s > 0.0 {
            dt_s / (self.accel_tau_s + dt_s)
        } else {
            1.0
        };
        self.accel_lp += k * (a - self.accel_lp);
        let mut omega = w - self.bias;
        self.rates = [omega.x, omega.y];
        let n = self.accel_lp.norm();
        if (n / GRAVITY_M_S2 - 1.0).abs() < GRAVITY_TRUST_SHARE {
            // Measured against estimated up, both in the body frame.
            let measured = self.accel_lp / n;
            let estimated = self.q.inverse() * Vector3::z();
            // The rotation that takes the estimate to the measurement, as an axis times its
            // angle (|measured x estimated| is only its sine: it vanishes at 180 deg, where a
            // righted robot's estimate would stay upside down; any axis across then).
            let cross = measured.cross(&estimated);
            let sin = cross.norm();
            let angle = sin.atan2(measured.dot(&estimated));
            let axis = if sin > 1e-9 {
                cross / sin
            } else if angle > 1.0 {
                let across = if measured.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                };
                measured.cross(&across).normalize()
            } else {
                Vector3::zeros()
            };
            let e = axis * angle;
            omega += self.kp * e;
            self.bias -= self.ki * e * dt_s;
        }
        self.q *= UnitQuaternion::from_scaled_axis(omega * dt_s);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = slimdog_config::GRAVITY_M_S2;

    fn tilted(roll: f64, pitch: f64) -> ImuSample {
        // Specific force of a body at rest with this roll and pitch.
        ImuSample {
            accel_m_s2: [
                -G * pitch.sin(),
                G * pitch.cos() * roll.sin(),
                G * pitch.cos() * roll.cos(),
            ],
            gyro_rad_s: [0.0; 3],
        }
    }

    #[test]
    fn converges_to_the_gravity_direction() {
        let mut e = Estimator::new(0.5);
        e.update(&tilted(0.0, 0.0), false, 0.005);
        // 60 s: the attitude follows within a few tau; the bias the first error wound up
        // decays over the bias' own 30 s.
        for _ in 0..12_000 {
            e.update(&tilted(0.1, -0.05), false, 0.005);
        }
        let a = e.attitude();
        assert!((a.roll_rad - 0.1).abs() < 1e-3, "{a:?}");
        assert!((a.pitch_rad + 0.05).abs() < 1e-3, "{a:?}");
    }

    #[test]
    fn follows_the_gyro_fast() {
        let mut e = Estimator::new(0.5);
        e.update(&tilted(0.0, 0.0), false, 0.005);
        let mut s = tilted(0.0, 0.0);
        s.gyro_rad_s = [1.0, 0.0, 0.0];
        for _ in 0..20 {
            e.update(&s, false, 0.005);
        }
        // 0.1 s at 1 rad/s, the accelerometer (still level) pulling back a little.
        let a = e.attitude();
        assert!(a.roll_rad > 0.09 && a.roll_rad < 0.1, "{a:?}");
        assert!((a.roll_rate_rad_s - 1.0).abs() < 1e-3, "{a:?}");
    }

    #[test]
    fn nan_and_saturated_samples_are_rejected() {
        let mut e = Estimator::new(0.5);
        e.update(&tilted(0.2, 0.0), false, 0.005);
        let before = e.attitude();
        let mut bad = tilted(0.0, 0.0);
        bad.gyro_rad_s[1] = f64::NAN;
        assert!(!e.update(&bad, false, 0.005));
        assert!(!e.update(&tilted(0.0, 0.0), true, 0.005));
        assert_eq!(e.attitude(), before);
        assert_eq!(e.rejected(), 2);
    }

    #[test]
    fn the_calibrated_level_and_gyro_offset_are_taken_off() {
        // The IMU is mounted 0.03 rad rolled and -0.02 rad pitched: on a level body it reads
        // that; with its level calibrated the body reads level.
        let mut e = Estimator::new(0.5).with_level([0.03, -0.02]);
        for _ in 0..2000 {
            e.update(&tilted(0.03, -0.02), false, 0.005);
        }
        let a = e.attitude();
        assert!(a.roll_rad.abs() < 1e-3 && a.pitch_rad.abs() < 1e-3, "{a:?}");
        let mut imu = slimdog_config::RobotConfig::embedded_default()
            .expect("the shipped robot")
            .imu;
        let raw = [100i16, -50, 7];
        let (plain, _) = ImuScale::new(&imu).convert([0, 0, 8192], raw);
        imu.gyro_offset_rad_s = [0.01, -0.02, 0.0];
        let (offset, _) = ImuScale::new(&imu).convert([0, 0, 8192], raw);
        for k in 0..3 {
            let d = plain.gyro_rad_s[k] - offset.gyro_rad_s[k];
            assert!(
                (d - imu.gyro_offset_rad_s[k]).abs() < 1e-12,
                "axis {k}: {d}"
            );
        }
    }

    #[test]
    fn any_orientation_is_held_a_nose_over_and_upside_down() {
        // Turned about y at 1 rad/s for 3 s (172 deg, past a nose-over, nearly on its back),
        // the accelerometer telling the same: the up axis goes through 0 to -1, no clamp at 90 deg.
        let mut e = Estimator::new(0.5);
        e.update(&tilted(0.0, 0.0), false, 0.005);
        let mut seen = Vec::new();
        for k in 1..=600 {
            let th = f64::from(k) * 0.005;
            let s = ImuSample {
                accel_m_s2: [-G * th.sin(), 0.0, G * th.cos()],
                gyro_rad_s: [0.0, 1.0, 0.0],
            };
            e.update(&s, false, 0.005);
            seen.push((th, e.up_z()));
        }
        for (th, up) in seen.iter().step_by(20) {
            assert!((up - th.cos()).abs() < 0.02, "at {th:.2} rad: up_z {up:.3}");
        }
        assert!(e.up_z() < -0.98, "{}", e.up_z());
        assert!((e.tilt_rad() - 3.0).abs() < 0.03, "{}", e.tilt_rad());
    }

    #[test]
    fn a_gyro_bias_is_learnt_and_the_attitude_does_not_drift() {
        // Level and still, the gyro reading 0.02 rad/s about x: without the bias term the roll
        // would settle at kp^-1 x 0.02 = 0.01 rad; learnt, it goes to 0.
        let mut e = Estimator::new(0.5);
        let mut s = tilted(0.0, 0.0);
        s.gyro_rad_s = [0.02, 0.0, 0.0];
        for _ in 0..(200 * 180) {
            e.update(&s, false, 0.005);
        }
        let b = e.gyro_bias_rad_s();
        assert!((b[0] - 0.02).abs() < 5e-4, "{b:?}");
        assert!(e.attitude().roll_rad.abs() < 1e-3, "{:?}", e.attitude());
    }
}
