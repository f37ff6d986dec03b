//! What the loop (the controller and its runtime) takes from the robot description and the
//! experiment ([`RuntimeConfig`]), converted once into the units the loop counts in (µs,
//! ticks), and what the device's firmware must have been built for ([`FirmwareCheck`]).

use std::path::Path;
use std::time::Duration;

use slimdog_config::{
    ExperimentConfig, FallPolicy, ParameterBounds, RobotConfig, StandingRopeLoad,
};

use slimdog_protocol::identity::FirmwareNumbers;

use crate::clock::Micros;
use crate::law::SoftStart;
use crate::sensors::SensorLimits;

/// What the runtime needs from the configuration (all of it from `controller.*` and the
/// experiment; see config/slimdog.toml for the reasoning behind each number).
#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    /// Control period, µs.
    pub period_us: Micros,
    /// Periods without an on-time fresh answer before the loop holds.
    pub stale_limit: u32,
    /// Fresh answers in a row that end a hold.
    pub resume_after_fresh: u32,
    /// Silence that counts as a lost link (servos off), µs.
    pub link_loss_us: Micros,
    /// Lockstep: the longest wait for one answer from a peer process known to be alive, µs.
    pub lockstep_patience_us: Micros,
    /// The search box: plans outside it are refused.
    pub bounds: ParameterBounds,
    /// Robot weight, N.
    pub weight_n: f64,
    /// Gauge tare, counts.
    pub gauge_offset_counts: f64,
    /// Gauge scale, counts per N.
    pub gauge_counts_per_newton: f64,
    /// Gauge noise level, N (keeps the paper's 1/force finite).
    pub gauge_floor_n: f64,
    /// The load cell's rated capacity, N (the wear ledger's overload).
    pub gauge_capacity_n: f64,
    /// The gauge's sample period, s.
    pub gauge_period_s: f64,
    /// The wear ledger's fall angle, as the up axis' world z.
    pub fall_up_z: f64,
    /// The wear ledger's fall recovery time, s.
    pub fall_recovery_s: f64,
    /// Ticks of a stop's ramp to the standing pose through the rate limiter.
    pub stop_ramp_ticks: u32,
    /// Ticks the standing pose is then held before the servos are disabled.
    pub stop_hold_ticks: u32,
    /// The highest support height a plan may ask for, m: the robot's height with its legs
    /// straight (the experiments' own rule).
    pub max_support_m: f64,
    /// The longest settle, trot or rest, s.
    pub plan_max_s: f64,
    /// Hellos sent before giving up.
    pub hello_tries: u32,
    /// Wait for each hello's answer.
    pub hello_wait: Duration,
    /// Pings of the start-up probe (0: none).
    pub probe_round_trips: u32,
    /// The probe's p99 limit as a share of the period.
    pub probe_max_share: f64,
    /// Share of the period the frames may take on the wire.
    pub link_share: f64,
    /// After an overrun, the least time left between the send and the next deadline, µs.
    pub overrun_margin_us: Micros,
    /// Longest step the attitude filter integrates, s.
    pub max_filter_dt_s: f64,
    /// The USB adapter's latency timer, ms, when the port is one (named by a failing probe).
    pub adapter_latency_timer_ms: Option<u32>,
    /// The command that sets that latency timer to 1 ms.
    pub port_fix: Option<String>,
    /// The sensor checks' limits.
    pub sensor_limits: SensorLimits,
    /// The rope's load standing at a support height (the dead-gauge check).
    pub rope_load: StandingRopeLoad,
    /// The robot numbers the device's firmware must have been built for.
    pub firmware: FirmwareCheck,
    /// The soft start (None: the servos are enabled at the handshake, in the standing pose).
    pub soft_start: Option<SoftStart>,
    /// What a fall does (`[falls] policy`).
    pub fall_policy: FallPolicy,
    /// Real time: periods an answer may come late by design and still be fresh (0, or 1 on a
    /// Mega's own USB link, `serial.transport = "mega-usb"`); the probe accepts that much more.
    pub answer_lag: u32,
}

impl RuntimeConfig {
    /// From the robot and the experiment (for the bounds).
    pub fn new(robot: &RobotConfig, experiment: &ExperimentConfig) -> Self {
        let c = &robot.controller;
        let period_s = c.period_s();
        let ticks = |s: f64| (s * c.rate_hz).round() as u32;
        Self {
            period_us: (period_s * 1e6).round() as Micros,
            stale_limit: c.stale_limit_ticks,
            resume_after_fresh: c.resume_after_fresh,
            link_loss_us: (c.link_loss_s * 1e6).round() as Micros,
            lockstep_patience_us: (c.lockstep_patience_s * 1e6).round() as Micros,
            bounds: experiment.bounds.clone(),
            weight_n: robot.weight_n(),
            gauge_offset_counts: robot.gauge.offset_counts,
            gauge_counts_per_newton: robot.gauge.counts_per_newton,
            gauge_floor_n: (robot.gauge.noise_counts / robot.gauge.counts_per_newton).max(1e-3),
            gauge_capacity_n: robot.gauge.rated_capacity_n,
            gauge_period_s: 1.0 / robot.gauge.sample_rate_hz,
            fall_up_z: robot.wear.fall_up_z(),
            fall_recovery_s: robot.wear.fall_recovery_s,
            stop_ramp_ticks: ticks(c.stop_ramp_s),
            stop_hold_ticks: ticks(c.stop_hold_s),
            max_support_m: robot.robot.extended_height_m,
            plan_max_s: c.plan_max_s,
            hello_tries: c.hello_tries,
            hello_wait: Duration::from_secs_f64(c.hello_wait_s),
            probe_round_trips: c.probe_round_trips,
            probe_max_share: c.probe_max_share,
            link_share: c.link_share,
            overrun_margin_us: (c.overrun_margin_share * period_s * 1e6).round() as Micros,
            max_filter_dt_s: c.max_filter_dt_s,
            adapter_latency_timer_ms: None,
            port_fix: None,
            sensor_limits: SensorLimits::new(robot),
            rope_load: robot.standing_rope_load(),
            firmware: FirmwareCheck::new(robot),
            soft_start: Some(SoftStart::new(robot)),
            fall_policy: robot.falls.policy,
            answer_lag: 0,
        }
    }
}

/// What the device's firmware must have been built for, and what to do when it was not.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareCheck {
    /// This robot description's numbers: the firmware's fingerprint must be theirs.
    pub numbers: FirmwareNumbers,
    /// The robot description, as a refusal names it.
    pub robot: String,
    /// What gives the device a firmware of this controller for this robot description (the
    /// command to run).
    pub fix: String,
}

impl FirmwareCheck {
    /// For `robot`, on a board whose port and file are not known yet ([`FirmwareCheck::board`]
    /// and [`FirmwareCheck::emulated`] name them).
    pub fn new(robot: &RobotConfig) -> Self {
        Self {
            numbers: robot.firmware_numbers(),
            robot: "the robot description".to_string(),
            fix: "build and flash the firmware for the robot description: `slimdog firmware flash --port PORT --robot FILE`"
                .to_string(),
        }
    }

    /// The robot description read from `file` (`None`: the shipped one), named in a refusal.
    fn robot_name(file: Option<&Path>) -> String {
        file.map_or_else(
            || "the shipped config/slimdog.toml".to_string(),
            |f| f.display().to_string(),
        )
    }

    /// A board on `port`, the robot description read from `file` (`None`: the shipped one):
    /// the fix builds and flashes its firmware.
    pub fn board(mut self, port: &str, file: Option<&Path>) -> Self {
        let arg = file.map_or(String::new(), |f| format!(" --robot {}", f.display()));
        self.robot = Self::robot_name(file);
        self.fix = format!(
            "build and flash the firmware for {}: `slimdog firmware flash --port {port}{arg}`",
            self.robot
        );
        self
    }

    /// The simulator's port: its device is the Rust model (always built for the robot
    /// description it runs) or an emulated firmware (`slimdog-sim --firmware ELF`), which the
    /// fix builds for the robot description.
    pub fn emulated(mut self, file: Option<&Path>) -> Self {
        let arg = file.map_or(String::new(), |f| format!(" --robot {}", f.display()));
        self.robot = Self::robot_name(file);
        self.fix = format!(
            "build the simulator's firmware (slimdog-sim --firmware ELF) for {}: `slimdog firmware build{arg}`, and give slimdog-sim that ELF",
            self.robot
        );
        self
    }
}
