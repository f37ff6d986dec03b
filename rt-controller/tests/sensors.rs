//! A failed sensor ends the trial unscored with its own reason, the robot is brought to standing
//! and its servos disabled, and the run stops naming the sensor (issue 22): scripted sensor
//! streams under the mocked serial clock.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use common::*;
use rt_controller::mock::AnswerHook;
use rt_controller::runtime::RuntimeError;
use slimdog_protocol::shm::{TrialEnd, TrialPlan};
use slimdog_protocol::wire::{Frame, SENSOR_FLAG_IMU_NEW};

/// Run `plan` with `hook` changing the answers until the runtime stops; the error and the tick.
fn run_until_stop(plan: TrialPlan, hook: AnswerHook) -> (MockRuntime, RuntimeError, u64) {
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l.with_hook(hook),
        |_| {},
        vec![plan],
    );
    for i in 0..2000 {
        if let Err(e) = rt.tick() {
            return (rt, e, i);
        }
    }
    panic!("no stop in 2000 ticks");
}

/// The stop was a sensor stop with `cause`, the trial's summary unscored with that reason, and
/// the servos off at the end (after the ramp to standing: a sensor stop is not limp).
fn assert_sensor_stop(rt: &MockRuntime, err: &RuntimeError, cause: TrialEnd, words: &str) {
    let RuntimeError::SensorFault {
        cause: got, what, ..
    } = err
    else {
        panic!("not a sensor stop: {err}")
    };
    assert_eq!(*got, cause, "{what}");
    assert!(what.contains(words), "{what}");
    let s = rt.bus().summaries.last().unwrap();
    assert_eq!(s.completed, 0, "not scored");
    assert_eq!(TrialEnd::from_code(s.end_reason), Some(cause));
    assert!(cause.sensor_fault() && !cause.retryable());
    assert_eq!(rt.stats().sensor_faults, 1);
    assert_eq!(
        rt.stats().safe_stops,
        0,
        "a stop that ramps, not a limp one"
    );
    assert!(rt.stats().servos_disabled);
    // The ramp's commands came before the servos were disabled.
    let newest = rt.device().link().sent.newest(2);
    assert!(
        matches!(newest[..], [Frame::Command(_), Frame::EnableServos(e)] if !e.any()),
        "{newest:?}"
    );
    let err = err.to_string();
    assert!(err.contains("the trial is not scored"), "{err}");
}

#[test]
fn a_gauge_stuck_on_zero_ends_the_trial_unscored_as_gauge_stuck() {
    let (robot, _) = configs();
    let zero = robot.gauge.offset_counts as i32;
    let (rt, err, _) = run_until_stop(
        plan(0, 10.0),
        Box::new(move |i, s| {
            if i >= 20 {
                s.gauge_raw = zero;
            }
        }),
    );
    assert_sensor_stop(&rt, &err, TrialEnd::GaugeStuck, "E+, E-, A+, A-");
}

#[test]
fn a_gauge_reading_nothing_while_standing_on_a_taut_rope_is_a_dead_gauge() {
    // 47.5 cm: standing loads the rope with 16 N; the gauge reads 0 N and its noise.
    let (robot, _) = configs();
    let zero = robot.gauge.offset_counts as i32;
    let mut p = plan(0, 10.0);
    p.support_height_m = 0.475;
    p.settle_s = 1.0;
    let (rt, err, tick) = run_until_stop(
        p,
        Box::new(move |i, s| s.gauge_raw = zero + ((i * 7919) % 201) as i32 - 100),
    );
    assert_sensor_stop(
        &rt,
        &err,
        TrialEnd::GaugeDead,
        "should load it with about 16.2 N",
    );
    // Found when the settle ends (200 ticks), not before.
    assert!((200..=203).contains(&tick), "{tick}");
    // The same gauge reading its 5 N at a slack support: a trial like any.
    let (mut rt, _clock) =
        runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![plan(0, 0.5)]);
    for _ in 0..200 {
        rt.tick().unwrap();
    }
    assert_eq!(rt.bus().summaries[0].completed, 1);
}

#[test]
fn a_saturated_gauge_ends_the_trial_unscored_as_gauge_saturated() {
    let (rt, err, _) = run_until_stop(
        plan(0, 10.0),
        Box::new(|i, s| {
            if i >= 100 {
                s.gauge_raw = 8_388_607;
            }
        }),
    );
    assert_sensor_stop(
        &rt,
        &err,
        TrialEnd::GaugeSaturated,
        "end of its ADC's range",
    );
}

#[test]
fn an_imu_that_stops_answering_ends_the_trial_unscored_as_imu_silent() {
    let (rt, err, tick) = run_until_stop(
        plan(0, 10.0),
        Box::new(|i, s| {
            if i >= 100 {
                s.flags &= !SENSOR_FLAG_IMU_NEW;
            }
        }),
    );
    assert_sensor_stop(&rt, &err, TrialEnd::ImuSilent, "MPU6050");
    // 50 ms (10 periods) after the last new sample, plus the tick that acts on it.
    assert!((108..=114).contains(&tick), "{tick}");
}
