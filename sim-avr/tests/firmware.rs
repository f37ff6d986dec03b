//! The firmware in the emulator: framing against PROTOCOL.md's test vectors and the Rust
//! encoder, the HelloAck's fingerprint and reset cause, servo pulses, the command watchdog, bad
//! frames, the sensors, a hung I2C bus, the answer latency. Each test skips (with a message)
//! where the build had no avr-gcc or simavr.

use std::path::Path;

use slimdog_config::RobotConfig;
use slimdog_protocol::identity::{KeyGroup, ResetCause};
use slimdog_protocol::wire::{
    Command, Decoder, EnableServos, Frame, Hello, HelloAck, MAX_WIRE_LEN, PROTOCOL_VERSION,
    SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_FAULT, SENSOR_FLAG_IMU_NEW, SENSOR_FLAG_PULSE_CLAMPED,
    SENSOR_FLAG_SERVOS_ENABLED, SENSOR_FLAG_WATCHDOG, Sensor, SetSupport, encode,
};
use slimdog_sim_avr::{Avr, CYCLES_PER_US, Pulse, TimedByte, firmware};

/// The firmware in a fresh emulator, or `None` (skip) where this build has none.
fn board(test: &str) -> Option<Bench> {
    let Some(elf) = slimdog_sim_avr::firmware_elf() else {
        eprintln!(
            "{test}: skipped: {}",
            slimdog_sim_avr::missing().unwrap_or("no firmware")
        );
        return None;
    };
    board_with(test, elf)
}

/// The firmware `elf` in a fresh emulator, or `None` (skip) where this build has no emulator.
fn board_with(test: &str, elf: &Path) -> Option<Bench> {
    if !slimdog_sim_avr::emulator_built() {
        eprintln!(
            "{test}: skipped: {}",
            slimdog_sim_avr::missing().unwrap_or("no simavr")
        );
        return None;
    }
    let avr = match Avr::load(elf) {
        Ok(a) => a,
        Err(e) => panic!("{test}: {e}"),
    };
    let mut b = Bench {
        avr,
        decoder: Decoder::new(),
        out: Vec::new(),
        pulses: Vec::new(),
        rx: Vec::new(),
    };
    // Start-up: the MPU6050's set-up writes and the timers.
    b.run_us(2000);
    Some(b)
}

struct Bench {
    avr: Avr,
    decoder: Decoder,
    out: Vec<TimedByte>,
    pulses: Vec<Pulse>,
    rx: Vec<u64>,
}

impl Bench {
    fn run_us(&mut self, us: u64) {
        let until = self.avr.cycle() + us * CYCLES_PER_US;
        self.avr.run_until(until).expect("the emulated core runs");
        self.avr.take_uart(&mut self.out);
        self.avr.take_pulses(&mut self.pulses);
        self.avr.take_rx_cycles(&mut self.rx);
    }

    fn send_bytes(&mut self, bytes: &[u8]) {
        assert_eq!(self.avr.uart_write(bytes), bytes.len());
    }

    fn send(&mut self, frame: &Frame) {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode(frame, &mut buf).expect("encodes");
        self.send_bytes(&buf[..n]);
    }

    /// Frames the firmware answered since the last call, with the cycle of each first byte.
    fn answers(&mut self) -> Vec<(Frame, u64)> {
        let mut frames = Vec::new();
        let mut first = None;
        for b in self.out.drain(..) {
            first.get_or_insert(b.cycle);
            if let Some(r) = self.decoder.push(b.byte) {
                let f = r.expect("the firmware's frames decode");
                frames.push((f, first.take().unwrap_or(b.cycle)));
            }
        }
        frames
    }

    /// Send `frame`, run `us`, return the single answer.
    fn ask(&mut self, frame: &Frame, us: u64) -> Frame {
        self.send(frame);
        self.run_us(us);
        let a = self.answers();
        assert_eq!(a.len(), 1, "one answer to {frame:?}, got {a:?}");
        a[0].0
    }

    fn sensor(&mut self, c: &Command, us: u64) -> Sensor {
        match self.ask(&Frame::Command(*c), us) {
            Frame::Sensor(s) => s,
            other => panic!("a sensor frame, got {other:?}"),
        }
    }

    fn hello_ack(&mut self, seq: u16) -> HelloAck {
        match self.ask(&hello(seq), 2000) {
            Frame::HelloAck(h) => h,
            other => panic!("a HelloAck, got {other:?}"),
        }
    }

    /// Send a command and run a control period: its answer, and the cycles from the command's
    /// last byte in the receiver to the answer's first byte written to the UART.
    fn timed_sensor(&mut self, c: &Command) -> (Sensor, u64) {
        self.rx.clear();
        self.send(&Frame::Command(*c));
        self.run_us(5000);
        let last_rx = *self.rx.last().expect("bytes received");
        let a = self.answers();
        let [(Frame::Sensor(s), first)] = a.as_slice() else {
            panic!("one sensor frame, got {a:?}")
        };
        (*s, first - last_rx)
    }
}

fn hello(seq: u16) -> Frame {
    Frame::Hello(Hello {
        seq,
        protocol_version: PROTOCOL_VERSION,
    })
}

fn command(seq: u16, pulses_us: [u16; 12]) -> Command {
    Command {
        seq,
        flags: 0,
        pulses_us,
    }
}

fn enable(seq: u16, on: bool) -> Frame {
    Frame::EnableServos(if on {
        EnableServos::all(seq)
    } else {
        EnableServos::none(seq)
    })
}

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).expect("hex"))
        .collect()
}

#[test]
fn hello_answered_with_the_robot_fingerprint_and_the_reset_cause() {
    let Some(mut b) = board("hello_answered_with_the_robot_fingerprint_and_the_reset_cause") else {
        return;
    };
    let h = b.hello_ack(7);
    assert_eq!(h.seq, 7);
    assert_eq!(h.protocol_version, PROTOCOL_VERSION);
    assert_eq!(h.servo_count, 12);
    // The numbers of the robot description the firmware was built for.
    let robot = RobotConfig::load(slimdog_sim_avr::firmware_robot()).expect("the build's robot");
    assert_eq!(h.robot_fingerprint, robot.firmware_numbers().fingerprint());
    // simavr starts the chip as a power-on does (PORF).
    assert_eq!(h.reset_cause, ResetCause(ResetCause::POWER_ON));
    // A brown-out reset, then an external one (the reset pin): the firmware reads MCUSR at its
    // start and says so at every hello until the next reset.
    for cause in [ResetCause::BROWN_OUT, ResetCause::EXTERNAL] {
        b.avr.reset(cause);
        b.run_us(2000);
        assert!(b.answers().is_empty(), "nothing said before a hello");
        let h = b.hello_ack(8);
        assert_eq!(h.reset_cause, ResetCause(cause));
        assert_eq!(b.hello_ack(9).reset_cause, ResetCause(cause));
        assert_eq!(h.robot_fingerprint, robot.firmware_numbers().fingerprint());
    }
}

/// The firmware built for a robot description with another gyro range answers with a
/// fingerprint that differs from the shipped robot's in the IMU ranges' hash only.
#[test]
fn a_firmware_built_for_another_gyro_range_says_so() {
    if slimdog_sim_avr::firmware_elf().is_none() || !slimdog_sim_avr::emulator_built() {
        eprintln!(
            "a_firmware_built_for_another_gyro_range_says_so: skipped: {}",
            slimdog_sim_avr::missing().unwrap_or("no firmware or emulator")
        );
        return;
    }
    let dir = tempfile::tempdir().expect("a temporary directory");
    let text = slimdog_config::DEFAULT_ROBOT_TOML.replacen(
        "gyro_range_dps = 500.0",
        "gyro_range_dps = 1000.0",
        1,
    );
    assert_ne!(text, slimdog_config::DEFAULT_ROBOT_TOML);
    let file = dir.path().join("fast-gyro.toml");
    let header = firmware::header(&text, &file, "a test").expect("a header");
    let config_h = dir.path().join(firmware::HEADER_NAME);
    std::fs::write(&config_h, header).expect("the header written");
    let made = firmware::MakeRequest {
        firmware_dir: &firmware::source_dir(),
        build_dir: dir.path(),
        config_h: &config_h,
        targets: &["all"],
    };
    made.run().expect("the firmware builds");
    let Some(mut b) = board_with(
        "a_firmware_built_for_another_gyro_range_says_so",
        &made.elf(),
    ) else {
        return;
    };
    let h = b.hello_ack(1);
    let shipped = RobotConfig::embedded_default().expect("the shipped robot");
    assert_eq!(
        h.robot_fingerprint
            .differing(&shipped.firmware_numbers().fingerprint()),
        [KeyGroup::ImuRanges]
    );
    let fast = RobotConfig::from_toml_str(&file, &text).expect("the robot with the fast gyro");
    assert_eq!(h.robot_fingerprint, fast.firmware_numbers().fingerprint());
    // And it set the chip up for it: FS_SEL 2 is +-1000 dps.
    assert_eq!((b.avr.mpu_registers()[0x1B] >> 3) & 3, 2);
}

#[test]
fn protocol_test_vectors_and_rust_frames() {
    let Some(mut b) = board("protocol_test_vectors_and_rust_frames") else {
        return;
    };
    // PROTOCOL.md's Hello vector.
    b.send_bytes(&hex("03 01 01 02 03 03 ba 98 00"));
    b.run_us(2000);
    let a = b.answers();
    assert!(
        matches!(a.as_slice(), [(Frame::HelloAck(h), _)] if h.seq == 1 && h.protocol_version == PROTOCOL_VERSION),
        "{a:?}"
    );
    // The device-to-host vector (a Sensor frame) is well formed but not for the device:
    // ignored, and not a receive error.
    b.send_bytes(&hex(
        "06 82 02 01 88 13 01 01 01 01 01 01 03 20 01 03 ff ff 01 03 50 c3 01 02 07 03 09 27 00",
    ));
    b.run_us(2000);
    assert!(b.answers().is_empty());
    // PROTOCOL.md's EnableServos vector (the front-left leg), then every servo, then its
    // Command vector.
    b.send_bytes(&hex("05 04 03 01 07 03 71 ad 00"));
    b.run_us(2000);
    let a = b.answers();
    assert!(
        matches!(a.as_slice(), [(Frame::Ack(a), _)] if a.seq == 0x0103 && a.of_type == 4 && a.status == 0),
        "{a:?}"
    );
    assert!(
        matches!(b.ask(&enable(2, true), 2000), Frame::Ack(a) if a.seq == 2 && a.of_type == 4 && a.status == 0)
    );
    b.send_bytes(&hex(
        "04 02 02 01 1b dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 e8 9d 00",
    ));
    b.run_us(2000);
    let a = b.answers();
    let [(Frame::Sensor(s), _)] = a.as_slice() else {
        panic!("{a:?}")
    };
    assert_eq!(s.seq, 0x0102);
    assert_eq!(s.rx_errors, 0);
    assert_ne!(s.flags & SENSOR_FLAG_SERVOS_ENABLED, 0);
    // Every host frame the Rust encoder makes, with fields that put zeros and 0xFF in the COBS
    // stream, is answered as PROTOCOL.md says.
    for (i, seq) in [0u16, 1, 0x00FF, 0xFF00, 0xFFFF, 0x0100]
        .into_iter()
        .enumerate()
    {
        let p = 500 + 250 * i as u16;
        let s = b.sensor(&command(seq, [p; 12]), 2000);
        assert_eq!(s.seq, seq);
        assert_eq!(s.flags & SENSOR_FLAG_PULSE_CLAMPED, 0);
        match b.ask(
            &Frame::SetSupport(SetSupport {
                seq,
                height_mm: 1200,
            }),
            2000,
        ) {
            Frame::Ack(a) => assert_eq!((a.seq, a.of_type, a.status), (seq, 3, 0)),
            other => panic!("{other:?}"),
        }
        // At or above the platform (1.5 m): refused; 0xFFFF (no rope): accepted.
        match b.ask(
            &Frame::SetSupport(SetSupport {
                seq,
                height_mm: 1500,
            }),
            2000,
        ) {
            Frame::Ack(a) => assert_eq!(a.status, 1),
            other => panic!("{other:?}"),
        }
        match b.ask(
            &Frame::SetSupport(SetSupport {
                seq,
                height_mm: 0xFFFF,
            }),
            2000,
        ) {
            Frame::Ack(a) => assert_eq!(a.status, 0),
            other => panic!("{other:?}"),
        }
        match b.ask(&hello(seq), 2000) {
            Frame::HelloAck(h) => assert_eq!(h.seq, seq),
            other => panic!("{other:?}"),
        }
        b.ask(&enable(seq, true), 2000);
    }
    // Out of range: clamped and flagged.
    let s = b.sensor(&command(9, [100; 12]), 2000);
    assert_ne!(s.flags & SENSOR_FLAG_PULSE_CLAMPED, 0);
    let s = b.sensor(&command(10, [1500; 12]), 2000);
    assert_eq!(s.flags & SENSOR_FLAG_PULSE_CLAMPED, 0);
    assert_eq!(s.rx_errors, 0);
}

#[test]
fn bad_frames_counted_and_survived() {
    let Some(mut b) = board("bad_frames_counted_and_survived") else {
        return;
    };
    b.ask(&hello(1), 2000);
    let mut good = [0u8; MAX_WIRE_LEN];
    let n = encode(&Frame::Command(command(5, [1500; 12])), &mut good).expect("encodes");
    let good = &good[..n];
    let mut stream: Vec<Vec<u8>> = Vec::new();
    // Garbage with a delimiter.
    stream.push(vec![0x13, 0x37, 0xAA, 0x55, 0xFF, 0x00]);
    // Truncated: a command's first half, then its delimiter.
    stream.push([&good[..12], &[0u8][..]].concat());
    // Oversized: 200 non-zero bytes, more than any frame.
    stream.push([vec![0x42; 200], vec![0]].concat());
    // A flipped bit (bad CRC).
    let mut flipped = good.to_vec();
    flipped[10] ^= 0x04;
    stream.push(flipped);
    // Valid COBS and CRC but an unknown type, and a known type with the wrong length.
    for raw in [vec![0x55u8, 1, 2, 3], vec![0x01u8, 1, 2]] {
        let crc = slimdog_protocol::wire::CRC16.checksum(&raw).to_le_bytes();
        let raw = [raw, crc.to_vec()].concat();
        stream.push(cobs_encode(&raw));
    }
    // Lone delimiters are not errors.
    stream.push(vec![0, 0, 0]);
    let mut rust = Decoder::new();
    for chunk in &stream {
        for &byte in chunk {
            let _ = rust.push(byte);
        }
        b.send_bytes(chunk);
        b.run_us(3000);
    }
    assert!(b.answers().is_empty(), "bad frames are never answered");
    let expected = rust.stats().errors();
    assert_eq!(expected, 6);
    let s = b.sensor(&command(5, [1500; 12]), 2000);
    assert_eq!(
        u64::from(s.rx_errors),
        expected,
        "counted like the Rust decoder: {:?}",
        rust.stats()
    );
    assert_eq!(s.seq, 5);
    // Hello clears the count.
    b.ask(&hello(2), 2000);
    assert_eq!(b.sensor(&command(6, [1500; 12]), 2000).rx_errors, 0);
}

fn cobs_encode(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8];
    let mut code_at = 0;
    let mut code = 1u8;
    for &b in raw {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
        }
    }
    out[code_at] = code;
    out.push(0);
    out
}

/// A per-servo mask: only the enabled channels pulse; a new mask changes which.
#[test]
fn only_the_enabled_servos_pulse() {
    let Some(mut b) = board("only_the_enabled_servos_pulse") else {
        return;
    };
    b.ask(&hello(1), 2000);
    // Channel 4 alone (one servo, as `slimdog calibrate` jogs it).
    b.ask(
        &Frame::EnableServos(EnableServos {
            seq: 2,
            mask: 1 << 4,
        }),
        2000,
    );
    for k in 0..10u16 {
        b.sensor(&command(k, [1500; 12]), 5000);
    }
    let channels = |b: &Bench| {
        let mut c: Vec<u32> = b.pulses.iter().map(|p| p.channel).collect();
        c.sort_unstable();
        c.dedup();
        c
    };
    assert!(b.pulses.len() >= 2, "pulses: {}", b.pulses.len());
    assert_eq!(channels(&b), [4], "only channel 4 pulses");
    // The rear-right leg (channels 9, 10, 11) instead.
    b.ask(
        &Frame::EnableServos(EnableServos {
            seq: 3,
            mask: 0b111 << 9,
        }),
        2000,
    );
    // Two servo periods for the switch to take effect, then only those.
    for k in 10..18u16 {
        b.sensor(&command(k, [1500; 12]), 5000);
    }
    b.pulses.clear();
    for k in 18..30u16 {
        b.sensor(&command(k, [1500; 12]), 5000);
    }
    assert_eq!(channels(&b), [9, 10, 11], "only the rear-right leg pulses");
    b.ask(&enable(4, false), 2000);
    for k in 30..38u16 {
        b.sensor(&command(k, [1500; 12]), 5000);
    }
    b.pulses.clear();
    for k in 38..50u16 {
        b.sensor(&command(k, [1500; 12]), 5000);
    }
    assert!(b.pulses.is_empty(), "limp: {:?}", b.pulses.first());
}

/// 200 Hz commands with changing pulses: every pulse on every pin is within 1 µs of the last
/// command the firmware had before the pulse began; none before EnableServos.
#[test]
fn pulses_within_one_microsecond() {
    let Some(mut b) = board("pulses_within_one_microsecond") else {
        return;
    };
    b.ask(&hello(1), 2000);
    // Commands before enabling: limp, no pulses.
    for k in 0..10u16 {
        b.sensor(&command(k, [1500; 12]), 5000);
    }
    assert!(
        b.pulses.is_empty(),
        "no pulses before EnableServos: {:?}",
        b.pulses.first()
    );
    b.ask(&enable(2, true), 2000);
    // For each command: the cycle its last byte was in (the firmware writes the compare registers
    // after it), the cycle of its answer's first byte (they are written by then), its pulses.
    let mut sent: Vec<(u64, u64, [u16; 12])> = Vec::new();
    for k in 0..100u16 {
        let pulses: [u16; 12] = std::array::from_fn(|c| {
            let v = 600 + ((u32::from(k) * 37 + c as u32 * 151) % 1900) as u16;
            if k % 17 == 3 && c == 4 { 2900 } else { v }
        });
        b.rx.clear();
        b.send(&Frame::Command(command(k, pulses)));
        b.run_us(5000);
        let rx_last = *b.rx.last().expect("received");
        let a = b.answers();
        let [(Frame::Sensor(s), first)] = a.as_slice() else {
            panic!("{a:?}")
        };
        assert_eq!(s.seq, k);
        let clamped = pulses.map(|p| p.clamp(500, 2500));
        sent.push((rx_last, *first, clamped));
    }
    assert!(b.pulses.len() > 200, "pulses: {}", b.pulses.len());
    let mut checked = 0;
    for p in &b.pulses {
        // The firmware writes a timer's compare values in its window between the pulses: a
        // pulse has the last command that arrived before it, or (a command that came in the
        // last 128 us of a period waits for the next window) the one before.
        let Some(last) = sent.iter().rposition(|(rx, _, _)| *rx < p.rise_cycle) else {
            continue;
        };
        let c = p.channel as usize;
        let mut allowed = vec![f64::from(sent[last].2[c])];
        if last > 0 {
            allowed.push(f64::from(sent[last - 1].2[c]));
        }
        assert!(
            allowed.iter().any(|w| (p.width_us() - w).abs() <= 1.0),
            "channel {c} at cycle {}: {} us, commanded {allowed:?} us",
            p.rise_cycle,
            p.width_us()
        );
        checked += 1;
    }
    assert!(checked > 200, "checked {checked}");
    // 50 Hz on each pin.
    let ch0: Vec<_> = b.pulses.iter().filter(|p| p.channel == 0).collect();
    for w in ch0.windows(2) {
        let period = w[1].rise_cycle - w[0].rise_cycle;
        assert!(
            period.abs_diff(320_000) <= CYCLES_PER_US,
            "a 20 ms period: {period} cycles"
        );
    }
}

#[test]
fn command_watchdog_goes_limp_and_flags() {
    let Some(mut b) = board("command_watchdog_goes_limp_and_flags") else {
        return;
    };
    b.ask(&hello(1), 2000);
    b.ask(&enable(2, true), 2000);
    for k in 0..20u16 {
        let s = b.sensor(&command(k, [1500; 12]), 5000);
        assert_eq!(s.flags & SENSOR_FLAG_WATCHDOG, 0);
    }
    let silence_from = b.avr.cycle();
    b.pulses.clear();
    // 99 ms of silence: still enabled, still pulsing.
    b.run_us(95_000);
    assert!(
        b.pulses.iter().any(|p| p.channel == 0),
        "pulses go on within the 100 ms"
    );
    b.pulses.clear();
    // Past 100 ms (and one servo period for the outputs' safe window): no more pulses.
    b.run_us(30_000);
    let after = silence_from + 125_000 * CYCLES_PER_US;
    b.pulses.clear();
    b.run_us(100_000);
    assert!(
        b.pulses.is_empty(),
        "limp after the watchdog: {:?}",
        b.pulses.first()
    );
    assert!(b.avr.cycle() > after);
    let s = b.sensor(&command(100, [1500; 12]), 2000);
    assert_ne!(s.flags & SENSOR_FLAG_WATCHDOG, 0);
    assert_eq!(s.flags & SENSOR_FLAG_SERVOS_ENABLED, 0);
    // The flag stays until a Hello.
    b.ask(&enable(3, true), 2000);
    let s = b.sensor(&command(101, [1500; 12]), 2000);
    assert_ne!(s.flags & SENSOR_FLAG_WATCHDOG, 0);
    b.ask(&hello(4), 2000);
    let s = b.sensor(&command(102, [1500; 12]), 2000);
    assert_eq!(
        s.flags & (SENSOR_FLAG_WATCHDOG | SENSOR_FLAG_SERVOS_ENABLED),
        0
    );
}

#[test]
fn sensors_read_and_flagged_new_once() {
    let Some(mut b) = board("sensors_read_and_flagged_new_once") else {
        return;
    };
    b.ask(&hello(1), 2000);
    // The MPU6050 set-up from config/slimdog.toml: DLPF_CFG 3 (44 Hz), +-500 dps, +-4 g,
    // 1 kHz, awake on the gyro's PLL.
    let r = b.avr.mpu_registers();
    assert_eq!(r[0x1A] & 0x07, 3);
    assert_eq!((r[0x1B] >> 3) & 3, 1);
    assert_eq!((r[0x1C] >> 3) & 3, 1);
    assert_eq!(r[0x19], 0);
    assert_eq!(r[0x6B], 0x01);
    b.avr.imu_sample([100, -200, 8192], [-3, 4, -5]);
    b.avr.gauge_sample(-1234);
    b.run_us(2000);
    let s = b.sensor(&command(2, [1500; 12]), 2000);
    assert_eq!(s.accel_raw, [100, -200, 8192]);
    assert_eq!(s.gyro_raw, [-3, 4, -5]);
    assert_eq!(s.gauge_raw, -1234);
    assert_eq!(
        s.flags & (SENSOR_FLAG_IMU_NEW | SENSOR_FLAG_GAUGE_NEW),
        SENSOR_FLAG_IMU_NEW | SENSOR_FLAG_GAUGE_NEW
    );
    // No new samples: the same values, not flagged new.
    b.run_us(2000);
    let s = b.sensor(&command(3, [1500; 12]), 2000);
    assert_eq!(s.gauge_raw, -1234);
    assert_eq!(s.flags & (SENSOR_FLAG_IMU_NEW | SENSOR_FLAG_GAUGE_NEW), 0);
    // The gauge's full 24-bit range, sign-extended.
    b.avr.gauge_sample(0x7F_FFFF);
    b.run_us(2000);
    assert_eq!(b.sensor(&command(4, [1500; 12]), 2000).gauge_raw, 0x7F_FFFF);
    b.avr.gauge_sample(-0x80_0000);
    b.run_us(2000);
    assert_eq!(
        b.sensor(&command(5, [1500; 12]), 2000).gauge_raw,
        -0x80_0000
    );
    // PD_SCK never stays high long enough to power the HX711 down (60 us).
    assert!(b.avr.gauge_max_sck_high_cycles() < 60 * CYCLES_PER_US);
}

/// The time from a command's last byte (its delimiter complete in the receiver) to the answer's
/// first byte written to the UART, over 200 commands with the IMU and gauge being read. Printed
/// for docs/MEASUREMENTS.md ("The firmware in simavr"); bounded here by a tenth of the 5 ms period.
#[test]
fn answer_latency_in_cycles() {
    let Some(mut b) = board("answer_latency_in_cycles") else {
        return;
    };
    b.ask(&hello(1), 2000);
    b.ask(&enable(2, true), 2000);
    let mut lat = Vec::new();
    for k in 0..200u16 {
        if k % 5 == 0 {
            b.avr.imu_sample([k as i16, 0, 8192], [0, 0, 0]);
        }
        if k % 3 == 0 {
            b.avr.gauge_sample(i32::from(k) * 100);
        }
        b.rx.clear();
        b.send(&Frame::Command(command(k, [1500; 12])));
        b.run_us(5000);
        let last_rx = *b.rx.last().expect("bytes received");
        let a = b.answers();
        let [(Frame::Sensor(_), first)] = a.as_slice() else {
            panic!("{a:?}")
        };
        lat.push(first - last_rx);
    }
    lat.sort_unstable();
    let (min, med, max) = (lat[0], lat[lat.len() / 2], lat[lat.len() - 1]);
    eprintln!(
        "answer latency, cycles: min {min} median {med} max {max} ({:.1} / {:.1} / {:.1} us)",
        min as f64 / 16.0,
        med as f64 / 16.0,
        max as f64 / 16.0
    );
    assert!(max < 5000 * CYCLES_PER_US / 10, "max {max} cycles");
}

/// The MPU6050 hangs holding SDA low: the firmware goes on answering every command on time,
/// flags IMU_FAULT with the last good sample and no IMU_NEW, tries to free the bus every
/// ~11 ms (nine clocks with SDA released, then a STOP), and reads the sensor again (set up
/// from its power-up state) once it lets go; a sensor that lets go after three clocks is freed
/// by the recovery itself.
#[test]
fn a_hung_imu_bus_is_flagged_recovered_and_never_delays_an_answer() {
    let Some(mut b) = board("a_hung_imu_bus_is_flagged_recovered_and_never_delays_an_answer")
    else {
        return;
    };
    b.ask(&hello(1), 2000);
    b.ask(&enable(2, true), 2000);
    let mut seq = 10u16;
    // A new sample, 2.5 ms for the firmware to read it (a burst read takes about 1.1 ms, and
    // the sample waits for the one under way to end), then the command: 7.5 ms a turn.
    let mut next = |b: &mut Bench, k: i16| {
        b.avr.imu_sample([k, -k, 8192], [k, 0, -k]);
        b.run_us(2500);
        seq += 1;
        b.timed_sensor(&command(seq, [1500; 12]))
    };
    let mut latency = Vec::new();
    for k in 0..10 {
        let (s, lat) = next(&mut b, k);
        latency.push(lat);
        assert_eq!(s.flags & SENSOR_FLAG_IMU_FAULT, 0, "healthy: {s:?}");
        assert_ne!(s.flags & SENSOR_FLAG_IMU_NEW, 0, "healthy: {s:?}");
        assert_eq!(s.accel_raw, [k, -k, 8192], "this turn's sample");
    }
    let good = ([9i16, -9, 8192], [9i16, 0, -9]);
    assert_eq!(b.avr.i2c_recovery().clocks, 0);

    // Hung until released: 300 ms (40 commands).
    b.avr.mpu_hang(None);
    let mut faulted_at = None;
    for k in 100..140 {
        let (s, lat) = next(&mut b, k);
        latency.push(lat);
        if s.flags & SENSOR_FLAG_IMU_FAULT != 0 {
            faulted_at.get_or_insert(k);
        }
        if faulted_at.is_some() {
            assert_ne!(
                s.flags & SENSOR_FLAG_IMU_FAULT,
                0,
                "flagged while hung: {s:?}"
            );
            assert_eq!(
                s.flags & SENSOR_FLAG_IMU_NEW,
                0,
                "nothing new while hung: {s:?}"
            );
            assert_eq!((s.accel_raw, s.gyro_raw), good, "the last good sample");
        }
    }
    // The first step that hangs times out after 1 ms: flagged in the first or second answer.
    let faulted_at = faulted_at.expect("IMU_FAULT while the sensor is hung");
    assert!(faulted_at <= 101, "flagged from command {faulted_at}");
    let r = b.avr.i2c_recovery();
    eprintln!(
        "hung 300 ms: {} recoveries ({} clocks) by the firmware",
        r.sda_pulls, r.clocks
    );
    // Each recovery: nine clocks (SDA stays low), a STOP (which the held line swallows), the
    // next try 10 ms later and its timeout 1 ms after that: about 26 in 300 ms. The test may
    // stop in the middle of one.
    assert!(
        r.clocks.abs_diff(9 * r.sda_pulls) < 9,
        "nine clocks a recovery: {r:?}"
    );
    assert_eq!(r.stops, 0, "no STOP gets through a held SDA: {r:?}");
    assert!((22..=30).contains(&r.sda_pulls), "{r:?}");

    // Released: read again within a retry period (and set up again from power-up).
    b.avr.mpu_release();
    let mut back = None;
    for k in 200..210 {
        let (s, lat) = next(&mut b, k);
        latency.push(lat);
        if s.flags & SENSOR_FLAG_IMU_NEW != 0 {
            assert_eq!(s.flags & SENSOR_FLAG_IMU_FAULT, 0, "{s:?}");
            assert_eq!(s.accel_raw, [k, -k, 8192]);
            back = Some(k);
            break;
        }
    }
    let back = back.expect("the IMU read again after its release");
    assert!(back <= 203, "back at command {back}");
    let regs = b.avr.mpu_registers();
    assert_eq!(
        (regs[0x6B], regs[0x1A] & 7, (regs[0x1B] >> 3) & 3),
        (0x01, 3, 1)
    );

    // Stuck for three clocks only: the recovery frees it, the test does nothing.
    let before = b.avr.i2c_recovery();
    b.avr.mpu_hang(Some(3));
    let mut freed = None;
    for k in 300..320 {
        let (s, lat) = next(&mut b, k);
        latency.push(lat);
        if s.flags & SENSOR_FLAG_IMU_FAULT != 0 {
            freed = Some(k);
        } else if freed.is_some() && s.flags & SENSOR_FLAG_IMU_NEW != 0 {
            break;
        }
    }
    assert!(freed.is_some(), "the hang was seen");
    assert!(!b.avr.mpu_hung(), "the recovery's clocks freed the sensor");
    let after = b.avr.i2c_recovery();
    assert_eq!(
        (
            after.clocks - before.clocks,
            after.sda_pulls - before.sda_pulls,
            after.stops - before.stops
        ),
        (3, 1, 1),
        "three clocks until SDA went high, then the STOP"
    );
    let (s, _) = next(&mut b, 400);
    assert_eq!(s.flags & SENSOR_FLAG_IMU_FAULT, 0, "{s:?}");

    latency.sort_unstable();
    let (min, med, max) = (
        latency[0],
        latency[latency.len() / 2],
        latency[latency.len() - 1],
    );
    eprintln!(
        "answer latency with the bus hung and recovered, cycles over {} commands: min {min} median {med} max {max} ({:.1} / {:.1} / {:.1} us)",
        latency.len(),
        min as f64 / 16.0,
        med as f64 / 16.0,
        max as f64 / 16.0
    );
    assert!(max < 5000 * CYCLES_PER_US / 10, "max {max} cycles");
}
