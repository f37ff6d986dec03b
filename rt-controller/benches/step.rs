//! One full control step (estimator, gait, stance law, IK for four legs, rate limit, servo
//! mapping, frame encode), the same step with its telemetry pushed onto the worker bus's queue
//! (what the loop's thread pays in the product), and the cost of one telemetry publish over
//! iceoryx2 (what the worker thread pays).
//!
//! `cargo bench -p rt-controller --bench step` prints criterion's estimates and then the
//! p50/p99/p99.9 of 200,000 timed steps.

#![allow(clippy::unwrap_used)] // a benchmark panics on failure by design

use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use rt_controller::estimator::{Estimator, ImuScale};
use rt_controller::ipc::{IpcPorts, WorkerBus};
use rt_controller::law::{Params, RateLimiter, TrotLaw};
use rt_controller::runtime::Bus;
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::Telemetry;
use slimdog_protocol::wire::{Command, Frame, MAX_WIRE_LEN, encode};
use slimdog_robot::ServoMap;

struct Step {
    law: TrotLaw,
    est: Estimator,
    scale: ImuScale,
    limiter: RateLimiter,
    map: ServoMap,
    params: Params,
    k: u64,
}

impl Step {
    fn new() -> Self {
        let robot = RobotConfig::embedded_default().unwrap();
        let law = TrotLaw::new(&robot);
        Self {
            limiter: RateLimiter::new(law.standing(), 6.98, 0.005),
            est: Estimator::new(0.5),
            scale: ImuScale::new(&robot.imu),
            map: ServoMap::new(&robot).unwrap(),
            params: Params::from_plan(&[77.99, -0.083, 0.172, 0.486, -0.052]),
            law,
            k: 0,
        }
    }

    fn run(&mut self) -> usize {
        self.k += 1;
        let wobble = (self.k % 40) as i16 - 20;
        let (sample, sat) = self
            .scale
            .convert([wobble * 10, -wobble * 7, 8192], [wobble, 3 * wobble, 0]);
        self.est.update(&sample, sat, 0.005);
        let out = self
            .law
            .step(self.k as f64 * 0.005, &self.params, &self.est.attitude());
        let q = self.limiter.apply(&out.joints_rad);
        let pulses = self.map.pulses_for(&q);
        let mut buf = [0u8; MAX_WIRE_LEN];
        encode(
            &Frame::Command(Command {
                seq: self.k as u16,
                flags: 0,
                pulses_us: pulses,
            }),
            &mut buf,
        )
        .unwrap()
    }
}

/// Time `f` 200,000 times one by one and print the p50, p99, p99.9 and max, ns.
fn timed_singly(name: &str, mut f: impl FnMut() -> usize) {
    let mut times = Vec::with_capacity(200_000);
    for _ in 0..200_000 {
        let t0 = Instant::now();
        std::hint::black_box(f());
        times.push(t0.elapsed().as_nanos() as u64);
    }
    times.sort_unstable();
    let q = |x: f64| times[((x * times.len() as f64) as usize).min(times.len() - 1)];
    println!(
        "{name} timed singly (200k): p50 {} ns, p99 {} ns, p99.9 {} ns, max {} ns",
        q(0.5),
        q(0.99),
        q(0.999),
        times[times.len() - 1]
    );
}

fn step(c: &mut Criterion) {
    let mut s = Step::new();
    c.bench_function("control_step", |b| b.iter(|| std::hint::black_box(s.run())));
    timed_singly("control_step", || s.run());

    // The step and its telemetry onto the worker bus's queue, with the worker publishing.
    let instance = format!("bench-{}-step", std::process::id());
    let mut bus = WorkerBus::open(&instance).unwrap();
    let sample = Telemetry::default();
    let push_step = |s: &mut Step, bus: &mut WorkerBus| {
        let n = s.run();
        bus.publish_telemetry(std::hint::black_box(&sample));
        n
    };
    c.bench_function("control_step_with_queue_push", |b| {
        b.iter(|| std::hint::black_box(push_step(&mut s, &mut bus)))
    });
    timed_singly("control_step_with_queue_push", || {
        push_step(&mut s, &mut bus)
    });
    println!("bus counts after the queue benchmark: {:?}", bus.counts());
    drop(bus);

    let instance = format!("bench-{}-ports", std::process::id());
    let mut ports = IpcPorts::open(&instance).unwrap();
    c.bench_function("telemetry_publish", |b| {
        b.iter(|| ports.publish_telemetry(std::hint::black_box(&sample)))
    });
}

criterion_group!(benches, step);
criterion_main!(benches);
