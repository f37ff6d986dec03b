//! The calibration bench: how `slimdog calibrate` measures (`[bench]`), how the simulator models
//! the operator's hands on it, and the record a calibrated robot description carries of what was
//! measured and when (`[calibration]`).

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::validate::Check;

/// `[bench]`: the calibration's steps and waits, and the simulator's model of the operator who
/// holds the robot and hangs a test mass on the gauge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchConfig {
    /// One fine jog key press moves the servo's pulse by this much, µs (the calibration's
    /// resolution).
    pub jog_step_us: f64,
    /// One coarse jog key press, µs.
    pub jog_coarse_us: f64,
    /// Wait after the operator says the rig is ready, before averaging, s (the rope and the
    /// hands settle).
    pub settle_s: f64,
    /// Readings are averaged over this long for the gauge's tare and scale and the IMU's bias
    /// and level, s.
    pub average_s: f64,
    /// The known mass the calibration proposes to hang on the gauge, kg.
    pub test_mass_kg: f64,
    /// The simulator's operator holds the body level with its centre at this height, m.
    pub hold_height_m: f64,
    /// ... with the stiffness of a critically damped grip of this natural frequency, Hz.
    pub hold_natural_hz: f64,
    /// ... lifting it there from where it was over this long, s.
    pub hold_rise_s: f64,
}

impl BenchConfig {
    /// The shipped bench: the `[bench]` table of the embedded `config/slimdog.toml` (NaN,
    /// refused by the validation, if it could not be read: a broken build).
    pub fn shipped() -> Self {
        crate::shipped::shipped_table("bench").unwrap_or(Self {
            jog_step_us: f64::NAN,
            jog_coarse_us: f64::NAN,
            settle_s: f64::NAN,
            average_s: f64::NAN,
            test_mass_kg: f64::NAN,
            hold_height_m: f64::NAN,
            hold_natural_hz: f64::NAN,
            hold_rise_s: f64::NAN,
        })
    }

    pub(crate) fn validate(&self, check: &Check) -> Result<(), ConfigError> {
        check.within("bench.jog_step_us", self.jog_step_us, 1.0, 100.0)?;
        check.within(
            "bench.jog_coarse_us",
            self.jog_coarse_us,
            self.jog_step_us,
            500.0,
        )?;
        check.within("bench.settle_s", self.settle_s, 0.0, 60.0)?;
        check.within("bench.average_s", self.average_s, 0.1, 60.0)?;
        check.within("bench.test_mass_kg", self.test_mass_kg, 0.01, 50.0)?;
        check.within("bench.hold_height_m", self.hold_height_m, 0.05, 5.0)?;
        check.within("bench.hold_natural_hz", self.hold_natural_hz, 0.1, 20.0)?;
        check.within("bench.hold_rise_s", self.hold_rise_s, 0.0, 10.0)?;
        Ok(())
    }
}

/// `[calibration]`: what `slimdog calibrate` measured into this description, and when. A
/// description without it has the shipped placeholder numbers, or numbers written by hand.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationRecord {
    /// When, UTC, RFC 3339.
    pub date: String,
    /// What wrote it (`slimdog calibrate` and its version).
    pub tool: String,
    /// The port of the device it was measured on.
    pub port: String,
    /// What was measured, one entry a quantity (`servo FL.knee`, `gauge.offset_counts`, ...).
    pub measured: Vec<String>,
}
