//! Shared set-up of the controller tests: the runtime on a mock clock and a scripted device.

#![allow(dead_code, clippy::unwrap_used)]

use rt_controller::device::FramedDevice;
use rt_controller::mock::{LatencyScript, MockClock, MockClockHandle, MockLink, TestBus};
use rt_controller::runtime::{Pacing, Runtime, RuntimeConfig};
use slimdog_config::{ExperimentConfig, RobotConfig};
use slimdog_protocol::shm::{PlanKind, TrialPlan};

pub type MockRuntime = Runtime<MockClock, FramedDevice<MockLink>, TestBus>;

pub const PERIOD_US: u64 = 5000;

pub fn configs() -> (RobotConfig, ExperimentConfig) {
    let robot = RobotConfig::embedded_default().unwrap();
    let exp = ExperimentConfig::embedded("reducing-support", &robot)
        .unwrap()
        .unwrap();
    (robot, exp)
}

/// A plan in the middle of the bounds with a long trot.
pub fn plan(trial: u32, trot_s: f64) -> TrialPlan {
    TrialPlan {
        trial,
        kind: PlanKind::Search as u32,
        run_id: 1,
        params: [78.0, -0.08, 0.17, 0.49, -0.05],
        support_height_m: 0.39,
        has_support: 1,
        reserved: [0; 7],
        settle_s: 0.05,
        trot_s,
        rest_s: 0.05,
    }
}

/// A runtime on a mock clock whose device answers per `latency`, not started.
pub fn runtime_unstarted(
    latency: LatencyScript,
    adjust_link: impl FnOnce(MockLink) -> MockLink,
    adjust_cfg: impl FnOnce(&mut RuntimeConfig),
    plans: Vec<TrialPlan>,
    pacing: Pacing,
) -> (MockRuntime, MockClockHandle) {
    let (robot, exp) = configs();
    let (clock, handle) = MockClock::new();
    let mut link = MockLink::new(handle.clone(), latency);
    link.gauge_raw =
        robot.gauge.offset_counts as i32 + (5.0 * robot.gauge.counts_per_newton) as i32;
    let link = adjust_link(link);
    let mut cfg = RuntimeConfig::new(&robot, &exp);
    // The timing tests start standing with the servos on (the soft start has its own tests:
    // `soft_start.rs`).
    cfg.soft_start = None;
    adjust_cfg(&mut cfg);
    let bus = TestBus {
        plans: plans.into(),
        ..Default::default()
    };
    let rt = Runtime::new(&robot, cfg, clock, link.into_device(), bus, pacing).unwrap();
    (rt, handle)
}

/// The standing pose's pulses.
pub fn standing_pulses() -> [u16; 12] {
    let (robot, _) = configs();
    let map = slimdog_robot::ServoMap::new(&robot).unwrap();
    map.pulses_for(
        &slimdog_robot::Geometry::new(&robot).standing_pose(robot.controller.stance_height_m),
    )
}

/// A started runtime on a mock clock whose device answers per `latency`; `adjust` may change
/// the link and the runtime configuration first.
pub fn runtime_with(
    latency: LatencyScript,
    adjust_link: impl FnOnce(MockLink) -> MockLink,
    adjust_cfg: impl FnOnce(&mut RuntimeConfig),
    plans: Vec<TrialPlan>,
) -> (MockRuntime, MockClockHandle) {
    let (mut rt, handle) =
        runtime_unstarted(latency, adjust_link, adjust_cfg, plans, Pacing::Realtime);
    rt.start().unwrap();
    (rt, handle)
}

pub fn runtime(latency: LatencyScript) -> (MockRuntime, MockClockHandle) {
    runtime_with(latency, |l| l, |_| {}, vec![plan(0, 1000.0)])
}
