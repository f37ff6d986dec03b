//! What the loop has to say, as plain values: the loop hands them to its [`Bus`] (a bounded
//! queue in the product), and the bus's worker thread formats and logs them, so that no
//! formatting, locking or allocation happens on the loop's thread.
//!
//! [`Bus`]: super::Bus

use slimdog_protocol::identity::ResetCause;
use slimdog_protocol::shm::{PARAM_COUNT, StallCause, TrialEnd};

/// Why a plan was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanRefusal {
    /// Its kind code is not a [`slimdog_protocol::shm::PlanKind`].
    UnknownKind(u32),
    /// A parameter is outside the experiment's bounds.
    OutOfBounds,
    /// A settle, trot or rest time is not finite, negative, or beyond `controller.plan_max_s`
    /// (or the trot is empty).
    BadTiming,
    /// The support height is not finite, below 0 or above the robot's extended height.
    BadSupport,
}

impl std::fmt::Display for PlanRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlanRefusal::UnknownKind(k) => write!(f, "its kind {k} is unknown"),
            PlanRefusal::OutOfBounds => write!(f, "its parameters are outside the bounds"),
            PlanRefusal::BadTiming => write!(
                f,
                "its settle, trot or rest time is not in 0..controller.plan_max_s (or the trot is empty)"
            ),
            PlanRefusal::BadSupport => write!(
                f,
                "its support height is not between 0 m and the robot's extended height"
            ),
        }
    }
}

/// One thing the loop reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// The session is open.
    Started {
        /// The device's firmware version.
        firmware_version: u16,
        /// Its servo count.
        servo_count: u8,
        /// Why it last reset.
        reset_cause: ResetCause,
        /// The probe's round trips, µs: p50, p99, p99.9, max (zeros without a probe).
        probe_round_trip_us: [u32; 4],
    },
    /// A trial starts.
    TrialStarted {
        /// Its index.
        trial: u32,
        /// x0..x4.
        params: [f64; PARAM_COUNT],
        /// Its support height, m (`None`: no rope).
        support_m: Option<f64>,
    },
    /// A trial ended.
    TrialEnded {
        /// Its index.
        trial: u32,
        /// Why.
        end: TrialEnd,
        /// Its fitness, %.
        fitness_pct: f64,
        /// Mean rope force over the trot, N.
        mean_force_n: f64,
        /// Gauge samples in the trot window.
        samples: u32,
    },
    /// The robot fell during a trot (`[falls]`): `acted`, the trot ended (its trial scored by
    /// the fall policy); else (`policy = "paper-literal"`) only told.
    Fell {
        /// The trial.
        trial: u32,
        /// How (a fall `TrialEnd`).
        end: TrialEnd,
        /// When, s into the trot.
        trot_s: f64,
        /// Whether the trot was ended.
        acted: bool,
    },
    /// The operator changed the running drive trial's parameters.
    ParamsChanged {
        /// Its index.
        trial: u32,
        /// x0..x4 now.
        params: [f64; PARAM_COUNT],
    },
    /// A completed trial was planned again: its summary was sent again.
    SummaryRepeated {
        /// Its index.
        trial: u32,
    },
    /// A plan was refused.
    PlanRefused {
        /// Its index.
        trial: u32,
        /// Why.
        why: PlanRefusal,
    },
    /// The support height could not be sent.
    SupportNotSent {
        /// The trial.
        trial: u32,
    },
    /// The answers went stale: the gait is frozen, the robot brought to standing.
    HoldStarted {
        /// The tick.
        tick: u64,
        /// To what the stall is attributed.
        cause: StallCause,
        /// Time since the last on-time fresh answer, µs.
        gap_us: u64,
    },
    /// Enough fresh answers came in a row: plans are taken again.
    HoldEnded {
        /// The tick.
        tick: u64,
        /// Ticks spent holding.
        held_ticks: u64,
    },
    /// The device's own count of bad frames it received grew.
    DeviceRxErrors {
        /// The device's count (it wraps at 256).
        count: u8,
        /// New since the last report.
        new: u8,
    },
    /// The soft start's last enabling was not acknowledged: it was asked again, and waited for.
    EnableResent {
        /// The servos it enables (bit i: channel i).
        mask: u16,
    },
    /// The device clamped a pulse to its calibrated range (first of a run of such frames).
    PulseClamped {
        /// The tick.
        tick: u64,
    },
    /// A stop began: ramp to standing, hold, then servos off.
    Stopping {
        /// The tick.
        tick: u64,
    },
    /// Lockstep: the answer is late, and the process that owes it is alive: waited for.
    AwaitingPeer {
        /// The tick.
        tick: u64,
        /// Its pid.
        pid: u32,
        /// Its scheduler state letter (`/proc/<pid>/stat`).
        state: char,
        /// How long it has been waited for, ms.
        waited_ms: u64,
    },
}
