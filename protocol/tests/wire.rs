//! The wire format: round trips, chunked feeds, corruption, and the spec's test vectors.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use proptest::prelude::*;
use slimdog_protocol::identity::{KEY_GROUP_COUNT, ResetCause, RobotFingerprint};
use slimdog_protocol::wire::*;

fn arb_frame() -> impl Strategy<Value = Frame> {
    prop_oneof![
        (any::<u16>(), any::<u16>()).prop_map(|(seq, protocol_version)| Frame::Hello(Hello {
            seq,
            protocol_version
        })),
        (
            any::<u16>(),
            any::<u16>(),
            any::<u16>(),
            any::<u8>(),
            any::<u32>(),
            any::<u8>(),
            any::<[u16; KEY_GROUP_COUNT]>()
        )
            .prop_map(
                |(
                    seq,
                    protocol_version,
                    firmware_version,
                    servo_count,
                    device_time_us,
                    reset_cause,
                    hashes,
                )| {
                    Frame::HelloAck(HelloAck {
                        seq,
                        protocol_version,
                        firmware_version,
                        servo_count,
                        device_time_us,
                        reset_cause: ResetCause(reset_cause),
                        robot_fingerprint: RobotFingerprint(hashes),
                    })
                }
            ),
        (any::<u16>(), any::<u8>(), any::<[u16; SERVO_COUNT]>()).prop_map(
            |(seq, flags, pulses_us)| Frame::Command(Command {
                seq,
                flags,
                pulses_us
            })
        ),
        (any::<u16>(), any::<u16>())
            .prop_map(|(seq, height_mm)| Frame::SetSupport(SetSupport { seq, height_mm })),
        (any::<u16>(), any::<u16>())
            .prop_map(|(seq, mask)| Frame::EnableServos(EnableServos { seq, mask })),
        (any::<u16>(), any::<u8>(), any::<u8>()).prop_map(|(seq, of_type, status)| Frame::Ack(
            Ack {
                seq,
                of_type,
                status
            }
        )),
        (
            any::<u16>(),
            any::<u32>(),
            any::<[i16; 3]>(),
            any::<[i16; 3]>(),
            any::<i32>(),
            any::<u8>(),
            any::<u8>()
        )
            .prop_map(
                |(seq, device_time_us, accel_raw, gyro_raw, gauge_raw, flags, rx_errors)| {
                    Frame::Sensor(Sensor {
                        seq,
                        device_time_us,
                        accel_raw,
                        gyro_raw,
                        gauge_raw,
                        flags,
                        rx_errors,
                    })
                }
            ),
    ]
}

fn encode_all(frames: &[Frame]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_WIRE_LEN];
    for f in frames {
        let n = encode(f, &mut buf).unwrap();
        out.extend_from_slice(&buf[..n]);
    }
    out
}

fn decode_chunks(bytes: &[u8], chunk_sizes: &[usize]) -> (Vec<Frame>, usize, DecoderStats) {
    let mut decoder = Decoder::new();
    let mut frames = Vec::new();
    let mut errors = 0;
    let mut pos = 0;
    let mut i = 0;
    while pos < bytes.len() {
        let size = chunk_sizes[i % chunk_sizes.len()].max(1);
        let end = (pos + size).min(bytes.len());
        for r in decoder.feed(&bytes[pos..end]) {
            match r {
                Ok(f) => frames.push(f),
                Err(_) => errors += 1,
            }
        }
        pos = end;
        i += 1;
    }
    (frames, errors, decoder.stats())
}

proptest! {
    #[test]
    fn every_frame_round_trips(frame in arb_frame()) {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode(&frame, &mut buf).unwrap();
        prop_assert_eq!(n, frame.wire_len());
        prop_assert_eq!(buf[n - 1], 0);
        prop_assert!(buf[..n - 1].iter().all(|b| *b != 0), "COBS leaves no zero inside");
        let mut decoder = Decoder::new();
        let out: Vec<_> = decoder.feed(&buf[..n]).collect();
        prop_assert_eq!(out, vec![Ok(frame)]);
    }

    #[test]
    fn random_chunks_give_the_same_frames(
        frames in prop::collection::vec(arb_frame(), 1..60),
        chunks in prop::collection::vec(1usize..80, 1..20),
    ) {
        let bytes = encode_all(&frames);
        let (one, e1, _) = decode_chunks(&bytes, &[1]);
        let (many, e2, stats) = decode_chunks(&bytes, &chunks);
        prop_assert_eq!(&one, &frames);
        prop_assert_eq!(&many, &frames);
        prop_assert_eq!(e1 + e2, 0);
        prop_assert_eq!(stats.frames, frames.len() as u64);
        prop_assert_eq!(stats.bytes, bytes.len() as u64);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_every_error_is_counted(
        bytes in prop::collection::vec(any::<u8>(), 0..2000),
        chunks in prop::collection::vec(1usize..100, 1..10),
    ) {
        let (frames, errors, stats) = decode_chunks(&bytes, &chunks);
        prop_assert_eq!(stats.errors(), errors as u64);
        prop_assert_eq!(stats.frames, frames.len() as u64);
    }

    #[test]
    fn garbage_before_a_frame_is_skipped(
        garbage in prop::collection::vec(any::<u8>(), 0..300),
        frame in arb_frame(),
    ) {
        // A sender resynchronises by sending a delimiter before its frame.
        let mut bytes = garbage.clone();
        bytes.push(0);
        bytes.extend(encode_all(&[frame]));
        let (frames, _, _) = decode_chunks(&bytes, &[7]);
        prop_assert_eq!(frames.last(), Some(&frame));
    }
}

/// A small deterministic generator, so the corruption test is the same on every run.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

#[test]
fn one_percent_corruption_rejects_every_damaged_frame_and_keeps_every_intact_one() {
    let mut rng = SplitMix(2026);
    let mut frames = Vec::new();
    for i in 0..5000u32 {
        let seq = i as u16;
        frames.push(if i % 2 == 0 {
            let mut pulses_us = [1500u16; SERVO_COUNT];
            for p in &mut pulses_us {
                *p = 500 + (rng.next() % 2001) as u16;
            }
            Frame::Command(Command {
                seq,
                flags: 0,
                pulses_us,
            })
        } else {
            Frame::Sensor(Sensor {
                seq,
                device_time_us: i * 5000,
                accel_raw: [rng.next() as i16, rng.next() as i16, 8192],
                gyro_raw: [rng.next() as i16, 0, -1],
                gauge_raw: (rng.next() % 1_000_000) as i32,
                flags: SENSOR_FLAG_IMU_NEW,
                rx_errors: 0,
            })
        });
    }
    // Encode, remembering where each frame's bytes are.
    let mut bytes = Vec::new();
    let mut spans = Vec::new();
    let mut buf = [0u8; MAX_WIRE_LEN];
    for f in &frames {
        let n = encode(f, &mut buf).unwrap();
        spans.push(bytes.len()..bytes.len() + n);
        bytes.extend_from_slice(&buf[..n]);
    }
    // Corrupt 1% of the bytes (each changed to a different value).
    let mut damaged_byte = vec![false; bytes.len()];
    let corruptions = bytes.len() / 100;
    for _ in 0..corruptions {
        let at = (rng.next() % bytes.len() as u64) as usize;
        let flip = (rng.next() % 255 + 1) as u8;
        bytes[at] ^= flip;
        damaged_byte[at] = true;
    }
    // A frame can be recovered when none of its bytes is damaged and the delimiter before it
    // is intact (else it merges with the damaged frame before it).
    let mut expected = Vec::new();
    for (i, span) in spans.iter().enumerate() {
        let own = damaged_byte[span.clone()].iter().any(|d| *d);
        let before = i > 0 && damaged_byte[span.start - 1];
        if !own && !before {
            expected.push(frames[i]);
        }
    }
    let (decoded, errors, stats) = decode_chunks(&bytes, &[1, 5, 17, 64, 3]);
    assert_eq!(decoded.len(), expected.len());
    assert_eq!(decoded, expected, "exactly the intact frames, in order");
    assert!(expected.len() < frames.len(), "some frames were damaged");
    assert!(errors > 0);
    assert_eq!(stats.errors(), errors as u64);
    assert!(
        expected.len() > frames.len() * 65 / 100,
        "at 1% byte errors about 0.99^31 = 73% of the frames survive: {} of {}",
        expected.len(),
        frames.len()
    );
}

#[test]
fn crc_is_crc16_ibm_3740() {
    assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
}

#[test]
fn frame_sizes() {
    assert_eq!(FrameType::Command.wire_len(), 32);
    assert_eq!(FrameType::Sensor.wire_len(), 29);
    assert_eq!(FrameType::Hello.wire_len(), 9);
    assert_eq!(FrameType::HelloAck.wire_len(), 31);
    assert_eq!(FrameType::SetSupport.wire_len(), 9);
    assert_eq!(FrameType::EnableServos.wire_len(), 9);
    assert_eq!(FrameType::Ack.wire_len(), 9);
    assert_eq!(MAX_WIRE_LEN, 32);
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The test vectors of docs/PROTOCOL.md: a firmware author checks an implementation against
/// these bytes.
#[test]
fn spec_test_vectors() {
    let mut buf = [0u8; MAX_WIRE_LEN];
    let hello = Frame::Hello(Hello {
        seq: 1,
        protocol_version: PROTOCOL_VERSION,
    });
    let n = encode(&hello, &mut buf).unwrap();
    assert_eq!(hex(&buf[..n]), "03 01 01 02 03 03 ba 98 00");
    let command = Frame::Command(Command {
        seq: 0x0102,
        flags: 0,
        pulses_us: [1500; SERVO_COUNT],
    });
    let n = encode(&command, &mut buf).unwrap();
    assert_eq!(
        hex(&buf[..n]),
        "04 02 02 01 1b dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 e8 9d 00"
    );
    let enable = Frame::EnableServos(EnableServos {
        seq: 0x0103,
        mask: 0x0007,
    });
    let n = encode(&enable, &mut buf).unwrap();
    assert_eq!(hex(&buf[..n]), "05 04 03 01 07 03 71 ad 00");
    let sensor = Frame::Sensor(Sensor {
        seq: 0x0102,
        device_time_us: 5000,
        accel_raw: [0, 0, 8192],
        gyro_raw: [1, -1, 0],
        gauge_raw: 50_000,
        flags: SENSOR_FLAG_IMU_NEW | SENSOR_FLAG_GAUGE_NEW | SENSOR_FLAG_SERVOS_ENABLED,
        rx_errors: 0,
    });
    let n = encode(&sensor, &mut buf).unwrap();
    assert_eq!(
        hex(&buf[..n]),
        "06 82 02 01 88 13 01 01 01 01 01 01 03 20 01 03 ff ff 01 03 50 c3 01 02 07 03 09 27 00"
    );
    let hello_ack = Frame::HelloAck(HelloAck {
        seq: 1,
        protocol_version: PROTOCOL_VERSION,
        firmware_version: 0x0101,
        servo_count: 12,
        device_time_us: 1500,
        reset_cause: ResetCause(ResetCause::EXTERNAL),
        robot_fingerprint: RobotFingerprint([
            0xa1b2, 0xc3d4, 0xe5f6, 0x0718, 0x293a, 0x4b5c, 0x6d7e,
        ]),
    });
    let n = encode(&hello_ack, &mut buf).unwrap();
    assert_eq!(
        hex(&buf[..n]),
        "03 81 01 02 03 06 01 01 0c dc 05 01 12 02 b2 a1 d4 c3 f6 e5 18 07 3a 29 5c 4b 7e 6d 34 7a 00"
    );
}

#[test]
fn typed_errors() {
    // A valid CRC over an unknown type byte.
    let mut raw = vec![0x7fu8, 1, 2];
    let crc = CRC16.checksum(&raw);
    raw.extend(crc.to_le_bytes());
    let mut enc = [0u8; 16];
    let n = cobs::encode(&raw, &mut enc);
    assert_eq!(
        decode_frame(&mut enc[..n]),
        Err(DecodeError::UnknownType { type_byte: 0x7f })
    );
    // A valid CRC over a Hello with a short body.
    let mut raw = vec![FrameType::Hello as u8, 1, 2];
    let crc = CRC16.checksum(&raw);
    raw.extend(crc.to_le_bytes());
    let n = cobs::encode(&raw, &mut enc);
    assert_eq!(
        decode_frame(&mut enc[..n]),
        Err(DecodeError::BadLength {
            frame_type: FrameType::Hello,
            expected: 4,
            got: 2
        })
    );
    // A version 1 HelloAck (11 bytes: no reset cause, no fingerprint): the peer's version is
    // named, not taken for a damaged frame.
    let mut raw = vec![
        FrameType::HelloAck as u8,
        7,
        0,
        1,
        0,
        0x00,
        0x01,
        12,
        0x10,
        0x27,
        0,
        0,
    ];
    let crc = CRC16.checksum(&raw);
    raw.extend(crc.to_le_bytes());
    let n = cobs::encode(&raw, &mut enc);
    let mut d = Decoder::new();
    let mut stream = enc[..n].to_vec();
    stream.push(0);
    let r: Vec<_> = d.feed(&stream).collect();
    assert_eq!(
        r,
        vec![Err(DecodeError::OtherVersion {
            protocol_version: 1,
            expected: 26,
            got: 11
        })]
    );
    assert_eq!(
        (d.stats().other_version, d.stats().peer_version),
        (1, Some(1))
    );
    assert_eq!(d.stats().errors(), 1);
    // A HelloAck of this version with a wrong length is a bad length.
    let mut raw = vec![FrameType::HelloAck as u8, 7, 0];
    raw.extend(PROTOCOL_VERSION.to_le_bytes());
    raw.extend([0u8; 8]);
    let crc = CRC16.checksum(&raw);
    raw.extend(crc.to_le_bytes());
    let n = cobs::encode(&raw, &mut enc);
    assert_eq!(
        decode_frame(&mut enc[..n]),
        Err(DecodeError::BadLength {
            frame_type: FrameType::HelloAck,
            expected: 26,
            got: 12
        })
    );
    // A flipped CRC byte.
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = encode(
        &Frame::Hello(Hello {
            seq: 9,
            protocol_version: 1,
        }),
        &mut buf,
    )
    .unwrap();
    buf[n - 2] ^= 0x40;
    assert!(matches!(
        decode_frame(&mut buf[..n - 1]),
        Err(DecodeError::BadCrc { .. })
    ));
    // Too short, and overlong.
    let mut d = Decoder::new();
    let r: Vec<_> = d.feed(&[0x02, 0x05, 0x00]).collect();
    assert_eq!(r, vec![Err(DecodeError::TooShort { len: 1 })]);
    let mut long = vec![0x11u8; MAX_WIRE_LEN + 10];
    long.push(0);
    let r: Vec<_> = d.feed(&long).collect();
    assert_eq!(
        r,
        vec![Err(DecodeError::Overlong {
            limit: MAX_WIRE_LEN,
            discarded: MAX_WIRE_LEN + 10
        })]
    );
    assert_eq!(d.stats().too_short, 1);
    assert_eq!(d.stats().overlong, 1);
    // Empty frames are not errors.
    let r: Vec<_> = d.feed(&[0, 0, 0]).collect();
    assert!(r.is_empty());
    // A buffer too small to encode into.
    let mut small = [0u8; 10];
    assert!(matches!(
        encode(&command_frame(), &mut small),
        Err(EncodeError::BufferTooSmall {
            needed: 32,
            got: 10,
            ..
        })
    ));
}

fn command_frame() -> Frame {
    Frame::Command(Command {
        seq: 1,
        flags: 0,
        pulses_us: [1500; SERVO_COUNT],
    })
}
