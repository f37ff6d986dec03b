//! The serial wire format between the PC and the robot's microcontroller.
//!
//! `docs/PROTOCOL.md` is the specification; this module is its implementation. A frame on the
//! wire is `COBS(type || body || crc16_le) || 0x00`: one type byte, a fixed-size little-endian
//! body whose length the type decides, and a CRC-16/IBM-3740 (also called CRC-16/CCITT-FALSE)
//! over type and body. COBS removes every 0x00 from the frame, so 0x00 marks where frames end and
//! a receiver finds the next frame after any garbage.

use crate::identity::{KEY_GROUP_COUNT, ResetCause, RobotFingerprint};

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

/// Why a frame could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The caller's buffer is shorter than the frame.
    #[error(
        "wire encode: buffer of {got} bytes is too small for a {frame_type:?} frame of {needed} bytes"
    )]
    BufferTooSmall {
        /// The frame's type.
        frame_type: FrameType,
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer has.
        got: usize,
    },
}

/// Why received bytes did not make a frame. Every variant is counted by the [`Decoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// More bytes than the largest frame arrived without a delimiter; they were discarded up to
    /// the next 0x00.
    #[error("wire decode: no delimiter within {limit} bytes ({discarded} bytes discarded)")]
    Overlong {
        /// The largest encoded frame.
        limit: usize,
        /// How many bytes were thrown away.
        discarded: usize,
    },
    /// The bytes between two delimiters are not valid COBS.
    #[error("wire decode: invalid COBS encoding in a {len}-byte frame")]
    Cobs {
        /// Encoded length.
        len: usize,
    },
    /// Too short to hold a type byte and a CRC.
    #[error("wire decode: frame of {len} bytes is too short (at least 3)")]
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// The CRC does not match the frame's contents.
    #[error(
        "wire decode: CRC mismatch (frame says {received:#06x}, contents give {computed:#06x})"
    )]
    BadCrc {
        /// The CRC in the frame.
        received: u16,
        /// The CRC of the contents.
        computed: u16,
    },
    /// The type byte names no frame type.
    #[error("wire decode: unknown frame type {type_byte:#04x}")]
    UnknownType {
        /// The type byte received.
        type_byte: u8,
    },
    /// A HelloAck of another protocol version (its body has another length, and its first
    /// bytes name another version): the peer speaks `protocol_version`.
    #[error(
        "wire decode: a HelloAck of protocol version {protocol_version} ({got}-byte body; version {PROTOCOL_VERSION} has {expected})"
    )]
    OtherVersion {
        /// The version the HelloAck names.
        protocol_version: u16,
        /// This version's body length.
        expected: usize,
        /// The body length received.
        got: usize,
    },
    /// The body length does not match the type.
    #[error("wire decode: {frame_type:?} frame has a {got}-byte body, expected {expected}")]
    BadLength {
        /// The type byte's type.
        frame_type: FrameType,
        /// The type's body length.
        expected: usize,
        /// The body length received.
        got: usize,
    },
}

/// A little-endian writer over a fixed buffer whose size the caller has checked.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn u8(&mut self, v: u8) {
        self.buf[self.pos] = v;
        self.pos += 1;
    }
    fn bytes(&mut self, v: &[u8]) {
        self.buf[self.pos..self.pos + v.len()].copy_from_slice(v);
        self.pos += v.len();
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.bytes(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.bytes(&v.to_le_bytes());
    }
}

/// A little-endian reader over a body whose length has been checked against its type.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.buf[self.pos..self.pos + N]);
        self.pos += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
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

    /// Write type byte and body (no CRC) into `w`.
    fn write_body(&self, w: &mut Writer<'_>) {
        w.u8(self.frame_type() as u8);
        match self {
            Frame::Hello(f) => {
                w.u16(f.seq);
                w.u16(f.protocol_version);
            }
            Frame::HelloAck(f) => {
                w.u16(f.seq);
                w.u16(f.protocol_version);
                w.u16(f.firmware_version);
                w.u8(f.servo_count);
                w.u32(f.device_time_us);
                w.u8(f.reset_cause.0);
                for h in f.robot_fingerprint.0 {
                    w.u16(h);
                }
            }
            Frame::Command(f) => {
                w.u16(f.seq);
                w.u8(f.flags);
                for p in f.pulses_us {
                    w.u16(p);
                }
            }
            Frame::SetSupport(f) => {
                w.u16(f.seq);
                w.u16(f.height_mm);
            }
            Frame::EnableServos(f) => {
                w.u16(f.seq);
                w.u16(f.mask);
            }
            Frame::Ack(f) => {
                w.u16(f.seq);
                w.u8(f.of_type);
                w.u8(f.status);
            }
            Frame::Sensor(f) => {
                w.u16(f.seq);
                w.u32(f.device_time_us);
                for a in f.accel_raw {
                    w.i16(a);
                }
                for g in f.gyro_raw {
                    w.i16(g);
                }
                w.i32(f.gauge_raw);
                w.u8(f.flags);
                w.u8(f.rx_errors);
            }
        }
    }

    /// Parse a body of `frame_type` whose length has been checked.
    fn read_body(frame_type: FrameType, body: &[u8]) -> Frame {
        let mut r = Reader { buf: body, pos: 0 };
        match frame_type {
            FrameType::Hello => Frame::Hello(Hello {
                seq: r.u16(),
                protocol_version: r.u16(),
            }),
            FrameType::HelloAck => {
                let seq = r.u16();
                let protocol_version = r.u16();
                let firmware_version = r.u16();
                let servo_count = r.u8();
                let device_time_us = r.u32();
                let reset_cause = ResetCause(r.u8());
                let mut hashes = [0u16; KEY_GROUP_COUNT];
                for h in &mut hashes {
                    *h = r.u16();
                }
                Frame::HelloAck(HelloAck {
                    seq,
                    protocol_version,
                    firmware_version,
                    servo_count,
                    device_time_us,
                    reset_cause,
                    robot_fingerprint: RobotFingerprint(hashes),
                })
            }
            FrameType::Command => {
                let seq = r.u16();
                let flags = r.u8();
                let mut pulses_us = [0u16; SERVO_COUNT];
                for p in &mut pulses_us {
                    *p = r.u16();
                }
                Frame::Command(Command {
                    seq,
                    flags,
                    pulses_us,
                })
            }
            FrameType::SetSupport => Frame::SetSupport(SetSupport {
                seq: r.u16(),
                height_mm: r.u16(),
            }),
            FrameType::EnableServos => Frame::EnableServos(EnableServos {
                seq: r.u16(),
                mask: r.u16(),
            }),
            FrameType::Ack => Frame::Ack(Ack {
                seq: r.u16(),
                of_type: r.u8(),
                status: r.u8(),
            }),
            FrameType::Sensor => {
                let seq = r.u16();
                let device_time_us = r.u32();
                let accel_raw = [r.i16(), r.i16(), r.i16()];
                let gyro_raw = [r.i16(), r.i16(), r.i16()];
                Frame::Sensor(Sensor {
                    seq,
                    device_time_us,
                    accel_raw,
                    gyro_raw,
                    gauge_raw: r.i32(),
                    flags: r.u8(),
                    rx_errors: r.u8(),
                })
            }
        }
    }

    /// Bytes this frame takes on the wire, delimiter included.
    pub fn wire_len(&self) -> usize {
        self.frame_type().wire_len()
    }
}

/// Encode `frame` into `out` as it goes on the wire (COBS, then the 0x00 delimiter) and return
/// the number of bytes written. Never allocates; `out` of [`MAX_WIRE_LEN`] bytes fits any frame.
pub fn encode(frame: &Frame, out: &mut [u8]) -> Result<usize, EncodeError> {
    let frame_type = frame.frame_type();
    let needed = frame_type.wire_len();
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall {
            frame_type,
            needed,
            got: out.len(),
        });
    }
    let mut raw = [0u8; MAX_RAW_LEN];
    let mut w = Writer {
        buf: &mut raw,
        pos: 0,
    };
    frame.write_body(&mut w);
    let crc = CRC16.checksum(&w.buf[..w.pos]);
    w.u16(crc);
    let raw_len = w.pos;
    let written = cobs::try_encode(&raw[..raw_len], &mut out[..needed - 1]).map_err(|_| {
        EncodeError::BufferTooSmall {
            frame_type,
            needed,
            got: out.len(),
        }
    })?;
    out[written] = 0x00;
    Ok(written + 1)
}

/// Decode one frame from its COBS bytes (without the delimiter), in place.
pub fn decode_frame(encoded: &mut [u8]) -> Result<Frame, DecodeError> {
    let len = encoded.len();
    let raw_len = cobs::decode_in_place(encoded).map_err(|_| DecodeError::Cobs { len })?;
    let raw = &encoded[..raw_len];
    if raw.len() < 3 {
        return Err(DecodeError::TooShort { len: raw.len() });
    }
    let (content, crc_bytes) = raw.split_at(raw.len() - 2);
    let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
    let computed = CRC16.checksum(content);
    if received != computed {
        return Err(DecodeError::BadCrc { received, computed });
    }
    let frame_type = FrameType::from_byte(content[0]).ok_or(DecodeError::UnknownType {
        type_byte: content[0],
    })?;
    let body = &content[1..];
    if frame_type == FrameType::HelloAck
        && body.len() != frame_type.body_len()
        && body.len() >= HELLO_ACK_VERSION_PREFIX_LEN
    {
        let protocol_version = u16::from_le_bytes([body[2], body[3]]);
        if protocol_version != PROTOCOL_VERSION {
            return Err(DecodeError::OtherVersion {
                protocol_version,
                expected: frame_type.body_len(),
                got: body.len(),
            });
        }
    }
    if body.len() != frame_type.body_len() {
        return Err(DecodeError::BadLength {
            frame_type,
            expected: frame_type.body_len(),
            got: body.len(),
        });
    }
    Ok(Frame::read_body(frame_type, body))
}

/// Counts of what a [`Decoder`] has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes fed in.
    pub bytes: u64,
    /// Frames rejected for being overlong.
    pub overlong: u64,
    /// Frames rejected for bad COBS.
    pub cobs: u64,
    /// Frames rejected for being too short.
    pub too_short: u64,
    /// Frames rejected for a CRC mismatch.
    pub bad_crc: u64,
    /// Frames rejected for an unknown type.
    pub unknown_type: u64,
    /// Frames rejected for a body length that does not fit the type.
    pub bad_length: u64,
    /// HelloAcks of another protocol version.
    pub other_version: u64,
    /// The protocol version the last of those named.
    pub peer_version: Option<u16>,
}

impl DecoderStats {
    /// All rejected frames.
    pub fn errors(&self) -> u64 {
        self.overlong
            + self.cobs
            + self.too_short
            + self.bad_crc
            + self.unknown_type
            + self.bad_length
            + self.other_version
    }

    fn count(&mut self, e: &DecodeError) {
        match e {
            DecodeError::Overlong { .. } => self.overlong += 1,
            DecodeError::Cobs { .. } => self.cobs += 1,
            DecodeError::TooShort { .. } => self.too_short += 1,
            DecodeError::BadCrc { .. } => self.bad_crc += 1,
            DecodeError::UnknownType { .. } => self.unknown_type += 1,
            DecodeError::BadLength { .. } => self.bad_length += 1,
            DecodeError::OtherVersion {
                protocol_version, ..
            } => {
                self.other_version += 1;
                self.peer_version = Some(*protocol_version);
            }
        }
    }
}

/// A streaming decoder: feed it bytes in any chunks (partial reads of a serial port) and it
/// yields each frame, or a counted error for each damaged one, as its delimiter arrives.
/// Fixed-size, no allocation.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_WIRE_LEN],
    len: usize,
    /// Bytes discarded since the buffer overflowed, until the next delimiter.
    discarding: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_WIRE_LEN],
            len: 0,
            discarding: 0,
            stats: DecoderStats {
                frames: 0,
                bytes: 0,
                overlong: 0,
                cobs: 0,
                too_short: 0,
                bad_crc: 0,
                unknown_type: 0,
                bad_length: 0,
                other_version: 0,
                peer_version: None,
            },
        }
    }

    /// What the decoder has seen so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Forget any partial frame (e.g. after the port was re-opened). Counters are kept.
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = 0;
    }

    /// Feed one byte. Returns a frame or an error when `byte` completes one; empty frames (two
    /// delimiters in a row, as senders use to resynchronise) yield nothing.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        self.stats.bytes += 1;
        if byte != 0x00 {
            if self.discarding > 0 {
                self.discarding += 1;
            } else if self.len < self.buf.len() {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.discarding = self.len + 1;
                self.len = 0;
            }
            return None;
        }
        let result = if self.discarding > 0 {
            Some(Err(DecodeError::Overlong {
                limit: MAX_WIRE_LEN,
                discarded: self.discarding,
            }))
        } else if self.len == 0 {
            None
        } else {
            Some(decode_frame(&mut self.buf[..self.len]))
        };
        self.len = 0;
        self.discarding = 0;
        match &result {
            Some(Ok(_)) => self.stats.frames += 1,
            Some(Err(e)) => self.stats.count(e),
            None => {}
        }
        result
    }

    /// Feed a chunk of bytes; the iterator yields each frame or error the chunk completes.
    /// Bytes of the chunk not consumed when the iterator is dropped are not fed.
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed {
            decoder: self,
            bytes,
            pos: 0,
        }
    }
}

/// The iterator of [`Decoder::feed`].
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut Decoder,
    bytes: &'b [u8],
    pos: usize,
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Frame, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.pos < self.bytes.len() {
            let byte = self.bytes[self.pos];
            self.pos += 1;
            if let Some(result) = self.decoder.push(byte) {
                return Some(result);
            }
        }
        None
    }
}
