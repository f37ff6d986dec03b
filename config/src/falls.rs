//! `[falls]`: when the controller calls a trial's robot fallen, from what a real robot has (its
//! IMU's attitude, the gauge, its own stance corrections), and how a fallen trial is scored.

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::validate::Check;

/// How a trial in which the robot fell is run and scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FallPolicy {
    /// The fall ends the trot; the paper's fitness over the whole trot window, the time after
    /// the fall counted as the rope carrying all of the weight (a collapsed robot carries
    /// nothing of itself): a fall never scores above standing.
    FallenCarriesNothing,
    /// The paper read literally: the trot goes on whatever the robot does, and the gauge alone
    /// scores it (falls are still detected and logged, not acted on).
    PaperLiteral,
}

impl FallPolicy {
    /// Its name in the files.
    pub fn name(self) -> &'static str {
        match self {
            FallPolicy::FallenCarriesNothing => "fallen-carries-nothing",
            FallPolicy::PaperLiteral => "paper-literal",
        }
    }
}

/// `[falls]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FallsConfig {
    /// What a fall does to the trial.
    pub policy: FallPolicy,
    /// A fall: the body tilted more than this from upright, deg ...
    pub tilt_deg: f64,
    /// ... for this long, s.
    pub tilt_s: f64,
    /// A fall: the body's up axis below the horizon by more than this (its world z under
    /// minus this), ...
    pub inverted_up_z: f64,
    /// ... for this long, s.
    pub inverted_s: f64,
    /// A fall: the rope holding more than this share of the weight ...
    pub rope_share: f64,
    /// ... for this long, s, at a support where the robot standing puts less than half of that
    /// on it.
    pub rope_s: f64,
    /// A fall: a stance correction (pitch or roll) held at its bound
    /// (`controller.max_attitude_correction_rad`) for this long, s, ...
    pub saturated_s: f64,
    /// ... while the body is tilted by more than this, deg (pinned corrections on an upright
    /// body are large gains, not a fall).
    pub saturated_tilt_deg: f64,
}

impl FallsConfig {
    /// The shipped thresholds: the `[falls]` table of the embedded `config/slimdog.toml` (NaN,
    /// refused by the validation, if it could not be read: a broken build).
    pub fn shipped() -> Self {
        crate::shipped::shipped_table("falls").unwrap_or(Self {
            policy: FallPolicy::FallenCarriesNothing,
            tilt_deg: f64::NAN,
            tilt_s: f64::NAN,
            inverted_up_z: f64::NAN,
            inverted_s: f64::NAN,
            rope_share: f64::NAN,
            rope_s: f64::NAN,
            saturated_s: f64::NAN,
            saturated_tilt_deg: f64::NAN,
        })
    }

    pub(crate) fn validate(&self, check: &Check) -> Result<(), ConfigError> {
        check.within("falls.tilt_deg", self.tilt_deg, 5.0, 90.0)?;
        check.within("falls.tilt_s", self.tilt_s, 0.0, 15.0)?;
        check.within("falls.inverted_up_z", self.inverted_up_z, 0.0, 1.0)?;
        check.within("falls.inverted_s", self.inverted_s, 0.0, 15.0)?;
        check.within("falls.rope_share", self.rope_share, 0.1, 1.5)?;
        check.within("falls.rope_s", self.rope_s, 0.0, 15.0)?;
        check.within("falls.saturated_s", self.saturated_s, 0.0, 15.0)?;
        check.within(
            "falls.saturated_tilt_deg",
            self.saturated_tilt_deg,
            0.0,
            90.0,
        )?;
        Ok(())
    }
}
