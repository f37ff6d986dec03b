//! `[imu]`, `[gauge]` and `[checks]`: the IMU, the strain gauge and the sensor checks of every
//! trial.

use serde::{Deserialize, Serialize};

use super::GRAVITY_M_S2;

/// The IMU, an MPU6050-class part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    /// Output data rate, Hz (up to 1000).
    pub sample_rate_hz: f64,
    /// Accelerometer full scale, ±g: 2, 4, 8 or 16.
    pub accel_range_g: f64,
    /// Gyroscope full scale, ±°/s: 250, 500, 1000 or 2000.
    pub gyro_range_dps: f64,
    /// Bandwidth of the digital low-pass filter (DLPF_CFG), Hz: 260, 184, 94, 44, 21, 10 or 5.
    pub dlpf_hz: f64,
    /// White noise of each accelerometer axis (standard deviation), m/s².
    pub accel_noise_m_s2: f64,
    /// White noise of each gyro axis (standard deviation), rad/s.
    pub gyro_noise_rad_s: f64,
    /// Standard deviation of the constant accelerometer bias drawn per run, m/s².
    pub accel_bias_m_s2: f64,
    /// Standard deviation of the constant gyro bias drawn per run, rad/s.
    pub gyro_bias_rad_s: f64,
    /// This IMU's gyro reading at rest, body x/y/z, rad/s, as `slimdog calibrate` measured it:
    /// the controller subtracts it from every sample (0: not measured).
    #[serde(default)]
    pub gyro_offset_rad_s: [f64; 3],
    /// The roll and pitch the IMU reads while the body is level, rad (its mounting), as `slimdog
    /// calibrate` measured it: the controller's attitude is taken relative to it (0: not
    /// measured).
    #[serde(default)]
    pub level_rad: [f64; 2],
}

impl ImuConfig {
    /// Accelerometer sensitivity, counts per m/s² (16-bit over ±range).
    pub fn accel_counts_per_m_s2(&self) -> f64 {
        32768.0 / (self.accel_range_g * GRAVITY_M_S2)
    }

    /// Gyro sensitivity, counts per rad/s (16-bit over ±range).
    pub fn gyro_counts_per_rad_s(&self) -> f64 {
        32768.0 / self.gyro_range_dps.to_radians()
    }
}

/// The strain gauge between the platform and the rope, read by an HX711-class ADC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaugeConfig {
    /// Samples per second: 10 or 80 (the HX711's two rates).
    pub sample_rate_hz: f64,
    /// Counts per newton of rope tension.
    pub counts_per_newton: f64,
    /// Reading with no load (tare), counts.
    pub offset_counts: f64,
    /// Noise of one reading (standard deviation), counts.
    pub noise_counts: f64,
    /// Rated capacity of the load cell, N. The cell stays linear well past it (safe overload is
    /// typically 150 %); the reading is limited only by the HX711's 24-bit range, so a fall
    /// reads as the force it was. Readings above the rating are flagged by the tools.
    pub rated_capacity_n: f64,
}

impl GaugeConfig {
    /// The largest force the HX711 can report, N (its 24-bit range over the calibration).
    pub fn adc_range_n(&self) -> f64 {
        (HX711_MAX_COUNTS - self.offset_counts) / self.counts_per_newton
    }
}

/// The HX711's largest reading: 24-bit two's complement.
pub const HX711_MAX_COUNTS: f64 = 8_388_607.0;

/// The sensor checks of every trial: a trial whose IMU or gauge failed is not scored, and the
/// run stops saying which sensor and what to check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChecksConfig {
    /// Device time without a new IMU sample that counts as a silent IMU, s.
    pub imu_stale_s: f64,
    /// Device time without a new gauge sample that counts as a silent gauge, s.
    pub gauge_stale_s: f64,
    /// The least share of a trot's expected gauge samples (length x the sample rate) it must
    /// hold.
    pub gauge_min_sample_share: f64,
    /// Gauge samples in a row with the same raw value that count as a stuck gauge.
    pub gauge_stuck_samples: u32,
    /// Gauge samples in a row at the end of the ADC's range that count as saturated.
    pub gauge_saturated_samples: u32,
    /// The dead-gauge check runs in a trial's settle when standing there stretches the rope
    /// for at least this load, N ...
    pub gauge_dead_min_load_n: f64,
    /// ... and fails when the settle's mean reading is below this share of that load.
    pub gauge_dead_share: f64,
}
