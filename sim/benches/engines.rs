//! One control period of physics in each engine, the same open-loop trot (the self-test's, at
//! 39 cm), physics only (no device side): rapier's world and MuJoCo's, the same robot file and
//! servo model. Feature `mujoco` (after scripts/mujoco-lib.sh):
//!
//! `cargo bench -p slimdog-sim --features mujoco --bench engines`

#![allow(clippy::unwrap_used)] // a benchmark panics on failure by design

use criterion::{Criterion, criterion_group, criterion_main};
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::{Geometry, ServoMap};
use slimdog_sim::model::World;
use slimdog_sim::mujoco::MjWorld;
use slimdog_sim::selftest::scripted_trot_pose;

fn engines(c: &mut Criterion) {
    let robot = RobotConfig::embedded_default().unwrap();
    let geometry = Geometry::new(&robot);
    let map = ServoMap::new(&robot).unwrap();
    let period_s = robot.controller.period_s();
    let steps = robot.physics_steps_per_period();
    let gait: Vec<[Option<f64>; SERVO_COUNT]> = (0..100)
        .map(|k| scripted_trot_pose(&robot, &geometry, f64::from(k) * period_s).map(Some))
        .collect();
    let stance = robot.controller.stance_height_m;

    let mut w = World::new(&robot, map, &geometry.standing_pose(stance), stance).unwrap();
    w.set_support(Some(0.39));
    let mut k = 0usize;
    let mut rapier_period = |w: &mut World| {
        k += 1;
        w.set_servo_targets(&gait[k % gait.len()]);
        for _ in 0..steps {
            w.step();
        }
    };
    for _ in 0..400 {
        rapier_period(&mut w);
    }
    c.bench_function("trot_period_physics_rapier", |b| {
        b.iter(|| rapier_period(std::hint::black_box(&mut w)))
    });

    let mut m = MjWorld::new(&robot).unwrap();
    m.set_support(Some(0.39));
    let mut k = 0usize;
    let mut mujoco_period = |m: &mut MjWorld| {
        k += 1;
        m.set_servo_targets(&gait[k % gait.len()]);
        for _ in 0..steps {
            m.step();
        }
    };
    for _ in 0..400 {
        mujoco_period(&mut m);
    }
    c.bench_function("trot_period_physics_mujoco", |b| {
        b.iter(|| mujoco_period(std::hint::black_box(&mut m)))
    });
}

criterion_group!(benches, engines);
criterion_main!(benches);
