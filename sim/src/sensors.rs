//! The simulated sensors: an MPU6050-class IMU and an HX711-class strain-gauge ADC, sampled at
//! their own rates with noise, bias and quantisation, from a seeded generator.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use slimdog_config::{GRAVITY_M_S2, GaugeConfig, ImuConfig};

use crate::model::World;

/// The HX711's output range: 24-bit two's complement.
const HX711_MAX: f64 = 8_388_607.0;

/// The latest raw readings and whether each is new since the last sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Readings {
    /// Accelerometer, body x/y/z, counts.
    pub accel_raw: [i16; 3],
    /// Gyroscope, body x/y/z, counts.
    pub gyro_raw: [i16; 3],
    /// Gauge, counts.
    pub gauge_raw: i32,
    /// An IMU sample was taken since the last [`Sensors::take`].
    pub imu_new: bool,
    /// A gauge sample was taken since the last [`Sensors::take`].
    pub gauge_new: bool,
}

/// Both sensors.
#[derive(Debug, Clone)]
pub struct Sensors {
    rng: ChaCha8Rng,
    imu: ImuConfig,
    gauge: GaugeConfig,
    accel_bias: [f64; 3],
    gyro_bias: [f64; 3],
    imu_period_s: f64,
    gauge_period_s: f64,
    next_imu_s: f64,
    next_gauge_s: f64,
    readings: Readings,
}

/// A normal sample with standard deviation `std`.
fn gauss(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    let z: f64 = rng.sample(StandardNormal);
    std * z
}

fn to_i16(v: f64) -> i16 {
    v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

impl Sensors {
    /// Sensors with the configured noise; `seed` fixes the biases and every noise sample.
    pub fn new(imu: &ImuConfig, gauge: &GaugeConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (ab, gb) = (imu.accel_bias_m_s2, imu.gyro_bias_rad_s);
        let accel_bias = [
            gauss(&mut rng, ab),
            gauss(&mut rng, ab),
            gauss(&mut rng, ab),
        ];
        let gyro_bias = [
            gauss(&mut rng, gb),
            gauss(&mut rng, gb),
            gauss(&mut rng, gb),
        ];
        Self {
            rng,
            imu: imu.clone(),
            gauge: gauge.clone(),
            accel_bias,
            gyro_bias,
            imu_period_s: 1.0 / imu.sample_rate_hz,
            gauge_period_s: 1.0 / gauge.sample_rate_hz,
            next_imu_s: 0.0,
            next_gauge_s: 0.0,
            readings: Readings::default(),
        }
    }

    /// Take any samples that fall due by the world's current time.
    pub fn sample(&mut self, world: &World) {
        let t = world.time_s();
        if t + 1e-12 >= self.next_imu_s {
            self.sample_imu(world);
            while self.next_imu_s <= t + 1e-12 {
                self.next_imu_s += self.imu_period_s;
            }
        }
        if t + 1e-12 >= self.next_gauge_s {
            self.sample_gauge(world.rope().tension_n);
            while self.next_gauge_s <= t + 1e-12 {
                self.next_gauge_s += self.gauge_period_s;
            }
        }
    }

    fn sample_imu(&mut self, world: &World) {
        let state = world.body_state();
        // An accelerometer measures specific force: acceleration minus gravity.
        let a = state.acceleration;
        let specific = world.to_body_frame([a[0], a[1], a[2] + GRAVITY_M_S2]);
        let omega = world.to_body_frame(state.angular_velocity);
        let ka = self.imu.accel_counts_per_m_s2();
        let kg = self.imu.gyro_counts_per_rad_s();
        for i in 0..3 {
            let accel =
                specific[i] + self.accel_bias[i] + gauss(&mut self.rng, self.imu.accel_noise_m_s2);
            let gyro =
                omega[i] + self.gyro_bias[i] + gauss(&mut self.rng, self.imu.gyro_noise_rad_s);
            self.readings.accel_raw[i] = to_i16(accel * ka);
            self.readings.gyro_raw[i] = to_i16(gyro * kg);
        }
        self.readings.imu_new = true;
    }

    fn sample_gauge(&mut self, tension_n: f64) {
        let force = tension_n.clamp(0.0, self.gauge.full_scale_n);
        let noise = gauss(&mut self.rng, self.gauge.noise_counts);
        let counts = self.gauge.offset_counts + self.gauge.counts_per_newton * force + noise;
        self.readings.gauge_raw = counts.round().clamp(-HX711_MAX - 1.0, HX711_MAX) as i32;
        self.readings.gauge_new = true;
    }

    /// The latest readings, clearing the "new" flags (one call per sensor frame).
    pub fn take(&mut self) -> Readings {
        let out = self.readings;
        self.readings.imu_new = false;
        self.readings.gauge_new = false;
        out
    }

    /// The latest readings without clearing the flags.
    pub fn peek(&self) -> Readings {
        self.readings
    }
}
