//! The self-test's open-loop trot in both engines, physics only (no device, no 50 Hz latch:
//! the targets go to the servo model every period): rapier's world (`slimdog_sim::model`) and
//! MuJoCo's (`slimdog_sim::mujoco`, feature `mujoco`), the same robot file, the same rig at
//! 39 cm, the same servo model, the same trot. What each shows after the first second: the
//! lowest body height, the feet's share of the weight, how far a joint went past its range.
//! Without the feature (or without MuJoCo's library) it skips, saying why.
//!
//! The figures of both are printed and written down in docs/MEASUREMENTS.md; the bounds here
//! are what a trot on a rope at 39 cm must show in any engine (the body well off the floor,
//! the feet carrying part but not all of the weight, the joints inside their ranges), not one
//! engine's numbers.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

/// What a trot showed after its first second.
#[derive(Debug, Clone, Copy)]
#[allow(dead_code)] // only read with the feature
struct Trot {
    min_body_height_m: f64,
    robot_share: f64,
    max_limit_excess_rad: f64,
    min_up_z: f64,
}

#[cfg(feature = "mujoco")]
mod with_mujoco {
    use super::Trot;
    use slimdog_config::{RobotConfig, SERVO_COUNT};
    use slimdog_robot::{Geometry, ServoMap};
    use slimdog_sim::model::World;
    use slimdog_sim::mujoco::MjWorld;
    use slimdog_sim::physics::Physics;
    use slimdog_sim::selftest::scripted_trot_pose;

    const SUPPORT_M: f64 = 0.39;
    const PERIODS: u32 = 1000;

    fn targets(robot: &RobotConfig, geometry: &Geometry, k: u32) -> [Option<f64>; SERVO_COUNT] {
        let t = f64::from(k) * robot.controller.period_s();
        scripted_trot_pose(robot, geometry, t).map(Some)
    }

    fn excess(map: &ServoMap, angles: &[f64; SERVO_COUNT]) -> f64 {
        angles
            .iter()
            .enumerate()
            .map(|(j, a)| (map.joints[j].min_rad - a).max(a - map.joints[j].max_rad))
            .fold(0.0, f64::max)
    }

    /// The trot on the engine `P`; `feet` reads the ground's vertical push on the feet, N.
    fn trot<P: Physics>(robot: &RobotConfig, feet: impl Fn(&P) -> f64) -> Trot {
        let geometry = Geometry::new(robot);
        let map = ServoMap::new(robot).unwrap();
        let stance = robot.controller.stance_height_m;
        let mut w = P::build(robot, map.clone(), &geometry.standing_pose(stance), stance).unwrap();
        w.set_support(Some(SUPPORT_M));
        let steps = robot.physics_steps_per_period();
        let mut t = Trot {
            min_body_height_m: f64::INFINITY,
            robot_share: 0.0,
            max_limit_excess_rad: 0.0,
            min_up_z: 1.0,
        };
        let mut n = 0.0;
        for k in 0..PERIODS {
            w.set_servo_targets(&targets(robot, &geometry, k));
            for _ in 0..steps {
                w.step();
            }
            if f64::from(k) * robot.controller.period_s() > 1.0 {
                let b = w.body_state();
                let [x, y, _, _] = b.orientation_xyzw;
                t.min_body_height_m = t.min_body_height_m.min(b.position[2]);
                t.robot_share += feet(&w);
                t.max_limit_excess_rad = t
                    .max_limit_excess_rad
                    .max(excess(&map, &w.joint_states().0));
                // The world z of the body's up axis.
                t.min_up_z = t.min_up_z.min(1.0 - 2.0 * (x * x + y * y));
                n += 1.0;
            }
        }
        t.robot_share /= n * robot.weight_n();
        t
    }

    pub fn both() -> (Trot, Trot) {
        let robot = RobotConfig::embedded_default().unwrap();
        (
            trot::<World>(&robot, World::foot_vertical_force_n),
            trot::<MjWorld>(&robot, MjWorld::foot_vertical_force_n),
        )
    }
}

#[test]
fn the_scripted_trot_on_the_rope_stays_up_and_shares_its_weight_in_both_engines() {
    #[cfg(not(feature = "mujoco"))]
    eprintln!(
        "the_scripted_trot_on_the_rope_stays_up_and_shares_its_weight_in_both_engines: skipped: built without the `mujoco` feature (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo test -p slimdog-sim --features mujoco)"
    );
    #[cfg(feature = "mujoco")]
    {
        let (r, m) = with_mujoco::both();
        println!("rapier: {r:?}\nmujoco: {m:?}");
        for (engine, t) in [("rapier", r), ("mujoco", m)] {
            assert!(t.min_body_height_m > 0.30, "{engine}: {t:?}");
            assert!(
                t.robot_share > 0.3 && t.robot_share < 0.95,
                "{engine}: {t:?}"
            );
            assert!(t.max_limit_excess_rad < 0.05, "{engine}: {t:?}");
            assert!(t.min_up_z > 0.9, "{engine}: {t:?}");
        }
    }
}

/// The self-test (`slimdog-sim selftest --physics mujoco`) on MuJoCo: what holds in both
/// engines is asserted with rapier's bounds (sim/tests/device.rs); where MuJoCo differs, the
/// figure measured here is asserted and said (docs/MEASUREMENTS.md, "The self-test in both
/// engines").
#[test]
fn the_self_test_on_mujoco_holds_what_rapier_holds_and_shows_where_it_differs() {
    #[cfg(not(feature = "mujoco"))]
    eprintln!(
        "the_self_test_on_mujoco_holds_what_rapier_holds_and_shows_where_it_differs: skipped: built without the `mujoco` feature (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo test -p slimdog-sim --features mujoco)"
    );
    #[cfg(feature = "mujoco")]
    {
        use slimdog_config::RobotConfig;
        use slimdog_sim::mujoco::MjWorld;
        let robot = RobotConfig::embedded_default().unwrap();
        let r = slimdog_sim::selftest::run_on::<MjWorld>(&robot, 1, "mujoco").unwrap();
        println!("{r:?}");
        assert_eq!(r.physics, "mujoco");
        // As in rapier: the rig holds a limp robot upright at every height and after a knock,
        // the rope carries the limp weight, the feet the standing weight, 47.5 cm a part.
        assert!(r.limp_up_z_min >= 0.95, "{r:?}");
        assert!(r.knock_recovery_up_z >= 0.9, "{r:?}");
        assert!(r.limp_rope_share >= 0.9, "{r:?}");
        assert!(r.stand_robot_share >= 0.95, "{r:?}");
        assert!(
            r.high_support_rope_share > 0.2 && r.high_support_rope_share < 1.0,
            "{r:?}"
        );
        assert!(r.max_foot_penetration_mm <= 5.0, "{r:?}");
        assert_eq!(r.rope_line_penetration_mm, 0.0, "{r:?}");
        assert!(
            r.scripted_trot_min_body_height_m > r.limp_body_height_39_m + 0.03,
            "{r:?}"
        );
        assert!(r.scripted_trot_robot_share >= 0.5, "{r:?}");
        assert!((0.39..0.41).contains(&r.stand_body_bottom_m), "{r:?}");
        assert!((0.08..0.09).contains(&r.full_weight_drop_m), "{r:?}");
        assert!(r.scripted_trot_max_limit_excess_rad <= 0.01, "{r:?}");
        let f = &r.failures;
        assert!(f.nose_dive_line_penetration_mm <= 0.25, "{f:?}");
        assert!(f.nose_dive_truth_fall_s.is_some_and(|t| t < 2.0), "{f:?}");
        assert!(f.roll_reached_deg >= 88.0, "{f:?}");
        assert!(f.turned_over_reached_deg >= 170.0, "{f:?}");
        // Where MuJoCo differs (measured, seed 1; rapier's bound in brackets):
        // - its contacts are soft: the scripted trot's feet land 8.9 mm deep at the stiffest
        //   stable contact (sim.mujoco_contact_time_s = 2 steps) [5 mm];
        assert!(r.max_link_penetration_mm <= 10.0, "{r:?}");
        // - a spatial tendon wraps one geom between two sites, so each line wraps one rounded
        //   side of the frame: rolled onto its side the line that rapier wraps over two edges
        //   cuts through the frame (30 mm, its half thickness) [0.25 mm], and its pull turns
        //   the robot on over: upside down after the roll, and a limp robot turned over stays
        //   inverted [rights itself]. When a better wrap fixes this, this fails: then assert
        //   rapier's bounds here and update the docs' table.
        for pen in [
            f.roll_line_penetration_mm,
            f.turned_over_line_penetration_mm,
        ] {
            assert!(pen > 25.0, "{f:?}");
        }
        assert!(f.inverted_equilibrium, "{f:?}");
        assert!(f.roll_up_z_after < 0.0, "{f:?}");
    }
}
