//! Timing under a mocked serial clock: deterministic and instant, no real sleeps, no wall-clock
//! limits.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use common::*;
use rt_controller::mock::SplitMix;
use rt_controller::runtime::{RuntimeError, Stop};
use slimdog_protocol::shm::{PlanKind, TrialPlan};
use slimdog_protocol::wire::{Frame, SENSOR_FLAG_IMU_NEW};

#[test]
fn a_no_drift_over_100k_ticks_with_random_reply_latencies() {
    let mut rng = SplitMix(42);
    let (mut rt, clock) = runtime(Box::new(move |_| Some(rng.next_u64() % 4001)));
    let base = rt.next_deadline_us();
    for k in 0..100_000u64 {
        let deadline = rt.next_deadline_us();
        assert_eq!(deadline, base + k * PERIOD_US, "tick {k}");
        assert!(rt.tick().unwrap().is_none());
        assert_eq!(rt.bus().last_telemetry.deadline_us, deadline);
        assert_eq!(rt.bus().last_telemetry.lateness_us, 0);
    }
    assert_eq!(clock.now_us(), base + 99_999 * PERIOD_US);
    let s = rt.stats();
    assert_eq!((s.ticks, s.overruns, s.stale), (100_000, 0, 0));
}

#[test]
fn b_one_12ms_stall_skips_two_ticks_and_realigns_on_the_grid() {
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l.with_stall(10, 12_000),
        |_| {},
        vec![plan(0, 1000.0)],
    );
    let base = rt.next_deadline_us();
    for _ in 0..=10 {
        rt.tick().unwrap();
    }
    // Tick 10 started at base + 50 ms and ended 12 ms later: the deadlines at +55 and +60 ms
    // are skipped, the next is +65 ms.
    assert_eq!(rt.stats().overruns, 2);
    assert_eq!(rt.next_deadline_us(), base + 13 * PERIOD_US);
    for k in 13..40 {
        assert_eq!(rt.next_deadline_us(), base + k * PERIOD_US);
        rt.tick().unwrap();
    }
    assert_eq!(
        rt.stats().overruns,
        2,
        "no burst of catch-up ticks, no further overruns"
    );
    assert_eq!(rt.stats().stale, 0);
}

#[test]
fn c_late_replies_are_stale_and_reused_without_a_safe_stop_below_the_limit() {
    let (mut rt, _clock) = runtime(Box::new(|i| {
        Some(if (20..23).contains(&i) { 7000 } else { 1000 })
    }));
    for _ in 0..21 {
        rt.tick().unwrap();
    }
    let before = rt.bus().last_telemetry;
    assert_eq!(before.stale, 0);
    for k in 21..24 {
        rt.tick().unwrap();
        let t = rt.bus().last_telemetry;
        assert_eq!(t.stale, 1, "tick {k} reuses the last frame");
    }
    rt.tick().unwrap();
    assert_eq!(rt.bus().last_telemetry.stale, 0, "fresh again at tick 24");
    for _ in 0..50 {
        rt.tick().unwrap();
    }
    let s = rt.stats();
    assert_eq!(s.stale, 3);
    assert_eq!(s.safe_stops, 0);
}

#[test]
fn d_link_lost_makes_a_safe_stop_within_the_stale_limit() {
    let (mut rt, _clock) = runtime(Box::new(|i| if i < 30 { Some(1000) } else { None }));
    let mut result = Ok(None);
    let mut ticks = 0;
    while ticks < 100 {
        result = rt.tick();
        ticks += 1;
        if result.is_err() {
            break;
        }
    }
    // Command 29's answer is the last; ticks 31..=34 are stale; the fourth makes the stop.
    assert_eq!(ticks, 35);
    let err = result.unwrap_err();
    let RuntimeError::SafeStop { tick, reason } = &err else {
        panic!("{err}")
    };
    assert_eq!(*tick, 34);
    assert!(
        reason.contains("no answer from the device for 4 ticks in a row (20 ms"),
        "{reason}"
    );
    assert!(err.to_string().contains("servos disabled"), "{err}");
    let sent = rt.device().link().sent.newest(2);
    let Frame::Command(stand) = sent[0] else {
        panic!("{sent:?}")
    };
    let (robot, _) = configs();
    let map = slimdog_robot::ServoMap::new(&robot).unwrap();
    let pose = slimdog_robot::Geometry::new(&robot).standing_pose(robot.controller.stance_height_m);
    assert_eq!(
        stand.pulses_us,
        map.pulses_for(&pose),
        "the standing pose first"
    );
    assert!(
        matches!(sent[1], Frame::EnableServos(e) if e.enable == 0),
        "then servos off: {sent:?}"
    );
    // The cut-short trial is reported.
    let summary = rt.bus().summaries.last().unwrap();
    assert_eq!(summary.completed, 0);
    assert_eq!(summary.safe_stops, 1);
}

#[test]
fn e_one_percent_corrupted_bytes_are_rejected_and_counted_and_the_loop_keeps_time() {
    // The stale limit is lifted here so that a run of damaged answers (a quarter of the 29-byte
    // frames are hit at 1% per byte) tests the decoding, not the safe-stop policy of (d).
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l.with_corruption(0.01, 7),
        |cfg| cfg.stale_limit = 100_000,
        vec![common::plan(0, 1000.0)],
    );
    let base = rt.next_deadline_us();
    for k in 0..10_000u64 {
        assert_eq!(rt.next_deadline_us(), base + k * PERIOD_US);
        rt.tick().unwrap();
    }
    let corrupted = rt.device().link().corrupted_answers;
    let errors = {
        use rt_controller::device::Device;
        rt.device().decoder_stats().errors()
    };
    let s = rt.stats();
    assert!(
        corrupted > 1000,
        "about a quarter of the answers: {corrupted}"
    );
    assert!(
        errors >= corrupted / 2 && errors <= corrupted,
        "{errors} errors for {corrupted} damaged answers"
    );
    // Each damaged answer costs its tick, and one whose delimiter was hit also the next.
    assert!(
        s.stale >= corrupted && s.stale <= 2 * corrupted,
        "{} stale for {corrupted}",
        s.stale
    );
    assert_eq!(s.overruns, 0);
    assert_eq!(rt.bus().last_telemetry.link_errors_total as u64, errors);
}

#[test]
fn f_lateness_percentiles_match_a_scripted_sequence_exactly() {
    let (mut rt, clock) = runtime(Box::new(|_| Some(500)));
    let mut rng = SplitMix(3);
    let mut values: Vec<u64> = (1..=2000).collect();
    // Shuffle (Fisher-Yates) so the order is not sorted.
    for i in (1..values.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        values.swap(i, j);
    }
    clock.script_lateness(&values);
    for _ in 0..values.len() {
        rt.tick().unwrap();
    }
    let mut sorted = values.clone();
    sorted.sort_unstable();
    let at = |q: f64| sorted[((q * sorted.len() as f64).ceil() as usize).max(1) - 1] as u32;
    let expected = [at(0.5), at(0.99), at(0.999), *sorted.last().unwrap() as u32];
    assert_eq!(rt.stats().lateness.percentiles(), expected);
    assert_eq!(expected, [1000, 1980, 1998, 2000]);
    assert_eq!(
        rt.stats().overruns,
        0,
        "lateness below a period skips nothing"
    );
}

#[test]
fn nan_and_saturated_imu_samples_are_rejected_and_counted() {
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.accel_raw = [i16::MAX, 0, 8192];
            l
        },
        |_| {},
        vec![plan(0, 1000.0)],
    );
    for _ in 0..20 {
        rt.tick().unwrap();
    }
    assert_eq!(
        rt.stats().rejected_samples,
        19,
        "every answered tick's sample was saturated"
    );
    let t = rt.bus().last_telemetry;
    assert_eq!(t.rejected_samples_total, 19);
    assert!(t.roll_rad.is_finite() && t.pitch_rad.is_finite());
    let _ = SENSOR_FLAG_IMU_NEW;
}

#[test]
fn a_support_above_the_robot_is_refused_in_metres() {
    // 0.7 m is above the robot's 0.63 m with its legs straight: no rope could support it there
    // (the check once took 0-60 "m").
    let mut bad = plan(0, 1.0);
    bad.support_height_m = 0.7;
    let (mut rt, _clock) = runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![bad]);
    for _ in 0..400 {
        rt.tick().unwrap();
    }
    assert_eq!(rt.stats().rejected_plans, 1);
    assert!(rt.bus().summaries.is_empty());
    let mut ok = plan(0, 1.0);
    ok.support_height_m = 0.63;
    let (mut rt, _clock) = runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![ok]);
    for _ in 0..10 {
        rt.tick().unwrap();
    }
    assert_eq!(
        rt.stats().rejected_plans,
        0,
        "the extended height itself is allowed"
    );
}

#[test]
fn a_plan_outside_the_bounds_is_refused_and_never_run() {
    let mut bad = plan(0, 1.0);
    bad.params[3] = 1.5;
    let (mut rt, _clock) = runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![bad]);
    for _ in 0..400 {
        rt.tick().unwrap();
    }
    assert_eq!(rt.stats().rejected_plans, 1);
    assert!(rt.bus().summaries.is_empty());
    assert_eq!(rt.bus().last_telemetry.trial, -1, "still idle");
}

#[test]
fn a_trial_runs_its_phases_and_scores_the_gauge_samples() {
    // The mock's gauge reads 5 N on every answer; the robot weighs 2.1 kg.
    let (mut rt, _clock) =
        runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![plan(4, 0.5)]);
    for _ in 0..200 {
        rt.tick().unwrap();
    }
    let summaries = &rt.bus().summaries;
    assert_eq!(summaries.len(), 1);
    let s = summaries[0];
    assert_eq!(s.trial, 4);
    assert_eq!(s.completed, 1);
    assert_eq!(
        s.gauge_samples, 100,
        "0.5 s of trot at one new sample per 5 ms tick"
    );
    let weight = 2.1 * 9.81;
    assert!(
        (s.fitness_pct - 100.0 * (1.0 - 5.0 / weight)).abs() < 1e-6,
        "{}",
        s.fitness_pct
    );
    assert!((s.mean_force_n - 5.0).abs() < 1e-9);
    assert_eq!(s.ticks, 10 + 100 + 10);
}

#[test]
fn a_completed_trial_planned_again_is_answered_with_its_summary_not_run_twice() {
    // An optimizer restarted after a crash plans the trial whose summary it missed once more.
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l,
        |_| {},
        vec![plan(4, 0.5), plan(4, 0.5), plan(5, 0.5)],
    );
    for _ in 0..400 {
        rt.tick().unwrap();
    }
    let summaries = &rt.bus().summaries;
    assert_eq!(summaries.len(), 3, "trial 4, trial 4 again, trial 5");
    assert_eq!(summaries[0], summaries[1], "the same summary, sent again");
    assert_eq!(summaries[2].trial, 5);
    assert_eq!(rt.stats().repeated_summaries, 1);
    assert_eq!(rt.stats().trials, 2, "trial 4 ran once");
}

#[test]
fn the_end_of_a_run_ramps_to_standing_holds_it_then_disables_the_servos() {
    // A trial, then the Done plan: the stop takes the joints from the trot to the standing pose
    // through the rate limiter, holds it, and only then disables the servos (controller.stop_*).
    let done = TrialPlan {
        kind: PlanKind::Done as u32,
        ..plan(1, 1.0)
    };
    let (mut rt, clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l,
        |_| {},
        vec![plan(0, 0.5), done],
    );
    let (robot, _) = configs();
    let ramp = (robot.controller.stop_ramp_s * robot.controller.rate_hz).round() as u64;
    let hold = (robot.controller.stop_hold_s * robot.controller.rate_hz).round() as u64;
    let mut stop = None;
    let mut sent_before = 0;
    let mut time_before = 0;
    for _ in 0..1000 {
        sent_before = rt.device().link().sent.count;
        time_before = clock.now_us();
        if let Some(s) = rt.tick().unwrap() {
            stop = Some(s);
            break;
        }
    }
    assert_eq!(stop, Some(Stop::Done));
    let link = rt.device().link();
    // The ramp and the hold, then the standing command and the disable.
    assert_eq!(link.sent.count - sent_before, ramp + hold + 2);
    assert!(
        clock.now_us() - time_before >= (ramp + hold - 1) * PERIOD_US,
        "paced on the period grid, not sent in a burst"
    );
    let newest = link.sent.newest(8);
    let map = slimdog_robot::ServoMap::new(&robot).unwrap();
    let stand = map.pulses_for(
        &slimdog_robot::Geometry::new(&robot).standing_pose(robot.controller.stance_height_m),
    );
    for frame in &newest[..7] {
        let Frame::Command(c) = frame else {
            panic!("{newest:?}")
        };
        assert_eq!(c.pulses_us, stand, "holding the standing pose: {newest:?}");
    }
    assert!(
        matches!(newest[7], Frame::EnableServos(e) if e.enable == 0),
        "then servos off: {newest:?}"
    );
}
