//! The device side of the protocol and the physics, in process and in lockstep.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::wire::*;
use slimdog_robot::{Geometry, ServoMap};
use slimdog_sim::device::{Clocking, Device};
use slimdog_sim::selftest::{self, Driver};

fn robot() -> RobotConfig {
    RobotConfig::embedded_default().unwrap()
}

fn stand_pulses(robot: &RobotConfig) -> [u16; SERVO_COUNT] {
    let q = Geometry::new(robot).standing_pose(robot.controller.stance_height_m);
    ServoMap::new(robot).unwrap().pulses_for(&q)
}

fn sensor(frame: Option<Frame>) -> Sensor {
    match frame {
        Some(Frame::Sensor(s)) => s,
        other => panic!("expected a sensor frame, got {other:?}"),
    }
}

#[test]
fn self_test_figures_hold() {
    let r = selftest::run(&robot(), 1).unwrap();
    // The rig holds a limp robot upright at every schedule height and after a knock.
    assert!(r.limp_up_z_min >= 0.95, "{r:?}");
    assert!(r.knock_recovery_up_z >= 0.9, "{r:?}");
    assert!(r.limp_rope_share >= 0.9, "{r:?}");
    assert_eq!(
        r.rope_line_penetration_mm, 0.0,
        "no rope line passes through the body: {r:?}"
    );
    assert!(r.stand_robot_share >= 0.95, "{r:?}");
    assert!(
        r.high_support_rope_share > 0.2 && r.high_support_rope_share < 1.0,
        "at 47.5 cm the rope carries a clear part, not all: {r:?}"
    );
    assert!(r.max_foot_penetration_mm <= 5.0, "{r:?}");
    assert!(r.max_link_penetration_mm <= 5.0, "{r:?}");
    // A passive hang at 39 cm puts the body at limp_body_height_39_m; a trotting robot that
    // carries itself keeps it clearly higher (measured: 0.388 m against 0.335 m) and carries
    // most of its weight (measured: 0.65).
    assert!(
        r.scripted_trot_min_body_height_m > r.limp_body_height_39_m + 0.03,
        "the robot holds itself up through the trot: {r:?}"
    );
    assert!(r.scripted_trot_robot_share >= 0.5, "{r:?}");
    // The support heights (issue 23): standing, the body's bottom is at 0.40 m (so 47.5 cm
    // loads the rope while standing and 39 cm is slack); the rope carries the whole limp
    // weight with the bottom 8.5 cm below the support height (measured 0.0852 m and 0.4018 m;
    // four lines of 62.5 N/m, slanted, under 20.6 N: 8.2 cm were they vertical).
    assert!(
        (0.39..0.41).contains(&r.stand_body_bottom_m),
        "standing bottom {r:?}"
    );
    assert!(
        (0.08..0.09).contains(&r.full_weight_drop_m),
        "full-weight drop {r:?}"
    );
    // The legs are a multibody: the limits are exact joint-space constraints.
    assert!(
        r.scripted_trot_max_limit_excess_rad <= 0.01,
        "joint limits hold: {r:?}"
    );
    // Where failure happens (issue 23, item 4), at 32.5 cm. The lines wrap the robot instead
    // of passing through it: at most the wrap's 0.2 mm tolerance inside any part, in a roll to
    // 90° and with the body turned over (the issue asks for at most 5 mm; measured 0.20).
    let f = &r.failures;
    for pen in [
        f.nose_dive_line_penetration_mm,
        f.roll_line_penetration_mm,
        f.turned_over_line_penetration_mm,
    ] {
        assert!(pen <= 0.25, "{f:?}");
    }
    assert!(
        f.roll_reached_deg >= 88.0,
        "the hands turned it onto its side: {f:?}"
    );
    assert!(
        f.turned_over_reached_deg >= 170.0,
        "the hands turned it over: {f:?}"
    );
    // Turned over limp inside its wrapped lines, the robot rights itself (measured: upright
    // again 2.5 s after it was let go, up_z 0.998): no inverted equilibrium on the rope.
    assert!(!f.inverted_equilibrium, "{f:?}");
    assert!(f.turned_over_up_z_after >= 0.95, "{f:?}");
    // The nose-dive puts the front knees on the floor: the ground truth calls it a fall
    // (measured 0.25 s after the fold, seed 1).
    assert!(f.nose_dive_truth_fall_s.is_some_and(|t| t < 2.0), "{f:?}");
    // Speed is measured by `cargo bench -p slimdog-sim` and reported, never asserted here.
}

#[test]
fn the_other_rig_layouts_fail_what_the_shipped_one_holds() {
    // docs/MEASUREMENTS.md, "The rig layouts' self-test": one belly rope, two lines on the centreline and two
    // slings sliding over the hook each fail at least one of: upright when hung limp, upright
    // after a knock, lines clear of the body.
    for name in ["single-belly", "two-lines-centreline", "two-sliding-slings"] {
        let robot = robot().with_rig(name).unwrap();
        let r = selftest::run(&robot, 1).unwrap();
        let holds = r.limp_up_z_min >= 0.95
            && r.knock_recovery_up_z >= 0.9
            && r.rope_line_penetration_mm == 0.0;
        assert!(!holds, "{name}: {r:?}");
    }
}

/// Run a fixed script of frames through a fresh lockstep device and return every byte it sent.
fn scripted_stream(seed: u64) -> Vec<u8> {
    let robot = robot();
    let stand = stand_pulses(&robot);
    let mut device = Device::new(&robot, Clocking::Lockstep, seed).unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_WIRE_LEN];
    let mut send = |device: &mut Device, f: Frame, out: &mut Vec<u8>| {
        let n = encode(&f, &mut buf).unwrap();
        device.on_bytes(&buf[..n], out).unwrap();
    };
    send(
        &mut device,
        Frame::Hello(Hello {
            seq: 1,
            protocol_version: 1,
        }),
        &mut out,
    );
    send(
        &mut device,
        Frame::SetSupport(SetSupport {
            seq: 2,
            height_mm: 390,
        }),
        &mut out,
    );
    send(
        &mut device,
        Frame::EnableServos(EnableServos::all(3)),
        &mut out,
    );
    for k in 0..400u16 {
        let mut pulses = stand;
        // Wiggle the knees so the stream has dynamics in it.
        let wiggle = ((f64::from(k) * 0.1).sin() * 80.0) as i16;
        for j in [2usize, 5, 8, 11] {
            pulses[j] = (pulses[j] as i16 + wiggle) as u16;
        }
        send(
            &mut device,
            Frame::Command(Command {
                seq: k,
                flags: 0,
                pulses_us: pulses,
            }),
            &mut out,
        );
    }
    out
}

#[test]
fn same_seed_and_commands_give_a_bit_identical_sensor_stream() {
    let a = scripted_stream(7);
    let b = scripted_stream(7);
    assert!(a.len() > 400 * 20);
    assert_eq!(a, b);
    let c = scripted_stream(8);
    assert_ne!(a, c, "another seed gives other noise");
}

/// After a reboot (the DTR reset of `--reset-on-open`) the hello answer says the reset pin.
#[test]
fn a_reboot_is_an_external_reset() {
    let robot = robot();
    let mut d = Device::new(&robot, Clocking::Lockstep, 1).unwrap();
    let hello = |d: &mut Device| {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode(
            &Frame::Hello(Hello {
                seq: 1,
                protocol_version: PROTOCOL_VERSION,
            }),
            &mut buf,
        )
        .unwrap();
        let mut out = Vec::new();
        d.on_bytes(&buf[..n], &mut out).unwrap();
        let mut decoder = Decoder::new();
        match decoder.feed(&out).next() {
            Some(Ok(Frame::HelloAck(a))) => a.reset_cause,
            other => panic!("a HelloAck, got {other:?}"),
        }
    };
    assert_eq!(hello(&mut d).name(), "power-on");
    d.reboot(0.0);
    assert_eq!(hello(&mut d).name(), "external");
}

/// The simulated device is always built for the robot it runs: its HelloAck carries that
/// robot's fingerprint (another gyro range: another IMU-ranges hash) and a power-on reset.
#[test]
fn the_hello_answer_names_the_robot_it_runs() {
    let shipped = robot();
    let mut fast = shipped.clone();
    fast.imu.gyro_range_dps = 1000.0;
    for r in [&shipped, &fast] {
        let mut d = Driver::new(r, 1).unwrap();
        let Some(Frame::HelloAck(a)) = d
            .send(Frame::Hello(Hello {
                seq: 3,
                protocol_version: PROTOCOL_VERSION,
            }))
            .unwrap()
        else {
            panic!("a HelloAck")
        };
        assert_eq!(a.protocol_version, PROTOCOL_VERSION);
        assert_eq!(a.robot_fingerprint, r.firmware_numbers().fingerprint());
        assert_eq!(a.reset_cause.name(), "power-on");
    }
    assert_eq!(
        fast.firmware_numbers()
            .fingerprint()
            .differing(&shipped.firmware_numbers().fingerprint()),
        [slimdog_protocol::identity::KeyGroup::ImuRanges]
    );
}

#[test]
fn answers_echo_sequence_numbers_and_device_time_advances_one_period() {
    let robot = robot();
    let mut d = Driver::new(&robot, 1).unwrap();
    let ack = d
        .send(Frame::Hello(Hello {
            seq: 77,
            protocol_version: 1,
        }))
        .unwrap();
    assert!(matches!(
        ack,
        Some(Frame::HelloAck(HelloAck {
            seq: 77,
            servo_count: 12,
            ..
        }))
    ));
    d.send(Frame::EnableServos(EnableServos::all(78))).unwrap();
    for _ in 0..200 {
        d.command(stand_pulses(&robot)).unwrap();
    }
    let s1 = sensor(d.command(stand_pulses(&robot)).unwrap());
    let s2 = sensor(d.command(stand_pulses(&robot)).unwrap());
    assert_eq!(s2.seq, s1.seq.wrapping_add(1));
    assert_eq!(s2.device_time_us - s1.device_time_us, 5000);
    assert_ne!(s1.flags & SENSOR_FLAG_IMU_NEW, 0);
    // Standing still after a second, the accelerometer reads about +1 g on z (8192 counts per g at ±4 g).
    assert!((s2.accel_raw[2] - 8192).abs() < 600, "{s2:?}");
}

#[test]
fn gauge_samples_arrive_at_the_hx711_rate() {
    let robot = robot();
    let mut d = Driver::new(&robot, 1).unwrap();
    d.setup(Some(0.475), true).unwrap();
    let mut new = 0;
    for _ in 0..200 {
        let s = sensor(d.command(stand_pulses(&robot)).unwrap());
        if s.flags & SENSOR_FLAG_GAUGE_NEW != 0 {
            new += 1;
        }
    }
    // 200 periods of 5 ms = 1 s at 80 samples/s.
    assert!((79..=81).contains(&new), "{new} new gauge samples in 1 s");
}

#[test]
fn garbage_is_counted_and_dropped_and_the_device_keeps_answering() {
    let robot = robot();
    let mut device = Device::new(&robot, Clocking::Lockstep, 1).unwrap();
    let mut out = Vec::new();
    device
        .on_bytes(&[0x13, 0x37, 0xff, 0x00, 0x05, 0x01, 0x02, 0x00], &mut out)
        .unwrap();
    assert!(out.is_empty());
    assert_eq!(device.stats().bad_frames, 2);
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = encode(
        &Frame::Command(Command {
            seq: 5,
            flags: 0,
            pulses_us: stand_pulses(&robot),
        }),
        &mut buf,
    )
    .unwrap();
    // A truncated frame followed by a whole one: the truncated one is lost, the next answered.
    let mut bytes = buf[..n / 2].to_vec();
    bytes.push(0);
    bytes.extend_from_slice(&buf[..n]);
    device.on_bytes(&bytes, &mut out).unwrap();
    let frames: Vec<_> = Decoder::new().feed(&out).collect();
    assert_eq!(frames.len(), 1);
    let Ok(Frame::Sensor(s)) = frames[0] else {
        panic!("{frames:?}")
    };
    assert_eq!(s.seq, 5);
    assert_eq!(s.rx_errors, 3);
    // A device-to-host frame sent to the device is counted, not answered.
    let n = encode(&Frame::Ack(Ack::default()), &mut buf).unwrap();
    out.clear();
    device.on_bytes(&buf[..n], &mut out).unwrap();
    assert!(out.is_empty());
    assert_eq!(device.stats().unexpected_frames, 1);
}

#[test]
fn pulses_outside_the_servo_range_are_clamped_and_flagged() {
    let robot = robot();
    let mut d = Driver::new(&robot, 1).unwrap();
    d.setup(None, true).unwrap();
    let mut pulses = stand_pulses(&robot);
    pulses[0] = 100;
    pulses[1] = 9000;
    let s = sensor(d.command(pulses).unwrap());
    assert_ne!(s.flags & SENSOR_FLAG_PULSE_CLAMPED, 0);
    assert_eq!(d.device.stats().clamped_pulses, 2);
    let s = sensor(d.command(stand_pulses(&robot)).unwrap());
    assert_eq!(s.flags & SENSOR_FLAG_PULSE_CLAMPED, 0);
}

#[test]
fn watchdog_goes_limp_without_commands_and_hello_clears_it() {
    let robot = robot();
    let mut device = Device::new(&robot, Clocking::Realtime, 1).unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_WIRE_LEN];
    let mut send = |device: &mut Device, f: Frame, out: &mut Vec<u8>| {
        let n = encode(&f, &mut buf).unwrap();
        out.clear();
        device.on_bytes(&buf[..n], out).unwrap();
        Decoder::new().feed(out).next().and_then(|r| r.ok())
    };
    send(
        &mut device,
        Frame::Hello(Hello {
            seq: 1,
            protocol_version: 1,
        }),
        &mut out,
    );
    send(
        &mut device,
        Frame::EnableServos(EnableServos::all(2)),
        &mut out,
    );
    let cmd = Frame::Command(Command {
        seq: 3,
        flags: 0,
        pulses_us: stand_pulses(&robot),
    });
    send(&mut device, cmd, &mut out);
    device.advance_to(0.05);
    assert!(device.servos_enabled(), "within the 100 ms watchdog");
    device.advance_to(0.2);
    assert!(
        !device.servos_enabled(),
        "limp after 100 ms without a command"
    );
    assert_eq!(device.stats().watchdog_trips, 1);
    let s = sensor(send(&mut device, cmd, &mut out));
    assert_ne!(s.flags & SENSOR_FLAG_WATCHDOG, 0);
    assert_eq!(
        s.flags & SENSOR_FLAG_SERVOS_ENABLED,
        0,
        "not re-armed by a command"
    );
    send(
        &mut device,
        Frame::Hello(Hello {
            seq: 4,
            protocol_version: 1,
        }),
        &mut out,
    );
    let s = sensor(send(&mut device, cmd, &mut out));
    assert_eq!(
        s.flags & SENSOR_FLAG_WATCHDOG,
        0,
        "a hello clears the watchdog flag"
    );
}

#[test]
fn support_is_refused_above_the_platform_and_none_removes_the_rope() {
    let robot = robot();
    let mut d = Driver::new(&robot, 1).unwrap();
    let a = d
        .send(Frame::SetSupport(SetSupport {
            seq: 9,
            height_mm: 2000,
        }))
        .unwrap();
    assert!(matches!(
        a,
        Some(Frame::Ack(Ack {
            seq: 9,
            status: ACK_REFUSED,
            ..
        }))
    ));
    let a = d
        .send(Frame::SetSupport(SetSupport {
            seq: 10,
            height_mm: NO_SUPPORT_MM,
        }))
        .unwrap();
    assert!(matches!(
        a,
        Some(Frame::Ack(Ack {
            seq: 10,
            status: ACK_OK,
            ..
        }))
    ));
    assert_eq!(d.device.world().rope().support_height_m, None);
    // Limp with no rope: the robot falls and the rope carries nothing.
    d.send(Frame::EnableServos(EnableServos::none(11))).unwrap();
    for _ in 0..400 {
        d.command(stand_pulses(&robot)).unwrap();
    }
    assert_eq!(d.device.world().rope().tension_n, 0.0);
    assert!(
        d.device.world().body_state().position[2] < 0.3,
        "the limp robot collapsed"
    );
}

#[test]
fn a_re_stand_before_a_trial_puts_a_collapsed_robot_back_on_its_feet_and_time_goes_on() {
    let robot = robot();
    for re_stand in [false, true] {
        let mut d = Driver::new(&robot, 1).unwrap();
        d.device.set_re_stand_each_trial(re_stand);
        d.send(Frame::SetSupport(SetSupport {
            seq: 1,
            height_mm: NO_SUPPORT_MM,
        }))
        .unwrap();
        // Limp with no rope: the robot collapses.
        d.send(Frame::EnableServos(EnableServos::none(2))).unwrap();
        for _ in 0..400 {
            d.command(stand_pulses(&robot)).unwrap();
        }
        let collapsed = d.device.world().body_state().position[2];
        assert!(collapsed < 0.3, "{collapsed}");
        let before_us = d.device.device_time_us();
        // The next trial's support height.
        d.send(Frame::SetSupport(SetSupport {
            seq: 3,
            height_mm: 390,
        }))
        .unwrap();
        // What the trial starts from, before any command of it.
        let z = d.device.world().body_state().position[2];
        d.send(Frame::EnableServos(EnableServos::all(4))).unwrap();
        for _ in 0..200 {
            d.command(stand_pulses(&robot)).unwrap();
        }
        assert_eq!(d.device.world().rope().support_height_m, Some(0.39));
        assert_eq!(
            d.device.device_time_us(),
            before_us + 200 * 5000,
            "the clock goes on"
        );
        if re_stand {
            assert_eq!(d.device.stats().re_stands, 2, "at each support height");
            assert!(z > 0.38, "standing again at the trial's start: {z}");
        } else {
            assert_eq!(d.device.stats().re_stands, 0);
            assert!(
                (z - collapsed).abs() < 1e-9,
                "without it the trial starts as the last one left the robot: {z}"
            );
        }
    }
}

/// EnableServos's mask powers only its channels; the others stay limp.
#[test]
fn only_the_servos_of_the_mask_are_powered() {
    let robot = robot();
    let mut device = Device::new(&robot, Clocking::Lockstep, 1).unwrap();
    let stand = stand_pulses(&robot);
    let command = |seq| {
        Frame::Command(Command {
            seq,
            flags: 0,
            pulses_us: stand,
        })
    };
    let on = |d: &Device| d.world().powered();
    // The front-right knee alone (channel 5), as `slimdog calibrate` jogs it.
    let knee = robot.servos.iter().position(|s| s.channel == 5).unwrap();
    device.handle(&Frame::EnableServos(EnableServos {
        seq: 1,
        mask: 1 << 5,
    }));
    for k in 0..4 {
        device.handle(&command(2 + k));
    }
    let p = on(&device);
    assert!(p[knee] && p.iter().filter(|x| **x).count() == 1, "{p:?}");
    assert!(device.servos_enabled());
    // Then the front-left leg (channels 0..3) instead.
    device.handle(&Frame::EnableServos(EnableServos {
        seq: 9,
        mask: 0b111,
    }));
    for k in 0..4 {
        device.handle(&command(10 + k));
    }
    let p = on(&device);
    let expected: Vec<bool> = robot.servos.iter().map(|s| s.channel < 3).collect();
    assert_eq!(p.to_vec(), expected);
    device.handle(&Frame::EnableServos(EnableServos::none(20)));
    device.handle(&command(21));
    assert!(on(&device).iter().all(|x| !x));
    assert!(!device.servos_enabled());
}

/// The operator's hands (`--operator-stdin`): `hold` lifts the limp robot level to the bench's
/// height and keeps it there still; `hang 2` puts 2 kg on the hook the gauge reads.
#[test]
fn the_operator_holds_the_robot_level_and_hangs_a_mass_on_the_hook() {
    use slimdog_sim::operator::OperatorAction;
    let robot = robot();
    let mut device = Device::new(&robot, Clocking::Lockstep, 1).unwrap();
    device.handle(&Frame::SetSupport(SetSupport {
        seq: 1,
        height_mm: NO_SUPPORT_MM,
    }));
    device.world_mut().operate(OperatorAction::Hold);
    assert!(device.world().held());
    // 3 s (the lift takes 1 s) with every servo limp.
    for _ in 0..600 {
        device.advance_period();
    }
    let g = device.ground_truth();
    let z = g.body_position_m[2];
    assert!(
        (z - robot.bench.hold_height_m).abs() < 0.01,
        "held at {z} m, the bench's {} m",
        robot.bench.hold_height_m
    );
    let [x, y, _, _] = g.body_orientation_xyzw;
    // Level: the quaternion's x and y are half the roll and pitch.
    assert!(
        x.abs() < 0.01 && y.abs() < 0.01,
        "{:?}",
        g.body_orientation_xyzw
    );
    let v = g.body_velocity_m_s;
    assert!(v.iter().all(|c| c.abs() < 0.01), "still: {v:?}");
    assert!(
        g.foot_contact.iter().all(|c| *c == 0),
        "feet clear: {:?}",
        g.foot_contact
    );
    assert_eq!(g.rope_force_n, 0.0, "nothing on the hook");
    device.world_mut().operate(OperatorAction::Hang(2.0));
    device.advance_period();
    let f = device.ground_truth().rope_force_n;
    assert!(
        (f - 2.0 * slimdog_config::GRAVITY_M_S2).abs() < 1e-9,
        "{f} N"
    );
    device.world_mut().operate(OperatorAction::Release);
    assert!(!device.world().held());
}
