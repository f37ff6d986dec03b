//! The robot description: `config/slimdog.toml`.
//!
//! Units are in the key names (`_m`, `_kg`, `_rad`, `_us`, `_hz`, ...). Angles are radians,
//! lengths metres; the body frame is x forward, y left, z up.
//!
//! The schema is split by section: the body and legs (`body`), the servos and their calibration
//! (`servos`), the IMU, the gauge and their checks (`sensors`), the rig (`rig`), the serial link
//! (`serial`), the controller (`controller`), the simulation and the wear ledger (`sim`). The
//! shipped values that older descriptions fall back to are in `defaults`, the rules every
//! description must keep in `validate`.

mod body;
mod controller;
mod defaults;
mod rig;
mod sensors;
mod serial;
mod servos;
mod sim;
mod validate;

use serde::{Deserialize, Serialize};

use crate::bench::{BenchConfig, CalibrationRecord};
use crate::falls::FallsConfig;

pub use body::{LegGeometry, RobotBody};
pub use controller::ControllerConfig;
pub use rig::{MAX_ROPE_LINES, RigConfig, RopeConfig, RopeLine, StandingRopeLoad};
pub use sensors::{ChecksConfig, GaugeConfig, HX711_MAX_COUNTS, ImuConfig};
pub use serial::{SerialConfig, Transport, TransportUse};
pub use servos::{Joint, Leg, SERVO_COUNT, ServoCalibration, ServoModel};
pub use sim::{SimConfig, WearConfig};

/// Standard gravity in m/s², used to turn the robot's mass into its weight.
pub const GRAVITY_M_S2: f64 = 9.81;

/// Everything about the robot, its sensors, its rig and the programs that drive it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Masses and outer dimensions.
    pub robot: RobotBody,
    /// Leg geometry and segment masses.
    pub geometry: LegGeometry,
    /// The hobby servo model shared by all twelve joints.
    pub servo_model: ServoModel,
    /// Calibration of each of the twelve servos.
    pub servos: Vec<ServoCalibration>,
    /// The IMU (MPU6050-class).
    pub imu: ImuConfig,
    /// The strain gauge on the support (HX711-class ADC).
    pub gauge: GaugeConfig,
    /// The support rig: platform and elastic rope.
    pub rig: RigConfig,
    /// The serial link between the PC and the microcontroller.
    pub serial: SerialConfig,
    /// The 200 Hz controller.
    pub controller: ControllerConfig,
    /// The physics simulation of the robot.
    pub sim: SimConfig,
    /// The wear ledger's thresholds (a description written before the ledger, such as a run
    /// directory's copy, gets the shipped ones).
    #[serde(default = "WearConfig::shipped")]
    pub wear: WearConfig,
    /// The sensor checks of every trial (a description written before them gets the shipped
    /// ones).
    #[serde(default = "ChecksConfig::shipped")]
    pub checks: ChecksConfig,
    /// When a trial's robot has fallen, and how such a trial is scored (a description written
    /// before it gets the shipped one).
    #[serde(default = "FallsConfig::shipped")]
    pub falls: FallsConfig,
    /// The calibration bench (a description written before it gets the shipped one).
    #[serde(default = "BenchConfig::shipped")]
    pub bench: BenchConfig,
    /// What `slimdog calibrate` measured into this description, and when (None: never).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<CalibrationRecord>,
}

impl RobotConfig {
    /// The robot's weight, N.
    pub fn weight_n(&self) -> f64 {
        self.robot.total_mass_kg * GRAVITY_M_S2
    }

    /// Physics steps per control period (the simulator publishes its ground truth once per
    /// control period, so its step count advances by this much between two samples).
    pub fn physics_steps_per_period(&self) -> u64 {
        ((self.controller.period_s() / self.sim.physics_dt_s).round() as u64).max(1)
    }

    /// The calibration of the servo of `leg`/`joint`.
    pub fn servo(&self, leg: Leg, joint: Joint) -> Option<&ServoCalibration> {
        self.servos
            .iter()
            .find(|s| s.leg == leg && s.joint == joint)
    }
}
