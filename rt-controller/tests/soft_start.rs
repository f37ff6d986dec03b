//! The soft start (issue 22): hobby servos have no position feedback, so the servos stay limp
//! until the first plan, are enabled in the rest pose the commands already hold, and the
//! joints are taken to standing no faster than the rate limiter allows before the trial runs.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use common::*;
use rt_controller::law::SoftStart;
use rt_controller::runtime::{Arming, Pacing};
use slimdog_robot::ServoMap;

#[test]
fn the_servos_wake_in_the_rest_pose_and_rise_to_standing_within_the_rate_limit() {
    let (robot, _) = configs();
    let soft = SoftStart::new(&robot);
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.record_pulses = true;
            l
        },
        |c| c.soft_start = Some(soft),
        Vec::new(),
        Pacing::Realtime,
    );
    rt.start().unwrap();
    // No plan yet: limp, the commands hold the rest pose, nothing enabled.
    for _ in 0..100 {
        rt.tick().unwrap();
    }
    assert_eq!(rt.arming(), Arming::Limp);
    let map = ServoMap::new(&robot).unwrap();
    let rest = map.pulses_for(&soft.rest);
    let standing = map.pulses_for(&soft.standing);
    assert!(rest != standing);
    {
        let link = rt.device().link();
        assert!(link.enables.is_empty(), "{:?}", link.enables);
        assert!(link.pulses.iter().all(|p| *p == rest));
    }
    // The first plan wakes the servos.
    rt.bus_mut().plans.push_back(plan(0, 0.5));
    let mut ready_at = None;
    for i in 0..2000 {
        rt.tick().unwrap();
        if ready_at.is_none() && rt.arming() == Arming::Ready {
            ready_at = Some(i);
        }
        if !rt.bus().summaries.is_empty() {
            break;
        }
    }
    let link = rt.device().link();
    // One leg at a time: FL, then RR, FR, RL (a diagonal pair first), each `leg_interval_ticks`
    // after the one before, each enabling all the legs so far.
    assert_eq!(link.enables.len(), 4, "{:?}", link.enables);
    let (enabled_after, first) = link.enables[0];
    let mut mask = 0u16;
    for (k, (after, m)) in link.enables.iter().enumerate() {
        mask |= soft.leg_masks[rt_controller::law::ENABLE_ORDER[k]];
        assert_eq!(*m, mask, "enabling {k}: {m:#06x}");
        assert_eq!(
            after - enabled_after,
            k as u64 * soft.leg_interval_ticks,
            "enabling {k} after {after} commands"
        );
    }
    assert_eq!(first, 0b111, "the front-left leg first");
    assert_eq!(mask, slimdog_protocol::wire::SERVO_MASK_ALL);
    // Every command until the servos were enabled held the rest pose: they woke where the legs
    // were.
    let before = usize::try_from(enabled_after).unwrap();
    assert!(before >= 100);
    assert!(link.pulses[..before].iter().all(|p| *p == rest));
    // From there on no pulse moves more than the rate limiter's step in one period.
    let step_us = robot.controller.max_joint_speed_rad_s / robot.controller.rate_hz
        * robot
            .servos
            .iter()
            .map(|s| s.us_per_rad)
            .fold(0.0, f64::max)
        + 1.0;
    let mut worst = 0.0f64;
    for w in link.pulses[before.saturating_sub(1)..].windows(2) {
        for (a, b) in w[0].iter().zip(&w[1]) {
            worst = worst.max((f64::from(*a) - f64::from(*b)).abs());
        }
    }
    assert!(
        worst <= step_us,
        "a pulse jumped {worst} µs (limit {step_us:.1})"
    );
    // The hold and the ramp take their configured time; standing is reached.
    let ready_at = ready_at.unwrap();
    let expected = 3 * soft.leg_interval_ticks + soft.hold_ticks + soft.ramp_ticks;
    assert!(
        (expected..=expected + 3).contains(&(ready_at as u64)),
        "ready after {ready_at} ticks, expected {expected}"
    );
    let first_trial_pulse = before + usize::try_from(expected).unwrap() + 1;
    assert_eq!(link.pulses[first_trial_pulse], standing);
    // Then the plan that woke the servos ran as a trial.
    let s = rt.bus().summaries[0];
    assert_eq!((s.trial, s.completed), (0, 1));
}

#[test]
fn a_stop_before_any_plan_leaves_the_servos_off_without_moving_them() {
    let (robot, _) = configs();
    let soft = SoftStart::new(&robot);
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(1000)),
        |mut l| {
            l.record_pulses = true;
            l
        },
        |c| c.soft_start = Some(soft),
        vec![slimdog_protocol::shm::TrialPlan {
            kind: slimdog_protocol::shm::PlanKind::Done as u32,
            ..plan(0, 1.0)
        }],
        Pacing::Realtime,
    );
    rt.start().unwrap();
    let mut stopped = false;
    for _ in 0..50 {
        if rt.tick().unwrap().is_some() {
            stopped = true;
            break;
        }
    }
    assert!(stopped);
    let link = rt.device().link();
    assert!(
        link.enables.iter().all(|(_, mask)| *mask == 0),
        "never enabled: {:?}",
        link.enables
    );
}

#[test]
fn a_leg_enabling_whose_ack_is_lost_is_asked_again_before_the_trial() {
    let (robot, _) = configs();
    let soft = SoftStart::new(&robot);
    let (mut rt, _clock) = runtime_unstarted(
        Box::new(|_| Some(1000)),
        |mut l| {
            // The last leg's enabling reaches the device, its Ack does not come back.
            l.lost_enable_acks = vec![3];
            l
        },
        |c| c.soft_start = Some(soft),
        vec![plan(0, 0.5)],
        Pacing::Realtime,
    );
    rt.start().unwrap();
    for _ in 0..2000 {
        rt.tick().unwrap();
        if !rt.bus().summaries.is_empty() {
            break;
        }
    }
    let all = slimdog_protocol::wire::SERVO_MASK_ALL;
    let link = rt.device().link();
    assert_eq!(link.enables.len(), 5, "{:?}", link.enables);
    assert_eq!(link.enables[3].1, all);
    assert_eq!(link.enables[4].1, all, "asked again");
    assert!(
        rt.bus().events.iter().any(
            |e| matches!(e, rt_controller::runtime::Event::EnableResent { mask } if *mask == all)
        ),
        "{:?}",
        rt.bus().events
    );
    assert_eq!(rt.bus().summaries[0].completed, 1);
}
