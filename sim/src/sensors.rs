//! The simulated sensors: an MPU6050-class IMU and an HX711-class strain-gauge ADC, each at its
//! own rate with noise, bias and quantisation, from a seeded generator.
//!
//! - IMU: a sample every `1 / sample_rate_hz` (1 kHz) of device time, between physics steps
//!   too: the body's angular velocity and orientation are interpolated over the step, its
//!   acceleration is the step's. The digital low-pass filter (DLPF_CFG) is a first-order filter
//!   of the configured bandwidth run at the sample rate; noise and bias are added after it, as
//!   the data sheet's noise figures are for the filtered output.
//! - Gauge: the HX711 converts continuously; a reading is the mean force over its conversion
//!   period (1 / 80 s), offset and scaled, with noise, limited only by the ADC's 24 bits: a fall
//!   that the load cell feels is read as it was, past the cell's rated capacity too.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use slimdog_config::{GaugeConfig, ImuConfig};

use crate::physics::Physics;

/// The HX711's output range: 24-bit two's complement.
const HX711_MAX: f64 = slimdog_config::HX711_MAX_COUNTS;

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

/// One sample as taken, with its device time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sample {
    /// An IMU sample (raw counts).
    Imu {
        /// Device time, s.
        t_s: f64,
        /// Accelerometer counts.
        accel_raw: [i16; 3],
        /// Gyroscope counts.
        gyro_raw: [i16; 3],
    },
    /// A gauge conversion (raw counts).
    Gauge {
        /// Device time, s.
        t_s: f64,
        /// HX711 counts.
        gauge_raw: i32,
    },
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
    /// The DLPF's weight per sample and its state (specific force, angular rate; body frame).
    dlpf_alpha: f64,
    filtered: Option<([f64; 3], [f64; 3])>,
    /// The gauge's conversion: force summed over the physics steps since the last reading.
    gauge_sum_n: f64,
    gauge_steps: u32,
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
            dlpf_alpha: {
                let dt = 1.0 / imu.sample_rate_hz;
                let tau = 1.0 / (std::f64::consts::TAU * imu.dlpf_hz);
                dt / (tau + dt)
            },
            filtered: None,
            gauge_sum_n: 0.0,
            gauge_steps: 0,
            readings: Readings::default(),
        }
    }

    /// Restart both sensors' sampling grids at `t_s` (the start of a trial), so a trial's
    /// samples fall at the same phase of its clock whatever the trial before left.
    pub fn align(&mut self, t_s: f64) {
        self.next_imu_s = t_s;
        self.next_gauge_s = t_s + self.gauge_period_s;
        self.gauge_sum_n = 0.0;
        self.gauge_steps = 0;
    }

    /// Take the samples that fell due during the world's last physics step.
    pub fn sample(&mut self, world: &impl Physics) {
        self.sample_with(world, &mut |_| {});
    }

    /// [`Sensors::sample`], calling `each` with every sample taken and its device time (for a
    /// device that hands them to emulated chips at those times).
    pub fn sample_with(&mut self, world: &impl Physics, each: &mut dyn FnMut(Sample)) {
        let t = world.time_s();
        let t0 = t - world.dt();
        while self.next_imu_s <= t + 1e-12 {
            let frac = ((self.next_imu_s - t0) / world.dt()).clamp(0.0, 1.0);
            self.sample_imu(world, frac);
            each(Sample::Imu {
                t_s: self.next_imu_s,
                accel_raw: self.readings.accel_raw,
                gyro_raw: self.readings.gyro_raw,
            });
            self.next_imu_s += self.imu_period_s;
        }
        self.gauge_sum_n += world.rope().tension_n;
        self.gauge_steps += 1;
        if t + 1e-12 >= self.next_gauge_s {
            let mean = self.gauge_sum_n / f64::from(self.gauge_steps.max(1));
            self.sample_gauge(mean);
            each(Sample::Gauge {
                t_s: t,
                gauge_raw: self.readings.gauge_raw,
            });
            self.gauge_sum_n = 0.0;
            self.gauge_steps = 0;
            while self.next_gauge_s <= t + 1e-12 {
                self.next_gauge_s += self.gauge_period_s;
            }
        }
    }

    fn sample_imu(&mut self, world: &impl Physics, frac: f64) {
        // An accelerometer measures specific force: acceleration minus gravity.
        let (specific, omega) = world.imu_at(frac);
        let (accel, gyro) = match self.filtered {
            None => (specific, omega),
            Some((fa, fw)) => {
                let k = self.dlpf_alpha;
                (
                    [0, 1, 2].map(|i| fa[i] + k * (specific[i] - fa[i])),
                    [0, 1, 2].map(|i| fw[i] + k * (omega[i] - fw[i])),
                )
            }
        };
        self.filtered = Some((accel, gyro));
        let ka = self.imu.accel_counts_per_m_s2();
        let kg = self.imu.gyro_counts_per_rad_s();
        for i in 0..3 {
            let a = accel[i] + self.accel_bias[i] + gauss(&mut self.rng, self.imu.accel_noise_m_s2);
            let w = gyro[i] + self.gyro_bias[i] + gauss(&mut self.rng, self.imu.gyro_noise_rad_s);
            self.readings.accel_raw[i] = to_i16(a * ka);
            self.readings.gyro_raw[i] = to_i16(w * kg);
        }
        self.readings.imu_new = true;
    }

    fn sample_gauge(&mut self, force_n: f64) {
        // The hook only pulls; a load cell in tension reads no push.
        let force = force_n.max(0.0);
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
