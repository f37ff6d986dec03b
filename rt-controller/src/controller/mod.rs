//! The controller: every decision of the loop as one plain struct with no clock, port or bus
//! (the anchors' shape: ros2_control's `update(time, period)`, copper-rs's algorithm struct
//! inside a thin task). It is handed what the runtime read — each sensor frame
//! ([`Controller::on_sensor`]), each plan, and once a tick the tick's facts ([`TickInput`]: the
//! clock's time, how late the tick woke, whether the answer came, a device fault seen) — and it
//! answers with what to do: the tick's command and telemetry ([`Decision`]), or a stop to make
//! ([`StopOrder`]), and, in order, the frames to send, the summaries and the events
//! ([`Outbox`]). The runtime only paces, moves the bytes and publishes.
//!
//! It holds every state machine of the loop: the trial's phases and its summary (`trial`), the
//! soft start (`arming`), holds and their attribution (`crate::stalls`), the fall watch and
//! its reaction (`fall`), the sensor checks (`crate::sensors`), the device-fault and silence
//! reactions, and the stop ramp (`stop`); the law, the estimator and the limiter are its pure
//! parts.
//!
//! One tick is three calls, in the order the runtime makes them: [`Controller::update`] (the
//! faults, the stall watch, the plans, the command), then, once the command is on the wire and
//! the tick's compute time is known, [`Controller::advance`] (the trial after the tick: the
//! wear proxies, the fall watch, the trial's end), then, after the next deadline is set,
//! [`Controller::start_armed_plan`] (the plan that woke the servos, once the robot stands).

mod arming;
mod config;
mod events;
mod fall;
mod faults;
mod outbox;
mod sense;
mod stats;
mod stop;
mod telemetry;
mod trial;

#[cfg(test)]
mod tests;

pub use arming::Arming;
pub use config::{FirmwareCheck, RuntimeConfig};
pub use events::{Event, PlanRefusal};
pub use outbox::{Outbox, Output, Request};
pub use stats::{DeviceIdentity, RunStats};
pub(crate) use telemetry::sat_u32;

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::{
    ControlState, EpisodeSummary, StallCause, Telemetry, TrialEnd, TrialPhase, TrialPlan,
};
use slimdog_protocol::wire::Sensor;
use slimdog_robot::{ServoMap, ServoMapError};

use crate::clock::Micros;
use crate::episode::{FitnessMeter, LatencyHistogram, ProxyMeter};
use crate::estimator::{Estimator, ImuScale};
use crate::falls::FallWatch;
use crate::law::{RateLimiter, TrotLaw};
use crate::sensors::{SensorFault, SensorWatch};
use crate::stalls::{StallChange, StallLimits, Stalls};

use trial::Trial;

/// Ticks after a long wake-up within which the device's watchdog going off is put down to it
/// (the watchdog's flag comes in the answer to the first command after the stall).
const LONG_WAKE_TICKS: u64 = 10;

/// A device fault the runtime read in a sensor frame (its clock jumped, its watchdog went off,
/// its servos went off by themselves), handed to the next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceFault {
    /// The trial end it causes.
    pub cause: TrialEnd,
    /// What was seen, in words.
    pub what: &'static str,
}

/// What the runtime knows of one tick when it asks for its command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TickInput {
    /// The clock's time, µs.
    pub now_us: Micros,
    /// How late the tick woke, µs (0 in lockstep).
    pub lateness_us: Micros,
    /// The answer to the last command has arrived.
    pub fresh: bool,
    /// A command has been sent (its answer is owed).
    pub sent_command: bool,
    /// Time since the newest frame arrived, µs.
    pub silent_us: Micros,
    /// A device fault seen since the last tick.
    pub device_fault: Option<DeviceFault>,
    /// The device refused the running trial's support height.
    pub support_refused: bool,
}

/// A stop the runtime is to make.
#[derive(Debug, Clone, PartialEq)]
pub enum StopOrder {
    /// The optimizer said the experiment is over: ramp to standing, hold, servos off.
    Done,
    /// A plan was refused (told already): ramp, hold, servos off, then the refusal.
    Refused {
        /// The trial.
        trial: u32,
        /// Why.
        why: PlanRefusal,
    },
    /// A sensor failed in the running trial (the trial is ended and counted): ramp, hold,
    /// servos off, then the error.
    Sensor {
        /// The trial.
        trial: u32,
        /// The check that failed.
        cause: TrialEnd,
        /// What it saw and what to check.
        what: String,
    },
    /// A safe stop: servos off at once ([`Controller::safe_stopped`] does its bookkeeping).
    Safe {
        /// What caused it.
        cause: TrialEnd,
        /// Why, in words.
        reason: String,
    },
}

/// The controller's answer to a tick.
// The telemetry is inline, not boxed: the loop's thread allocates nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// The command is in the outbox; this is the tick's telemetry, but for what only the
    /// runtime knows (the deadline, the lateness, the compute time, the link's counts).
    Command(Telemetry),
    /// The run is to stop.
    Stop(StopOrder),
}

/// The loop's decisions (see the module's text).
pub struct Controller {
    cfg: RuntimeConfig,
    /// Real-time pacing (the silence limit applies; plans are polled each tick).
    realtime: bool,
    law: TrotLaw,
    estimator: Estimator,
    imu_scale: ImuScale,
    limiter: RateLimiter,
    servo_map: ServoMap,
    max_speed_rad_s: f64,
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
    /// The last enabling sent without waiting has not been acknowledged yet.
    enable_unacked: bool,
    tick: u64,
    /// The stall watch (holds and their causes).
    stalls: Stalls,
    stopping: bool,
    /// Commands of the stop ramp and its hold still to send.
    stop_left: u32,
    gauge_force_n: f64,
    /// The device's time of the newest sensor frame, µs.
    device_time_us: Micros,
    last_sensor: Option<Sensor>,
    trial: Option<Trial>,
    pending_plan: Option<TrialPlan>,
    meter: FitnessMeter,
    /// The wear the sensors show over the trial.
    proxy: ProxyMeter,
    trial_lateness: LatencyHistogram,
    trial_compute: LatencyHistogram,
    stats: RunStats,
    safe_stop_reason: Option<String>,
    /// The summary of the last completed trial, sent again if its plan comes again (an
    /// optimizer restarted after a crash re-plans the trial whose summary it never received).
    last_summary: Option<EpisodeSummary>,
    out: Outbox,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("tick", &self.tick)
            .field("arming", &self.arming)
            .field("trial", &self.trial.as_ref().map(|t| t.plan.trial))
            .finish_non_exhaustive()
    }
}

impl Controller {
    /// The controller of `robot` under `cfg`, paced in real time or in lockstep. (Long: one
    /// struct literal, a line a field.)
    pub fn new(
        robot: &RobotConfig,
        cfg: RuntimeConfig,
        realtime: bool,
    ) -> Result<Self, ServoMapError> {
        let law = TrotLaw::new(robot);
        let stalls = Stalls::new(StallLimits {
            period_us: cfg.period_us,
            stale_limit: cfg.stale_limit,
            resume_after_fresh: cfg.resume_after_fresh,
        });
        let standing = law.standing();
        let period_s = cfg.period_us as f64 / 1e6;
        Ok(Self {
            meter: FitnessMeter::new(cfg.weight_n, cfg.gauge_floor_n),
            proxy: ProxyMeter::new(
                slimdog_config::GRAVITY_M_S2,
                cfg.gauge_capacity_n,
                cfg.gauge_period_s,
                cfg.fall_up_z,
                cfg.fall_recovery_s,
            ),
            sensors: SensorWatch::new(cfg.sensor_limits),
            realtime,
            law,
            estimator: Estimator::for_robot(robot),
            imu_scale: ImuScale::new(&robot.imu),
            limiter: RateLimiter::new(standing, robot.controller.max_joint_speed_rad_s, period_s),
            servo_map: ServoMap::new(robot)?,
            max_speed_rad_s: robot.controller.max_joint_speed_rad_s,
            sensor_fault: None,
            falls: FallWatch::new(robot),
            law_saturated: false,
            long_wake: None,
            arming: Arming::Limp,
            armed_plan: None,
            enabled_mask: 0,
            pending_enable: None,
            enable_unacked: false,
            tick: 0,
            stalls,
            stopping: false,
            stop_left: 0,
            gauge_force_n: 0.0,
            device_time_us: 0,
            last_sensor: None,
            trial: None,
            pending_plan: None,
            trial_lateness: LatencyHistogram::new(),
            trial_compute: LatencyHistogram::new(),
            stats: RunStats::default(),
            safe_stop_reason: None,
            last_summary: None,
            out: Outbox::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &RuntimeConfig {
        &self.cfg
    }

    /// The run's counts and histograms.
    pub fn stats(&self) -> &RunStats {
        &self.stats
    }

    /// The run's counts, for the runtime's own (the link's round trips, the device's errors,
    /// the overruns of its pacing, the probe, the device's identity).
    pub fn stats_mut(&mut self) -> &mut RunStats {
        &mut self.stats
    }

    /// The attitude filter.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// Ticks run.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Where the servos are.
    pub fn arming(&self) -> Arming {
        self.arming
    }

    /// Whether the loop is holding (gait frozen after stale answers).
    pub fn holding(&self) -> bool {
        self.stalls.holding()
    }

    /// The cause of the current hold, if holding.
    pub fn hold_cause(&self) -> Option<StallCause> {
        self.stalls.hold_cause()
    }

    /// The last safe stop's reason, if any.
    pub fn safe_stop_reason(&self) -> Option<&str> {
        self.safe_stop_reason.as_deref()
    }

    /// Whether a trial runs.
    pub fn in_trial(&self) -> bool {
        self.trial.is_some()
    }

    /// Whether nothing moves: no trial runs and the soft start is not standing the robot up
    /// (lockstep then idles in wall time, waiting for a plan).
    pub fn idle(&self) -> bool {
        self.trial.is_none() && !matches!(self.arming, Arming::Rising { .. })
    }

    /// The next output to send or publish, oldest first.
    pub fn next_output(&mut self) -> Option<Output> {
        self.out.pop()
    }

    /// The loop's state for the telemetry.
    pub fn control_state(&self) -> ControlState {
        if self.stopping {
            ControlState::Stopping
        } else if self.stalls.holding() {
            ControlState::Holding
        } else {
            ControlState::Running
        }
    }

    /// The session opened at `now_us` (the stall watch's first good tick).
    pub fn started(&mut self, now_us: Micros) {
        self.stalls.start(now_us);
    }

    /// An answer came after its tick had passed.
    pub fn answer_was_late(&mut self) {
        self.stats.late_answers += 1;
        self.stalls.answer_was_late();
    }

    /// The runtime's pacing skipped `skipped` deadlines (a tick overran or woke late).
    pub fn woke_late(&mut self, skipped: u64) {
        self.stats.overruns += skipped;
        self.stalls.woke_late();
    }

    /// The soft start's last enabling sent without waiting was acknowledged.
    pub fn enable_acknowledged(&mut self) {
        self.enable_unacked = false;
    }

    /// One tick's decision: the device's faults and the sensors' first (a stop), then the
    /// stall watch, a refused support height, the plans (`next_plan` polls for one, in real
    /// time; lockstep hands plans over between ticks with [`Controller::take_plan`]), and the
    /// command of the tick's phase through the rate limiter.
    pub fn update(
        &mut self,
        input: &TickInput,
        next_plan: &mut impl FnMut() -> Option<TrialPlan>,
    ) -> Decision {
        let rising = matches!(self.arming, Arming::Rising { .. });
        if let Some(order) = self.check_faults(input) {
            return Decision::Stop(order);
        }
        self.watch_stalls(input);
        // A refused support height ends the trial: it would not run at the planned support.
        if input.support_refused && self.trial.is_some() {
            self.finish_trial(TrialEnd::SupportRefused);
        }
        if let Some(order) = self.poll_plan(rising, next_plan) {
            return Decision::Stop(order);
        }
        Decision::Command(self.command())
    }

    /// The tick after its command went out, `lateness_us` late and `compute_us` long: its
    /// timing counted, then the trial: the attitude into the wear proxies, the fall watch, and
    /// the end of a trial whose time is up (a sensor that failed over the trot ends it
    /// unscored, at the next tick).
    pub fn advance(&mut self, lateness_us: Micros, compute_us: Micros) {
        self.stats.lateness.record(lateness_us);
        self.stats.compute.record(compute_us);
        self.trial_lateness.record(lateness_us);
        self.trial_compute.record(compute_us);
        self.stats.ticks += 1;
        self.tick += 1;
        if self.trial.is_some() {
            let a = self.estimator.attitude();
            self.proxy
                .add_attitude(a.roll_rad, a.pitch_rad, self.device_time_us);
        }
        self.watch_falls();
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
    }

    /// After the next deadline is set: once the soft start is over, the plan that woke the
    /// servos runs.
    pub fn start_armed_plan(&mut self) -> Option<StopOrder> {
        if self.arming != Arming::Ready {
            return None;
        }
        let plan = self.armed_plan.take()?;
        self.take_plan(plan)
    }

    /// The reading of this tick through the stall watch: a stale tick counted, a hold begun
    /// (the trial cut short with its cause) or ended.
    fn watch_stalls(&mut self, input: &TickInput) {
        let seen = self.stalls.observe(
            self.tick,
            input.now_us,
            input.lateness_us,
            input.fresh,
            input.sent_command,
        );
        if seen.stale {
            self.stats.stale += 1;
        }
        if seen.held {
            self.stats.hold_ticks += 1;
        }
        match seen.change {
            StallChange::HoldStarted { cause, gap_us } => self.on_hold_started(cause, gap_us),
            StallChange::HoldEnded { held_ticks } => self.out.event(Event::HoldEnded {
                tick: self.tick,
                held_ticks,
            }),
            StallChange::None => {}
        }
    }

    /// Plans in real time, polled every tick (lockstep takes its plans between ticks); none
    /// while holding or standing up. A plan that comes during a trial waits for its end,
    /// unless it is the operator's change to the running drive trial.
    fn poll_plan(
        &mut self,
        rising: bool,
        next_plan: &mut impl FnMut() -> Option<TrialPlan>,
    ) -> Option<StopOrder> {
        if self.stalls.holding() || !self.realtime || rising {
            return None;
        }
        if self.pending_plan.is_none() {
            self.pending_plan = next_plan();
        }
        let plan = self.pending_plan?;
        if self.trial.is_none() {
            self.pending_plan = None;
            return self.take_plan(plan);
        }
        match self.live_change(plan) {
            Ok(true) => self.pending_plan = None,
            Ok(false) => {}
            Err(order) => return Some(order),
        }
        None
    }

    /// The command of this tick (the trial's target, rate-limited, as pulses) and the soft
    /// start's next enabling, queued; the tick's telemetry.
    fn command(&mut self) -> Telemetry {
        let (phase, target, stance_mask, gait_phase) = self.target();
        let joints = self.limiter.apply(&target);
        let pulses = self.servo_map.pulses_for(&joints);
        self.out.send(Request::Command { pulses_us: pulses });
        if let Some(mask) = self.pending_enable.take() {
            // The next leg: enabled after this tick's command (which holds the rest pose where
            // the legs are), so it is on from that tick; not waited for.
            self.out.send(Request::EnableNext { mask });
            self.enabled_mask = mask;
            self.enable_unacked = true;
        }
        if self.arming == Arming::Ready && self.enable_unacked {
            // The soft start is over and its last enabling was not acknowledged: ask again,
            // and wait for it.
            self.enable_unacked = false;
            let mask = self.enabled_mask;
            self.out.event(Event::EnableResent { mask });
            self.out.send(Request::Enable {
                mask,
                restart_deadline: false,
            });
        }
        self.telemetry(phase, &joints, &pulses, stance_mask, gait_phase)
    }

    /// The joint targets of this tick: the trial's phase, or standing (idle, holding), or the
    /// soft start's.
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
