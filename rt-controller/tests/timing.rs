//! Timing under a mocked serial clock: deterministic and instant, no real sleeps, no wall-clock
//! limits.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use common::*;
use rt_controller::clock::Clock;
use rt_controller::mock::{MockClock, SplitMix};
use rt_controller::runtime::{Event, Pacing, PlanRefusal, RuntimeError, Stop};
use slimdog_protocol::shm::{PlanKind, StallCause, TrialEnd, TrialPlan};
use slimdog_protocol::wire::{
    ACK_REFUSED, Frame, SENSOR_FLAG_IMU_NEW, SENSOR_FLAG_PULSE_CLAMPED, SENSOR_FLAG_SERVOS_ENABLED,
};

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

/// Whether `deadlines` are the period grid from `base` (the first tick that is off, if not).
fn on_the_grid(deadlines: &[u64], base: u64) -> Result<(), String> {
    for (k, d) in deadlines.iter().enumerate() {
        let want = base + k as u64 * PERIOD_US;
        if *d != want {
            return Err(format!("tick {k}: deadline {d}, the grid says {want}"));
        }
    }
    Ok(())
}

/// The deadlines a `next = now + period` loop keeps under the same wake-up lateness and compute
/// time: the check above must fail it.
fn drifting_loop_deadlines(lateness: &[u64], compute: &[u64], base: u64) -> Vec<u64> {
    let (mut clock, handle) = MockClock::new();
    handle.script_lateness(lateness);
    let mut next = base;
    let mut out = Vec::with_capacity(compute.len());
    for c in compute {
        out.push(next);
        clock.sleep_until_us(next);
        handle.advance_us(*c);
        next = clock.now_us() + PERIOD_US;
    }
    out
}

#[test]
fn a_no_drift_with_scripted_lateness_compute_time_and_reply_latencies() {
    // Each tick wakes up to 1.5 ms late and computes up to 1 ms (as the mock clock sees it):
    // absolute deadlines stay on the grid; a loop that sleeps `now + period` does not.
    let n = 20_000usize;
    let mut rng = SplitMix(42);
    let lateness: Vec<u64> = (0..n).map(|_| rng.next_u64() % 1501).collect();
    let compute: Vec<u64> = (0..n).map(|_| rng.next_u64() % 1001).collect();
    let mut replies = SplitMix(7);
    let script = compute.clone();
    let (mut rt, clock) = runtime_with(
        // Answers within the time left before the next deadline (at most 5 - 1.5 - 1 ms).
        Box::new(move |_| Some(replies.next_u64() % 2401)),
        move |l| l.with_write_time(Box::new(move |i| script[i as usize % script.len()])),
        |_| {},
        vec![plan(0, 1000.0)],
    );
    clock.script_lateness(&lateness);
    let base = rt.next_deadline_us();
    let mut deadlines = Vec::with_capacity(n);
    for _ in 0..n {
        deadlines.push(rt.next_deadline_us());
        assert!(rt.tick().unwrap().is_none());
    }
    on_the_grid(&deadlines, base).unwrap();
    let s = rt.stats();
    assert_eq!((s.ticks, s.overruns, s.stale, s.holds), (n as u64, 0, 0, 0));
    assert_eq!(rt.stats().lateness.percentiles()[3], 1500);
    let drifting = drifting_loop_deadlines(&lateness, &compute, base);
    let err = on_the_grid(&drifting, base).unwrap_err();
    assert!(
        err.starts_with("tick 1:"),
        "the drifting loop is off at once: {err}"
    );
    assert!(
        drifting[n - 1] > deadlines[n - 1] + 1_000_000,
        "and more than a second behind after {n} ticks: {} vs {}",
        drifting[n - 1],
        deadlines[n - 1]
    );
}

#[test]
fn the_deadline_after_an_overrun_leaves_room_for_the_round_trip() {
    // Tick 10 takes 9.8 ms: it sends at +59.8 ms. The next grid deadline, +60 ms, would come
    // 0.2 ms after the send, before any answer (1 ms here): a stale tick by construction. The
    // loop skips to +65 ms, at least controller.overrun_margin_share of a period after the send.
    let (robot, _) = configs();
    let margin = (robot.controller.overrun_margin_share * PERIOD_US as f64) as u64;
    let (mut rt, clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l.with_stall(10, 9_800),
        |_| {},
        vec![plan(0, 1000.0)],
    );
    let base = rt.next_deadline_us();
    for _ in 0..=10 {
        rt.tick().unwrap();
    }
    let sent_at = base + 10 * PERIOD_US + 9_800;
    assert_eq!(clock.now_us(), sent_at);
    let next = rt.next_deadline_us();
    assert_eq!(next, base + 13 * PERIOD_US);
    assert!(
        next - sent_at >= margin,
        "{} µs after the send",
        next - sent_at
    );
    assert_eq!(rt.stats().overruns, 2);
    for _ in 0..20 {
        rt.tick().unwrap();
    }
    assert_eq!(
        rt.stats().stale,
        0,
        "the tick after the overrun had its answer"
    );
}

/// Tick until `stop`, at most `n` ticks; the ticks run.
fn tick_until(rt: &mut MockRuntime, n: u64, mut stop: impl FnMut(&MockRuntime) -> bool) -> u64 {
    for k in 0..n {
        if stop(rt) {
            return k;
        }
        assert!(rt.tick().unwrap().is_none());
    }
    n
}

#[test]
fn a_60ms_host_stall_holds_stands_resumes_and_the_trial_is_run_again_never_limp() {
    let (robot, _) = configs();
    let (mut rt, clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.record_pulses = true;
            l
        },
        |_| {},
        vec![plan(0, 3.0)],
    );
    // 60 ticks in (settle 10, then the trot), the PC stalls for 60 ms.
    let mut lateness = vec![0u64; 60];
    lateness.push(60_000);
    clock.script_lateness(&lateness);
    let held_at = tick_until(&mut rt, 200, |rt| rt.holding());
    assert_eq!(held_at, 61, "the tick that woke 60 ms late holds");
    assert_eq!(rt.hold_cause(), Some(StallCause::HostStall));
    let s = rt.bus().summaries[0];
    assert_eq!((s.trial, s.completed), (0, 0));
    assert_eq!(TrialEnd::from_code(s.end_reason), Some(TrialEnd::HostStall));
    assert!(TrialEnd::HostStall.retryable());
    // Fresh answers in a row end the hold; meanwhile the robot is brought to standing.
    let resumed = tick_until(&mut rt, 200, |rt| !rt.holding());
    assert_eq!(resumed, u64::from(robot.controller.resume_after_fresh));
    assert!(rt.bus().events.iter().any(|e| matches!(
        e,
        Event::HoldStarted {
            cause: StallCause::HostStall,
            gap_us: 60_000..=65_000,
            ..
        }
    )));
    // The optimizer plans the trial again; it runs to the end and is scored.
    rt.bus_mut().plans.push_back(plan(0, 0.5));
    tick_until(&mut rt, 400, |rt| rt.bus().summaries.len() == 2);
    let again = rt.bus().summaries[1];
    assert_eq!((again.trial, again.completed), (0, 1));
    let stand = standing_pulses();
    let pulses = &rt.device().link().pulses;
    let first_standing = pulses[61..]
        .iter()
        .position(|p| *p == stand)
        .expect("standing during the hold");
    let ramp = (robot.controller.stop_ramp_s * robot.controller.rate_hz) as usize;
    assert!(
        first_standing <= ramp,
        "standing {first_standing} ticks after the stall"
    );
    // Never limp: no disable was sent, no safe stop.
    assert!(
        rt.device()
            .link()
            .sent
            .newest(8)
            .iter()
            .all(|f| !matches!(f, Frame::EnableServos(e) if !e.any()))
    );
    let st = rt.stats();
    assert_eq!((st.safe_stops, st.holds, st.servos_disabled), (0, 1, false));
    assert_eq!(st.stalls_by_cause[StallCause::HostStall as usize], 1);
    assert_eq!(st.cut_trials, 1);
}

#[test]
fn a_silent_link_holds_then_goes_limp_at_the_watchdog_time() {
    let (robot, _) = configs();
    let link_loss_us = (robot.controller.link_loss_s * 1e6) as u64;
    let (mut rt, clock) = runtime(Box::new(|i| if i < 30 { Some(1000) } else { None }));
    let base = rt.next_deadline_us();
    // Command 29's answer is the last (at tick 29 + 1 ms); ticks 31.. are stale; at the fourth
    // (tick 34, 20 ms without an on-time answer) the loop holds.
    let held_at = tick_until(&mut rt, 100, |rt| rt.holding());
    assert_eq!(held_at, 35);
    assert_eq!(rt.hold_cause(), Some(StallCause::LinkLoss));
    let s = *rt.bus().summaries.last().unwrap();
    assert_eq!(s.completed, 0);
    assert_eq!(TrialEnd::from_code(s.end_reason), Some(TrialEnd::LinkLoss));
    assert_eq!(s.safe_stops, 0, "a hold, not a safe stop");
    // Silence for the device's watchdog time: servos off.
    let mut err = None;
    for _ in 0..100 {
        if let Err(e) = rt.tick() {
            err = Some(e);
            break;
        }
    }
    let err = err.unwrap();
    let RuntimeError::SafeStop { cause, reason, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*cause, TrialEnd::LinkLoss);
    assert!(reason.contains("silent for 10"), "{reason}");
    let last_answer = base + 29 * PERIOD_US + 1000;
    let silence = clock.now_us() - last_answer;
    assert!(
        (link_loss_us..link_loss_us + PERIOD_US).contains(&silence),
        "limp after {silence} µs of silence"
    );
    let sent = rt.device().link().sent.newest(2);
    let Frame::Command(stand) = sent[0] else {
        panic!("{sent:?}")
    };
    assert_eq!(
        stand.pulses_us,
        standing_pulses(),
        "the standing pose first"
    );
    assert!(
        matches!(sent[1], Frame::EnableServos(e) if !e.any()),
        "then servos off: {sent:?}"
    );
    assert!(rt.stats().servos_disabled);
}

#[test]
fn a_device_reset_makes_a_safe_stop_with_that_reason() {
    // (a) The device's clock goes back to a small stamp (it restarted); (b) its servos go off
    // by themselves (a brown-out resets it to limp).
    let hooks: [rt_controller::mock::AnswerHook; 2] = [
        Box::new(|i, s| {
            if i >= 50 {
                s.device_time_us = 1000 + (i as u32 - 50) * 5000;
            }
        }),
        Box::new(|i, s| {
            if i >= 50 {
                s.flags &= !SENSOR_FLAG_SERVOS_ENABLED;
            }
        }),
    ];
    for (case, hook) in hooks.into_iter().enumerate() {
        let (mut rt, _clock) = runtime_with(
            Box::new(|_| Some(1000)),
            |l| l.with_hook(hook),
            |_| {},
            vec![plan(0, 10.0)],
        );
        let mut err = None;
        for _ in 0..100 {
            if let Err(e) = rt.tick() {
                err = Some(e);
                break;
            }
        }
        let err = err.unwrap_or_else(|| panic!("case {case}: no stop"));
        let RuntimeError::SafeStop {
            cause,
            reason,
            tick,
        } = &err
        else {
            panic!("{err}")
        };
        assert_eq!(*cause, TrialEnd::DeviceReset, "case {case}: {reason}");
        assert_eq!(*tick, 51, "case {case}: the tick that read answer 50");
        let s = *rt.bus().summaries.last().unwrap();
        assert_eq!(
            TrialEnd::from_code(s.end_reason),
            Some(TrialEnd::DeviceReset)
        );
        assert_eq!(s.safe_stops, 1);
    }
}

#[test]
fn the_round_trip_histogram_equals_the_scripted_latencies() {
    let n = 3000usize;
    let mut rng = SplitMix(11);
    // Below 2048 µs the histogram is exact (3 significant digits).
    let latencies: Vec<u64> = (0..n).map(|_| 50 + rng.next_u64() % 1998).collect();
    let script = latencies.clone();
    let (mut rt, _clock) = runtime(Box::new(move |i| Some(script[i as usize])));
    for _ in 0..n {
        rt.tick().unwrap();
    }
    // Ticks 0..n-1 sent commands 0..n-1; the answers of 0..n-2 were taken.
    let mut taken = latencies[..n - 1].to_vec();
    taken.sort_unstable();
    let at = |q: f64| taken[((q * taken.len() as f64).ceil() as usize).max(1) - 1] as u32;
    let expected = [at(0.5), at(0.99), at(0.999), *taken.last().unwrap() as u32];
    let hist = &rt.stats().round_trip;
    assert_eq!(hist.len(), (n - 1) as u64);
    assert_eq!(hist.percentiles(), expected);
    let last = latencies[n - 2] as u32;
    assert_eq!(rt.bus().last_telemetry.round_trip_us, last);
}

#[test]
fn the_probe_refuses_a_16ms_adapter_and_names_the_fix() {
    let fix = "echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer";
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(16_000)),
        |mut l| {
            l.reply_latency_us = 16_000;
            l
        },
        |cfg| {
            cfg.adapter_latency_timer_ms = Some(16);
            cfg.port_fix = Some(fix.to_string());
        },
        vec![],
        Pacing::Realtime,
    );
    let err = rt.start().unwrap_err();
    let RuntimeError::SlowRoundTrip {
        p99_us,
        limit_us,
        count,
        ..
    } = &err
    else {
        panic!("{err}")
    };
    // 16 ms in a 3-significant-digit histogram: the bucket 16000..16007.
    assert!((16_000..16_008).contains(p99_us), "{p99_us}");
    let (robot, _) = configs();
    assert_eq!(
        (*limit_us, *count),
        (2500, robot.controller.probe_round_trips)
    );
    let text = err.to_string();
    assert!(
        text.contains("latency timer is 16 ms") && text.contains(fix),
        "{text}"
    );
    assert!(
        rt.device()
            .link()
            .sent
            .newest(8)
            .iter()
            .all(|f| !matches!(f, Frame::EnableServos(_))),
        "the servos were never enabled"
    );
    // An adapter at 1 ms passes.
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.reply_latency_us = 1000;
            l
        },
        |_| {},
        vec![],
        Pacing::Realtime,
    );
    rt.start().unwrap();
    assert_eq!(rt.stats().probe.percentiles()[1], 1000);
}

#[test]
fn the_stop_ramp_reaches_standing_within_the_ramp_time_and_disables_only_after_the_hold() {
    // A trial, then the Done plan: the stop takes the joints from the trot to the standing pose
    // through the rate limiter, holds it, and only then disables the servos (controller.stop_*).
    let done = TrialPlan {
        kind: PlanKind::Done as u32,
        ..plan(1, 1.0)
    };
    let (mut rt, clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.record_pulses = true;
            l
        },
        |_| {},
        vec![plan(0, 0.5), done],
    );
    let (robot, _) = configs();
    let ramp = (robot.controller.stop_ramp_s * robot.controller.rate_hz).round() as usize;
    let hold = (robot.controller.stop_hold_s * robot.controller.rate_hz).round() as usize;
    let mut stop = None;
    let mut commands_before = 0;
    let mut time_before = 0;
    for _ in 0..1000 {
        commands_before = rt.device().link().pulses.len();
        time_before = clock.now_us();
        if let Some(s) = rt.tick().unwrap() {
            stop = Some(s);
            break;
        }
    }
    assert_eq!(stop, Some(Stop::Done));
    let link = rt.device().link();
    let stop_commands = &link.pulses[commands_before..];
    // The ramp and the hold, then the standing command sent with the disable.
    assert_eq!(stop_commands.len(), ramp + hold + 1);
    let stand = standing_pulses();
    let reached = stop_commands.iter().position(|p| *p == stand).unwrap();
    assert!(
        reached < ramp,
        "standing after {reached} of {ramp} ramp ticks"
    );
    assert!(stop_commands[reached..].iter().all(|p| *p == stand));
    assert!(
        clock.now_us() - time_before >= (ramp + hold - 1) as u64 * PERIOD_US,
        "paced on the period grid, not sent in a burst"
    );
    let newest = link.sent.newest(2);
    assert!(
        matches!(newest[1], Frame::EnableServos(e) if !e.any()),
        "servos off last: {newest:?}"
    );
}

#[test]
fn the_lockstep_timeout_is_in_time_not_polls() {
    // The device stops answering after command 20; in lockstep the loop waits for each answer
    // and gives up after lockstep_timeout of (here mock) time, however many polls that takes.
    let timeout = std::time::Duration::from_millis(750);
    let (mut rt, clock) = runtime_unstarted(
        Box::new(|i| if i < 20 { Some(1000) } else { None }),
        |l| l,
        |_| {},
        vec![plan(0, 10.0)],
        Pacing::Lockstep { timeout },
    );
    rt.start().unwrap();
    let mut err = None;
    let mut waited_from = 0;
    for _ in 0..100 {
        waited_from = clock.now_us();
        if let Err(e) = rt.tick() {
            err = Some(e);
            break;
        }
    }
    let err = err.unwrap();
    assert!(matches!(
        err,
        RuntimeError::SafeStop {
            cause: TrialEnd::LinkLoss,
            ..
        }
    ));
    assert_eq!(clock.now_us() - waited_from, 750_000);
}

#[test]
fn late_answers_are_used_for_the_estimate_and_the_episode() {
    // Commands 40..43 (in the trot) are answered 7 ms late: their ticks are stale, but their
    // gauge samples still count: all 100 of the 0.5 s trot.
    let (mut rt, _clock) = runtime_with(
        Box::new(|i| Some(if (40..43).contains(&i) { 7000 } else { 1000 })),
        |l| l,
        |_| {},
        vec![plan(0, 0.5)],
    );
    tick_until(&mut rt, 400, |rt| !rt.bus().summaries.is_empty());
    let s = rt.bus().summaries[0];
    assert_eq!(s.completed, 1);
    assert_eq!(s.stale_ticks, 3);
    assert_eq!(s.gauge_samples, 100);
    assert_eq!(rt.stats().late_answers, 3);
}

#[test]
fn a_refused_support_height_ends_the_trial_unscored() {
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.support_status = ACK_REFUSED;
            l
        },
        |_| {},
        vec![plan(0, 1.0)],
    );
    tick_until(&mut rt, 50, |rt| !rt.bus().summaries.is_empty());
    let s = rt.bus().summaries[0];
    assert_eq!(s.completed, 0);
    assert_eq!(
        TrialEnd::from_code(s.end_reason),
        Some(TrialEnd::SupportRefused)
    );
    assert!(s.ticks <= 2, "ended at once: {} ticks", s.ticks);
    assert_eq!(
        rt.bus().last_telemetry.trial,
        -1,
        "standing, waiting for a plan"
    );
}

#[test]
fn pulse_clamps_and_device_receive_errors_are_counted_and_reported() {
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| {
            l.with_hook(Box::new(|i, s| {
                if (100..110).contains(&i) {
                    s.flags |= SENSOR_FLAG_PULSE_CLAMPED;
                }
                if i >= 200 {
                    s.rx_errors = 3;
                }
            }))
        },
        |_| {},
        vec![plan(0, 10.0)],
    );
    for _ in 0..300 {
        rt.tick().unwrap();
    }
    let st = rt.stats();
    assert_eq!(
        (st.device_clamps, st.device_rx_errors, st.safe_stops),
        (10, 3, 0)
    );
    let events = &rt.bus().events;
    assert_eq!(
        events
            .iter()
            .filter(|e| matches!(e, Event::PulseClamped { .. }))
            .count(),
        1,
        "one warning for the run of clamped frames"
    );
    assert!(events.contains(&Event::DeviceRxErrors { count: 3, new: 3 }));
    let t = rt.bus().last_telemetry;
    assert_eq!((t.device_clamps_total, t.device_rx_errors), (10, 3));
}

#[test]
fn a_refused_plan_stands_the_robot_disables_the_servos_and_says_why() {
    let mut high = plan(0, 1.0);
    high.support_height_m = 0.7; // above the robot's 0.63 m with straight legs
    let mut wide = plan(0, 1.0);
    wide.params[3] = 1.5;
    let mut long = plan(0, 1.0);
    long.trot_s = 4000.0;
    for (bad, why) in [
        (high, PlanRefusal::BadSupport),
        (wide, PlanRefusal::OutOfBounds),
        (long, PlanRefusal::BadTiming),
    ] {
        let (mut rt, _clock) = runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![bad]);
        let err = rt.tick().unwrap_err();
        let RuntimeError::PlanRefused { why: got, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(*got, why);
        assert_eq!(rt.stats().rejected_plans, 1);
        assert!(rt.bus().summaries.is_empty(), "never run");
        let newest = rt.device().link().sent.newest(2);
        assert!(matches!(newest[1], Frame::EnableServos(e) if !e.any()));
        assert!(err.to_string().contains("standing"), "{err}");
    }
    // The extended height itself is allowed.
    let mut ok = plan(0, 1.0);
    ok.support_height_m = 0.63;
    let (mut rt, _clock) = runtime_with(Box::new(|_| Some(1000)), |l| l, |_| {}, vec![ok]);
    for _ in 0..10 {
        rt.tick().unwrap();
    }
    assert_eq!(rt.stats().rejected_plans, 0);
}

#[test]
fn a_drive_trial_takes_new_parameters_in_place_and_stands_on_request() {
    // The operator's console: trot, change a gain mid-trot (the gait phase goes on), stand,
    // trot again.
    let drive = |trial: u32, kp1: f64| TrialPlan {
        kind: PlanKind::Drive as u32,
        params: [78.0, kp1, 0.17, 0.49, -0.05],
        ..plan(trial, 3600.0)
    };
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| l,
        |_| {},
        vec![drive(0, -0.08)],
    );
    for _ in 0..50 {
        rt.tick().unwrap();
    }
    let before = rt.bus().last_telemetry;
    assert_eq!((before.trial, before.trial_phase), (0, 2), "trotting");
    rt.bus_mut().plans.push_back(drive(0, 0.1));
    rt.tick().unwrap();
    let after = rt.bus().last_telemetry;
    assert_eq!(
        (after.trial, after.trial_phase),
        (0, 2),
        "still the same trial, trotting"
    );
    assert!(
        (after.gait_phase - before.gait_phase - 0.01).abs() < 1e-6,
        "the gait phase goes on: {} then {}",
        before.gait_phase,
        after.gait_phase
    );
    assert!(rt.bus().events.iter().any(|e| matches!(
        e,
        Event::ParamsChanged { trial: 0, params } if params[1] == 0.1
    )));
    assert!(rt.bus().summaries.is_empty());
    // Stand: the trial ends unscored, the robot stands.
    rt.bus_mut().plans.push_back(TrialPlan {
        kind: PlanKind::Stand as u32,
        ..plan(0, 1.0)
    });
    rt.tick().unwrap();
    rt.tick().unwrap();
    let s = rt.bus().summaries[0];
    assert_eq!((s.trial, s.completed), (0, 0));
    assert_eq!(
        TrialEnd::from_code(s.end_reason),
        Some(TrialEnd::Terminated)
    );
    assert_eq!(
        s.params[1], 0.1,
        "the summary has the parameters it ended with"
    );
    assert_eq!(rt.bus().last_telemetry.trial, -1);
    // With no trial running, a new drive trial starts at once.
    rt.bus_mut().plans.push_back(drive(1, -0.08));
    rt.tick().unwrap();
    assert_eq!(rt.bus().last_telemetry.trial, 1);
    assert_eq!(rt.stats().safe_stops, 0);
}

#[test]
fn a_pc_stall_past_the_device_watchdog_is_told_as_the_pcs_stall() {
    // 60 ticks in, the PC stalls for 150 ms (past the 100 ms watchdog): the device's watchdog
    // goes off and its next answers carry the flag. Not a link loss, not a device fault.
    let (mut rt, clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |l| {
            l.with_hook(Box::new(|i, s| {
                if i >= 60 {
                    s.flags |= slimdog_protocol::wire::SENSOR_FLAG_WATCHDOG;
                }
            }))
        },
        |_| {},
        vec![plan(0, 3.0)],
    );
    let mut lateness = vec![0u64; 60];
    lateness.push(150_000);
    clock.script_lateness(&lateness);
    let mut err = None;
    for _ in 0..200 {
        if let Err(e) = rt.tick() {
            err = Some(e);
            break;
        }
    }
    let err = err.unwrap();
    let RuntimeError::SafeStop { cause, reason, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*cause, TrialEnd::HostStall, "{reason}");
    assert!(
        reason.starts_with(
            "the PC stalled: the loop woke 150 ms late, past the device's watchdog time (100 ms"
        ),
        "{reason}"
    );
    assert!(rt.stats().servos_disabled);
}

#[test]
fn a_megas_own_usb_link_answers_a_period_late_and_its_transport_takes_that_as_fresh() {
    // A genuine Mega's ATmega16U2 flushes its USB-CDC buffer about every 4 ms: the round trip
    // measured through such a link (emulated) was 4.1 ms at p50, 4.6 ms at p99.
    let latency = 4_600;
    // Taken as a pseudo-terminal (answers due within the period): the probe refuses and says
    // why.
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(move |_| Some(latency)),
        |mut l| {
            l.reply_latency_us = latency;
            l
        },
        |_| {},
        vec![],
        Pacing::Realtime,
    );
    let err = rt.start().unwrap_err().to_string();
    assert!(err.contains("serial.transport = \"mega-usb\""), "{err}");
    // As mega-usb (an answer a period late is fresh): the probe passes, and a trial's answers,
    // each arriving 6 ms after its command (a flush late in the next period), i.e. after the
    // next tick's deadline, are fresh every tick.
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(6_000)),
        |mut l| {
            l.reply_latency_us = latency;
            l
        },
        |cfg| cfg.answer_lag = 1,
        vec![plan(0, 2.0)],
        Pacing::Realtime,
    );
    rt.start().unwrap();
    for _ in 0..500 {
        rt.tick().unwrap();
    }
    let st = rt.stats();
    assert_eq!((st.holds, st.safe_stops), (0, 0));
    // Only the ticks right after the plan's SetSupport (whose sequence number sits between
    // two commands) may find no fresh answer.
    assert!(st.stale <= 2, "stale ticks: {}", st.stale);
    let s = rt.bus().summaries[0];
    assert_eq!((s.trial, s.completed), (0, 1));
    // The same answers without the lag: every tick is stale and the loop holds.
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(6_000)),
        |mut l| {
            l.reply_latency_us = 1000;
            l
        },
        |_| {},
        vec![plan(0, 2.0)],
        Pacing::Realtime,
    );
    rt.start().unwrap();
    for _ in 0..100 {
        rt.tick().unwrap();
    }
    assert!(rt.stats().holds >= 1, "{:?}", rt.stats().holds);
}
