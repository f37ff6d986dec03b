//! The runtime: it owns the clock, the device and the loop. Each tick it takes the newest sensor
//! frame, estimates the attitude, runs the trial's phase (stand, trot with the stance law, rest),
//! maps the joint angles to pulses and sends the command; it measures lateness and compute time,
//! publishes telemetry, and keeps to absolute deadlines (an overrun skips to the next deadline on
//! the grid and is counted, never a burst of catch-up ticks).
//!
//! Pipelining: tick k computes from the sensor frame that answered command k-1 and sends command
//! k. In real time a missing or late answer is not waited for: the last frame is reused, marked
//! stale and counted, and after `stale_limit` stale ticks in a row the runtime makes a safe stop
//! (standing pose, then servos disabled). In lockstep the answer *is* the clock's tick: the
//! runtime waits for it, and a wait longer than the configured wall-clock timeout is link loss.

use std::time::Duration;

use slimdog_config::{ExperimentConfig, ParameterBounds, RobotConfig, SERVO_COUNT};
use slimdog_protocol::LinkBudget;
use slimdog_protocol::shm::{EpisodeSummary, PlanKind, Telemetry, TrialPhase, TrialPlan};
use slimdog_protocol::wire::{
    ACK_OK, COMMAND_FLAG_LIMP, Command, EnableServos, Frame, FrameType, Hello, NO_SUPPORT_MM,
    PROTOCOL_VERSION, SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW, SENSOR_FLAG_SERVOS_ENABLED,
    SENSOR_FLAG_WATCHDOG, Sensor, SetSupport,
};
use slimdog_robot::{ServoMap, ServoMapError};

use crate::clock::{Clock, DeviceTimeUnwrapper, Micros};
use crate::device::{Device, LinkError};
use crate::episode::{FitnessMeter, LatencyHistogram, Percentiles};
use crate::estimator::{Estimator, ImuScale};
use crate::law::{Params, RateLimiter, TrotLaw};

/// Where plans come from and telemetry and summaries go (iceoryx2 in the product).
pub trait Bus {
    /// The next plan, if one has arrived (never blocks).
    fn poll_plan(&mut self) -> Option<TrialPlan>;
    /// Publish one tick's telemetry (never blocks; a slow subscriber loses old samples).
    fn publish_telemetry(&mut self, sample: &Telemetry);
    /// Publish a trial's summary.
    fn publish_summary(&mut self, summary: &EpisodeSummary);
    /// Whether SIGINT/SIGTERM asked the process to stop.
    fn termination_requested(&mut self) -> bool;
}

/// How the loop is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Absolute deadlines on the clock; late answers are not waited for.
    Realtime,
    /// Wait for each answer (device time is the clock); longer than `timeout` is link loss.
    Lockstep {
        /// Wall-clock limit on one wait.
        timeout: Duration,
    },
}

/// Why the runtime stopped.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The link cannot carry the loop.
    #[error(
        "rt-controller: the serial link cannot carry the loop: {budget}; it must take at most half the period (use a higher baud rate, 1000000 by default)"
    )]
    LinkTooSlow {
        /// The budget.
        budget: LinkBudget,
    },
    /// The device did not answer the hello.
    #[error(
        "rt-controller: no answer to hello from the device after {tries} tries: is the robot (or slimdog-sim) on the port?"
    )]
    NoHello {
        /// Hellos sent.
        tries: u32,
    },
    /// The device speaks another protocol version.
    #[error("rt-controller: the device speaks protocol version {device}, this controller {host}")]
    Version {
        /// The device's version.
        device: u16,
        /// Ours.
        host: u16,
    },
    /// The device refused or did not acknowledge a request.
    #[error("rt-controller: the device did not acknowledge {what}")]
    NoAck {
        /// The request.
        what: &'static str,
    },
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A safe stop was made.
    #[error(
        "rt-controller: safe stop at tick {tick}: {reason} (standing pose sent, servos disabled; restart the controller to re-arm)"
    )]
    SafeStop {
        /// The tick.
        tick: u64,
        /// Why.
        reason: String,
    },
    /// The servo calibration is incomplete.
    #[error("rt-controller: {0}")]
    ServoMap(#[from] ServoMapError),
}

/// How a run ended without error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The optimizer said the experiment is over.
    Done,
    /// SIGINT/SIGTERM.
    Terminated,
    /// The tick limit given to [`Runtime::run`] was reached.
    TickLimit,
}

/// Counts and timing over the whole run.
#[derive(Debug, Clone, Default)]
pub struct RunStats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose answer had not arrived (last frame reused).
    pub stale: u64,
    /// Deadlines skipped because a tick overran.
    pub overruns: u64,
    /// IMU samples rejected (NaN, saturated).
    pub rejected_samples: u64,
    /// Plans refused (outside the bounds, bad kind).
    pub rejected_plans: u64,
    /// Plans of an already completed trial, answered with its summary again.
    pub repeated_summaries: u64,
    /// Trials completed.
    pub trials: u64,
    /// Safe stops.
    pub safe_stops: u64,
    /// Wake-up lateness, µs.
    pub lateness: LatencyHistogram,
    /// Compute time per tick, µs.
    pub compute: LatencyHistogram,
}

/// What the runtime needs from the configuration.
#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    /// Control period, µs.
    pub period_us: Micros,
    /// Stale ticks in a row before a safe stop.
    pub stale_limit: u32,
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
    /// Ticks of standing pose a safe stop sends before disabling the servos.
    pub safe_stop_ticks: u32,
    /// Ticks of a stop's ramp to the standing pose through the rate limiter.
    pub stop_ramp_ticks: u32,
    /// Ticks the standing pose is then held before the servos are disabled.
    pub stop_hold_ticks: u32,
    /// The highest support height a plan may ask for, m: the robot's height with its legs
    /// straight (the experiments' own rule).
    pub max_support_m: f64,
}

impl RuntimeConfig {
    /// From the robot and the experiment (for the bounds).
    pub fn new(robot: &RobotConfig, experiment: &ExperimentConfig) -> Self {
        Self {
            period_us: (robot.controller.period_s() * 1e6).round() as Micros,
            stale_limit: robot.controller.stale_limit_ticks,
            bounds: experiment.bounds.clone(),
            weight_n: robot.weight_n(),
            gauge_offset_counts: robot.gauge.offset_counts,
            gauge_counts_per_newton: robot.gauge.counts_per_newton,
            gauge_floor_n: (robot.gauge.noise_counts / robot.gauge.counts_per_newton).max(1e-3),
            safe_stop_ticks: 1,
            stop_ramp_ticks: (robot.controller.stop_ramp_s * robot.controller.rate_hz).round()
                as u32,
            stop_hold_ticks: (robot.controller.stop_hold_s * robot.controller.rate_hz).round()
                as u32,
            max_support_m: robot.robot.extended_height_m,
        }
    }
}

#[derive(Debug, Clone)]
struct Trial {
    plan: TrialPlan,
    params: Params,
    ticks: u64,
    settle_ticks: u64,
    trot_ticks: u64,
    rest_ticks: u64,
    start_stale: u64,
    start_overruns: u64,
    start_rejected: u64,
    trot_start_us: Micros,
    trot_end_us: Micros,
}

impl Trial {
    fn phase(&self) -> TrialPhase {
        if self.ticks < self.settle_ticks {
            TrialPhase::Settle
        } else if self.ticks < self.settle_ticks + self.trot_ticks {
            TrialPhase::Trot
        } else {
            TrialPhase::Rest
        }
    }

    fn done(&self) -> bool {
        self.ticks >= self.settle_ticks + self.trot_ticks + self.rest_ticks
    }
}

/// The control loop.
pub struct Runtime<C, D, B> {
    clock: C,
    device: D,
    bus: B,
    pacing: Pacing,
    cfg: RuntimeConfig,
    law: TrotLaw,
    estimator: Estimator,
    imu_scale: ImuScale,
    limiter: RateLimiter,
    servo_map: ServoMap,
    max_speed_rad_s: f64,
    seq: u16,
    last_command_seq: u16,
    sent_command: bool,
    last_sensor: Option<Sensor>,
    fresh: Option<Sensor>,
    acks: [Option<u8>; 2],
    unwrap: DeviceTimeUnwrapper,
    device_time_us: Micros,
    tick: u64,
    next_deadline: Micros,
    stale_run: u32,
    gauge_force_n: f64,
    trial: Option<Trial>,
    meter: FitnessMeter,
    trial_lateness: LatencyHistogram,
    trial_compute: LatencyHistogram,
    last_compute_us: Micros,
    stats: RunStats,
    safe_stop_reason: Option<String>,
    /// The summary of the last completed trial, sent again if its plan comes again (an
    /// optimizer restarted after a crash re-plans the trial whose summary it never received).
    last_summary: Option<EpisodeSummary>,
}

impl<C, D, B> std::fmt::Debug for Runtime<C, D, B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runtime")
            .field("tick", &self.tick)
            .field("pacing", &self.pacing)
            .finish_non_exhaustive()
    }
}

fn to_f32<const N: usize>(v: &[f64; N]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = *x as f32;
    }
    out
}

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// A runtime for `robot`; refuses a baud rate whose frames take more than half the period.
    pub fn new(
        robot: &RobotConfig,
        cfg: RuntimeConfig,
        clock: C,
        device: D,
        bus: B,
        pacing: Pacing,
    ) -> Result<Self, RuntimeError> {
        let budget = LinkBudget::new(robot.serial.baud, robot.controller.rate_hz);
        if !budget.fits(0.5) {
            return Err(RuntimeError::LinkTooSlow { budget });
        }
        let law = TrotLaw::new(robot);
        let standing = law.standing();
        let period_s = cfg.period_us as f64 / 1e6;
        Ok(Self {
            clock,
            device,
            bus,
            pacing,
            meter: FitnessMeter::new(cfg.weight_n, cfg.gauge_floor_n),
            cfg,
            law,
            estimator: Estimator::new(robot.controller.attitude_filter_tau_s),
            imu_scale: ImuScale::new(&robot.imu),
            limiter: RateLimiter::new(standing, robot.controller.max_joint_speed_rad_s, period_s),
            servo_map: ServoMap::new(robot)?,
            max_speed_rad_s: robot.controller.max_joint_speed_rad_s,
            seq: 0,
            last_command_seq: 0,
            sent_command: false,
            last_sensor: None,
            fresh: None,
            acks: [None; 2],
            unwrap: DeviceTimeUnwrapper::default(),
            device_time_us: 0,
            tick: 0,
            next_deadline: 0,
            stale_run: 0,
            gauge_force_n: 0.0,
            trial: None,
            trial_lateness: LatencyHistogram::new(),
            trial_compute: LatencyHistogram::new(),
            last_compute_us: 0,
            stats: RunStats::default(),
            safe_stop_reason: None,
            last_summary: None,
        })
    }

    /// The run's counts and histograms.
    pub fn stats(&self) -> &RunStats {
        &self.stats
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.device
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The clock.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }

    /// The deadline of the next tick, µs.
    pub fn next_deadline_us(&self) -> Micros {
        self.next_deadline
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// Lockstep: wait for the answer to the last command in 10 ms polls, up to `timeout`.
    /// Whether it came.
    fn await_answer(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        let step = Duration::from_millis(10);
        let tries = (timeout.as_millis() / 10).max(1);
        let mut waited = 0;
        while self.fresh.is_none() && waited < tries {
            self.drain(step)?;
            waited += 1;
        }
        Ok(self.fresh.is_some())
    }

    /// Take every frame that has arrived, waiting up to `wait` when none has.
    fn drain(&mut self, wait: Duration) -> Result<(), LinkError> {
        let expect = self.last_command_seq;
        let mut fresh = None;
        let mut newest = None;
        let mut acks = self.acks;
        self.device.poll(wait, &mut |frame| match frame {
            Frame::Sensor(s) => {
                if s.seq == expect {
                    fresh = Some(s);
                }
                newest = Some(s);
            }
            Frame::Ack(a) if a.of_type == FrameType::SetSupport as u8 => acks[0] = Some(a.status),
            Frame::Ack(a) if a.of_type == FrameType::EnableServos as u8 => acks[1] = Some(a.status),
            _ => {}
        })?;
        self.acks = acks;
        if fresh.is_some() {
            self.fresh = fresh;
        }
        if newest.is_some() && self.fresh.is_none() {
            // A late answer to an older command: newer data, but still stale for this tick.
            self.last_sensor = newest;
        }
        Ok(())
    }

    /// Wait for an answer with `poll` steps of 10 ms, at most `tries` of them without any byte.
    fn request(
        &mut self,
        frame: Frame,
        what: &'static str,
        tries: u32,
    ) -> Result<Frame, RuntimeError> {
        self.device.send(&frame)?;
        for _ in 0..tries {
            let mut answer = None;
            self.device.poll(Duration::from_millis(10), &mut |f| {
                let matches = match (&frame, &f) {
                    (Frame::Hello(h), Frame::HelloAck(a)) => a.seq == h.seq,
                    (Frame::EnableServos(e), Frame::Ack(a)) => a.seq == e.seq,
                    (Frame::SetSupport(s), Frame::Ack(a)) => a.seq == s.seq,
                    _ => false,
                };
                if matches {
                    answer = Some(f);
                }
            })?;
            if let Some(a) = answer {
                return Ok(a);
            }
        }
        Err(RuntimeError::NoAck { what })
    }

    /// Open the session: hello (retried), version check, servos enabled.
    pub fn start(&mut self) -> Result<(), RuntimeError> {
        let mut hello = None;
        let tries = 10;
        for _ in 0..tries {
            let seq = self.next_seq();
            match self.request(
                Frame::Hello(Hello {
                    seq,
                    protocol_version: PROTOCOL_VERSION,
                }),
                "hello",
                20,
            ) {
                Ok(Frame::HelloAck(a)) => {
                    hello = Some(a);
                    break;
                }
                Ok(_) | Err(RuntimeError::NoAck { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        let hello = hello.ok_or(RuntimeError::NoHello { tries })?;
        if hello.protocol_version != PROTOCOL_VERSION {
            return Err(RuntimeError::Version {
                device: hello.protocol_version,
                host: PROTOCOL_VERSION,
            });
        }
        let seq = self.next_seq();
        match self.request(
            Frame::EnableServos(EnableServos { seq, enable: 1 }),
            "enable servos",
            100,
        )? {
            Frame::Ack(a) if a.status == ACK_OK => {}
            _ => {
                return Err(RuntimeError::NoAck {
                    what: "enable servos",
                });
            }
        }
        let now = self.clock.now_us();
        let p = self.cfg.period_us;
        self.next_deadline = now.div_ceil(p) * p;
        self.limiter = RateLimiter::new(
            self.law.standing(),
            self.max_speed_rad_s,
            self.cfg.period_us as f64 / 1e6,
        );
        tracing::info!(
            "rt-controller: device firmware {:#06x}, {} servos, protocol {}; servos enabled",
            hello.firmware_version,
            hello.servo_count,
            hello.protocol_version
        );
        Ok(())
    }

    /// Run ticks until the experiment is done, a termination request, an error, or `max_ticks`.
    pub fn run(&mut self, max_ticks: Option<u64>) -> Result<Stop, RuntimeError> {
        loop {
            if max_ticks.is_some_and(|m| self.stats.ticks >= m) {
                return Ok(Stop::TickLimit);
            }
            if self.bus.termination_requested() {
                tracing::info!("rt-controller: termination requested: standing, then servos off");
                self.stand_then_disable()?;
                return Ok(Stop::Terminated);
            }
            if let Some(stop) = self.tick()? {
                return Ok(stop);
            }
        }
    }

    /// A stop that leaves the robot standing: `stop_ramp_ticks` commands that take the joints to
    /// the standing pose through the rate limiter, `stop_hold_ticks` more that hold it, paced as
    /// the loop is (real time: on the period grid; lockstep: each command waits for its answer),
    /// then the servos disabled. A link that stops answering ends the ramp early (lockstep).
    fn stand_then_disable(&mut self) -> Result<(), LinkError> {
        let stand = self.law.standing();
        let p = self.cfg.period_us;
        for _ in 0..self.cfg.stop_ramp_ticks + self.cfg.stop_hold_ticks {
            match self.pacing {
                Pacing::Realtime => {
                    self.clock.sleep_until_us(self.next_deadline);
                    let now = self.clock.now_us();
                    self.next_deadline = (self.next_deadline + p).max(now.div_ceil(p) * p);
                    self.drain(Duration::ZERO)?;
                }
                Pacing::Lockstep { timeout } => {
                    if self.sent_command && !self.await_answer(timeout)? {
                        break;
                    }
                }
            }
            self.fresh = None;
            let joints = self.limiter.apply(&stand);
            let pulses = self.servo_map.pulses_for(&joints);
            self.send_command(0, pulses)?;
            self.sent_command = true;
        }
        self.shutdown_servos()
    }

    fn shutdown_servos(&mut self) -> Result<(), LinkError> {
        let stand = self.law.standing();
        let pulses = self.servo_map.pulses_for(&stand);
        self.send_command(0, pulses)?;
        let seq = self.next_seq();
        self.device
            .send(&Frame::EnableServos(EnableServos { seq, enable: 0 }))
    }

    /// A safe stop: standing pose, servos disabled, the trial cut short and reported.
    fn safe_stop(&mut self, reason: String) -> RuntimeError {
        self.stats.safe_stops += 1;
        tracing::error!("rt-controller: safe stop at tick {}: {reason}", self.tick);
        for _ in 0..self.cfg.safe_stop_ticks {
            if self.shutdown_servos().is_err() {
                break;
            }
        }
        if self.trial.is_some() {
            self.finish_trial(false, 1);
        }
        self.safe_stop_reason = Some(reason.clone());
        RuntimeError::SafeStop {
            tick: self.tick,
            reason,
        }
    }

    fn start_trial(&mut self, plan: TrialPlan) -> Option<Stop> {
        match PlanKind::from_code(plan.kind) {
            Some(PlanKind::Done) => return Some(Stop::Done),
            Some(PlanKind::Search | PlanKind::Replay) => {}
            None => {
                self.stats.rejected_plans += 1;
                tracing::error!(
                    "rt-controller: plan for trial {} has unknown kind {}: refused",
                    plan.trial,
                    plan.kind
                );
                return None;
            }
        }
        if let Some(last) = self.last_summary
            && last.run_id == plan.run_id
            && last.trial == plan.trial
            && last.kind == plan.kind
            && last.params == plan.params
        {
            // Already run: the optimizer lost the answer (it restarted). Answer again, do not
            // run the trial twice.
            tracing::warn!(
                "rt-controller: trial {} was planned again (the optimizer restarted?): its summary is sent again",
                plan.trial
            );
            self.stats.repeated_summaries += 1;
            self.bus.publish_summary(&last);
            return None;
        }
        if !self.cfg.bounds.contains(&plan.params) {
            self.stats.rejected_plans += 1;
            tracing::error!(
                "rt-controller: plan for trial {} has parameters {:?} outside the bounds {:?}: refused, not run",
                plan.trial,
                plan.params,
                self.cfg.bounds.as_array()
            );
            return None;
        }
        let times_ok = [plan.settle_s, plan.trot_s, plan.rest_s]
            .iter()
            .all(|t| t.is_finite() && *t >= 0.0 && *t < 3600.0);
        let support_ok = plan.has_support == 0
            || (plan.support_height_m.is_finite()
                && (0.0..=self.cfg.max_support_m).contains(&plan.support_height_m));
        if !times_ok || !support_ok || plan.trot_s <= 0.0 {
            self.stats.rejected_plans += 1;
            tracing::error!(
                "rt-controller: plan for trial {} has bad timing or support: refused",
                plan.trial
            );
            return None;
        }
        let p = self.cfg.period_us as f64 / 1e6;
        let ticks = |s: f64| (s / p).round() as u64;
        let height_mm = if plan.has_support == 1 {
            (plan.support_height_m * 1000.0)
                .round()
                .clamp(0.0, f64::from(NO_SUPPORT_MM - 1)) as u16
        } else {
            NO_SUPPORT_MM
        };
        let seq = self.next_seq();
        self.acks[0] = None;
        if let Err(e) = self
            .device
            .send(&Frame::SetSupport(SetSupport { seq, height_mm }))
        {
            tracing::warn!("rt-controller: could not send the support height: {e}");
        }
        self.meter.reset();
        self.trial_lateness.reset();
        self.trial_compute.reset();
        self.trial = Some(Trial {
            params: Params::from_plan(&plan.params),
            plan,
            ticks: 0,
            settle_ticks: ticks(plan.settle_s),
            trot_ticks: ticks(plan.trot_s).max(1),
            rest_ticks: ticks(plan.rest_s),
            start_stale: self.stats.stale,
            start_overruns: self.stats.overruns,
            start_rejected: self.stats.rejected_samples,
            trot_start_us: 0,
            trot_end_us: 0,
        });
        tracing::info!(
            "rt-controller: trial {} starts: h {:.1} mm, kp1 {:.3}, kv1 {:.3}, kp2 {:.3}, kv2 {:.3}, support {}",
            plan.trial,
            plan.params[0],
            plan.params[1],
            plan.params[2],
            plan.params[3],
            plan.params[4],
            if plan.has_support == 1 {
                format!("{:.3} m", plan.support_height_m)
            } else {
                "none".to_string()
            }
        );
        None
    }

    fn finish_trial(&mut self, completed: bool, safe_stops: u32) {
        let Some(t) = self.trial.take() else { return };
        let f = self.meter.result();
        let lateness: Percentiles = self.trial_lateness.percentiles();
        let compute: Percentiles = self.trial_compute.percentiles();
        let summary = EpisodeSummary {
            trial: t.plan.trial,
            kind: t.plan.kind,
            run_id: t.plan.run_id,
            params: t.plan.params,
            support_height_m: t.plan.support_height_m,
            has_support: t.plan.has_support,
            completed: u8::from(completed),
            reserved: [0; 2],
            end_reason: 0,
            fitness_pct: f.fitness_pct,
            inverse_force_sum: f.inverse_force_sum,
            mean_force_n: f.mean_force_n,
            peak_force_n: f.peak_force_n,
            gauge_samples: f.samples,
            ticks: t.ticks as u32,
            stale_ticks: (self.stats.stale - t.start_stale) as u32,
            overruns: (self.stats.overruns - t.start_overruns) as u32,
            safe_stops,
            rejected_samples: (self.stats.rejected_samples - t.start_rejected) as u32,
            lateness_us: lateness,
            compute_us: compute,
            trot_device_time_us: [t.trot_start_us, t.trot_end_us],
        };
        self.bus.publish_summary(&summary);
        if completed {
            self.stats.trials += 1;
            self.last_summary = Some(summary);
        }
        tracing::info!(
            "rt-controller: trial {} {}: fitness {:.2}% (mean rope force {:.2} N over {} gauge samples)",
            t.plan.trial,
            if completed { "done" } else { "cut short" },
            f.fitness_pct,
            f.mean_force_n,
            f.samples
        );
    }

    /// One tick. Returns `Some(stop)` when the run should end. A failing serial link (the
    /// device unplugged, the simulator gone) ends in a safe stop, like a silent one.
    pub fn tick(&mut self) -> Result<Option<Stop>, RuntimeError> {
        match self.tick_inner() {
            Err(RuntimeError::Link(e)) => {
                Err(self.safe_stop(format!("the serial link failed: {e}")))
            }
            other => other,
        }
    }

    fn tick_inner(&mut self) -> Result<Option<Stop>, RuntimeError> {
        // Lockstep idles in wall time while no trial runs (device time stands still).
        if let Pacing::Lockstep { .. } = self.pacing
            && self.trial.is_none()
        {
            match self.bus.poll_plan() {
                Some(plan) => {
                    if let Some(stop) = self.start_trial(plan) {
                        self.stand_then_disable()?;
                        return Ok(Some(stop));
                    }
                    if self.trial.is_none() {
                        return Ok(None);
                    }
                }
                None => {
                    self.clock.idle_us(1000);
                    return Ok(None);
                }
            }
        }

        let deadline = self.next_deadline;
        let lateness;
        match self.pacing {
            Pacing::Realtime => {
                self.clock.sleep_until_us(deadline);
                let now = self.clock.now_us();
                lateness = now.saturating_sub(deadline);
                self.drain(Duration::ZERO)?;
            }
            Pacing::Lockstep { timeout } => {
                lateness = 0;
                if self.sent_command && !self.await_answer(timeout)? {
                    return Err(self.safe_stop(format!(
                        "no sensor frame within the lockstep timeout of {:.1} s (link lost?)",
                        timeout.as_secs_f64()
                    )));
                }
            }
        }
        let start = self.clock.stopwatch_us();

        // The reading of this tick.
        match self.fresh.take() {
            Some(s) => {
                self.stale_run = 0;
                self.on_sensor(&s);
            }
            None if self.sent_command => {
                self.stale_run += 1;
                self.stats.stale += 1;
                if self.stale_run >= self.cfg.stale_limit {
                    return Err(self.safe_stop(format!(
                        "no answer from the device for {} ticks in a row ({} ms; the limit is {}): link lost?",
                        self.stale_run,
                        u64::from(self.stale_run) * self.cfg.period_us / 1000,
                        self.cfg.stale_limit
                    )));
                }
            }
            None => {}
        }
        if let Some(s) = self.last_sensor
            && s.flags & SENSOR_FLAG_WATCHDOG != 0
        {
            return Err(self.safe_stop(
                    "the device's watchdog went off (it saw no command for too long) and its servos are limp".to_string(),
                ));
        }
        if let Some(status) = self.acks[0].take()
            && status != ACK_OK
        {
            tracing::warn!("rt-controller: the device refused the support height");
        }

        // Plans (real time polls every tick; lockstep took its plan above).
        if self.trial.is_none()
            && self.pacing == Pacing::Realtime
            && let Some(plan) = self.bus.poll_plan()
            && let Some(stop) = self.start_trial(plan)
        {
            self.stand_then_disable()?;
            return Ok(Some(stop));
        }

        // The command.
        let attitude = self.estimator.attitude();
        let (phase, target, stance_mask, gait_phase) = match &mut self.trial {
            Some(t) => {
                let phase = t.phase();
                if phase == TrialPhase::Trot {
                    let k = t.ticks - t.settle_ticks;
                    if k == 0 {
                        t.trot_start_us = self.device_time_us;
                    }
                    t.trot_end_us = self.device_time_us;
                    let time_s = (k * self.cfg.period_us) as f64 / 1e6;
                    let out = self.law.step(time_s, &t.params, &attitude);
                    (phase, out.joints_rad, out.stance_mask, out.gait_phase)
                } else {
                    (phase, self.law.standing(), 0x0f, 0.0)
                }
            }
            None => (TrialPhase::Idle, self.law.standing(), 0x0f, 0.0),
        };
        let joints = self.limiter.apply(&target);
        let pulses = self.servo_map.pulses_for(&joints);
        self.send_command(0, pulses)?;
        self.sent_command = true;

        // Bookkeeping.
        let end = self.clock.stopwatch_us();
        let compute = end.saturating_sub(start);
        self.stats.lateness.record(lateness);
        self.stats.compute.record(compute);
        self.trial_lateness.record(lateness);
        self.trial_compute.record(compute);
        self.publish_telemetry(
            deadline,
            lateness,
            phase,
            &joints,
            &pulses,
            stance_mask,
            gait_phase,
        );
        self.last_compute_us = compute;
        self.stats.ticks += 1;
        self.tick += 1;

        if let Some(t) = &mut self.trial {
            t.ticks += 1;
            if t.done() {
                self.finish_trial(true, 0);
            }
        }

        let p = self.cfg.period_us;
        self.next_deadline = match self.pacing {
            Pacing::Realtime => {
                let now = self.clock.now_us();
                if now > deadline + p {
                    let passed = (now - deadline) / p;
                    self.stats.overruns += passed;
                    deadline + (passed + 1) * p
                } else {
                    deadline + p
                }
            }
            Pacing::Lockstep { .. } => deadline + p,
        };
        Ok(None)
    }

    fn on_sensor(&mut self, s: &Sensor) {
        let t = self.unwrap.unwrap(s.device_time_us);
        let dt_s = match self.last_sensor {
            Some(_) if t > self.device_time_us => (t - self.device_time_us) as f64 / 1e6,
            _ => self.cfg.period_us as f64 / 1e6,
        };
        self.device_time_us = t;
        self.clock.observe_device_time_us(t);
        if s.flags & SENSOR_FLAG_IMU_NEW != 0 {
            let (sample, saturated) = self.imu_scale.convert(s.accel_raw, s.gyro_raw);
            if !self.estimator.update(&sample, saturated, dt_s.min(0.1)) {
                self.stats.rejected_samples += 1;
            }
        }
        if s.flags & SENSOR_FLAG_GAUGE_NEW != 0 {
            let force = (f64::from(s.gauge_raw) - self.cfg.gauge_offset_counts)
                / self.cfg.gauge_counts_per_newton;
            self.gauge_force_n = force;
            if let Some(trial) = &self.trial
                && trial.phase() == TrialPhase::Trot
            {
                self.meter.add(force);
            }
        }
        self.last_sensor = Some(*s);
    }

    #[allow(clippy::too_many_arguments)]
    fn publish_telemetry(
        &mut self,
        deadline: Micros,
        lateness: Micros,
        phase: TrialPhase,
        joints: &[f64; SERVO_COUNT],
        pulses: &[u16; SERVO_COUNT],
        stance_mask: u8,
        gait_phase: f64,
    ) {
        let a = self.estimator.attitude();
        let (accel, gyro, flags) = match &self.last_sensor {
            Some(s) => {
                let (sample, _) = self.imu_scale.convert(s.accel_raw, s.gyro_raw);
                (sample.accel_m_s2, sample.gyro_rad_s, s.flags)
            }
            None => ([0.0; 3], [0.0; 3], 0),
        };
        let decoder = self.device.decoder_stats();
        let sample = Telemetry {
            tick: self.tick,
            device_time_us: self.device_time_us,
            deadline_us: deadline,
            trial: self.trial.as_ref().map_or(-1, |t| t.plan.trial as i32),
            trial_phase: phase as u32,
            roll_rad: a.roll_rad as f32,
            pitch_rad: a.pitch_rad as f32,
            roll_rate_rad_s: a.roll_rate_rad_s as f32,
            pitch_rate_rad_s: a.pitch_rate_rad_s as f32,
            accel_m_s2: to_f32(&accel),
            gyro_rad_s: to_f32(&gyro),
            gauge_force_n: self.gauge_force_n as f32,
            gait_phase: gait_phase as f32,
            joint_cmd_rad: to_f32(joints),
            pulse_us: *pulses,
            stance_mask,
            stale: u8::from(self.stale_run > 0),
            gauge_new: u8::from(flags & SENSOR_FLAG_GAUGE_NEW != 0),
            servos_enabled: u8::from(flags & SENSOR_FLAG_SERVOS_ENABLED != 0),
            lateness_us: lateness.min(u64::from(u32::MAX)) as u32,
            compute_us: self.last_compute_us.min(u64::from(u32::MAX)) as u32,
            stale_total: self.stats.stale as u32,
            overruns_total: self.stats.overruns as u32,
            rejected_samples_total: self.stats.rejected_samples as u32,
            link_errors_total: decoder.errors() as u32,
            round_trip_us: 0,
            control_state: 0,
            stall_cause: 0,
            holds_total: 0,
            device_rx_errors: 0,
            device_clamps_total: 0,
        };
        self.bus.publish_telemetry(&sample);
    }

    /// The last safe stop's reason, if any.
    pub fn safe_stop_reason(&self) -> Option<&str> {
        self.safe_stop_reason.as_deref()
    }

    /// Send one command frame with the next sequence number; its answer is the one the next
    /// tick waits for.
    fn send_command(&mut self, flags: u8, pulses_us: [u16; SERVO_COUNT]) -> Result<(), LinkError> {
        let seq = self.next_seq();
        self.last_command_seq = seq;
        self.device.send(&Frame::Command(Command {
            seq,
            flags,
            pulses_us,
        }))
    }

    /// Send a limp command (servos keep their enable state but output no pulses).
    pub fn send_limp(&mut self) -> Result<(), LinkError> {
        let pulses = self.servo_map.pulses_for(&self.law.standing());
        self.send_command(COMMAND_FLAG_LIMP, pulses)
    }
}
