//! The run's counts and timing histograms ([`RunStats`]), kept by the controller (the runtime
//! adds its link's: round trips, the device's errors, its pacing's overruns, the probe) and
//! written into the controller's report when it stops; and what the device said of itself at
//! the hello ([`DeviceIdentity`]).

use slimdog_protocol::identity::{ResetCause, RobotFingerprint};

use crate::episode::LatencyHistogram;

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
    /// Holds by cause, indexed by [`StallCause`](slimdog_protocol::shm::StallCause) code.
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

/// What the device said of itself at the hello.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceIdentity {
    /// Its firmware version.
    pub firmware_version: u16,
    /// Why it last reset.
    pub reset_cause: ResetCause,
    /// The robot numbers its firmware was built with.
    pub robot_fingerprint: RobotFingerprint,
}
