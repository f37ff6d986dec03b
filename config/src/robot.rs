//! The robot description: `config/slimdog.toml`.
//!
//! Units are in the key names (`_m`, `_kg`, `_rad`, `_us`, `_hz`, ...). Angles are radians,
//! lengths metres; the body frame is x forward, y left, z up.

use serde::{Deserialize, Serialize};

use crate::bench::{BenchConfig, CalibrationRecord};
use crate::falls::FallsConfig;
use crate::shipped::shipped_table;

use crate::ConfigError;
use crate::validate::Check;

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

/// The load the rig carries, N, while the robot stands level at the rig's centre: every line is
/// just taut with its attachment point at the support height, so standing lower by d stretches a
/// tied line by about d (the lines hang nearly vertically from the hook above). A plain value
/// (no allocation), for the controller's loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandingRopeLoad {
    /// Per line: its effective stiffness, N/m, and its attachment point's height standing, m.
    lines: [(f64, f64); MAX_ROPE_LINES],
    count: usize,
    weight_n: f64,
}

impl StandingRopeLoad {
    /// The load, N, with the support at `support_m` (at most the robot's weight: then it hangs;
    /// 0 when standing leaves every line slack).
    pub fn at(&self, support_m: f64) -> f64 {
        let load: f64 = self.lines[..self.count]
            .iter()
            .map(|&(k, z)| k * (support_m - z).max(0.0))
            .sum();
        load.min(self.weight_n)
    }
}

/// A key of the shipped `[controller]` table, for a description written before it (NaN, which
/// the validation refuses, only in a broken build).
fn shipped_controller(key: fn(&ControllerConfig) -> f64) -> f64 {
    shipped_table::<ControllerConfig>("controller").map_or(f64::NAN, |c| key(&c))
}

fn shipped_rest_height_m() -> f64 {
    shipped_controller(|c| c.rest_height_m)
}

fn shipped_soft_start_hold_s() -> f64 {
    shipped_controller(|c| c.soft_start_hold_s)
}

fn shipped_soft_start_ramp_s() -> f64 {
    shipped_controller(|c| c.soft_start_ramp_s)
}

fn shipped_gyro_bias_tau_s() -> f64 {
    shipped_controller(|c| c.gyro_bias_tau_s)
}

fn shipped_accel_lowpass_s() -> f64 {
    shipped_controller(|c| c.accel_lowpass_s)
}

fn shipped_soft_start_leg_interval_s() -> f64 {
    shipped_controller(|c| c.soft_start_leg_interval_s)
}

fn shipped_lockstep_patience_s() -> f64 {
    shipped_controller(|c| c.lockstep_patience_s)
}

fn shipped_mega_usb_settle_ms() -> u64 {
    shipped_table::<SerialConfig>("serial").map_or(u64::MAX, |s| s.mega_usb_settle_ms)
}

fn shipped_mega_usb_answer_lag_periods() -> u32 {
    shipped_table::<SerialConfig>("serial").map_or(u32::MAX, |s| s.mega_usb_answer_lag_periods)
}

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

/// The thresholds of the wear ledger (what counts as a fall, an impact, a joint-limit hit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WearConfig {
    /// The body counts as fallen when its up axis is tilted more than this from the vertical,
    /// degrees (or when any part but the feet touches the ground).
    pub fall_tilt_deg: f64,
    /// A fall is over once the robot has not been fallen for this long, s (a robot rocking on
    /// its side is one fall).
    pub fall_recovery_s: f64,
    /// A foot impact: the ground's vertical force on the feet above the quasi-static load
    /// (weight minus the rope's pull) by more than this, N.
    pub impact_threshold_n: f64,
    /// A joint-limit hit: a joint entering this band of a mechanical stop, rad.
    pub joint_limit_band_rad: f64,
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

    /// The world z of the up axis below which the body counts as fallen: cos(fall_tilt_deg).
    pub fn fall_up_z(&self) -> f64 {
        self.fall_tilt_deg.to_radians().cos()
    }
}

/// Masses and outer dimensions of the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotBody {
    /// A name for logs and reports.
    pub name: String,
    /// Total mass, body and legs, in kg (Slimdog: 2.1).
    pub total_mass_kg: f64,
    /// Mass of the body alone (frame, battery, electronics), kg.
    pub body_mass_kg: f64,
    /// Body length along x, m (Slimdog: 0.485).
    pub body_length_m: f64,
    /// Overall width along y, m (Slimdog: 0.42).
    pub body_width_m: f64,
    /// Thickness of the body box along z, m.
    pub body_thickness_m: f64,
    /// Height of the body's top with the legs fully extended, m (Slimdog: 0.63).
    pub extended_height_m: f64,
}

/// Geometry of one leg (all four are alike, mirrored left/right and front/rear).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegGeometry {
    /// Distance of the hip axes from the body centre along x, m (front +, rear -).
    pub hip_x_m: f64,
    /// Distance of the hip-roll axes from the body centre along y, m (left +, right -).
    pub hip_y_m: f64,
    /// Lateral offset from the hip-roll axis to the plane of the leg, m (outwards).
    pub hip_offset_m: f64,
    /// Upper leg, hip pitch axis to knee axis, m.
    pub upper_leg_m: f64,
    /// Lower leg, knee axis to foot centre, m.
    pub lower_leg_m: f64,
    /// Radius of the round foot, m.
    pub foot_radius_m: f64,
    /// Radius of the hip bracket and the upper leg (a servo and its bracket), m: their colliders
    /// (capsules) and their inertia about their own long axis (solid cylinders).
    pub link_radius_m: f64,
    /// Radius of the lower leg (a carbon tube with printed clamps), m: its collider and inertia.
    pub shank_radius_m: f64,
    /// Where the upper leg's centre of mass lies along it, from the hip-pitch axis, as a share
    /// of its length (0.5: the knee servo at the knee balances the hip end's horn and bracket).
    pub upper_leg_com_ratio: f64,
    /// Where the lower leg's centre of mass lies along it, from the knee axis, as a share of its
    /// length (the rubber foot and its clamp sit at the far end).
    pub lower_leg_com_ratio: f64,
    /// Mass of the hip bracket (hip-roll to hip-pitch), kg.
    pub hip_mass_kg: f64,
    /// Mass of the upper leg including the knee servo, kg.
    pub upper_leg_mass_kg: f64,
    /// Mass of the lower leg and foot, kg.
    pub lower_leg_mass_kg: f64,
}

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

/// Most rope lines a rig may have (the ground truth carries one tension per line).
pub use slimdog_protocol::MAX_ROPE_LINES;

/// The support rig: the strain gauge hangs below a fixed platform, and elastic ropes run from
/// its hook (or from points around it) to the robot. The gauge is a load cell in line with the
/// hook: it measures the force along its axis, the vertical, i.e. the vertical sum of the lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Height of the gauge's hook above the ground, m (directly above the rig's centre).
    pub platform_height_m: f64,
    /// The ropes.
    pub ropes: Vec<RopeConfig>,
}

/// One rope of the rig: one or more straight lines, each from its anchor to its attachment
/// point on the body. The support height sets every line's rest length: a line is just taut
/// when the body is level at the rig's centre with its bottom at the support height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RopeConfig {
    /// A name for logs and the recording.
    pub name: String,
    /// Stiffness of each line of this rope once taut, N/m.
    pub stiffness_n_per_m: f64,
    /// Damping of each line while taut, N·s/m.
    pub damping_n_s_per_m: f64,
    /// true: the rope slides freely over the hook (or under the body), so all its lines carry
    /// one tension, set by the rope's total stretch; false: each line is tied at both ends.
    pub sliding: bool,
    /// The rope's lines.
    pub lines: Vec<RopeLine>,
}

/// One straight line of a rope.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RopeLine {
    /// Where the line pulls on the body, body frame (origin at the body centre), m.
    #[serde(deserialize_with = "point")]
    pub attach_m: [f64; 3],
    /// Where the line is anchored, relative to the gauge's hook, m (`[0, 0, 0]`: on the hook).
    #[serde(deserialize_with = "point")]
    pub anchor_m: [f64; 3],
}

/// Read an `[x, y, z]` point, refusing any other count (serde's fixed arrays would silently drop
/// extra elements).
fn point<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<[f64; 3], D::Error> {
    crate::validate::fixed_numbers(deserializer, "a point of three numbers [x, y, z]")
}

impl RigConfig {
    /// Every line of every rope, in order, with its rope's index.
    pub fn lines(&self) -> impl Iterator<Item = (usize, &RopeLine)> {
        self.ropes
            .iter()
            .enumerate()
            .flat_map(|(i, r)| r.lines.iter().map(move |l| (i, l)))
    }

    /// Number of lines in all.
    pub fn line_count(&self) -> usize {
        self.ropes.iter().map(|r| r.lines.len()).sum()
    }

    /// The world position of a line's anchor, m.
    pub fn anchor_world_m(&self, line: &RopeLine) -> [f64; 3] {
        let [x, y, z] = line.anchor_m;
        [x, y, self.platform_height_m + z]
    }
}

/// The serial link to the microcontroller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialConfig {
    /// Device path, e.g. `/dev/ttyACM0`; empty when the simulator supplies its pseudo-terminal.
    pub port: String,
    /// Baud rate, 8N1 (default 1,000,000).
    pub baud: u32,
    /// Time to wait after opening the port before the hello, ms (on top of the transport's).
    pub open_settle_ms: u64,
    /// What carries the bytes (a description written before it: `auto`).
    #[serde(default)]
    pub transport: Transport,
    /// A Mega's own USB: the wait after opening the port (it resets on DTR and its bootloader
    /// listens first), ms, after which what arrived is dropped.
    #[serde(default = "shipped_mega_usb_settle_ms")]
    pub mega_usb_settle_ms: u64,
    /// A Mega's own USB: the periods an answer comes late by design (its 16U2's flush timer).
    #[serde(default = "shipped_mega_usb_answer_lag_periods")]
    pub mega_usb_answer_lag_periods: u32,
}

/// What carries the serial bytes between the PC and the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// From the port's name: `/dev/ttyACM*` a Mega's own USB, `/dev/ttyUSB*` an FTDI
    /// adapter, anything else (the simulator's `/dev/pts/*`) a pseudo-terminal.
    #[default]
    Auto,
    /// The simulator's pseudo-terminal: no latency, no reset.
    Pty,
    /// An FTDI USB-serial adapter on the Mega's Serial1 (pins 18/19): its latency timer set
    /// to 1 ms, no reset on open.
    Ftdi,
    /// A genuine Mega's own USB port (its ATmega16U2 running the USB-CDC firmware): it resets
    /// when the port opens and its answers come about 4 ms after they leave the 2560.
    MegaUsb,
}

/// How a transport is used: the wait after opening, whether to drop what arrived in it, and
/// the periods an answer may come late by design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransportUse {
    /// The transport, resolved (never `Auto`).
    pub transport: Transport,
    /// The wait after opening the port, ms.
    pub settle_ms: u64,
    /// Drop what arrived while settling (a bootloader's bytes).
    pub flush_input: bool,
    /// Periods an answer may come late and still be fresh.
    pub answer_lag_periods: u32,
}

impl Transport {
    /// Its name in the robot file.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Auto => "auto",
            Transport::Pty => "pty",
            Transport::Ftdi => "ftdi",
            Transport::MegaUsb => "mega-usb",
        }
    }
}

impl SerialConfig {
    /// How the link to `port` is used.
    pub fn transport_for(&self, port: &str) -> TransportUse {
        let transport = match self.transport {
            Transport::Auto => {
                let name = std::fs::canonicalize(port)
                    .ok()
                    .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                    .unwrap_or_else(|| port.rsplit('/').next().unwrap_or(port).to_string());
                if name.starts_with("ttyACM") {
                    Transport::MegaUsb
                } else if name.starts_with("ttyUSB") {
                    Transport::Ftdi
                } else {
                    Transport::Pty
                }
            }
            t => t,
        };
        match transport {
            Transport::MegaUsb => TransportUse {
                transport,
                settle_ms: self.mega_usb_settle_ms + self.open_settle_ms,
                flush_input: true,
                answer_lag_periods: self.mega_usb_answer_lag_periods,
            },
            _ => TransportUse {
                transport,
                settle_ms: self.open_settle_ms,
                flush_input: self.open_settle_ms > 0,
                answer_lag_periods: 0,
            },
        }
    }
}

/// The controller: loop rate, gait and safety.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Loop rate, Hz (200).
    pub rate_hz: f64,
    /// Period of one full trot cycle (both diagonal pairs), s.
    pub gait_period_s: f64,
    /// Share of the cycle a leg spends in stance, 0..1.
    pub duty_factor: f64,
    /// Height of the hip-pitch axes above the ground in the standing pose, m.
    pub stance_height_m: f64,
    /// The rest pose of the soft start: a crouch with the hip-pitch axes this high, m (a
    /// description written before the soft start gets the shipped value, as for the next two).
    #[serde(default = "shipped_rest_height_m")]
    pub rest_height_m: f64,
    /// The soft start holds the rest pose this long after enabling the servos, s ...
    #[serde(default = "shipped_soft_start_hold_s")]
    pub soft_start_hold_s: f64,
    /// ... then takes the joints to the standing pose over this long, s.
    #[serde(default = "shipped_soft_start_ramp_s")]
    pub soft_start_ramp_s: f64,
    /// The soft start enables the legs one at a time (FL, RR, FR, RL), this far apart, s; the
    /// hold starts once the last is on.
    #[serde(default = "shipped_soft_start_leg_interval_s")]
    pub soft_start_leg_interval_s: f64,
    /// Largest joint speed the controller commands, rad/s (a rate limit on the setpoints).
    pub max_joint_speed_rad_s: f64,
    /// The attitude filter learns the gyro's residual bias over about this long, s.
    #[serde(default = "shipped_gyro_bias_tau_s")]
    pub gyro_bias_tau_s: f64,
    /// The accelerometer is low-passed with this time constant before the filter uses it, s.
    #[serde(default = "shipped_accel_lowpass_s")]
    pub accel_lowpass_s: f64,
    /// Time constant of the attitude filter's pull towards the accelerometer, s.
    pub attitude_filter_tau_s: f64,
    /// SCHED_FIFO priority of the loop thread, 1..99.
    pub rt_priority: u8,
    /// Consecutive stale ticks after which the controller holds: the gait freezes, the trial is
    /// cut short (unscored) and the standing pose is held through the rate limiter (4 = 20 ms).
    pub stale_limit_ticks: u32,
    /// Fresh answers in a row after which a hold ends and the controller takes plans again.
    pub resume_after_fresh: u32,
    /// Silence after which the link counts as lost and the servos are disabled, s: the device's
    /// own command watchdog (`sim.watchdog_ms`; PROTOCOL.md), past which it is limp anyway.
    pub link_loss_s: f64,
    /// Round trips of the start-up ping probe (0: no probe).
    pub probe_round_trips: u32,
    /// The probe refuses to start when its p99 round trip exceeds this share of the period.
    pub probe_max_share: f64,
    /// Hellos sent before the device counts as absent.
    pub hello_tries: u32,
    /// Wait for each hello's answer, s.
    pub hello_wait_s: f64,
    /// The longest settle, trot or rest a plan may ask for, s.
    pub plan_max_s: f64,
    /// Largest share of the period the command and its answer may take on the wire at the baud
    /// rate (the rest is the device's and the PC's time).
    pub link_share: f64,
    /// The serial write timeout as a share of the period (a write that blocks longer fails).
    pub write_timeout_share: f64,
    /// After an overrun, the next deadline leaves at least this share of a period after the send,
    /// so that its answer can arrive (else the tick after an overrun is stale by construction).
    pub overrun_margin_share: f64,
    /// Longest time step the attitude filter integrates, s (after a gap in the samples).
    pub max_filter_dt_s: f64,
    /// Bound on the stance law's attitude corrections theta_pitch and theta_roll, rad.
    pub max_attitude_correction_rad: f64,
    /// In lockstep, how long to wait for a sensor frame before the link counts as lost when the
    /// simulator's process is not known, and between warnings while a live one is waited for, s.
    pub lockstep_timeout_s: f64,
    /// In lockstep, the longest wait for one answer from a simulator process that is alive
    /// (stopped, starved, waiting for the disk), s.
    #[serde(default = "shipped_lockstep_patience_s")]
    pub lockstep_patience_s: f64,
    /// A stop (Ctrl-C, the end of a run) first brings the robot to its standing pose through the
    /// rate limiter over this long, s, ...
    pub stop_ramp_s: f64,
    /// ... then holds it this long, s, before it disables the servos, so the robot is left
    /// standing (a dead link or the device's watchdog goes limp at once: nothing else can be done).
    pub stop_hold_s: f64,
}

impl ControllerConfig {
    /// The control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// The physics simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Physics time step, s.
    pub physics_dt_s: f64,
    /// Solver iterations (rapier's substeps) per step.
    pub solver_iterations: u32,
    /// Projected Gauss-Seidel iterations inside each solver iteration.
    pub internal_pgs_iterations: u32,
    /// Coulomb friction coefficient between the rubber feet and the ground.
    pub ground_friction: f64,
    /// Coulomb friction coefficient between any other part (carbon, ABS, servo cases) and the
    /// ground or another part.
    pub link_friction: f64,
    /// Restitution of every contact (0: no bounce).
    pub restitution: f64,
    /// The device goes limp when no command has arrived for this long, ms.
    pub watchdog_ms: f64,
}

impl RobotConfig {
    /// The robot's weight, N.
    pub fn weight_n(&self) -> f64 {
        self.robot.total_mass_kg * GRAVITY_M_S2
    }

    /// The load the rig carries while the robot stands level at the rig's centre, as a function
    /// of the support height ([`StandingRopeLoad::at`]).
    pub fn standing_rope_load(&self) -> StandingRopeLoad {
        let mut lines = [(0.0, 0.0); MAX_ROPE_LINES];
        let mut count = 0;
        for rope in &self.rig.ropes {
            let n = rope.lines.len() as f64;
            for line in &rope.lines {
                if count < MAX_ROPE_LINES {
                    // A sliding rope of n lines stretches by n·d when the body drops by d, and
                    // each of its lines pulls with that one tension.
                    let k = if rope.sliding {
                        n * rope.stiffness_n_per_m
                    } else {
                        rope.stiffness_n_per_m
                    };
                    lines[count] = (k, self.controller.stance_height_m + line.attach_m[2]);
                    count += 1;
                }
            }
        }
        StandingRopeLoad {
            lines,
            count,
            weight_n: self.weight_n(),
        }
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

    /// Second loading step: every rule a robot file must keep.
    pub(crate) fn validate(&self, check: &Check) -> Result<(), ConfigError> {
        let r = &self.robot;
        check.positive("robot.total_mass_kg", r.total_mass_kg)?;
        check.positive("robot.body_mass_kg", r.body_mass_kg)?;
        check.positive("robot.body_length_m", r.body_length_m)?;
        check.positive("robot.body_width_m", r.body_width_m)?;
        check.positive("robot.body_thickness_m", r.body_thickness_m)?;
        check.positive("robot.extended_height_m", r.extended_height_m)?;

        let g = &self.geometry;
        check.positive("geometry.hip_x_m", g.hip_x_m)?;
        check.positive("geometry.hip_y_m", g.hip_y_m)?;
        check.non_negative("geometry.hip_offset_m", g.hip_offset_m)?;
        check.positive("geometry.upper_leg_m", g.upper_leg_m)?;
        check.positive("geometry.lower_leg_m", g.lower_leg_m)?;
        check.positive("geometry.foot_radius_m", g.foot_radius_m)?;
        check.within("geometry.link_radius_m", g.link_radius_m, 0.001, 0.2)?;
        check.within("geometry.shank_radius_m", g.shank_radius_m, 0.001, 0.2)?;
        check.within(
            "geometry.upper_leg_com_ratio",
            g.upper_leg_com_ratio,
            0.0,
            1.0,
        )?;
        check.within(
            "geometry.lower_leg_com_ratio",
            g.lower_leg_com_ratio,
            0.0,
            1.0,
        )?;
        check.positive("geometry.hip_mass_kg", g.hip_mass_kg)?;
        check.positive("geometry.upper_leg_mass_kg", g.upper_leg_mass_kg)?;
        check.positive("geometry.lower_leg_mass_kg", g.lower_leg_mass_kg)?;
        if g.hip_x_m > r.body_length_m / 2.0 {
            return Err(check.fail(
                "geometry.hip_x_m",
                g.hip_x_m,
                format!(
                    "must be <= half the body length ({})",
                    r.body_length_m / 2.0
                ),
            ));
        }
        let parts =
            r.body_mass_kg + 4.0 * (g.hip_mass_kg + g.upper_leg_mass_kg + g.lower_leg_mass_kg);
        if (parts - r.total_mass_kg).abs() > 0.01 * r.total_mass_kg {
            return Err(check.fail(
                "robot.total_mass_kg",
                r.total_mass_kg,
                format!(
                    "must equal the body and the four legs within 1% (they add up to {parts:.4} kg)"
                ),
            ));
        }
        let extended = r.body_thickness_m / 2.0 + g.upper_leg_m + g.lower_leg_m + g.foot_radius_m;
        if (extended - r.extended_height_m).abs() > 0.02 {
            return Err(check.fail(
                "robot.extended_height_m",
                r.extended_height_m,
                format!(
                    "must match half the body thickness plus the legs and the foot within 2 cm (they give {extended:.4} m)"
                ),
            ));
        }

        let s = &self.servo_model;
        check.positive("servo_model.stall_torque_nm", s.stall_torque_nm)?;
        check.positive("servo_model.no_load_speed_rad_s", s.no_load_speed_rad_s)?;
        check.within("servo_model.pulse_min_us", s.pulse_min_us, 400.0, 2600.0)?;
        check.within("servo_model.pulse_max_us", s.pulse_max_us, 400.0, 2600.0)?;
        if s.pulse_min_us >= s.pulse_max_us {
            return Err(check.fail(
                "servo_model.pulse_min_us",
                s.pulse_min_us,
                format!("must be < servo_model.pulse_max_us ({})", s.pulse_max_us),
            ));
        }
        check.non_negative("servo_model.deadband_us", s.deadband_us)?;
        check.positive(
            "servo_model.position_gain_nm_per_rad",
            s.position_gain_nm_per_rad,
        )?;
        check.non_negative("servo_model.armature_kg_m2", s.armature_kg_m2)?;
        check.non_negative("servo_model.friction_nm", s.friction_nm)?;
        if s.friction_nm >= s.stall_torque_nm {
            return Err(check.fail(
                "servo_model.friction_nm",
                s.friction_nm,
                format!(
                    "must be below the stall torque ({} N·m), or the servo cannot move",
                    s.stall_torque_nm
                ),
            ));
        }
        check.non_negative(
            "servo_model.limp_damping_nm_s_per_rad",
            s.limp_damping_nm_s_per_rad,
        )?;
        check.within("servo_model.refresh_hz", s.refresh_hz, 1.0, 1000.0)?;
        self.validate_servos(check)?;

        let i = &self.imu;
        check.within("imu.sample_rate_hz", i.sample_rate_hz, 1.0, 1000.0)?;
        check.one_of("imu.accel_range_g", i.accel_range_g, &[2.0, 4.0, 8.0, 16.0])?;
        check.one_of(
            "imu.gyro_range_dps",
            i.gyro_range_dps,
            &[250.0, 500.0, 1000.0, 2000.0],
        )?;
        check.one_of(
            "imu.dlpf_hz",
            i.dlpf_hz,
            &[260.0, 184.0, 94.0, 44.0, 21.0, 10.0, 5.0],
        )?;
        check.non_negative("imu.accel_noise_m_s2", i.accel_noise_m_s2)?;
        check.non_negative("imu.gyro_noise_rad_s", i.gyro_noise_rad_s)?;
        check.non_negative("imu.accel_bias_m_s2", i.accel_bias_m_s2)?;
        check.non_negative("imu.gyro_bias_rad_s", i.gyro_bias_rad_s)?;
        for (k, v) in i.gyro_offset_rad_s.iter().enumerate() {
            check.within(&format!("imu.gyro_offset_rad_s[{k}]"), *v, -0.5, 0.5)?;
        }
        for (k, v) in i.level_rad.iter().enumerate() {
            check.within(&format!("imu.level_rad[{k}]"), *v, -0.5, 0.5)?;
        }
        self.bench.validate(check)?;
        self.falls.validate(check)?;

        let ga = &self.gauge;
        check.one_of("gauge.sample_rate_hz", ga.sample_rate_hz, &[10.0, 80.0])?;
        check.positive("gauge.counts_per_newton", ga.counts_per_newton)?;
        check.within(
            "gauge.offset_counts",
            ga.offset_counts,
            -8_388_608.0,
            8_388_607.0,
        )?;
        check.non_negative("gauge.noise_counts", ga.noise_counts)?;
        check.positive("gauge.rated_capacity_n", ga.rated_capacity_n)?;
        if ga.offset_counts.abs() + 2.0 * ga.rated_capacity_n * ga.counts_per_newton
            > HX711_MAX_COUNTS
        {
            return Err(check.fail(
                "gauge.counts_per_newton",
                ga.counts_per_newton,
                "offset plus twice the rated capacity (a fall) must fit the HX711's 24-bit signed range",
            ));
        }

        let w = &self.wear;
        check.within("wear.fall_tilt_deg", w.fall_tilt_deg, 1.0, 179.0)?;
        check.within("wear.fall_recovery_s", w.fall_recovery_s, 0.0, 60.0)?;
        check.positive("wear.impact_threshold_n", w.impact_threshold_n)?;
        check.within(
            "wear.joint_limit_band_rad",
            w.joint_limit_band_rad,
            1e-4,
            0.5,
        )?;

        let k = &self.checks;
        check.within("checks.imu_stale_s", k.imu_stale_s, 0.002, 10.0)?;
        check.within("checks.gauge_stale_s", k.gauge_stale_s, 0.002, 10.0)?;
        if k.gauge_stale_s * self.gauge.sample_rate_hz < 2.0 {
            return Err(check.fail(
                "checks.gauge_stale_s",
                k.gauge_stale_s,
                "must span at least two gauge sample periods (gauge.sample_rate_hz)",
            ));
        }
        check.within(
            "checks.gauge_min_sample_share",
            k.gauge_min_sample_share,
            0.0,
            1.0,
        )?;
        check.within(
            "checks.gauge_stuck_samples",
            f64::from(k.gauge_stuck_samples),
            2.0,
            100_000.0,
        )?;
        check.within(
            "checks.gauge_saturated_samples",
            f64::from(k.gauge_saturated_samples),
            1.0,
            100_000.0,
        )?;
        check.positive("checks.gauge_dead_min_load_n", k.gauge_dead_min_load_n)?;
        check.within("checks.gauge_dead_share", k.gauge_dead_share, 0.0, 1.0)?;

        let rig = &self.rig;
        check.positive("rig.platform_height_m", rig.platform_height_m)?;
        if rig.platform_height_m <= r.extended_height_m {
            return Err(check.fail(
                "rig.platform_height_m",
                rig.platform_height_m,
                format!(
                    "must be above the robot's extended height ({} m)",
                    r.extended_height_m
                ),
            ));
        }
        self.validate_rig(check)?;

        check.within_int("serial.baud", u64::from(self.serial.baud), 300, 4_000_000)?;
        check.within_int(
            "serial.open_settle_ms",
            self.serial.open_settle_ms,
            0,
            10_000,
        )?;
        check.within_int(
            "serial.mega_usb_settle_ms",
            self.serial.mega_usb_settle_ms,
            0,
            10_000,
        )?;
        check.within_int(
            "serial.mega_usb_answer_lag_periods",
            u64::from(self.serial.mega_usb_answer_lag_periods),
            0,
            2,
        )?;

        let c = &self.controller;
        check.within("controller.rate_hz", c.rate_hz, 1.0, 2000.0)?;
        check.positive("controller.gait_period_s", c.gait_period_s)?;
        if c.gait_period_s < 4.0 / c.rate_hz {
            return Err(check.fail(
                "controller.gait_period_s",
                c.gait_period_s,
                "must last at least four control periods",
            ));
        }
        check.within("controller.duty_factor", c.duty_factor, 0.05, 0.95)?;
        let leg_len = g.upper_leg_m + g.lower_leg_m + g.foot_radius_m;
        check.within(
            "controller.stance_height_m",
            c.stance_height_m,
            0.3 * leg_len,
            leg_len,
        )?;
        check.positive("controller.max_joint_speed_rad_s", c.max_joint_speed_rad_s)?;
        // The crouch must be lower than standing and no deeper than the standing pose's own
        // lower bound (beyond it the knee runs into its stop).
        check.within(
            "controller.rest_height_m",
            c.rest_height_m,
            0.3 * leg_len,
            c.stance_height_m,
        )?;
        check.within(
            "controller.soft_start_hold_s",
            c.soft_start_hold_s,
            0.0,
            10.0,
        )?;
        check.within(
            "controller.soft_start_ramp_s",
            c.soft_start_ramp_s,
            0.1,
            30.0,
        )?;
        check.within("controller.gyro_bias_tau_s", c.gyro_bias_tau_s, 1.0, 3600.0)?;
        check.within("controller.accel_lowpass_s", c.accel_lowpass_s, 0.0, 1.0)?;
        check.within(
            "controller.soft_start_leg_interval_s",
            c.soft_start_leg_interval_s,
            0.0,
            5.0,
        )?;
        check.positive("controller.attitude_filter_tau_s", c.attitude_filter_tau_s)?;
        check.within_int("controller.rt_priority", u64::from(c.rt_priority), 1, 99)?;
        check.within_int(
            "controller.stale_limit_ticks",
            u64::from(c.stale_limit_ticks),
            1,
            1000,
        )?;
        check.positive("controller.lockstep_timeout_s", c.lockstep_timeout_s)?;
        check.positive("controller.lockstep_patience_s", c.lockstep_patience_s)?;
        check.within("controller.stop_ramp_s", c.stop_ramp_s, 0.0, 10.0)?;
        check.within("controller.stop_hold_s", c.stop_hold_s, 0.0, 10.0)?;
        check.within_int(
            "controller.resume_after_fresh",
            u64::from(c.resume_after_fresh),
            1,
            100_000,
        )?;
        check.within(
            "controller.link_loss_s",
            c.link_loss_s,
            f64::from(c.stale_limit_ticks) * c.period_s(),
            self.sim.watchdog_ms / 1000.0,
        )?;
        check.within_int(
            "controller.probe_round_trips",
            u64::from(c.probe_round_trips),
            0,
            100_000,
        )?;
        check.within("controller.probe_max_share", c.probe_max_share, 0.01, 10.0)?;
        check.within_int("controller.hello_tries", u64::from(c.hello_tries), 1, 1000)?;
        check.within("controller.hello_wait_s", c.hello_wait_s, 0.001, 60.0)?;
        check.within("controller.plan_max_s", c.plan_max_s, 0.01, 86_400.0)?;
        check.within("controller.link_share", c.link_share, 0.01, 1.0)?;
        check.within(
            "controller.write_timeout_share",
            c.write_timeout_share,
            0.01,
            1.0,
        )?;
        check.within(
            "controller.overrun_margin_share",
            c.overrun_margin_share,
            0.0,
            1.0,
        )?;
        check.within(
            "controller.max_filter_dt_s",
            c.max_filter_dt_s,
            c.period_s(),
            10.0,
        )?;
        check.within(
            "controller.max_attitude_correction_rad",
            c.max_attitude_correction_rad,
            0.0,
            std::f64::consts::FRAC_PI_2,
        )?;

        let sim = &self.sim;
        check.within("sim.physics_dt_s", sim.physics_dt_s, 1e-5, 0.01)?;
        let steps = c.period_s() / sim.physics_dt_s;
        if (steps - steps.round()).abs() > 1e-6 {
            return Err(check.fail(
                "sim.physics_dt_s",
                sim.physics_dt_s,
                format!(
                    "must divide the control period ({} s) into whole steps",
                    c.period_s()
                ),
            ));
        }
        check.within_int(
            "sim.solver_iterations",
            u64::from(sim.solver_iterations),
            1,
            64,
        )?;
        check.within_int(
            "sim.internal_pgs_iterations",
            u64::from(sim.internal_pgs_iterations),
            1,
            64,
        )?;
        check.within("sim.ground_friction", sim.ground_friction, 0.0, 5.0)?;
        check.within("sim.link_friction", sim.link_friction, 0.0, 5.0)?;
        check.within("sim.restitution", sim.restitution, 0.0, 1.0)?;
        check.positive("sim.watchdog_ms", sim.watchdog_ms)?;
        Ok(())
    }

    fn validate_rig(&self, check: &Check) -> Result<(), ConfigError> {
        let rig = &self.rig;
        let r = &self.robot;
        if rig.line_count() == 0 {
            return Err(check.fail(
                "rig.ropes",
                "no lines",
                "must hold at least one rope with at least one line",
            ));
        }
        if rig.line_count() > MAX_ROPE_LINES {
            return Err(check.fail(
                "rig.ropes",
                format!("{} lines", rig.line_count()),
                format!("must hold at most {MAX_ROPE_LINES} lines in all"),
            ));
        }
        for (i, rope) in rig.ropes.iter().enumerate() {
            let key = |k: &str| format!("rig.ropes[{i}].{k}");
            check.positive(&key("stiffness_n_per_m"), rope.stiffness_n_per_m)?;
            check.non_negative(&key("damping_n_s_per_m"), rope.damping_n_s_per_m)?;
            if rope.lines.is_empty() {
                return Err(check.fail(&key("lines"), "[]", "must hold at least one line"));
            }
            for (j, line) in rope.lines.iter().enumerate() {
                let lkey = |k: &str| format!("rig.ropes[{i}].lines[{j}].{k}");
                for (k, v) in line.attach_m.iter().enumerate() {
                    check.finite(&format!("{}[{k}]", lkey("attach_m")), *v)?;
                }
                for (k, v) in line.anchor_m.iter().enumerate() {
                    check.finite(&format!("{}[{k}]", lkey("anchor_m")), *v)?;
                }
                let [x, y, z] = line.attach_m;
                if x.abs() > r.body_length_m || y.abs() > r.body_width_m || z.abs() > 0.5 {
                    return Err(check.fail(
                        &lkey("attach_m"),
                        format!("[{x}, {y}, {z}]"),
                        "must lie on or near the body (within its length, width and 0.5 m)",
                    ));
                }
                let anchor_z = rig.platform_height_m + line.anchor_m[2];
                if anchor_z <= r.extended_height_m {
                    return Err(check.fail(
                        &lkey("anchor_m"),
                        format!("{:?}", line.anchor_m),
                        format!(
                            "puts the anchor {anchor_z} m up, not above the robot's extended height ({} m)",
                            r.extended_height_m
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_servos(&self, check: &Check) -> Result<(), ConfigError> {
        if self.servos.len() != SERVO_COUNT {
            return Err(check.fail(
                "servos",
                format!("{} entries", self.servos.len()),
                format!("must have exactly {SERVO_COUNT} entries, one per leg and joint"),
            ));
        }
        let model = &self.servo_model;
        for (i, s) in self.servos.iter().enumerate() {
            let key = |k: &str| format!("servos[{i}].{k}");
            if usize::from(s.channel) >= SERVO_COUNT {
                return Err(check.fail(&key("channel"), s.channel, "must be within 0..=11"));
            }
            if let Some(j) = self.servos[..i].iter().position(|o| o.channel == s.channel) {
                return Err(check.fail(
                    &key("channel"),
                    s.channel,
                    format!("is already used by servos[{j}]"),
                ));
            }
            if let Some(j) = self.servos[..i]
                .iter()
                .position(|o| o.leg == s.leg && o.joint == s.joint)
            {
                return Err(check.fail(
                    &key("joint"),
                    format!("{:?}/{:?}", s.leg, s.joint),
                    format!("is already calibrated by servos[{j}]"),
                ));
            }
            if s.direction != 1 && s.direction != -1 {
                return Err(check.fail(&key("direction"), s.direction, "must be 1 or -1"));
            }
            check.within(
                &key("neutral_us"),
                s.neutral_us,
                model.pulse_min_us,
                model.pulse_max_us,
            )?;
            check.finite(&key("neutral_rad"), s.neutral_rad)?;
            check.positive(&key("us_per_rad"), s.us_per_rad)?;
            check.within(
                &key("min_rad"),
                s.min_rad,
                -std::f64::consts::PI,
                std::f64::consts::PI,
            )?;
            check.within(
                &key("max_rad"),
                s.max_rad,
                -std::f64::consts::PI,
                std::f64::consts::PI,
            )?;
            if s.min_rad >= s.max_rad {
                return Err(check.fail(
                    &key("min_rad"),
                    s.min_rad,
                    format!("must be < max_rad ({})", s.max_rad),
                ));
            }
            for (k, angle) in [("min_rad", s.min_rad), ("max_rad", s.max_rad)] {
                let pulse =
                    s.neutral_us + f64::from(s.direction) * s.us_per_rad * (angle - s.neutral_rad);
                if pulse < model.pulse_min_us - 1e-9 || pulse > model.pulse_max_us + 1e-9 {
                    return Err(check.fail(
                        &key(k),
                        angle,
                        format!(
                            "maps to a pulse of {pulse:.1} µs, outside the servo's {}..={} µs",
                            model.pulse_min_us, model.pulse_max_us
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
