//! Roll and pitch with their rates from the accelerometer and gyro: a complementary filter
//! (gyro integration for the fast part, the gravity direction from the accelerometer for the
//! slow part). A NaN, infinite or saturated sample is rejected and counted; the estimate then
//! holds.

use slimdog_config::ImuConfig;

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
}

impl ImuScale {
    /// The scale of the configured ranges.
    pub fn new(imu: &ImuConfig) -> Self {
        Self {
            accel_per_count: 1.0 / imu.accel_counts_per_m_s2(),
            gyro_per_count: 1.0 / imu.gyro_counts_per_rad_s(),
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
            s.gyro_rad_s[i] = f64::from(gyro_raw[i]) * self.gyro_per_count;
        }
        (s, saturated)
    }
}

/// The complementary filter.
#[derive(Debug, Clone)]
pub struct Estimator {
    tau_s: f64,
    attitude: Attitude,
    initialised: bool,
    rejected: u64,
}

impl Estimator {
    /// A filter with time constant `tau_s` (the accelerometer's weight per step is dt / (tau + dt)).
    pub fn new(tau_s: f64) -> Self {
        Self {
            tau_s,
            attitude: Attitude::default(),
            initialised: false,
            rejected: 0,
        }
    }

    /// The current estimate.
    pub fn attitude(&self) -> Attitude {
        self.attitude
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
        let [ax, ay, az] = sample.accel_m_s2;
        let norm = (ax * ax + ay * ay + az * az).sqrt();
        if !finite || saturated || !dt_s.is_finite() || dt_s < 0.0 {
            self.rejected += 1;
            return false;
        }
        let [gx, gy, gz] = sample.gyro_rad_s;
        self.attitude.roll_rate_rad_s = gx;
        self.attitude.pitch_rate_rad_s = gy;
        // With no usable gravity direction (free fall) only the gyro is integrated.
        let gravity_ok = norm > 1e-3;
        let roll_acc = ay.atan2(az);
        let pitch_acc = (-ax).atan2(ay.hypot(az));
        if !self.initialised {
            if gravity_ok {
                self.attitude.roll_rad = roll_acc;
                self.attitude.pitch_rad = pitch_acc;
                self.initialised = true;
            }
            return true;
        }
        let (roll, pitch) = (self.attitude.roll_rad, self.attitude.pitch_rad);
        // Euler-angle rates from body rates (roll-pitch-yaw).
        let tan_p = pitch.tan().clamp(-50.0, 50.0);
        let roll_dot = gx + (roll.sin() * gy + roll.cos() * gz) * tan_p;
        let pitch_dot = roll.cos() * gy - roll.sin() * gz;
        let mut r = roll + roll_dot * dt_s;
        let mut p = pitch + pitch_dot * dt_s;
        if gravity_ok {
            let w = dt_s / (self.tau_s + dt_s);
            r += w * wrap(roll_acc - r);
            p += w * (pitch_acc - p);
        }
        self.attitude.roll_rad = wrap(r);
        self.attitude.pitch_rad =
            p.clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
        true
    }
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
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
        for _ in 0..2000 {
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
        assert_eq!(a.roll_rate_rad_s, 1.0);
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
}
