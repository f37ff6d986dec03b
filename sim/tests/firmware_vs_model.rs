//! The Rust device model and the real firmware (in the emulated ATmega2560), given the same
//! command stream and seed, give the same sensor frames apart from what the emulated timing
//! changes:
//!
//! - device time: the firmware's own clock (µs since its reset, the time it took the command),
//!   the model's the world's (the end of the period the command stepped); both advance 5000 µs a
//!   command in lockstep (the firmware's give or take its loop turn, up to 22 µs measured);
//! - which samples a frame carries: the model answers after the period's physics, the firmware
//!   about 1 ms after the command's first byte with the samples it has read by then (so the
//!   first frame of a trial has no new IMU sample yet);
//! - the IMU's sample instants: the trial's sampling grid starts at the SetSupport, which the
//!   firmware device gets after the board's start-up and the Hello (about 1.5 ms of AVR time,
//!   not on the 5 ms physics grid), so the samples interpolate the body's motion at other
//!   instants of the same steps (same noise draws, other values);
//! - the servos: the firmware drives pulses from the next PWM period (up to 20 ms after a
//!   command); the model latches at its own refresh grid. Here the servos stay limp, so the
//!   world's motion is the same in both.
//!
//! - the noise draws: the board runs from its reset, so the firmware device steps the world and
//!   draws sensor noise before the trial; the same generator's draws then fall on other samples.
//!
//! Checked: seq, flags and rx_errors identical frame for frame; the gauge's readings (which
//! depend only on the physics steps, not on the sampling instants) the same sequence within the
//! noise; the IMU flagged new in every frame of
//! both but the firmware's first; the firmware's clock 5000 µs a frame.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design
#![cfg(feature = "firmware")]

use slimdog_config::RobotConfig;
use slimdog_protocol::wire::{
    Command, Decoder, Frame, Hello, MAX_WIRE_LEN, SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW,
    Sensor, SetSupport, encode,
};
use slimdog_sim::device::{Clocking, Device};
use slimdog_sim::firmware::FirmwareDevice;

fn stream() -> Vec<u8> {
    let mut frames = vec![
        Frame::Hello(Hello {
            seq: 1,
            protocol_version: 1,
        }),
        Frame::SetSupport(SetSupport {
            seq: 2,
            height_mm: 1100,
        }),
    ];
    for k in 0..200u16 {
        frames.push(Frame::Command(Command {
            seq: 100 + k,
            flags: 0,
            pulses_us: [1500; 12],
        }));
    }
    let mut bytes = Vec::new();
    for f in &frames {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode(f, &mut buf).unwrap();
        bytes.extend_from_slice(&buf[..n]);
    }
    bytes
}

fn sensors(bytes: &[u8]) -> Vec<Sensor> {
    let mut d = Decoder::new();
    bytes
        .iter()
        .filter_map(|&b| d.push(b))
        .filter_map(|r| match r.unwrap() {
            Frame::Sensor(s) => Some(s),
            _ => None,
        })
        .collect()
}

#[test]
fn model_and_firmware_give_the_same_sensor_frames() {
    let (Some(elf), true) = (
        slimdog_sim_avr::firmware_elf(),
        slimdog_sim_avr::emulator_built(),
    ) else {
        eprintln!(
            "model_and_firmware_give_the_same_sensor_frames: skipped: {}",
            slimdog_sim_avr::missing().unwrap_or("no firmware or emulator")
        );
        return;
    };
    let robot = RobotConfig::embedded_default().unwrap();
    let bytes = stream();

    let mut model = Device::new(&robot, Clocking::Lockstep, 7).unwrap();
    let mut out_model = Vec::new();
    model.on_bytes(&bytes, &mut out_model).unwrap();

    let mut fw = FirmwareDevice::new(&robot, elf, 7).unwrap();
    let mut out_fw = Vec::new();
    // The board's start-up (the MPU6050's set-up) before the controller opens the port.
    let mut none = |_| {};
    fw.advance_to(0.001, &mut out_fw, &mut none).unwrap();
    // One frame at a time, as the controller sends them in lockstep.
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if b == 0 {
            fw.on_bytes_with(&bytes[start..=i], &mut out_fw, &mut none)
                .unwrap();
            start = i + 1;
        }
    }

    let a = sensors(&out_model);
    let b = sensors(&out_fw);
    assert_eq!(a.len(), 200);
    assert_eq!(b.len(), 200);
    // The first command comes 0.4 ms after the SetSupport restarted the sampling: the model
    // has stepped its period when it answers, the firmware has no sample of the trial yet.
    assert_eq!(b[0].flags & SENSOR_FLAG_IMU_NEW, 0);
    for (k, (m, f)) in a.iter().zip(&b).enumerate() {
        assert_eq!(m.seq, f.seq);
        assert_eq!(m.rx_errors, f.rx_errors);
        let skip = if k == 0 { SENSOR_FLAG_IMU_NEW } else { 0 } | SENSOR_FLAG_GAUGE_NEW;
        assert_eq!(m.flags & !skip, f.flags & !skip, "flags of seq {}", m.seq);
    }
    // The firmware stamps a frame when it has decoded the command: 5000 µs apart, give or take
    // where its loop was when the last byte came (measured: up to 22 µs, the spread of the
    // answer latency too; bounded here by 50).
    let mut worst = 0;
    for w in b.windows(2) {
        let dt = w[1].device_time_us.wrapping_sub(w[0].device_time_us);
        worst = worst.max(dt.abs_diff(5000));
    }
    eprintln!("firmware clock: frames 5000 us apart within {worst} us");
    assert!(worst <= 50, "{worst}");
    let span = b[199].device_time_us.wrapping_sub(b[0].device_time_us);
    assert!(span.abs_diff(199 * 5000) <= 50, "{span}");
    let gauge = |s: &[Sensor]| -> Vec<i32> {
        s.iter()
            .filter(|s| s.flags & SENSOR_FLAG_GAUGE_NEW != 0)
            .map(|s| s.gauge_raw)
            .collect()
    };
    let (ga, gb) = (gauge(&a), gauge(&b));
    assert!(ga.len() > 70, "80 Hz over 1 s: {}", ga.len());
    // The board runs from its reset, so the firmware device steps the world (and draws sensor
    // noise) before the trial starts: its first reading is from before the SetSupport (no
    // rope: the offset), and from there on the same generator's draws fall on other samples.
    // So the readings agree to the noise, not to the count: within 6 standard deviations of the
    // difference of two independent draws (100 counts each).
    let offset = robot.gauge.offset_counts;
    let sigma = robot.gauge.noise_counts * 2f64.sqrt();
    assert!((f64::from(gb[0]) - offset).abs() <= 6.0 * robot.gauge.noise_counts);
    let gb = &gb[1..];
    let n = ga.len().min(gb.len());
    assert!(
        ga.len().abs_diff(gb.len()) <= 1,
        "{} vs {}",
        ga.len(),
        gb.len()
    );
    let mut worst = 0.0f64;
    for (x, y) in ga[..n].iter().zip(&gb[..n]) {
        worst = worst.max((f64::from(*x) - f64::from(*y)).abs());
    }
    eprintln!("gauge readings, model vs firmware: largest difference {worst} counts over {n}");
    assert!(worst <= 6.0 * sigma, "{worst} counts");
    let max_accel = a
        .iter()
        .zip(&b)
        .flat_map(|(m, f)| {
            (0..3).map(move |i| (i32::from(m.accel_raw[i]) - i32::from(f.accel_raw[i])).abs())
        })
        .max()
        .unwrap_or(0);
    eprintln!("largest accelerometer difference, model vs firmware frame: {max_accel} counts");
}
