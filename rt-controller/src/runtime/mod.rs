//! The runtime: it owns the clock, the device, the bus and the loop. Each tick it waits for its
//! deadline and the answer, hands the newest sensor frames and the tick's facts to the
//! [`Controller`] (which estimates the attitude, runs the trial's phase — stand, trot with the
//! stance law, rest — and maps the joint angles to pulses), sends the command it answers with;
//! it measures lateness, compute time and the serial round trip, hands telemetry to its
//! [`Bus`], and keeps to absolute deadlines (an
//! overrun skips to the next deadline on the grid that leaves room for the answer, and is
//! counted, never a burst of catch-up ticks).
//!
//! Pipelining: tick k computes from the sensor frame that answered command k-1 and sends command
//! k; between ticks the loop waits on the port for that answer (so its arrival is stamped) until
//! the next deadline. A missing answer is not waited for past it: the last frame is reused,
//! marked stale and counted. Every frame that arrives, late or not, goes through the estimator
//! and the episode; the sequence number decides only what counts as stale.
//!
//! When the loop has had no on-time fresh answer for `stale_limit` periods it *holds* (the pure
//! stall watch, [`crate::stalls`], decides when and why): the gait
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
//! Every decision — trial phases, the soft start, holds and their attribution, falls, the
//! sensor and device-fault reactions, the stop ramp — is the [`Controller`]'s (a plain struct,
//! tested without a clock or a port); the runtime hands it what it read and carries out what
//! it answers, in order (`outputs`).
//!
//! The parts: [`handshake`](self) (hello, probe, enabling), `link` (frames in, round trips,
//! device health), `outputs` (the controller's requests sent, its summaries and events
//! published), `stop` (the stops paced and made), `telemetry`.

mod handshake;
mod identity;
mod link;
mod outputs;
mod stop;
mod telemetry;
mod tick;

use std::time::Duration;

pub use crate::controller::{
    Arming, DeviceIdentity, Event, FirmwareCheck, PlanRefusal, RunStats, RuntimeConfig,
};
pub use handshake::{latency_timer_fix, latency_timer_ms};

use slimdog_config::RobotConfig;
use slimdog_protocol::LinkBudget;
use slimdog_protocol::shm::{EpisodeSummary, StallCause, Telemetry, TrialEnd, TrialPlan};
use slimdog_protocol::wire::Sensor;
use slimdog_robot::ServoMapError;

use crate::clock::{Clock, DeviceTimeUnwrapper, Micros};
use crate::controller::{Controller, DeviceFault};
use crate::device::{Device, LinkError};
use crate::estimator::Estimator;

use link::SendLog;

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

/// The control loop.
pub struct Runtime<C, D, B> {
    clock: C,
    device: D,
    bus: B,
    pacing: Pacing,
    /// Every decision of the loop.
    ctl: Controller,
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
    /// A device fault seen in a sensor frame, handed to the next tick.
    fault: Option<DeviceFault>,
    /// The sequence number of the soft start's last enabling sent without waiting.
    enable_sent: Option<u16>,
    next_deadline: Micros,
    last_compute_us: Micros,
}

impl<C, D, B> std::fmt::Debug for Runtime<C, D, B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runtime")
            .field("tick", &self.ctl.tick())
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
        let budget = LinkBudget::new(robot.serial.baud, robot.controller.rate_hz);
        if !budget.fits(cfg.link_share) {
            return Err(RuntimeError::LinkTooSlow {
                budget,
                share: cfg.link_share,
            });
        }
        let ctl = Controller::new(robot, cfg, pacing == Pacing::Realtime)?;
        Ok(Self {
            clock,
            device,
            bus,
            pacing,
            ctl,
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
            enable_sent: None,
            next_deadline: 0,
            last_compute_us: 0,
        })
    }

    /// The loop's configuration.
    fn cfg(&self) -> &RuntimeConfig {
        self.ctl.config()
    }

    /// The run's counts and histograms.
    pub fn stats(&self) -> &RunStats {
        self.ctl.stats()
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.device
    }

    /// The attitude filter.
    pub fn estimator(&self) -> &Estimator {
        self.ctl.estimator()
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.ctl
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
        self.ctl.holding()
    }

    /// The cause of the current hold, if holding.
    pub fn hold_cause(&self) -> Option<StallCause> {
        self.ctl.hold_cause()
    }

    /// Where the servos are.
    pub fn arming(&self) -> Arming {
        self.ctl.arming()
    }

    /// The last safe stop's reason, if any.
    pub fn safe_stop_reason(&self) -> Option<&str> {
        self.ctl.safe_stop_reason()
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// Run ticks until the experiment is done, a termination request, an error, or `max_ticks`.
    pub fn run(&mut self, max_ticks: Option<u64>) -> Result<Stop, RuntimeError> {
        loop {
            if max_ticks.is_some_and(|m| self.ctl.stats().ticks >= m) {
                return Ok(Stop::TickLimit);
            }
            if self.bus.termination_requested() {
                self.ctl.terminate();
                self.flush()?;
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
}
