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
