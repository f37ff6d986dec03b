//! A fall ends the trot (issue 23), decided from the IMU and the gauge as a real robot has them:
//! scripted sensor streams under the mocked serial clock. The trial is scored by the fall
//! policy (the rest of its window as the rope carrying the whole weight) and learnt from; an
//! inverted robot goes limp; `paper-literal` trots on.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use common::*;
use rt_controller::runtime::{Arming, Event, RuntimeConfig};
use slimdog_config::FallPolicy;
use slimdog_protocol::shm::{EpisodeSummary, TrialEnd};
use slimdog_protocol::wire::Frame;

/// The accelerometer's counts of a body at rest pitched by `pitch` (rad) and rolled by `roll`.
fn accel_counts(roll: f64, pitch: f64) -> [i16; 3] {
    let (robot, _) = configs();
    let k = robot.imu.accel_counts_per_m_s2() * slimdog_config::GRAVITY_M_S2;
    [
        (-pitch.sin() * k) as i16,
        (pitch.cos() * roll.sin() * k) as i16,
        (pitch.cos() * roll.cos() * k) as i16,
    ]
}

/// One trial of a 4 s trot with the IMU reading `accel` throughout, under `policy`; its summary.
fn one_trial(accel: [i16; 3], policy: FallPolicy) -> (MockRuntime, EpisodeSummary) {
    let (mut rt, _clock) = runtime_with(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.accel_raw = accel;
            l
        },
        |c: &mut RuntimeConfig| c.fall_policy = policy,
        vec![plan(0, 4.0)],
    );
    for _ in 0..2000 {
        rt.tick().unwrap();
        if let Some(s) = rt.bus().summaries.first() {
            let s = *s;
            return (rt, s);
        }
    }
    panic!("no summary in 2000 ticks");
}

#[test]
fn a_kneel_ends_the_trot_scored_as_the_rope_carrying_the_rest() {
    let (robot, _) = configs();
    let (rt, s) = one_trial(
        accel_counts(0.0, 47f64.to_radians()),
        FallPolicy::FallenCarriesNothing,
    );
    assert_eq!(
        TrialEnd::from_code(s.end_reason),
        Some(TrialEnd::FallTilted)
    );
    assert_eq!(s.completed, 1, "scored: the optimizer learns from it");
    // Tilted from the trot's first tick: told tilt_s in.
    assert!(
        (s.fall_trot_s - robot.falls.tilt_s).abs() < 0.02,
        "fell at {} s",
        s.fall_trot_s
    );
    // The mock's gauge reads 5 N until the fall; the rest of the window, the gauge's samples
    // for the remaining time at its configured rate, count as the whole weight.
    let w = robot.weight_n();
    let period = 1.0 / robot.controller.rate_hz;
    let filled = ((4.0 - s.fall_trot_s - period) * robot.gauge.sample_rate_hz).round();
    let before = f64::from(s.gauge_samples) - filled;
    assert!(before > 0.0, "{before}");
    let expected = 100.0 * (1.0 - (before * 5.0 + filled * w) / (f64::from(s.gauge_samples) * w));
    assert!(
        (s.fitness_pct - expected).abs() < 0.1,
        "fitness {} %, expected {expected:.1} %",
        s.fitness_pct
    );
    // The trot stopped at the fall, and was told.
    assert!(rt.bus().events.iter().any(|e| matches!(
        e,
        Event::Fell {
            end: TrialEnd::FallTilted,
            acted: true,
            ..
        }
    )));
    // Not inverted: the servos stay on (the stand ramp), not limp.
    assert_eq!(rt.arming(), Arming::Ready);
}

#[test]
fn upside_down_goes_limp_and_the_next_plan_powers_it_again() {
    let (mut rt, s) = one_trial([0, 0, -8192], FallPolicy::FallenCarriesNothing);
    assert_eq!(
        TrialEnd::from_code(s.end_reason),
        Some(TrialEnd::FallInverted)
    );
    assert_eq!(s.completed, 1);
    assert_eq!(rt.arming(), Arming::Limp);
    let sent = rt.device().link().sent.newest(1);
    assert!(
        matches!(sent[..], [Frame::EnableServos(e)] if !e.any()),
        "limp at the fall: {sent:?}"
    );
    // Righted (the simulator's re-stand, an operator's hands), the next trial runs.
    rt.device_mut().link_mut().accel_raw = [0, 0, 8192];
    rt.bus_mut().plans.push_back(plan(1, 1.0));
    for _ in 0..1000 {
        rt.tick().unwrap();
        if rt.bus().summaries.len() == 2 {
            break;
        }
    }
    let s = rt.bus().summaries[1];
    assert_eq!((s.trial, s.end_reason), (1, TrialEnd::Completed as u32));
    assert_eq!(rt.arming(), Arming::Ready);
}

#[test]
fn the_paper_literal_policy_trots_on_and_only_tells_the_fall() {
    let (rt, s) = one_trial(
        accel_counts(0.0, 47f64.to_radians()),
        FallPolicy::PaperLiteral,
    );
    assert_eq!(TrialEnd::from_code(s.end_reason), Some(TrialEnd::Completed));
    assert!(
        s.fall_trot_s >= 0.0,
        "the fall time is kept: {}",
        s.fall_trot_s
    );
    // The gauge alone: 5 N of the weight over the whole trot.
    let (robot, _) = configs();
    let expected = 100.0 * (1.0 - 5.0 / robot.weight_n());
    assert!((s.fitness_pct - expected).abs() < 0.5, "{}", s.fitness_pct);
    assert!(
        rt.bus()
            .events
            .iter()
            .any(|e| matches!(e, Event::Fell { acted: false, .. }))
    );
}

#[test]
fn an_upright_trot_is_no_fall() {
    let (_rt, s) = one_trial(
        accel_counts(5f64.to_radians(), -8f64.to_radians()),
        FallPolicy::FallenCarriesNothing,
    );
    assert_eq!(TrialEnd::from_code(s.end_reason), Some(TrialEnd::Completed));
    assert_eq!(s.fall_trot_s, -1.0);
}

#[test]
fn in_lockstep_an_inverted_robot_is_re_armed_by_the_soft_start_and_the_next_trial_runs() {
    // The soft start's enabling waits for its Ack while the fall tick's command is still
    // unanswered in lockstep: that answer must reach the loop, not be dropped by the wait (it
    // was, and the controller waited for it for ever: the no-support runs of a sweep hung).
    let (robot, _) = configs();
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.accel_raw = [0, 0, -8192];
            l
        },
        |c: &mut RuntimeConfig| {
            c.soft_start = Some(rt_controller::law::SoftStart::new(&robot));
        },
        vec![plan(0, 2.0)],
        rt_controller::runtime::Pacing::Lockstep {
            timeout: std::time::Duration::from_secs(5),
        },
    );
    rt.start().unwrap();
    let mut righted = false;
    for _ in 0..20_000 {
        rt.tick().unwrap();
        let done = rt.bus().summaries.len();
        if done == 1 && !righted {
            assert_eq!(rt.arming(), Arming::Limp);
            rt.device_mut().link_mut().accel_raw = [0, 0, 8192];
            rt.bus_mut().plans.push_back(plan(1, 1.0));
            righted = true;
        }
        if done == 2 {
            break;
        }
    }
    let s = rt.bus().summaries.clone();
    assert_eq!(s.len(), 2, "the next trial ran: {s:?}");
    assert_eq!(
        TrialEnd::from_code(s[0].end_reason),
        Some(TrialEnd::FallInverted)
    );
    assert_eq!(
        TrialEnd::from_code(s[1].end_reason),
        Some(TrialEnd::Completed)
    );
}
