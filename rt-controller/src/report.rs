//! `controller-report.json`: the controller's own figures when it stops, written by
//! `rt-controller --report FILE` and read back by `slimdog run` (the summary), `slimdog drive`
//! and `slimdog bench` through [`ControllerReport`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::episode::Percentiles;
use crate::ipc::BusCounts;
use crate::runtime::RunStats;
use slimdog_protocol::shm::{StallCause, TrialEnd};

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

/// Why the report could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not a controller report.
    #[error("{path} is not a controller report: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        reason: String,
    },
}

impl ControllerReport {
    /// The name in a run directory.
    pub const NAME: &'static str = "controller-report.json";

    /// The report of a loop that stopped with `stop`.
    pub fn new(
        stats: &RunStats,
        stop: StopKind,
        safe_stop: Option<(String, TrialEnd)>,
        sched_fifo: bool,
        memory: String,
        bus: BusCounts,
    ) -> Self {
        let by_cause = |c: StallCause| stats.stalls_by_cause[c as usize];
        let (safe_stop_reason, safe_stop_cause) = match safe_stop {
            Some((reason, cause)) => (Some(reason), Some(cause.name().to_string())),
            None => (None, None),
        };
        Self {
            stop,
            safe_stop_reason,
            safe_stop_cause,
            servos_disabled: stats.servos_disabled,
            ticks: stats.ticks,
            trials: stats.trials,
            cut_trials: stats.cut_trials,
            stale_ticks: stats.stale,
            late_answers: stats.late_answers,
            overruns: stats.overruns,
            holds: stats.holds,
            hold_ticks: stats.hold_ticks,
            stalls: Stalls {
                host_stall: by_cause(StallCause::HostStall),
                slow_transport: by_cause(StallCause::SlowTransport),
                link_loss: by_cause(StallCause::LinkLoss),
            },
            safe_stops: stats.safe_stops,
            rejected_samples: stats.rejected_samples,
            rejected_plans: stats.rejected_plans,
            repeated_summaries: stats.repeated_summaries,
            device_rx_errors: stats.device_rx_errors,
            device_clamps: stats.device_clamps,
            dropped_frames: stats.dropped_frames,
            lateness_us: stats.lateness.percentiles(),
            compute_us: stats.compute.percentiles(),
            round_trip_us: stats.round_trip.percentiles(),
            probe_round_trip_us: stats.probe.percentiles(),
            sched_fifo,
            memory,
            bus,
            device: stats.device.map(|d| DeviceReport {
                firmware_version: d.firmware_version,
                reset_cause: d.reset_cause.name(),
                reset_flags: d.reset_cause.0,
                reset_alarming: d.reset_cause.is_alarming(),
            }),
        }
    }

    /// Write it to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<(), ReportError> {
        let io = |source| ReportError::Io {
            path: path.to_path_buf(),
            source,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| io(std::io::Error::other(e)))?;
        slimdog_protocol::files::write_atomic(path, format!("{text}\n").as_bytes()).map_err(io)
    }

    /// Read `path`.
    pub fn load(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| ReportError::Parse {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}
