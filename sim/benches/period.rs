//! One control period of the simulator in lockstep: the physics of 5 ms plus the device side
//! (decode the command, latch servos, sample sensors, encode the answer), standing and trotting.
//!
//! `cargo bench -p slimdog-sim --bench period`

#![allow(clippy::unwrap_used)] // a benchmark panics on failure by design

use criterion::{Criterion, criterion_group, criterion_main};
use slimdog_config::RobotConfig;
use slimdog_robot::{Geometry, ServoMap};
use slimdog_sim::selftest::{Driver, scripted_trot_pose};

fn period(c: &mut Criterion) {
    let robot = RobotConfig::embedded_default().unwrap();
    let geometry = Geometry::new(&robot);
    let map = ServoMap::new(&robot).unwrap();
    let stand = map.pulses_for(&geometry.standing_pose(robot.controller.stance_height_m));
    let mut d = Driver::new(&robot, 1).unwrap();
    d.setup(Some(0.39), true).unwrap();
    for _ in 0..200 {
        d.command(stand).unwrap();
    }
    c.bench_function("lockstep_control_period_5ms", |b| {
        b.iter(|| d.command(std::hint::black_box(stand)).unwrap())
    });

    // The self-test's open-loop trot at 39 cm: contacts come and go, the servos work.
    let period_s = robot.controller.period_s();
    let gait: Vec<[u16; 12]> = (0..100)
        .map(|k| {
            map.pulses_for(&scripted_trot_pose(
                &robot,
                &geometry,
                f64::from(k) * period_s,
            ))
        })
        .collect();
    let mut d = Driver::new(&robot, 1).unwrap();
    d.setup(Some(0.39), true).unwrap();
    for k in 0..400 {
        d.command(gait[k % gait.len()]).unwrap();
    }
    let mut k = 0usize;
    c.bench_function("lockstep_trot_period_5ms", |b| {
        b.iter(|| {
            k += 1;
            d.command(std::hint::black_box(gait[k % gait.len()]))
                .unwrap()
        })
    });
}

criterion_group!(benches, period);
criterion_main!(benches);
