//! The device's identity at the hello: a firmware built for other robot numbers, or of another
//! protocol version, is refused before the servos are enabled, naming what differs and the
//! command that fixes it; the reset cause is kept for the report.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use rt_controller::mock::MockLink;
use rt_controller::report::{ControllerReport, StopKind};
use rt_controller::runtime::{Event, FirmwareCheck, Pacing, RuntimeError};
use slimdog_protocol::identity::ResetCause;
use slimdog_protocol::wire::Frame;

use common::{configs, runtime_unstarted};

fn on_time() -> rt_controller::mock::LatencyScript {
    Box::new(|_| Some(1000))
}

/// Whether the controller sent an EnableServos.
fn enabled_servos(rt: &common::MockRuntime) -> bool {
    rt.device()
        .link()
        .sent
        .newest(8)
        .iter()
        .any(|f| matches!(f, Frame::EnableServos(_)))
}

#[test]
fn a_firmware_built_for_another_gyro_range_is_refused_naming_the_imu_ranges() {
    let (robot, _) = configs();
    let mut built_for = robot.clone();
    built_for.imu.gyro_range_dps = 1000.0;
    let (mut rt, _clock) = runtime_unstarted(
        on_time(),
        |mut l: MockLink| {
            l.robot_fingerprint = built_for.firmware_numbers().fingerprint();
            l
        },
        |cfg| {
            cfg.firmware = FirmwareCheck::new(&robot).board(
                "/dev/ttyACM0",
                Some(std::path::Path::new("my-slimdog.toml")),
            )
        },
        vec![],
        Pacing::Realtime,
    );
    let err = rt.start().expect_err("a firmware for another gyro range");
    assert!(
        matches!(err, RuntimeError::FirmwareMismatch { .. }),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        "rt-controller: the device's firmware was built for other robot numbers than my-slimdog.toml: \
         imu.gyro_range_dps, imu.accel_range_g differ (my-slimdog.toml has imu.gyro_range_dps = 500, \
         imu.accel_range_g = 4); build and flash the firmware for my-slimdog.toml: \
         `slimdog firmware flash --port /dev/ttyACM0 --robot my-slimdog.toml`"
    );
    assert!(!enabled_servos(&rt), "the servos were never enabled");
    // The device's identity is kept for the report all the same.
    let device = rt.stats().device.expect("the hello was answered");
    assert_eq!(
        device.robot_fingerprint,
        built_for.firmware_numbers().fingerprint()
    );
}

#[test]
fn two_groups_that_differ_are_both_named_and_the_simulator_gets_its_own_fix() {
    let (robot, _) = configs();
    let mut built_for = robot.clone();
    built_for.serial.baud = 500_000;
    built_for.sim.watchdog_ms = 50.0;
    let (mut rt, _clock) = runtime_unstarted(
        on_time(),
        |mut l: MockLink| {
            l.robot_fingerprint = built_for.firmware_numbers().fingerprint();
            l
        },
        |cfg| cfg.firmware = FirmwareCheck::new(&robot).emulated(None),
        vec![],
        Pacing::Realtime,
    );
    let err = rt
        .start()
        .expect_err("a firmware for another baud and watchdog");
    assert_eq!(
        err.to_string(),
        "rt-controller: the device's firmware was built for other robot numbers than the shipped \
         config/slimdog.toml: serial.baud, sim.watchdog_ms differ (the shipped config/slimdog.toml \
         has serial.baud = 1000000, sim.watchdog_ms = 100); build the simulator's firmware \
         (slimdog-sim --firmware ELF) for the shipped config/slimdog.toml: `slimdog firmware build`, \
         and give slimdog-sim that ELF"
    );
    assert!(!enabled_servos(&rt));
}

#[test]
fn a_firmware_of_protocol_version_1_is_named_not_taken_for_a_silent_port() {
    let (robot, _) = configs();
    let (mut rt, _clock) = runtime_unstarted(
        on_time(),
        |mut l: MockLink| {
            l.hello_ack_v1 = true;
            l
        },
        |cfg| cfg.firmware = FirmwareCheck::new(&robot).board("/dev/ttyACM1", None),
        vec![],
        Pacing::Realtime,
    );
    let err = rt.start().expect_err("an old firmware");
    assert_eq!(
        err.to_string(),
        "rt-controller: the device speaks protocol version 1, this controller 3; build and flash the \
         firmware for the shipped config/slimdog.toml: `slimdog firmware flash --port /dev/ttyACM1`"
    );
    assert!(!enabled_servos(&rt));
}

#[test]
fn the_reset_cause_is_logged_and_reported() {
    let (mut rt, _clock) = runtime_unstarted(
        on_time(),
        |mut l: MockLink| {
            l.reset_cause = ResetCause(ResetCause::BROWN_OUT);
            l
        },
        |_| {},
        vec![],
        Pacing::Realtime,
    );
    rt.start().expect("the shipped robot's firmware starts");
    assert!(
        rt.bus().events.iter().any(|e| matches!(
            e,
            Event::Started { reset_cause, .. } if *reset_cause == ResetCause(ResetCause::BROWN_OUT)
        )),
        "{:?}",
        rt.bus().events
    );
    let report = rt_controller::report::of_run(
        rt.stats(),
        StopKind::Done,
        None,
        false,
        String::new(),
        Default::default(),
    );
    let device = report
        .device
        .clone()
        .expect("the device's identity in the report");
    assert_eq!(device.reset_cause, "brown-out");
    assert_eq!(device.reset_flags, ResetCause::BROWN_OUT);
    assert!(device.reset_alarming);
    // And it survives the report's file.
    let json = serde_json::to_string(&report).unwrap();
    let back: ControllerReport = serde_json::from_str(&json).unwrap();
    assert_eq!(back.device, Some(device));
}
