//! `controller-report.json`: the controller's own figures when it stops, written by
//! `rt-controller --report FILE` (`rt_controller::report::of_run` fills it from the loop's
//! statistics) and read back by `slimdog run` (the summary), `slimdog drive` and `slimdog bench`
//! through [`ControllerReport`].

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::FileError;

/// Lateness or time percentiles: p50, p99, p99.9, max, µs.
pub type Percentiles = [u32; 4];

/// What the controller's iceoryx2 bus counted: every loss has its counter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BusCounts {
    /// Telemetry samples dropped because the queue was full (the worker fell behind).
    pub telemetry_dropped: u64,
    /// Telemetry samples iceoryx2 did not take (no loan: every sample is held).
    pub telemetry_failures: u64,
    /// Summaries dropped because the queue was full.
    pub summaries_dropped: u64,
    /// Summaries iceoryx2 did not take.
    pub summary_failures: u64,
    /// Events (log lines) dropped because the queue was full.
    pub events_dropped: u64,
    /// Plans dropped because the queue was full.
    pub plans_dropped: u64,
    /// Failed plan receives.
    pub plan_receive_failures: u64,
}

/// How the controller stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopKind {
    /// The optimizer's Done plan.
    Done,
    /// SIGTERM / SIGINT.
    Terminated,
    /// A tick limit (tests).
    TickLimit,
    /// A safe stop: servos off.
    SafeStop,
    /// A plan the robot refused (ramped to standing, servos off).
    PlanRefused,
    /// A sensor failed in a trial (ramped to standing, servos off; the trial unscored).
    SensorFault,
    /// Any other error.
    Error,
}

/// Holds per attributed cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stalls {
    /// The PC itself was late.
    pub host_stall: u64,
    /// Answers came, but after their tick.
    pub slow_transport: u64,
    /// No answer at all.
    pub link_loss: u64,
}

/// What the device said of itself at the hello.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceReport {
    /// Its firmware version.
    pub firmware_version: u16,
    /// Why it last reset, in words: `power-on`, `brown-out`, `watchdog`, `external`, `JTAG`
    /// or `unknown` (`slimdog_protocol::identity::ResetCause::name`).
    pub reset_cause: String,
    /// The reset flags as the firmware read them (the ATmega's MCUSR).
    pub reset_flags: u8,
    /// A brown-out or watchdog reset (worth a look at the board).
    pub reset_alarming: bool,
}

/// The controller's report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerReport {
    /// How it stopped.
    pub stop: StopKind,
    /// A safe stop's (or a sensor stop's) reason.
    pub safe_stop_reason: Option<String>,
    /// A safe stop's (or a sensor stop's) cause (`TrialEnd::name`).
    pub safe_stop_cause: Option<String>,
    /// Whether the servos were disabled at the end.
    pub servos_disabled: bool,
    /// Control ticks.
    pub ticks: u64,
    /// Trials run.
    pub trials: u64,
    /// Trials cut short.
    pub cut_trials: u64,
    /// Ticks without a fresh answer.
    pub stale_ticks: u64,
    /// Answers that arrived after their tick.
    pub late_answers: u64,
    /// Ticks whose work overran the period.
    pub overruns: u64,
    /// Holds (stalls that froze the gait).
    pub holds: u64,
    /// Ticks spent holding.
    pub hold_ticks: u64,
    /// Holds by cause.
    pub stalls: Stalls,
    /// Safe stops.
    pub safe_stops: u64,
    /// Sensor samples refused (NaN, out of range).
    pub rejected_samples: u64,
    /// Plans refused.
    pub rejected_plans: u64,
    /// Summaries sent again for a re-planned trial.
    pub repeated_summaries: u64,
    /// The device's receive errors.
    pub device_rx_errors: u64,
    /// The device's pulse clamps.
    pub device_clamps: u64,
    /// Frames dropped on the link.
    pub dropped_frames: u64,
    /// Wake-up lateness p50, p99, p99.9, max, µs.
    pub lateness_us: Percentiles,
    /// Compute time per tick, same percentiles, µs.
    pub compute_us: Percentiles,
    /// Serial round trip, same percentiles, µs.
    pub round_trip_us: Percentiles,
    /// The start-up probe's round trips, same percentiles, µs.
    pub probe_round_trip_us: Percentiles,
    /// Whether the loop ran under SCHED_FIFO.
    pub sched_fifo: bool,
    /// What locking the memory did.
    pub memory: String,
    /// The iceoryx2 bus's counts.
    pub bus: BusCounts,
    /// What the device said of itself (none when it never answered a hello; a report written
    /// before this field has none).
    #[serde(default)]
    pub device: Option<DeviceReport>,
}

impl ControllerReport {
    /// Write it to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<(), FileError> {
        crate::write_json(path, self)
    }

    /// Read `path`.
    pub fn load(path: &Path) -> Result<Self, FileError> {
        crate::read_json(path)
    }
}
