//! The controller's fall watch over the sensor frames of the simulator's failure self-tests
//! (issue 23, item 4; `slimdog_sim::selftest::failures`): the runtime's own IMU conversion,
//! attitude filter and fall watch, fed the device's sensor frames of a nose-dive, a roll to 90°
//! and a limp robot turned over at 32.5 cm, against the ground truth's fall (the wear ledger's:
//! tilted past `[wear] fall_tilt_deg`, or any part but the feet on the floor). No stance law
//! runs in these scripts, so the watch's saturation check has nothing to see.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use rt_controller::estimator::{Estimator, ImuScale};
use rt_controller::falls::{Fall, FallInputs, FallWatch};
use slimdog_config::RobotConfig;
use slimdog_protocol::wire::{Frame, SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW};
use slimdog_sim::selftest::failures::{Script, run_script};
use slimdog_sim::selftest::up_z;

/// What one script showed: when the truth saw a fall and when (and how) the controller did, s
/// after the script's start.
#[derive(Debug)]
struct Watched {
    truth_s: Option<f64>,
    controller: Option<(Fall, f64)>,
}

fn watch(script: Script) -> Watched {
    let robot = RobotConfig::embedded_default().unwrap();
    let scale = ImuScale::new(&robot.imu);
    let mut estimator = Estimator::for_robot(&robot);
    let mut falls = FallWatch::new(&robot);
    let support_m = 0.325;
    falls.start(Some(robot.standing_rope_load().at(support_m)));
    let period_s = robot.controller.period_s();
    let (offset, per_n) = (robot.gauge.offset_counts, robot.gauge.counts_per_newton);
    let fall_up_z = robot.wear.fall_up_z();
    let mut rope_n = 0.0;
    let mut seen = Watched {
        truth_s: None,
        controller: None,
    };
    run_script(&robot, 3, script, &mut |p| {
        if seen.truth_s.is_none() && (up_z(p.world) < fall_up_z || p.world.body_or_link_on_ground())
        {
            seen.truth_s = Some(p.t_s);
        }
        let Some(Frame::Sensor(s)) = p.answer else {
            return;
        };
        if s.flags & SENSOR_FLAG_IMU_NEW != 0 {
            let (sample, saturated) = scale.convert(s.accel_raw, s.gyro_raw);
            estimator.update(&sample, saturated, period_s);
        }
        if s.flags & SENSOR_FLAG_GAUGE_NEW != 0 {
            rope_n = (f64::from(s.gauge_raw) - offset) / per_n;
        }
        let inputs = FallInputs {
            up_z: estimator.up_z(),
            rope_n,
            corrections_saturated: false,
        };
        if let (None, Some(f)) = (seen.controller, falls.update(p.t_s, &inputs)) {
            seen.controller = Some((f, p.t_s));
        }
    })
    .unwrap();
    eprintln!("{}: {seen:?}", script.name());
    seen
}

/// Rolled onto its side by hand, the robot is tilted past 30° for half a second: the watch
/// calls it tilted (measured, seed 3: the truth's 60° at 0.92 s, the watch at 1.32 s — its 30°
/// comes earlier, its 0.5 s hold after).
#[test]
fn a_roll_onto_the_side_is_caught_by_the_tilt() {
    let w = watch(Script::Roll);
    let truth = w.truth_s.unwrap();
    let (fall, at) = w.controller.unwrap();
    assert_eq!(fall, Fall::Tilted, "{w:?}");
    assert!((at - truth).abs() < 1.0, "{w:?}");
}

/// Limp at 32.5 cm and turned over by hand: the limp robot hangs in its rope (its knees on the
/// floor: the truth's fall at once, 0.2 s) and the gauge holds its weight, so the watch calls
/// it on the rope after its 1 s — before the hands have it on its side (measured, seed 3:
/// truth 0.195 s, the watch's rope check at 1.01 s).
#[test]
fn a_limp_robot_turned_over_is_caught() {
    let w = watch(Script::TurnedOver);
    let truth = w.truth_s.unwrap();
    let (fall, at) = w.controller.unwrap();
    assert!(
        matches!(fall, Fall::OnRope | Fall::Tilted | Fall::Inverted),
        "{w:?}"
    );
    assert!(at - truth < 1.0, "{w:?}");
}

/// The nose-dive puts the front knees on the floor (the truth's fall at 0.25 s), but the body
/// only pitches 19° and the rope takes 43 % of the weight: under the tilt's 30° and the rope's
/// 60 %, so the watch does not call it (in a trot the stance law's pitch correction pinned at
/// its bound would: the saturation check; nothing runs the law here). This is the measured
/// gap of the watch, kept visible: the day a threshold changes, this test says what it does.
#[test]
fn a_nose_dive_onto_the_knees_is_not_seen_by_tilt_or_rope() {
    let w = watch(Script::NoseDive);
    assert!(w.truth_s.is_some_and(|t| t < 1.0), "{w:?}");
    assert!(w.controller.is_none(), "{w:?}");
}
