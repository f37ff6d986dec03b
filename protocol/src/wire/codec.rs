//! A frame to and from its bytes: the little-endian body after its type byte, the CRC, and COBS
//! with its 0x00 delimiter.

use super::{
    Ack, CRC16, Command, DecodeError, EnableServos, EncodeError, Frame, FrameType,
    HELLO_ACK_VERSION_PREFIX_LEN, Hello, HelloAck, MAX_RAW_LEN, PROTOCOL_VERSION, SERVO_COUNT,
    Sensor, SetSupport,
};
use crate::identity::{KEY_GROUP_COUNT, ResetCause, RobotFingerprint};

#[cfg(doc)]
use super::MAX_WIRE_LEN;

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
