//! One control period of the simulator in lockstep: the physics steps of 5 ms plus the device
//! side (decode the command, latch servos, sample sensors, encode the answer).
//!
//! `cargo bench -p slimdog-sim --bench period`

#![allow(clippy::unwrap_used)] // a benchmark panics on failure by design

use criterion::{Criterion, criterion_group, criterion_main};
use slimdog_config::RobotConfig;
use slimdog_robot::{Geometry, ServoMap};
use slimdog_sim::selftest::Driver;

fn period(c: &mut Criterion) {
    let robot = RobotConfig::embedded_default().unwrap();
    let q = Geometry::new(&robot).standing_pose(robot.controller.stance_height_m);
    let stand = ServoMap::new(&robot).unwrap().pulses_for(&q);
    let mut d = Driver::new(&robot, 1).unwrap();
    d.setup(Some(0.39), true).unwrap();
    for _ in 0..200 {
        d.command(stand).unwrap();
    }
    c.bench_function("lockstep_control_period_5ms", |b| {
        b.iter(|| d.command(std::hint::black_box(stand)).unwrap())
    });
}

criterion_group!(benches, period);
criterion_main!(benches);
