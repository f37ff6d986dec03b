//! The controller's tests: no clock, no port, no bus — sensor frames and tick facts in, the
//! decisions and the outputs out.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::collections::VecDeque;

use slimdog_config::{ExperimentConfig, GRAVITY_M_S2, RobotConfig};
use slimdog_protocol::shm::{
    EpisodeSummary, PlanKind, StallCause, TrialEnd, TrialPhase, TrialPlan,
};
use slimdog_protocol::wire::{
    SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW, SENSOR_FLAG_SERVOS_ENABLED, SERVO_MASK_ALL, Sensor,
};

use super::*;

/// A controller fed by hand: one frame a period from a robot upright (or upside down), the
/// gauge at `rope_n` (a count of jitter, as a live gauge has).
struct Rig {
    robot: RobotConfig,
    ctl: Controller,
    period_us: Micros,
    t_us: Micros,
    frames: u32,
    rope_n: f64,
    inverted: bool,
    plans: VecDeque<TrialPlan>,
}

impl Rig {
    fn new(realtime: bool, adjust: impl FnOnce(&mut RuntimeConfig)) -> Self {
        let robot = RobotConfig::embedded_default().unwrap();
        let exp = ExperimentConfig::embedded("reducing-support", &robot)
            .unwrap()
            .unwrap();
        let mut cfg = RuntimeConfig::new(&robot, &exp);
        adjust(&mut cfg);
        let period_us = cfg.period_us;
        let ctl = Controller::new(&robot, cfg, realtime).unwrap();
        Self {
            robot,
            ctl,
            period_us,
            t_us: 0,
            frames: 0,
            rope_n: 0.0,
            inverted: false,
            plans: VecDeque::new(),
        }
    }

    /// The next period's sensor frame.
    fn frame(&mut self) -> Sensor {
        self.frames += 1;
        let g = GRAVITY_M_S2 * self.robot.imu.accel_counts_per_m_s2();
        let z = if self.inverted { -g } else { g };
        let gauge = &self.robot.gauge;
        let jitter = i32::from(self.frames % 4 < 2);
        let mut flags = SENSOR_FLAG_IMU_NEW | SENSOR_FLAG_SERVOS_ENABLED;
        if self.frames.is_multiple_of(2) {
            flags |= SENSOR_FLAG_GAUGE_NEW;
        }
        Sensor {
            seq: 0,
            device_time_us: self.t_us as u32,
            accel_raw: [0, 0, z.round() as i16],
            gyro_raw: [0; 3],
            gauge_raw: (gauge.offset_counts + self.rope_n * gauge.counts_per_newton).round() as i32
                + jitter,
            flags,
            rx_errors: 0,
        }
    }

    /// Every output queued so far.
    fn outputs(&mut self) -> Vec<Output> {
        std::iter::from_fn(|| self.ctl.next_output()).collect()
    }

    /// One tick as the runtime makes it: the answer (when `fresh`), the decision, the trial
    /// advanced, the armed plan. The decision and every output of the tick.
    fn tick(&mut self, fresh: bool) -> (Decision, Vec<Output>) {
        if fresh {
            let s = self.frame();
            self.ctl
                .on_sensor(&s, self.t_us, self.period_us as f64 / 1e6);
        }
        let input = TickInput {
            now_us: self.t_us,
            fresh,
            sent_command: true,
            ..TickInput::default()
        };
        let plans = &mut self.plans;
        let decision = self.ctl.update(&input, &mut || plans.pop_front());
        let mut outs = self.outputs();
        if let Decision::Command(_) = decision {
            self.ctl.advance(0, 100);
            assert_eq!(self.ctl.start_armed_plan(), None);
            outs.extend(self.outputs());
        }
        self.t_us += self.period_us;
        (decision, outs)
    }

    /// Ticks until a summary comes out (at most `limit`): it, and the phases the ticks ran.
    fn run_to_summary(&mut self, limit: usize) -> (EpisodeSummary, Vec<TrialPhase>) {
        let mut phases = Vec::new();
        for _ in 0..limit {
            let (d, outs) = self.tick(true);
            if let Decision::Command(t) = d {
                phases.push(TrialPhase::from_code(t.trial_phase).unwrap());
            }
            if let Some(s) = summary(&outs) {
                return (s, phases);
            }
        }
        panic!("no summary in {limit} ticks");
    }
}

fn summary(outs: &[Output]) -> Option<EpisodeSummary> {
    outs.iter().find_map(|o| match o {
        Output::Summary(s) => Some(*s),
        _ => None,
    })
}

fn events(outs: &[Output]) -> Vec<Event> {
    outs.iter()
        .filter_map(|o| match o {
            Output::Event(e) => Some(*e),
            _ => None,
        })
        .collect()
}

fn sends(outs: &[Output]) -> Vec<Request> {
    outs.iter()
        .filter_map(|o| match o {
            Output::Send(r) => Some(*r),
            _ => None,
        })
        .collect()
}

/// A search plan in the middle of the bounds, no rope.
fn plan(trial: u32, settle_s: f64, trot_s: f64, rest_s: f64) -> TrialPlan {
    TrialPlan {
        trial,
        kind: PlanKind::Search as u32,
        run_id: 7,
        params: [78.0, -0.08, 0.17, 0.49, -0.05],
        support_height_m: 0.0,
        has_support: 0,
        reserved: [0; 7],
        settle_s,
        trot_s,
        rest_s,
    }
}

/// Started without a soft start: the servos on at once, standing.
fn armed(realtime: bool) -> Rig {
    let mut rig = Rig::new(realtime, |c| c.soft_start = None);
    rig.ctl.arm_at_start();
    assert_eq!(
        sends(&rig.outputs()),
        vec![Request::Enable {
            mask: SERVO_MASK_ALL,
            restart_deadline: false
        }]
    );
    assert_eq!(rig.ctl.arming(), Arming::Ready);
    rig
}

#[test]
fn a_plan_runs_settle_trot_and_rest_for_their_ticks_and_ends_in_one_scored_summary() {
    let mut rig = armed(false);
    rig.rope_n = 4.0;
    assert_eq!(rig.ctl.take_plan(plan(3, 0.1, 1.0, 0.1)), None);
    let outs = rig.outputs();
    assert!(matches!(
        sends(&outs)[..],
        [Request::Support { trial: 3, height_mm }] if height_mm == slimdog_protocol::wire::NO_SUPPORT_MM
    ));
    assert!(matches!(
        events(&outs)[..],
        [Event::TrialStarted { trial: 3, .. }]
    ));
    let (s, phases) = rig.run_to_summary(1000);
    // 200 Hz: 20 ticks of settle, 200 of trot, 20 of rest.
    let count = |p| phases.iter().filter(|q| **q == p).count();
    assert_eq!(
        (
            count(TrialPhase::Settle),
            count(TrialPhase::Trot),
            count(TrialPhase::Rest)
        ),
        (20, 200, 20)
    );
    assert_eq!((s.trial, s.completed, s.ticks), (3, 1, 240));
    assert_eq!(s.end_reason, TrialEnd::Completed as u32);
    // The trot's gauge samples (every other frame) at 4 N (± a count).
    assert_eq!(s.gauge_samples, 100);
    assert!((s.mean_force_n - 4.0).abs() < 0.01, "{}", s.mean_force_n);
    let weight_n = rig.robot.weight_n();
    let expected_pct = 100.0 * (1.0 - 4.0 / weight_n);
    assert!(
        (s.fitness_pct - expected_pct).abs() < 0.5,
        "{} vs {expected_pct}",
        s.fitness_pct
    );
    assert_eq!(rig.ctl.stats().trials, 1);
    // Idle again: standing.
    let (d, _) = rig.tick(true);
    assert!(
        matches!(d, Decision::Command(t) if t.trial == -1 && t.trial_phase == TrialPhase::Idle as u32)
    );
}

#[test]
fn stale_answers_hold_the_loop_and_cut_the_trial_with_the_stalls_cause() {
    let mut rig = armed(false);
    rig.ctl.take_plan(plan(1, 0.05, 5.0, 0.05));
    rig.outputs();
    for _ in 0..40 {
        rig.tick(true);
    }
    let limit = rig.ctl.config().stale_limit as usize;
    let mut held = None;
    for k in 0..limit + 2 {
        let (_, outs) = rig.tick(false);
        if let Some(s) = summary(&outs) {
            held = Some((k, s, events(&outs)));
            break;
        }
    }
    let (k, s, evs) = held.expect("a hold");
    assert_eq!(k + 1, limit, "the hold begins at the stale limit");
    assert_eq!(s.completed, 0);
    let cause = rig.ctl.hold_cause().unwrap();
    assert_eq!(s.end_reason, cause.trial_end() as u32);
    assert!(
        evs.iter()
            .any(|e| matches!(e, Event::HoldStarted { cause: c, .. } if *c == cause))
    );
    assert!(rig.ctl.holding());
    assert_eq!(rig.ctl.stats().holds, 1);
    assert_eq!(rig.ctl.stats().stalls_by_cause[cause as usize], 1);
    assert_ne!(cause, StallCause::None);
}

#[test]
fn the_stop_ramps_then_holds_standing_for_its_ticks_and_a_limp_robot_has_no_ramp() {
    let mut rig = armed(false);
    assert!(rig.ctl.begin_stop());
    assert!(matches!(
        events(&rig.outputs())[..],
        [Event::Stopping { .. }]
    ));
    let cfg = rig.ctl.config().clone();
    let mut steps = 0;
    let mut last = [0; 12];
    while rig.ctl.stop_commands_left() > 0 {
        last = rig.ctl.stop_step();
        steps += 1;
    }
    assert_eq!(steps, cfg.stop_ramp_ticks + cfg.stop_hold_ticks);
    assert_eq!(last, rig.ctl.shutdown_pulses());
    assert!(rig.ctl.stats().servos_disabled);
    assert_eq!(rig.ctl.control_state(), ControlState::Stopping);

    let mut limp = Rig::new(false, |_| {});
    limp.ctl.arm_at_start();
    assert_eq!(limp.ctl.arming(), Arming::Limp);
    assert!(!limp.ctl.begin_stop());
    assert!(limp.outputs().is_empty());
}

#[test]
fn the_soft_start_enables_leg_by_leg_then_runs_the_plan_that_woke_it() {
    let mut rig = Rig::new(false, |_| {});
    let soft = rig.ctl.config().soft_start.unwrap();
    rig.ctl.arm_at_start();
    assert!(rig.outputs().is_empty(), "limp: nothing is enabled");
    assert_eq!(rig.ctl.take_plan(plan(1, 0.05, 1.0, 0.05)), None);
    assert_eq!(
        sends(&rig.outputs()),
        vec![Request::Enable {
            mask: soft.mask(0),
            restart_deadline: true
        }]
    );
    assert_eq!(rig.ctl.arming(), Arming::Rising { tick: 0 });
    assert!(!rig.ctl.idle());
    let mut masks = vec![soft.mask(0)];
    let mut started = false;
    for _ in 0..10_000 {
        let (_, outs) = rig.tick(true);
        for r in sends(&outs) {
            if let Request::EnableNext { mask } = r {
                masks.push(mask);
                rig.ctl.enable_acknowledged();
            }
        }
        if rig.ctl.arming() == Arming::Ready {
            // The tick that ended the soft start started the plan (after its deadline).
            started = events(&outs)
                .iter()
                .any(|e| matches!(e, Event::TrialStarted { trial: 1, .. }));
            break;
        }
    }
    assert!(started, "the plan runs once the robot stands");
    // One leg more each time, to all of them.
    assert!(
        masks
            .windows(2)
            .all(|w| w[1] & w[0] == w[0] && w[1] != w[0])
    );
    assert_eq!(masks.last().copied(), Some(soft.mask(u64::MAX / 2)));
}

#[test]
fn an_unacknowledged_last_enabling_is_asked_again_and_waited_for() {
    let mut rig = Rig::new(false, |_| {});
    rig.ctl.arm_at_start();
    rig.ctl.take_plan(plan(1, 0.05, 1.0, 0.05));
    rig.outputs();
    let mut resent = None;
    for _ in 0..10_000 {
        let (_, outs) = rig.tick(true);
        if events(&outs)
            .iter()
            .any(|e| matches!(e, Event::EnableResent { .. }))
        {
            resent = Some(sends(&outs));
            break;
        }
    }
    let sent = resent.expect("a resend once standing");
    assert!(sent.iter().any(|r| matches!(
        r,
        Request::Enable {
            restart_deadline: false,
            ..
        }
    )));
}

#[test]
fn a_watchdog_just_after_a_long_wake_is_the_pcs_stall_and_otherwise_the_devices() {
    let fault = DeviceFault {
        cause: TrialEnd::DeviceWatchdog,
        what: "watchdog",
    };
    let mut rig = armed(true);
    let late = rig.ctl.config().link_loss_us;
    let input = TickInput {
        lateness_us: late,
        fresh: true,
        sent_command: true,
        ..TickInput::default()
    };
    assert!(matches!(
        rig.ctl.update(&input, &mut || None),
        Decision::Command(_)
    ));
    rig.ctl.advance(late, 10);
    let input = TickInput {
        device_fault: Some(fault),
        ..input
    };
    assert!(matches!(
        rig.ctl.update(&input, &mut || None),
        Decision::Stop(StopOrder::Safe {
            cause: TrialEnd::HostStall,
            ..
        })
    ));

    let mut rig = armed(true);
    let input = TickInput {
        device_fault: Some(fault),
        fresh: true,
        sent_command: true,
        ..TickInput::default()
    };
    assert!(matches!(
        rig.ctl.update(&input, &mut || None),
        Decision::Stop(StopOrder::Safe {
            cause: TrialEnd::DeviceWatchdog,
            ..
        })
    ));
}

#[test]
fn silence_past_the_link_loss_time_is_link_loss_unless_the_tick_itself_woke_that_late() {
    let mut rig = armed(true);
    let loss = rig.ctl.config().link_loss_us;
    let quiet = TickInput {
        silent_us: loss,
        sent_command: true,
        ..TickInput::default()
    };
    assert!(matches!(
        rig.ctl.update(&quiet, &mut || None),
        Decision::Stop(StopOrder::Safe {
            cause: TrialEnd::LinkLoss,
            ..
        })
    ));
    let mut rig = armed(true);
    let asleep = TickInput {
        lateness_us: loss,
        ..quiet
    };
    assert!(matches!(
        rig.ctl.update(&asleep, &mut || None),
        Decision::Stop(StopOrder::Safe {
            cause: TrialEnd::HostStall,
            ..
        })
    ));
}

#[test]
fn a_plan_outside_the_bounds_is_refused_told_and_stops_the_run() {
    let mut rig = armed(false);
    let mut bad = plan(2, 0.05, 1.0, 0.05);
    bad.params[0] = 1e6;
    assert_eq!(
        rig.ctl.take_plan(bad),
        Some(StopOrder::Refused {
            trial: 2,
            why: PlanRefusal::OutOfBounds
        })
    );
    assert!(matches!(
        events(&rig.outputs())[..],
        [Event::PlanRefused {
            trial: 2,
            why: PlanRefusal::OutOfBounds
        }]
    ));
    assert_eq!(rig.ctl.stats().rejected_plans, 1);
    assert!(!rig.ctl.in_trial());
}

#[test]
fn a_completed_trial_planned_again_is_answered_with_its_summary_not_run_twice() {
    let mut rig = armed(false);
    let p = plan(4, 0.05, 0.2, 0.05);
    rig.ctl.take_plan(p);
    rig.outputs();
    let (first, _) = rig.run_to_summary(1000);
    assert_eq!(rig.ctl.take_plan(p), None);
    let outs = rig.outputs();
    assert_eq!(summary(&outs), Some(first));
    assert!(!rig.ctl.in_trial());
    assert_eq!(rig.ctl.stats().repeated_summaries, 1);
}

#[test]
fn upside_down_in_the_trot_ends_it_as_a_fall_and_goes_limp() {
    let mut rig = armed(false);
    rig.ctl.take_plan(plan(5, 0.05, 10.0, 0.05));
    rig.outputs();
    for _ in 0..40 {
        rig.tick(true);
    }
    rig.inverted = true;
    let mut fell = None;
    for _ in 0..2000 {
        let (_, outs) = rig.tick(true);
        if let Some(s) = summary(&outs) {
            fell = Some((s, outs));
            break;
        }
    }
    let (s, outs) = fell.expect("a fall");
    assert_eq!(s.end_reason, TrialEnd::FallInverted as u32);
    assert!(s.fall_trot_s > 0.0);
    assert!(sends(&outs).contains(&Request::Disable));
    assert!(
        events(&outs)
            .iter()
            .any(|e| matches!(e, Event::Fell { acted: true, .. }))
    );
    assert_eq!(rig.ctl.arming(), Arming::Limp);
}

#[test]
fn in_real_time_a_plan_is_polled_each_tick_and_waits_while_holding() {
    let mut rig = armed(true);
    rig.ctl.started(0);
    for _ in 0..10 {
        rig.tick(true);
    }
    let limit = rig.ctl.config().stale_limit as usize;
    for _ in 0..limit {
        rig.tick(false);
    }
    assert!(rig.ctl.holding());
    rig.plans.push_back(plan(9, 0.05, 1.0, 0.05));
    rig.tick(false);
    assert_eq!(rig.plans.len(), 1, "not polled while holding");
    let resume = rig.ctl.config().resume_after_fresh as usize;
    let mut started = false;
    for _ in 0..resume + 2 {
        let (_, outs) = rig.tick(true);
        started |= events(&outs)
            .iter()
            .any(|e| matches!(e, Event::TrialStarted { trial: 9, .. }));
    }
    assert!(started);
    assert!(rig.ctl.in_trial());
}
