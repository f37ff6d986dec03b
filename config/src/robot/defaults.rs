//! The shipped values a robot description written before a key or a table gets: each read from
//! the embedded `config/slimdog.toml` (NaN or an out-of-range number, which the validation
//! refuses, only in a broken build).

use crate::shipped::shipped_table;

use super::{ChecksConfig, ControllerConfig, SerialConfig, WearConfig};

/// A key of the shipped `[controller]` table, for a description written before it (NaN, which
/// the validation refuses, only in a broken build).
fn shipped_controller(key: fn(&ControllerConfig) -> f64) -> f64 {
    shipped_table::<ControllerConfig>("controller").map_or(f64::NAN, |c| key(&c))
}

pub(super) fn shipped_rest_height_m() -> f64 {
    shipped_controller(|c| c.rest_height_m)
}

pub(super) fn shipped_soft_start_hold_s() -> f64 {
    shipped_controller(|c| c.soft_start_hold_s)
}

pub(super) fn shipped_soft_start_ramp_s() -> f64 {
    shipped_controller(|c| c.soft_start_ramp_s)
}

pub(super) fn shipped_gyro_bias_tau_s() -> f64 {
    shipped_controller(|c| c.gyro_bias_tau_s)
}

pub(super) fn shipped_accel_lowpass_s() -> f64 {
    shipped_controller(|c| c.accel_lowpass_s)
}

pub(super) fn shipped_soft_start_leg_interval_s() -> f64 {
    shipped_controller(|c| c.soft_start_leg_interval_s)
}

pub(super) fn shipped_lockstep_patience_s() -> f64 {
    shipped_controller(|c| c.lockstep_patience_s)
}

pub(super) fn shipped_mega_usb_settle_ms() -> u64 {
    shipped_table::<SerialConfig>("serial").map_or(u64::MAX, |s| s.mega_usb_settle_ms)
}

pub(super) fn shipped_mega_usb_answer_lag_periods() -> u32 {
    shipped_table::<SerialConfig>("serial").map_or(u32::MAX, |s| s.mega_usb_answer_lag_periods)
}

impl ChecksConfig {
    /// The shipped checks: the `[checks]` table of the embedded `config/slimdog.toml`.
    pub fn shipped() -> Self {
        shipped_table("checks").unwrap_or(Self {
            imu_stale_s: f64::NAN,
            gauge_stale_s: f64::NAN,
            gauge_min_sample_share: f64::NAN,
            gauge_stuck_samples: 0,
            gauge_saturated_samples: 0,
            gauge_dead_min_load_n: f64::NAN,
            gauge_dead_share: f64::NAN,
        })
    }
}

impl WearConfig {
    /// The shipped thresholds: the `[wear]` table of the embedded `config/slimdog.toml` (NaN,
    /// refused by the validation, if that table could not be read: a broken build).
    pub fn shipped() -> Self {
        shipped_table("wear").unwrap_or(Self {
            fall_tilt_deg: f64::NAN,
            fall_recovery_s: f64::NAN,
            impact_threshold_n: f64::NAN,
            joint_limit_band_rad: f64::NAN,
        })
    }
}
