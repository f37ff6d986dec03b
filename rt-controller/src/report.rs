//! The controller's report (`controller-report.json`, its type in
//! [`slimdog_rundir::controller_report`]) filled from the loop's statistics when it stops.

pub use slimdog_rundir::controller_report::{ControllerReport, DeviceReport, Stalls, StopKind};

use crate::ipc::BusCounts;
use crate::runtime::RunStats;
use slimdog_protocol::shm::{StallCause, TrialEnd};

/// The report of a loop that stopped with `stop`.
pub fn of_run(
    stats: &RunStats,
    stop: StopKind,
    safe_stop: Option<(String, TrialEnd)>,
    sched_fifo: bool,
    memory: String,
    bus: BusCounts,
) -> ControllerReport {
    let by_cause = |c: StallCause| stats.stalls_by_cause[c as usize];
    let (safe_stop_reason, safe_stop_cause) = match safe_stop {
        Some((reason, cause)) => (Some(reason), Some(cause.name().to_string())),
        None => (None, None),
    };
    ControllerReport {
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
