//! `[servo_model]` and `[[servos]]`: the hobby servo shared by every joint, which leg and joint
//! each servo drives, and each servo's pulse <-> angle calibration.

use serde::{Deserialize, Serialize};

/// The hobby position servo (35 kg·cm class) shared by all joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoModel {
    /// Stall torque, N·m (35 kg·cm = 3.43 N·m).
    pub stall_torque_nm: f64,
    /// No-load speed, rad/s: the available torque falls linearly to zero at this speed.
    pub no_load_speed_rad_s: f64,
    /// Shortest pulse the servo accepts, µs.
    pub pulse_min_us: f64,
    /// Longest pulse the servo accepts, µs.
    pub pulse_max_us: f64,
    /// Dead band of the servo's position loop, µs of pulse width.
    pub deadband_us: f64,
    /// Proportional gain of the servo's internal position loop, N·m/rad: the drive torque is
    /// `gain × error`, saturated at the stall torque; the motor's back-EMF then takes
    /// `stall / no_load_speed` N·m per rad/s off it (the torque-speed line, in both quadrants).
    pub position_gain_nm_per_rad: f64,
    /// Reflected rotor inertia at the output shaft (rotor inertia × gear ratio²), kg·m².
    pub armature_kg_m2: f64,
    /// Dry (Coulomb) friction of the gear train at the output shaft, N·m.
    pub friction_nm: f64,
    /// Viscous drag of a disabled (limp) servo, its motor open: gear train only, N·m·s/rad.
    pub limp_damping_nm_s_per_rad: f64,
    /// Rate at which the pulse is refreshed to the servos, Hz (Arduino Servo library: 50;
    /// PCA9685-class drivers: 240-330).
    pub refresh_hz: f64,
}

/// Which leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Leg {
    /// Front left.
    FL,
    /// Front right.
    FR,
    /// Rear left.
    RL,
    /// Rear right.
    RR,
}

impl Leg {
    /// The four legs in the order used everywhere (joint index = 3 * leg + joint).
    pub const ALL: [Leg; 4] = [Leg::FL, Leg::FR, Leg::RL, Leg::RR];

    /// Index 0..4 in [`Leg::ALL`].
    pub fn index(self) -> usize {
        match self {
            Leg::FL => 0,
            Leg::FR => 1,
            Leg::RL => 2,
            Leg::RR => 3,
        }
    }
}

/// Which joint of a leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Joint {
    /// Hip roll (abduction), about the body x axis.
    HipRoll,
    /// Hip pitch, about the leg's y axis.
    HipPitch,
    /// Knee, about the leg's y axis.
    Knee,
}

impl Joint {
    /// The three joints in order.
    pub const ALL: [Joint; 3] = [Joint::HipRoll, Joint::HipPitch, Joint::Knee];

    /// Index 0..3 in [`Joint::ALL`].
    pub fn index(self) -> usize {
        match self {
            Joint::HipRoll => 0,
            Joint::HipPitch => 1,
            Joint::Knee => 2,
        }
    }

    /// Its name in the robot description (`hip_roll`, `hip_pitch`, `knee`).
    pub fn name(self) -> &'static str {
        match self {
            Joint::HipRoll => "hip_roll",
            Joint::HipPitch => "hip_pitch",
            Joint::Knee => "knee",
        }
    }
}

/// Number of servos (and joints) of the robot: the protocol's, defined once there.
pub use slimdog_protocol::wire::SERVO_COUNT;

/// Calibration of one servo: pulse = neutral_us + direction * us_per_rad * (angle - neutral_rad).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoCalibration {
    /// The leg this servo drives.
    pub leg: Leg,
    /// The joint this servo drives.
    pub joint: Joint,
    /// Output channel on the microcontroller, 0..12: the index of this pulse in the command frame.
    pub channel: u8,
    /// Pulse width at `neutral_rad`, µs.
    pub neutral_us: f64,
    /// Joint angle at the neutral pulse, rad.
    pub neutral_rad: f64,
    /// Pulse-width change per radian, µs/rad (180° over 2000 µs: 636.6).
    pub us_per_rad: f64,
    /// +1 or -1: whether a longer pulse turns the joint positive.
    pub direction: i8,
    /// Lowest allowed joint angle, rad.
    pub min_rad: f64,
    /// Highest allowed joint angle, rad.
    pub max_rad: f64,
}
