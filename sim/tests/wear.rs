//! The wear meter on the physics: each figure on a scene with a known answer.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use slimdog_config::{GRAVITY_M_S2, RobotConfig, SERVO_COUNT};
use slimdog_robot::{Geometry, ServoMap};
use slimdog_sim::model::World;

fn robot() -> RobotConfig {
    RobotConfig::embedded_default().unwrap()
}

/// The robot in its standing pose, servos holding it, its hips `drop_m` above where it would
/// stand, no rope: step it for `seconds` and return the world.
fn drop_from(drop_m: f64, seconds: f64) -> World {
    let r = robot();
    let stance = r.controller.stance_height_m;
    let q = Geometry::new(&r).standing_pose(stance);
    let mut w = World::new(&r, ServoMap::new(&r).unwrap(), &q, stance + drop_m).unwrap();
    w.set_servo_targets(&q.map(Some));
    let steps = (seconds / w.dt()).round() as u64;
    for _ in 0..steps {
        w.step();
    }
    w
}

#[test]
fn a_drop_delivers_the_momentum_of_its_height() {
    let m = robot().robot.total_mass_kg;
    for h in [0.03, 0.06, 0.10] {
        let w = drop_from(h, 1.5).wear();
        let expected = m * (2.0 * GRAVITY_M_S2 * h).sqrt();
        // One impact, landing on the feet. Its impulse is the momentum the ground takes out of
        // the fall, m sqrt(2 g h), plus what the servos' springs give back as the body rebounds
        // (restitution 0 at the contact, but the legs are springs): measured 1.08, 1.11 and
        // 1.17 times m v from 3, 6 and 10 cm, the rebound growing with the compression.
        assert_eq!(w.foot_impacts, 1, "{w:?}");
        assert_eq!(w.link_impacts, 0, "lands on its feet: {w:?}");
        let ratio = w.foot_impact_n_s / expected;
        assert!((1.0..=1.25).contains(&ratio), "{ratio}: {w:?}");
        assert_eq!(w.foot_impact_peak_n_s, w.foot_impact_n_s);
        // A hard landing back-drives the rear knees past their proportional band: their drives
        // saturate for a few steps (measured 35 ms from 10 cm; none from 3 cm).
        let rear_knees = w.servo_saturated_s[8] + w.servo_saturated_s[11];
        if h >= 0.1 {
            assert!(rear_knees > 0.0, "{w:?}");
        } else if h <= 0.03 {
            assert_eq!(w.servo_saturated_s, [0.0; SERVO_COUNT], "{w:?}");
        }
    }
}

#[test]
fn a_robot_set_down_on_its_feet_and_held_accumulates_no_impact() {
    let w = drop_from(0.0, 2.0).wear();
    assert_eq!(w.foot_impacts, 0, "{w:?}");
    assert_eq!(w.foot_impact_n_s, 0.0, "{w:?}");
    assert_eq!(w.link_impacts, 0, "{w:?}");
    assert_eq!(w.joint_limit_hits, 0, "{w:?}");
    assert_eq!(w.servo_saturated_s, [0.0; SERVO_COUNT], "{w:?}");
    // Holding the pose costs heat (a servo's holding torque is current) but almost no work:
    // measured 0.16 J over 2 s as the legs settle into the ground.
    assert!(w.servo_work_j < 0.5, "{w:?}");
    assert!(w.servo_thermal_n2m2_s.iter().sum::<f64>() > 0.0);
}

#[test]
fn a_robot_hung_still_on_its_rope_accumulates_nothing_but_the_rope_and_the_heat_of_holding() {
    let r = robot();
    let stance = r.controller.stance_height_m;
    let q = Geometry::new(&r).standing_pose(stance);
    // Hips 20 cm above standing height, the rope taut at the body's bottom: the rope's stretch
    // under the weight leaves the feet well off the ground.
    let hip = stance + 0.2;
    let mut w = World::new(&r, ServoMap::new(&r).unwrap(), &q, hip).unwrap();
    w.set_support(Some(hip - r.robot.body_thickness_m / 2.0));
    w.set_servo_targets(&q.map(Some));
    let dt = w.dt();
    let steps = |s: f64| (s / dt).round() as u64;
    for _ in 0..steps(3.0) {
        w.step();
    }
    let a = w.wear();
    for _ in 0..steps(2.0) {
        w.step();
    }
    let b = w.wear();
    assert!(w.foot_contacts().iter().all(|c| !c), "hung off the ground");
    assert_eq!(b.foot_impacts, a.foot_impacts, "{b:?}");
    assert_eq!(b.foot_impact_n_s, a.foot_impact_n_s);
    assert_eq!(b.link_impacts, a.link_impacts);
    assert_eq!(b.link_impact_n_s, a.link_impact_n_s);
    assert_eq!(b.joint_limit_hits, a.joint_limit_hits);
    assert_eq!(b.servo_saturated_s, a.servo_saturated_s);
    let work = b.servo_work_j - a.servo_work_j;
    assert!(work < 0.01, "hanging still does no work: {work} J");
    // Holding the legs up against gravity costs current: heat without work.
    let heat = |c: &slimdog_protocol::shm::WearCounters| c.servo_thermal_n2m2_s.iter().sum::<f64>();
    assert!(heat(&b) > heat(&a), "{a:?} {b:?}");
    // The rope carries the weight: its impulse over the 2 s is the weight times the time.
    let rope = b.rope_impulse_n_s - a.rope_impulse_n_s;
    let weight = r.weight_n();
    assert!(
        (rope - 2.0 * weight).abs() < 0.02 * 2.0 * weight,
        "{rope} N·s"
    );
}
