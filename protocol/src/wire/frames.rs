//! The frames of either direction, field by field, with their body lengths and flag bits.

use super::{FrameType, SERVO_COUNT};
use crate::identity::{KEY_GROUP_COUNT, ResetCause, RobotFingerprint};

#[cfg(doc)]
use super::{NO_SUPPORT_MM, PROTOCOL_VERSION};

/// Host -> device: open (or re-open) a session. The device answers with [`HelloAck`], disables
/// its servos and clears its watchdog and error state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Hello {
    /// Sequence number, echoed in the answer.
    pub seq: u16,
    /// The host's [`PROTOCOL_VERSION`].
    pub protocol_version: u16,
}

impl Hello {
    /// Body bytes.
    pub const BODY_LEN: usize = 4;
}

/// Device -> host: answer to [`Hello`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HelloAck {
    /// The hello's sequence number.
    pub seq: u16,
    /// The device's [`PROTOCOL_VERSION`].
    pub protocol_version: u16,
    /// Firmware version, free for the firmware to choose.
    pub firmware_version: u16,
    /// How many servos the device drives (12).
    pub servo_count: u8,
    /// Device time, µs since the device started (wraps after 2^32 µs, about 71.6 minutes).
    pub device_time_us: u32,
    /// Why the device last reset (the ATmega's MCUSR at start-up).
    pub reset_cause: ResetCause,
    /// The robot numbers the firmware was built with, one hash per key group.
    pub robot_fingerprint: RobotFingerprint,
}

impl HelloAck {
    /// Body bytes.
    pub const BODY_LEN: usize = 12 + 2 * KEY_GROUP_COUNT;
}

/// [`Command::flags`]: output no pulses for this frame (the servos go limp) while the link
/// stays alive.
pub const COMMAND_FLAG_LIMP: u8 = 0x01;

/// Host -> device: the twelve servo pulses for this control period. The device answers each
/// command with one [`Sensor`] frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Command {
    /// Sequence number, echoed in the answering sensor frame.
    pub seq: u16,
    /// Bit flags: [`COMMAND_FLAG_LIMP`]; other bits are reserved and sent as 0.
    pub flags: u8,
    /// Pulse width of each servo channel, µs (channel i is `pulses_us[i]`).
    pub pulses_us: [u16; SERVO_COUNT],
}

impl Command {
    /// Body bytes.
    pub const BODY_LEN: usize = 3 + 2 * SERVO_COUNT;
}

/// Host -> device: set the support height (on the simulator it moves the rope; on a real rig the
/// operator moves it and the device only acknowledges).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SetSupport {
    /// Sequence number, echoed in the [`Ack`].
    pub seq: u16,
    /// Height of the support above the ground, mm, or [`NO_SUPPORT_MM`] for no rope.
    pub height_mm: u16,
}

impl SetSupport {
    /// Body bytes.
    pub const BODY_LEN: usize = 4;
}

/// [`EnableServos::mask`] of every servo channel.
pub const SERVO_MASK_ALL: u16 = (1 << SERVO_COUNT) - 1;

/// Host -> device: which servos are powered: bit i of the mask enables channel i (its pulses
/// are output); a clear bit leaves that servo limp. 0 disables them all; bits above the last
/// channel are reserved and sent as 0 (the device ignores them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EnableServos {
    /// Sequence number, echoed in the [`Ack`].
    pub seq: u16,
    /// Bit i: channel i enabled.
    pub mask: u16,
}

impl EnableServos {
    /// Body bytes.
    pub const BODY_LEN: usize = 4;

    /// Every servo enabled.
    pub fn all(seq: u16) -> Self {
        Self {
            seq,
            mask: SERVO_MASK_ALL,
        }
    }

    /// Every servo limp.
    pub fn none(seq: u16) -> Self {
        Self { seq, mask: 0 }
    }

    /// Whether any servo is enabled.
    pub fn any(&self) -> bool {
        self.mask & SERVO_MASK_ALL != 0
    }

    /// Whether channel `channel` is enabled.
    pub fn channel(&self, channel: usize) -> bool {
        channel < SERVO_COUNT && self.mask & (1 << channel) != 0
    }
}

/// [`Ack::status`]: the request was carried out.
pub const ACK_OK: u8 = 0;
/// [`Ack::status`]: the request was refused (e.g. a support height the rig cannot reach).
pub const ACK_REFUSED: u8 = 1;

/// Device -> host: answer to [`SetSupport`] and [`EnableServos`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ack {
    /// The request's sequence number.
    pub seq: u16,
    /// The request's type byte.
    pub of_type: u8,
    /// [`ACK_OK`] or [`ACK_REFUSED`].
    pub status: u8,
}

impl Ack {
    /// Body bytes.
    pub const BODY_LEN: usize = 4;
}

/// [`Sensor::flags`]: the IMU sample is new since the previous sensor frame.
pub const SENSOR_FLAG_IMU_NEW: u8 = 0x01;
/// [`Sensor::flags`]: the gauge sample is new since the previous sensor frame.
pub const SENSOR_FLAG_GAUGE_NEW: u8 = 0x02;
/// [`Sensor::flags`]: the servos are enabled.
pub const SENSOR_FLAG_SERVOS_ENABLED: u8 = 0x04;
/// [`Sensor::flags`]: the device watchdog went off since the last hello (servos went limp).
pub const SENSOR_FLAG_WATCHDOG: u8 = 0x08;
/// [`Sensor::flags`]: a pulse of the answered command was outside the servo range and clamped.
pub const SENSOR_FLAG_PULSE_CLAMPED: u8 = 0x10;
/// [`Sensor::flags`]: the IMU is failing: its last transaction on the I²C bus timed out or was
/// not acknowledged (the device is recovering the bus and retrying); the IMU fields hold the
/// last good sample and [`SENSOR_FLAG_IMU_NEW`] is clear until a read succeeds again.
pub const SENSOR_FLAG_IMU_FAULT: u8 = 0x20;

/// Device -> host: one set of sensor readings, sent in answer to each [`Command`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sensor {
    /// Sequence number of the command this frame answers.
    pub seq: u16,
    /// Device time of the readings, µs (wraps after 2^32 µs).
    pub device_time_us: u32,
    /// Raw accelerometer, body x/y/z, counts (MPU6050 registers).
    pub accel_raw: [i16; 3],
    /// Raw gyroscope, body x/y/z, counts.
    pub gyro_raw: [i16; 3],
    /// Raw gauge reading, counts (HX711: 24-bit signed, sign-extended).
    pub gauge_raw: i32,
    /// Bit flags: `SENSOR_FLAG_*`.
    pub flags: u8,
    /// Malformed frames the device has received since the hello (saturates at 255).
    pub rx_errors: u8,
}

impl Sensor {
    /// Body bytes.
    pub const BODY_LEN: usize = 2 + 4 + 6 + 6 + 4 + 1 + 1;
}

/// One frame of either direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// See [`Hello`].
    Hello(Hello),
    /// See [`HelloAck`].
    HelloAck(HelloAck),
    /// See [`Command`].
    Command(Command),
    /// See [`SetSupport`].
    SetSupport(SetSupport),
    /// See [`EnableServos`].
    EnableServos(EnableServos),
    /// See [`Ack`].
    Ack(Ack),
    /// See [`Sensor`].
    Sensor(Sensor),
}

impl Frame {
    /// The frame's type.
    pub fn frame_type(&self) -> FrameType {
        match self {
            Frame::Hello(_) => FrameType::Hello,
            Frame::HelloAck(_) => FrameType::HelloAck,
            Frame::Command(_) => FrameType::Command,
            Frame::SetSupport(_) => FrameType::SetSupport,
            Frame::EnableServos(_) => FrameType::EnableServos,
            Frame::Ack(_) => FrameType::Ack,
            Frame::Sensor(_) => FrameType::Sensor,
        }
    }

    /// Bytes this frame takes on the wire, delimiter included.
    pub fn wire_len(&self) -> usize {
        self.frame_type().wire_len()
    }
}
