//! The runtime: it owns the clock, the device and the loop. Each tick it takes the newest sensor
//! frame, estimates the attitude, runs the trial's phase (stand, trot with the stance law, rest),
//! maps the joint angles to pulses and sends the command; it measures lateness, compute time and
//! the serial round trip, hands telemetry to its [`Bus`], and keeps to absolute deadlines (an
//! overrun skips to the next deadline on the grid that leaves room for the answer, and is
//! counted, never a burst of catch-up ticks).
//!
//! Pipelining: tick k computes from the sensor frame that answered command k-1 and sends command
//! k; between ticks the loop waits on the port for that answer (so its arrival is stamped) until
//! the next deadline. A missing answer is not waited for past it: the last frame is reused,
//! marked stale and counted. Every frame that arrives, late or not, goes through the estimator
//! and the episode; the sequence number decides only what counts as stale.
//!
//! When the loop has had no on-time fresh answer for `stale_limit` periods it *holds*: the gait
//! freezes, the trial is cut short (unscored, with its cause: a host stall, a slow transport or
//! a silent link) and the standing pose is commanded through the rate limiter; after
//! `resume_after_fresh` fresh answers in a row it takes plans again. Only silence for the
//! device's watchdog time (`link_loss_s`), the device's WATCHDOG flag, a device reset or a failed
//! port disable the servos at once. Every other stop (the end of the run, SIGINT/SIGTERM, a
//! refused plan) ramps to standing, holds it, then disables the servos.
//!
//! In lockstep the answer *is* the clock's tick: the runtime waits for it. A wait longer than the
//! configured wall-clock timeout asks the device boundary about the process that answers (the
//! simulator): gone is a failed link at once; alive is waited for, warning at each timeout, up to
//! the configured patience; unknown (no pid) is link loss after the timeout.
//!
//! The parts: [`handshake`](self) (hello, probe, enabling), `link` (frames in, round trips,
//! device health), `trial` (plans and summaries), `stop` (holds and stops), `telemetry`.

mod arming;
mod events;
mod fall;
mod handshake;
mod identity;
mod link;
mod stop;
mod telemetry;
mod trial;

use std::time::Duration;

pub use arming::Arming;
pub use events::{Event, PlanRefusal};
pub use handshake::{latency_timer_fix, latency_timer_ms};
pub use identity::{DeviceIdentity, FirmwareCheck};

use slimdog_config::{
    ExperimentConfig, FallPolicy, ParameterBounds, RobotConfig, SERVO_COUNT, StandingRopeLoad,
};
use slimdog_protocol::LinkBudget;
use slimdog_protocol::shm::{
    ControlState, EpisodeSummary, StallCause, Telemetry, TrialEnd, TrialPhase, TrialPlan,
};
use slimdog_protocol::wire::Sensor;
use slimdog_robot::{ServoMap, ServoMapError};

use crate::clock::{Clock, DeviceTimeUnwrapper, Micros};
use crate::device::{Device, LinkError};
use crate::episode::{FitnessMeter, LatencyHistogram, ProxyMeter};
use crate::estimator::{Estimator, ImuScale};
use crate::falls::FallWatch;
use crate::law::{RateLimiter, SoftStart, TrotLaw};
use crate::sensors::{SensorFault, SensorLimits, SensorWatch};

use link::{Awaited, SendLog};
use trial::Trial;

/// Where plans come from and telemetry, summaries and events go. In the product a bounded,
/// lock-free queue to a worker thread that owns the iceoryx2 ports and the logging
/// ([`crate::ipc::WorkerBus`]): nothing here may block, lock or allocate.
pub trait Bus {
    /// The next plan, if one has arrived (never blocks).
    fn poll_plan(&mut self) -> Option<TrialPlan>;
    /// Publish one tick's telemetry (never blocks; what does not fit is dropped and counted).
    fn publish_telemetry(&mut self, sample: &Telemetry);
    /// Publish a trial's summary.
    fn publish_summary(&mut self, summary: &EpisodeSummary);
    /// Report an event (logged off the loop's thread).
    fn event(&mut self, event: Event);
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
        "rt-controller: the serial link cannot carry the loop: {budget}; it may take at most {share} of the period (controller.link_share; use a higher baud rate, 1000000 by default)"
    )]
    LinkTooSlow {
        /// The budget.
        budget: LinkBudget,
        /// The allowed share.
        share: f64,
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
    #[error(
        "rt-controller: the device speaks protocol version {device}, this controller {host}; {fix}"
    )]
    Version {
        /// The device's version.
        device: u16,
        /// Ours.
        host: u16,
        /// What gives it this controller's firmware.
        fix: String,
    },
    /// The device's firmware was built for other robot numbers than the robot description's.
    #[error(
        "rt-controller: the device's firmware was built for other robot numbers than {robot}: {keys} differ ({robot} has {ours}); {fix}"
    )]
    FirmwareMismatch {
        /// The robot description.
        robot: String,
        /// The keys of the groups whose hashes differ.
        keys: String,
        /// Their values in the robot description.
        ours: String,
        /// What gives the device the right firmware.
        fix: String,
    },
    /// The device refused or did not acknowledge a request.
    #[error("rt-controller: the device did not acknowledge {what}")]
    NoAck {
        /// The request.
        what: &'static str,
    },
    /// The start-up probe found the serial round trip too slow for the loop.
    #[error(
        "rt-controller: the serial round trip is too slow for a {period_us} µs loop: p99 {p99_us} µs over {count} pings (the limit is {limit_us} µs, controller.probe_max_share). {hint}"
    )]
    SlowRoundTrip {
        /// The probe's p99, µs.
        p99_us: u32,
        /// The limit, µs.
        limit_us: u64,
        /// The period, µs.
        period_us: u64,
        /// Pings answered.
        count: u32,
        /// The likely cause.
        hint: String,
    },
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A plan was refused; the robot was brought to standing and its servos disabled.
    #[error(
        "rt-controller: the plan of trial {trial} was refused: {why} (the robot was brought to standing, then its servos disabled)"
    )]
    PlanRefused {
        /// The trial.
        trial: u32,
        /// Why.
        why: PlanRefusal,
    },
    /// A safe stop was made.
    #[error(
        "rt-controller: safe stop at tick {tick}: {reason} (standing pose sent, servos disabled; restart the controller to re-arm)"
    )]
    SafeStop {
        /// The tick.
        tick: u64,
        /// What caused it.
        cause: TrialEnd,
        /// Why, in words.
        reason: String,
    },
    /// The servo calibration is incomplete.
    #[error("rt-controller: {0}")]
    ServoMap(#[from] ServoMapError),
    /// A sensor failed during a trial: the trial was not scored, the robot was brought to
    /// standing and its servos disabled.
    #[error(
        "rt-controller: trial {trial} stopped at tick {tick}: {what} (the trial is not scored; the robot was brought to standing and its servos disabled; fix the sensor, then resume the run)"
    )]
    SensorFault {
        /// The tick.
        tick: u64,
        /// The trial.
        trial: u32,
        /// The check that failed.
        cause: TrialEnd,
        /// What it saw and what to check, in words.
        what: String,
    },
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
    /// Trials stopped by a failed sensor check.
    pub sensor_faults: u64,
    /// Ticks whose answer had not arrived (last frame reused).
    pub stale: u64,
    /// Deadlines skipped because a tick overran or woke late.
    pub overruns: u64,
    /// IMU samples rejected (NaN, saturated).
    pub rejected_samples: u64,
    /// Plans refused (outside the bounds, bad kind).
    pub rejected_plans: u64,
    /// Plans of an already completed trial, answered with its summary again.
    pub repeated_summaries: u64,
    /// Trials completed.
    pub trials: u64,
    /// Trials cut short (any reason).
    pub cut_trials: u64,
    /// Safe stops (servos disabled at once).
    pub safe_stops: u64,
    /// Holds (gait frozen, standing, waiting for fresh answers).
    pub holds: u64,
    /// Ticks spent holding.
    pub hold_ticks: u64,
    /// Holds by cause, indexed by [`StallCause`] code.
    pub stalls_by_cause: [u64; 4],
    /// Answers that arrived after their tick (used for the estimate and the episode, but stale).
    pub late_answers: u64,
    /// Sensor frames with the device's PULSE_CLAMPED flag.
    pub device_clamps: u64,
    /// Bad frames the device counted (its wrapping u8 counter, accumulated).
    pub device_rx_errors: u64,
    /// Frames that did not fit the loop's per-poll buffer (never expected: counted).
    pub dropped_frames: u64,
    /// Whether the servos were disabled (by a stop or a safe stop).
    pub servos_disabled: bool,
    /// Wake-up lateness, µs.
    pub lateness: LatencyHistogram,
    /// Compute time per tick, µs.
    pub compute: LatencyHistogram,
    /// Serial round trip, command sent to its answer's arrival, µs.
    pub round_trip: LatencyHistogram,
    /// The start-up probe's round trips, µs.
    pub probe: LatencyHistogram,
    /// What the device said of itself at the hello.
    pub device: Option<DeviceIdentity>,
}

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

/// A hold in progress.
#[derive(Debug, Clone, Copy)]
struct Hold {
    cause: StallCause,
    since_tick: u64,
    fresh_in_row: u32,
}

/// What the loop knows about the link since the last on-time fresh answer.
#[derive(Debug, Clone, Copy, Default)]
struct StallWatch {
    /// Clock time of the last tick that ran on time with a fresh answer, µs.
    last_good_us: Micros,
    /// A tick since then woke more than a period late (or overran).
    late_wake: bool,
    /// An answer since then arrived after its tick.
    late_answer: bool,
    /// The cause of the current or last run of stale ticks.
    cause: StallCause,
}

/// Ticks after a long wake-up within which the device's watchdog going off is put down to it
/// (the watchdog's flag comes in the answer to the first command after the stall).
const LONG_WAKE_TICKS: u64 = 10;

/// A device fault seen in a sensor frame, acted on at the next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Fault {
    cause: TrialEnd,
    what: &'static str,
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
    /// The command sent before the last one (a late-by-design transport's fresh answer).
    prev_command_seq: u16,
    sent_command: bool,
    sent: SendLog,
    last_sensor: Option<Sensor>,
    /// The answer to the last command has arrived.
    fresh: bool,
    support_ack: Option<(u16, u8)>,
    support_seq: u16,
    unwrap: DeviceTimeUnwrapper,
    device_time_us: Micros,
    /// Clock time of the newest frame's arrival, µs (for the silence limit).
    last_answer_us: Micros,
    /// Clock time the newest sensor frame was taken at (to check the device's clock), µs.
    last_sensor_host_us: Micros,
    last_round_trip_us: Micros,
    servos_expected: bool,
    clamped_run: bool,
    fault: Option<Fault>,
    /// The sensor checks of the running trial.
    sensors: SensorWatch,
    /// A sensor failure seen in a frame, acted on at the next tick.
    sensor_fault: Option<SensorFault>,
    /// The fall watch of the running trot.
    falls: FallWatch,
    /// Whether the law's stance corrections were at their bound this tick.
    law_saturated: bool,
    /// The last tick that woke at least half the watchdog time late, and how late, µs.
    long_wake: Option<(u64, Micros)>,
    /// Where the servos are (the soft start).
    arming: Arming,
    /// The plan that woke the servos, run once the robot stands.
    armed_plan: Option<TrialPlan>,
    /// The servos the soft start has enabled so far (bit i: channel i).
    enabled_mask: u16,
    /// The next leg's enabling, sent after this tick's command.
    pending_enable: Option<u16>,
    /// The sequence number of the last enabling sent without waiting, and of the last
    /// enabling the device acknowledged.
    enable_sent: Option<u16>,
    enable_acked: Option<u16>,
    tick: u64,
    next_deadline: Micros,
    stale_run: u32,
    watch: StallWatch,
    hold: Option<Hold>,
    stopping: bool,
    gauge_force_n: f64,
    trial: Option<Trial>,
    pending_plan: Option<TrialPlan>,
    meter: FitnessMeter,
    /// The wear the sensors show over the trial.
    proxy: ProxyMeter,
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

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// A runtime for `robot`; refuses a baud rate whose frames take more than
    /// `controller.link_share` of the period.
    pub fn new(
        robot: &RobotConfig,
        cfg: RuntimeConfig,
        clock: C,
        device: D,
        bus: B,
        pacing: Pacing,
    ) -> Result<Self, RuntimeError> {
        let sensor_limits = cfg.sensor_limits;
        let budget = LinkBudget::new(robot.serial.baud, robot.controller.rate_hz);
        if !budget.fits(cfg.link_share) {
            return Err(RuntimeError::LinkTooSlow {
                budget,
                share: cfg.link_share,
            });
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
            proxy: ProxyMeter::new(
                slimdog_config::GRAVITY_M_S2,
                cfg.gauge_capacity_n,
                cfg.gauge_period_s,
                cfg.fall_up_z,
                cfg.fall_recovery_s,
            ),
            cfg,
            law,
            estimator: Estimator::for_robot(robot),
            imu_scale: ImuScale::new(&robot.imu),
            limiter: RateLimiter::new(standing, robot.controller.max_joint_speed_rad_s, period_s),
            servo_map: ServoMap::new(robot)?,
            max_speed_rad_s: robot.controller.max_joint_speed_rad_s,
            seq: 0,
            last_command_seq: 0,
            prev_command_seq: 0,
            sent_command: false,
            sent: SendLog::default(),
            last_sensor: None,
            fresh: false,
            support_ack: None,
            support_seq: 0,
            unwrap: DeviceTimeUnwrapper::default(),
            device_time_us: 0,
            last_answer_us: 0,
            last_sensor_host_us: 0,
            last_round_trip_us: 0,
            servos_expected: false,
            clamped_run: false,
            fault: None,
            sensors: SensorWatch::new(sensor_limits),
            sensor_fault: None,
            falls: FallWatch::new(robot),
            law_saturated: false,
            long_wake: None,
            arming: Arming::Limp,
            armed_plan: None,
            enabled_mask: 0,
            pending_enable: None,
            enable_sent: None,
            enable_acked: None,
            tick: 0,
            next_deadline: 0,
            stale_run: 0,
            watch: StallWatch::default(),
            hold: None,
            stopping: false,
            gauge_force_n: 0.0,
            trial: None,
            pending_plan: None,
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

    /// The attitude filter.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The device, to script it (tests).
    pub fn device_mut(&mut self) -> &mut D {
        &mut self.device
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus, mutably.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// The clock.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }

    /// The deadline of the next tick, µs.
    pub fn next_deadline_us(&self) -> Micros {
        self.next_deadline
    }

    /// Whether the loop is holding (gait frozen after stale answers).
    pub fn holding(&self) -> bool {
        self.hold.is_some()
    }

    /// The last safe stop's reason, if any.
    pub fn safe_stop_reason(&self) -> Option<&str> {
        self.safe_stop_reason.as_deref()
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    fn control_state(&self) -> ControlState {
        if self.stopping {
            ControlState::Stopping
        } else if self.hold.is_some() {
            ControlState::Holding
        } else {
            ControlState::Running
        }
    }

    /// Run ticks until the experiment is done, a termination request, an error, or `max_ticks`.
    pub fn run(&mut self, max_ticks: Option<u64>) -> Result<Stop, RuntimeError> {
        loop {
            if max_ticks.is_some_and(|m| self.stats.ticks >= m) {
                return Ok(Stop::TickLimit);
            }
            if self.bus.termination_requested() {
                if self.trial.is_some() {
                    self.finish_trial(TrialEnd::Terminated);
                }
                self.stand_then_disable()?;
                return Ok(Stop::Terminated);
            }
            if let Some(stop) = self.tick()? {
                return Ok(stop);
            }
        }
    }

    /// One tick. Returns `Some(stop)` when the run should end. A failing serial link (the
    /// device unplugged, the simulator gone) ends in a safe stop, like a silent one.
    pub fn tick(&mut self) -> Result<Option<Stop>, RuntimeError> {
        match self.tick_inner() {
            Err(RuntimeError::Link(e)) => {
                Err(self.safe_stop(TrialEnd::LinkFailed, format!("the serial link failed: {e}")))
            }
            other => other,
        }
    }

    fn tick_inner(&mut self) -> Result<Option<Stop>, RuntimeError> {
        // Lockstep idles in wall time while no trial runs (device time stands still), except
        // while the soft start stands the robot up.
        let rising = matches!(self.arming, Arming::Rising { .. });
        if let Pacing::Lockstep { .. } = self.pacing
            && self.trial.is_none()
            && !rising
        {
            match self.bus.poll_plan() {
                Some(plan) => {
                    if let Some(stop) = self.take_plan(plan)? {
                        return Ok(Some(stop));
                    }
                    if self.trial.is_none() && !matches!(self.arming, Arming::Rising { .. }) {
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
        let p = self.cfg.period_us;
        let lateness;
        match self.pacing {
            Pacing::Realtime => {
                // Wait on the port for the last command's answer (stamping its arrival), then
                // to the deadline.
                self.await_answer_until(deadline)?;
                self.clock.sleep_until_us(deadline);
                let now = self.clock.now_us();
                lateness = now.saturating_sub(deadline);
                self.drain(Duration::ZERO)?;
            }
            Pacing::Lockstep { timeout } => {
                lateness = 0;
                if self.sent_command {
                    match self.await_answer(timeout)? {
                        Awaited::Answered => {}
                        Awaited::Silent => {
                            return Err(self.safe_stop(
                                TrialEnd::LinkLoss,
                                format!(
                                    "no sensor frame within the lockstep timeout of {:.1} s (link lost)",
                                    timeout.as_secs_f64()
                                ),
                            ));
                        }
                        Awaited::Unanswered { pid, waited_s } => {
                            return Err(self.safe_stop(
                                TrialEnd::LinkLoss,
                                format!(
                                    "the simulator (pid {pid}) is alive but has not answered for {waited_s:.0} s (controller.lockstep_patience_s): it is hung"
                                ),
                            ));
                        }
                        Awaited::PeerGone { pid } => {
                            return Err(self.safe_stop(
                                TrialEnd::LinkFailed,
                                format!(
                                    "the simulator (pid {pid}) is gone: the serial link failed"
                                ),
                            ));
                        }
                    }
                }
            }
        }
        let start = self.clock.stopwatch_us();
        let now = self.clock.now_us();

        // Device health first: these go limp at once. The device's watchdog going off just
        // after the loop woke far too late is the PC's stall, and is told as such.
        if lateness >= self.cfg.link_loss_us / 2 {
            self.long_wake = Some((self.tick, lateness));
        }
        if let Some(fault) = self.fault.take() {
            return Err(match self.long_wake {
                Some((at, late))
                    if fault.cause == TrialEnd::DeviceWatchdog
                        && self.tick.saturating_sub(at) <= LONG_WAKE_TICKS =>
                {
                    let what = self.pc_stall_reason(late);
                    self.safe_stop(TrialEnd::HostStall, what)
                }
                _ => self.safe_stop(fault.cause, fault.what.to_string()),
            });
        }
        // Then the sensors: a failed one ends the trial unscored and the run with a stop that
        // leaves the robot standing.
        if self.sensor_fault.is_none()
            && self.trial.is_some()
            && let Some(f) = self.sensors.check_time(self.device_time_us)
        {
            self.sensor_fault = Some(f);
        }
        if let Some(f) = self.sensor_fault.take() {
            return Err(self.sensor_stop(f)?);
        }
        let silent = now.saturating_sub(self.last_answer_us);
        if self.pacing == Pacing::Realtime && self.sent_command && silent >= self.cfg.link_loss_us {
            // Whose silence: when this tick itself woke late by (nearly) all of it, the PC did
            // not run and sent no commands; otherwise the device stopped answering a loop that
            // was on time.
            if lateness + 2 * p >= silent {
                let what = self.pc_stall_reason(lateness);
                return Err(self.safe_stop(TrialEnd::HostStall, what));
            }
            return Err(self.safe_stop(
                TrialEnd::LinkLoss,
                format!(
                    "the device has been silent for {} ms (controller.link_loss_s, its own watchdog time): the link is lost",
                    silent / 1000
                ),
            ));
        }

        // The reading of this tick, and the stall watch.
        if lateness > p {
            self.watch.late_wake = true;
        }
        let fresh = std::mem::take(&mut self.fresh);
        if self.sent_command {
            if fresh {
                self.stale_run = 0;
            } else {
                self.stale_run += 1;
                self.stats.stale += 1;
            }
        }
        let on_time = lateness <= p;
        let good = (fresh || !self.sent_command) && on_time;
        let gap = now.saturating_sub(self.watch.last_good_us);
        match &mut self.hold {
            Some(h) => {
                self.stats.hold_ticks += 1;
                if good {
                    h.fresh_in_row += 1;
                } else {
                    h.fresh_in_row = 0;
                }
                if h.fresh_in_row >= self.cfg.resume_after_fresh {
                    let held = self.tick - h.since_tick;
                    self.hold = None;
                    self.bus.event(Event::HoldEnded {
                        tick: self.tick,
                        held_ticks: held,
                    });
                }
            }
            None if !good && gap >= u64::from(self.cfg.stale_limit) * p => {
                self.start_hold(gap);
            }
            None => {}
        }
        if good {
            self.watch = StallWatch {
                last_good_us: now,
                cause: self.watch.cause,
                ..StallWatch::default()
            };
        }

        // A refused support height ends the trial: it would not run at the planned support.
        if let Some((seq, status)) = self.support_ack.take()
            && seq == self.support_seq
            && status != slimdog_protocol::wire::ACK_OK
            && self.trial.is_some()
        {
            self.finish_trial(TrialEnd::SupportRefused);
        }

        // Plans (real time polls every tick; lockstep took its plan above). None while holding.
        // A plan that comes during a trial waits for its end, unless it is the operator's
        // change to the running drive trial.
        if self.hold.is_none() && self.pacing == Pacing::Realtime && !rising {
            if self.pending_plan.is_none() {
                self.pending_plan = self.bus.poll_plan();
            }
            if let Some(plan) = self.pending_plan {
                if self.trial.is_none() {
                    self.pending_plan = None;
                    if let Some(stop) = self.take_plan(plan)? {
                        return Ok(Some(stop));
                    }
                } else if self.live_change(plan)? {
                    self.pending_plan = None;
                }
            }
        }

        // The command.
        let (phase, target, stance_mask, gait_phase) = self.target();
        let joints = self.limiter.apply(&target);
        let pulses = self.servo_map.pulses_for(&joints);
        self.send_command(pulses)?;
        self.send_pending_enable()?;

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

        if self.trial.is_some() {
            let a = self.estimator.attitude();
            self.proxy
                .add_attitude(a.roll_rad, a.pitch_rad, self.device_time_us);
        }
        self.watch_falls()?;
        if let Some(t) = &mut self.trial {
            t.ticks += 1;
            if t.done() {
                let trot_s = t.plan.trot_s;
                match self.sensors.trot_ended(trot_s) {
                    Some(f) => self.sensor_fault = Some(f),
                    None => self.finish_trial(TrialEnd::Completed),
                }
            }
        }

        self.next_deadline = match self.pacing {
            Pacing::Realtime => self.deadline_after(deadline),
            Pacing::Lockstep { .. } => deadline + p,
        };
        // The soft start is over: the plan that woke the servos runs.
        if self.arming == Arming::Ready
            && let Some(plan) = self.armed_plan.take()
            && let Some(stop) = self.take_plan(plan)?
        {
            return Ok(Some(stop));
        }
        Ok(None)
    }

    /// The words for a PC stall of `lateness_us` past the device's watchdog.
    fn pc_stall_reason(&self, lateness_us: Micros) -> String {
        format!(
            "the PC stalled: the loop woke {} ms late, past the device's watchdog time ({} ms, controller.link_loss_s), so the device has disabled its servos; give the controller real-time priority (docs/HARDWARE.md) or find what stalls the PC",
            lateness_us / 1000,
            self.cfg.link_loss_us / 1000
        )
    }

    /// The next deadline after the tick of `deadline`: one period on, unless the tick ran (or
    /// woke) so late that its answer could not arrive before it; then the first deadline on the
    /// grid at least `overrun_margin_us` after now, the skipped ones counted as overruns.
    fn deadline_after(&mut self, deadline: Micros) -> Micros {
        let p = self.cfg.period_us;
        let now = self.clock.now_us();
        let earliest = now + self.cfg.overrun_margin_us;
        let next = deadline + p;
        if earliest <= next {
            return next;
        }
        let k = (earliest - deadline).div_ceil(p);
        self.stats.overruns += k - 1;
        self.watch.late_wake = true;
        deadline + k * p
    }

    /// The joint targets of this tick: the trial's phase, or standing (idle, holding).
    fn target(&mut self) -> (TrialPhase, [f64; SERVO_COUNT], u8, f64) {
        let attitude = self.estimator.attitude();
        match &mut self.trial {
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
                    self.law_saturated = out.corrections_saturated;
                    (phase, out.joints_rad, out.stance_mask, out.gait_phase)
                } else {
                    (phase, self.law.standing(), 0x0f, 0.0)
                }
            }
            None => {
                let q = self.arming_target().unwrap_or(self.law.standing());
                (TrialPhase::Idle, q, 0x0f, 0.0)
            }
        }
    }
}
