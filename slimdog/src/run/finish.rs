//! The end of a run: stopping the children in order, clearing what dead processes left in
//! shared memory, and writing the results (`trials.csv`, the wear ledger, `summary.json`) and
//! the end message.

use std::path::Path;
use std::time::{Duration, Instant};

use slimdog_rundir::controller_report::ControllerReport;
use slimdog_rundir::summary::{Lateness, Summary};
use slimdog_rundir::trials::TrialRow;
use slimdog_rundir::{BestFile, RunDir, TrialRecord};

use super::launch::Proc;
use super::progress::Progress;
use super::signal::stop_requested;
use super::supervise::{Outcome, wait_for_controller};
use super::{Invocation, read_journal, write_atomic};

fn write_trials_csv(dir: &Path, records: &[TrialRecord]) -> anyhow::Result<()> {
    let rows: Vec<TrialRow> = records.iter().map(TrialRow::from_record).collect();
    write_atomic(
        &RunDir::new(dir).trials(),
        TrialRow::to_csv(&rows).as_bytes(),
    )
}

/// One line of a run's wear for the operator (wear.csv has each trial's).
fn wear_line(w: &crate::wear::WearTotals) -> String {
    let proxies = format!(
        "{} falls by the attitude estimate, accelerometer peak {:.1} m/s², {} IMU samples saturated, {:.2} s over the gauge's capacity, {} safe stops",
        w.attitude_falls,
        w.accel_peak_m_s2,
        w.imu_saturated_samples,
        w.gauge_over_capacity_s,
        w.safe_stops
    );
    match &w.truth {
        Some(t) => format!(
            "falls {} (in {} of {} trials), impacts {:.0} N·s at the feet and {:.0} N·s elsewhere, servos {:.0} s at their torque limit (sum of 12), {:.0} J of work, {} joint-limit hits; {proxies} (wear.csv)",
            t.falls,
            w.trials_fallen,
            w.trials,
            t.foot_impact_sum_n_s,
            t.link_impact_sum_n_s,
            t.servo_saturated_s.iter().sum::<f64>(),
            t.servo_work_j,
            t.joint_limit_hits
        ),
        None => format!("{proxies} (wear.csv; no ground truth on a real robot)"),
    }
}

/// Stop the children, the last started first; the bridge's last flush (on SIGTERM) may find
/// the recording unwritable too.
fn stop_children(procs: &mut [Proc], progress: &Progress, bridge_lost: &mut Option<String>) {
    for p in procs.iter_mut().rev() {
        let status = p.terminate();
        if p.name() == "bridge"
            && let Some(status) = status
            && status.code() == Some(slimdog_protocol::exit::RECORDING_LOST)
        {
            progress.suspend(|| {
                eprintln!(
                    "slimdog: viewer-bridge could not write the recording ({status}). Its last lines:\n{}",
                    p.tail()
                )
            });
            *bridge_lost = Some(status.to_string());
        }
    }
}

/// A child killed hard leaves its iceoryx2 node behind; clear what dead processes left.
/// (After the children, as iceoryx2's node may install its own signal handling; quietly, as
/// iceoryx2's notice that it runs on its default config would end the output.)
fn clean_shared_memory(progress: &Progress) {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if let Ok(node) =
        iceoryx2::prelude::NodeBuilder::new().create::<iceoryx2::prelude::ipc::Service>()
    {
        let cleaned = slimdog_protocol::shm::cleanup_dead_nodes(&node);
        if cleaned > 0 {
            progress.suspend(|| {
                eprintln!(
                    "slimdog: cleaned the shared-memory resources of {cleaned} dead processes"
                )
            });
        }
    }
}

/// Stop the children, write the results, and say how the run ended; returns the process exit
/// code.
pub(super) fn finish(
    inv: &Invocation,
    start: Instant,
    procs: &mut [Proc],
    progress: &mut Progress,
    mut out: Outcome,
) -> anyhow::Result<i32> {
    if out.optimizer_done {
        // Let the controller take the Done plan and stop on its own.
        wait_for_controller(procs, Duration::from_secs(10))?;
    }
    stop_children(procs, progress, &mut out.bridge_lost);
    clean_shared_memory(progress);
    let dir = inv.dir;
    let records = read_journal(dir)?;
    progress.update(&records);
    progress.finish();
    if out.refused {
        let f = out.failure.unwrap_or_default();
        eprintln!("slimdog: {f}");
        return Ok(1);
    }
    let wall_s = start.elapsed().as_secs_f64();
    write_trials_csv(dir, &records)?;
    // The wear ledger: a damaged ground-truth line is said, and the run's other files are
    // still written.
    let wear = match crate::wear::write(dir, &records) {
        Ok(t) => Some(t),
        Err(e) => {
            progress.suspend(|| eprintln!("slimdog: the wear ledger: {e:#}"));
            None
        }
    };
    let report = ControllerReport::load(&inv.report_path);
    if let Err(e) = &report
        && inv.args.serial.is_none()
    {
        progress.suspend(|| eprintln!("slimdog: no controller report: {e}"));
    }
    let mut summary = summary(inv, &records, wall_s, report.ok().as_ref(), &out);
    summary.wear = wear;
    summary.write(dir)?;
    Ok(end_message(inv, &records, &summary, out.failure))
}

/// The run's `summary.json` (without its wear, which the caller adds).
fn summary(
    inv: &Invocation,
    records: &[TrialRecord],
    wall_s: f64,
    report: Option<&ControllerReport>,
    out: &Outcome,
) -> Summary {
    let args = inv.args;
    let ticks = report.map_or(0, |r| r.ticks);
    let simulated_s = ticks as f64 * inv.robot.controller.period_s();
    // The optimizer's result: best.toml (absent until the run is done).
    let best = BestFile::load(&RunDir::new(inv.dir).best()).ok();
    Summary {
        experiment: inv.experiment.name.clone(),
        seed: inv.seed,
        mode: args.mode,
        serial: args.serial.clone(),
        pinned: args.pin,
        fixed: args.fixed.clone(),
        instance: inv.instance.clone(),
        trials: records.len(),
        best_fitness_pct: best.as_ref().map(|b| b.p1.fitness_pct),
        best_params: best.as_ref().map(|b| b.p1.clone()),
        p1: best.as_ref().map(|b| b.p1.clone()),
        p2: best.as_ref().map(|b| b.p2.clone()),
        p3: best.as_ref().and_then(|b| b.p3.clone()),
        wall_s,
        simulated_s,
        realtime_factor: if wall_s > 0.0 {
            simulated_s / wall_s
        } else {
            0.0
        },
        control_ticks: ticks,
        overruns: report.map_or(0, |r| r.overruns),
        stale_ticks: report.map_or(0, |r| r.stale_ticks),
        safe_stops: report.map_or(0, |r| r.safe_stops),
        safe_stop_reason: report.and_then(|r| r.safe_stop_reason.clone()),
        lateness_us: report.map_or_else(Lateness::default, |r| Lateness {
            p50: r.lateness_us[0],
            p99: r.lateness_us[1],
            max: r.lateness_us[3],
        }),
        optimizer_restarts: out.optimizer_restarts,
        repeated_summaries: report.map_or(0, |r| r.repeated_summaries),
        recording_lost: out.bridge_lost.clone(),
        wear: None,
        complete: out.failure.is_none() && out.optimizer_done,
        error: out.failure.clone(),
    }
}

/// Say how the run ended; the process exit code (130 after a stop was asked).
fn end_message(
    inv: &Invocation,
    records: &[TrialRecord],
    summary: &Summary,
    failure: Option<String>,
) -> i32 {
    match failure {
        Some(f) => {
            eprintln!("slimdog: {f}");
            if stop_requested() { 130 } else { 1 }
        }
        None => {
            let (simulated_s, wall_s) = (summary.simulated_s, summary.wall_s);
            eprintln!(
                "slimdog: done: {} trials, best fitness {:.2}%, {:.0} s simulated in {:.1} s ({:.1}x real time); results in {}",
                records.len(),
                summary.best_fitness_pct.unwrap_or(f64::NAN),
                simulated_s,
                wall_s,
                simulated_s / wall_s.max(1e-9),
                inv.dir.display()
            );
            if let Some(w) = &summary.wear {
                eprintln!("slimdog: wear: {}", wear_line(w));
            }
            0
        }
    }
}
