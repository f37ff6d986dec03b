//! The serial wire format between the PC and the robot's microcontroller.
//!
//! `docs/PROTOCOL.md` is the specification; this module is its implementation. A frame on the
//! wire is `COBS(type || body || crc16_le) || 0x00`: one type byte, a fixed-size little-endian
//! body whose length the type decides, and a CRC-16/IBM-3740 (also called CRC-16/CCITT-FALSE)
//! over type and body. COBS removes every 0x00 from the frame, so 0x00 marks where frames end and
//! a receiver finds the next frame after any garbage.
//!
//! Here: the frame types and sizes; the frames (`frames`), their encoding and decoding
//! (`codec`), why that can fail (`error`) and the streaming decoder (`decoder`).

mod codec;
mod decoder;
mod error;
mod frames;

pub use codec::{decode_frame, encode};
pub use decoder::{Decoder, DecoderStats, Feed};
pub use error::{DecodeError, EncodeError};
pub use frames::{
    ACK_OK, ACK_REFUSED, Ack, COMMAND_FLAG_LIMP, Command, EnableServos, Frame, Hello, HelloAck,
    SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_FAULT, SENSOR_FLAG_IMU_NEW, SENSOR_FLAG_PULSE_CLAMPED,
    SENSOR_FLAG_SERVOS_ENABLED, SENSOR_FLAG_WATCHDOG, SERVO_MASK_ALL, Sensor, SetSupport,
};

/// Version of this wire format, exchanged in [`Hello`] and [`HelloAck`]. Version 2 added the
/// reset cause and the robot fingerprint to [`HelloAck`]; version 3 made [`EnableServos`] a
/// per-servo mask.
pub const PROTOCOL_VERSION: u16 = 3;

/// Body bytes of the first fields of [`HelloAck`] (`seq`, `protocol_version`), the same in every
/// protocol version: a receiver reads the version of a HelloAck of another length from them.
pub const HELLO_ACK_VERSION_PREFIX_LEN: usize = 4;

/// Number of servo pulses in a [`Command`].
pub const SERVO_COUNT: usize = 12;

/// `SetSupport::height_mm` value that means "no rope".
pub const NO_SUPPORT_MM: u16 = u16::MAX;

/// The CRC of every frame (defined in [`crate::crc`]).
pub use crate::crc::CRC16;

/// Bytes a frame takes before COBS: type byte, body, CRC.
pub const fn raw_len(body_len: usize) -> usize {
    1 + body_len + 2
}

/// Bytes a frame takes on the wire: COBS adds one byte per started 254 bytes, plus the 0x00
/// delimiter.
pub const fn wire_len(body_len: usize) -> usize {
    let raw = raw_len(body_len);
    raw + raw.div_ceil(254) + 1
}

/// The type byte of each frame. Host-to-device types have the high bit clear,
/// device-to-host types set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FrameType {
    /// Host -> device: open a session.
    Hello = 0x01,
    /// Host -> device: twelve servo pulses; answered by a [`Sensor`] frame.
    Command = 0x02,
    /// Host -> device: set the support height; answered by an [`Ack`].
    SetSupport = 0x03,
    /// Host -> device: enable or disable the servos; answered by an [`Ack`].
    EnableServos = 0x04,
    /// Device -> host: answer to [`Hello`].
    HelloAck = 0x81,
    /// Device -> host: sensor readings, answer to [`Command`].
    Sensor = 0x82,
    /// Device -> host: answer to [`SetSupport`] and [`EnableServos`].
    Ack = 0x83,
}

impl FrameType {
    /// Every frame type.
    pub const ALL: [FrameType; 7] = [
        FrameType::Hello,
        FrameType::Command,
        FrameType::SetSupport,
        FrameType::EnableServos,
        FrameType::HelloAck,
        FrameType::Sensor,
        FrameType::Ack,
    ];

    /// The type of a type byte, if it is one.
    pub fn from_byte(byte: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|t| *t as u8 == byte)
    }

    /// Length of this type's body in bytes.
    pub const fn body_len(self) -> usize {
        match self {
            FrameType::Hello => Hello::BODY_LEN,
            FrameType::Command => Command::BODY_LEN,
            FrameType::SetSupport => SetSupport::BODY_LEN,
            FrameType::EnableServos => EnableServos::BODY_LEN,
            FrameType::HelloAck => HelloAck::BODY_LEN,
            FrameType::Sensor => Sensor::BODY_LEN,
            FrameType::Ack => Ack::BODY_LEN,
        }
    }

    /// Bytes a frame of this type takes on the wire, delimiter included.
    pub const fn wire_len(self) -> usize {
        wire_len(self.body_len())
    }
}

/// The largest body of any frame type.
pub const MAX_BODY_LEN: usize = {
    let mut max = 0;
    let mut i = 0;
    while i < FrameType::ALL.len() {
        let len = FrameType::ALL[i].body_len();
        if len > max {
            max = len;
        }
        i += 1;
    }
    max
};

/// The largest frame before COBS.
pub const MAX_RAW_LEN: usize = raw_len(MAX_BODY_LEN);

/// The largest frame on the wire, delimiter included: the buffer size [`encode`] needs.
pub const MAX_WIRE_LEN: usize = wire_len(MAX_BODY_LEN);
