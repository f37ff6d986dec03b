//! One trial: publish its plan, wait for the controller's summary, publish the plan again
//! after a retryable cut-short run, tell a parameter set cut short too often as a failure,
//! and make the journal's record.

use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2_bb_posix::signal::SignalHandler;
use slimdog_protocol::shm::{EpisodeSummary, PlanKind, TrialEnd, TrialPlan};

use super::link::Link;
use super::{DaemonError, RunSpec};
use crate::bo::ModelSummary;
use crate::journal::{Figures, TrialRecord};

/// How waiting for a trial's summary ended.
enum Waited {
    /// A complete run: score it.
    Completed(Box<EpisodeSummary>, u32),
    /// Cut short `max_cut_short` times in a row: told as a failure.
    Failed(Box<EpisodeSummary>, u32, String),
    /// SIGINT/SIGTERM.
    Interrupted,
}

fn figures_of(s: &EpisodeSummary) -> Figures {
    Figures {
        fitness_pct: s.fitness_pct,
        inverse_force_sum: s.inverse_force_sum,
        mean_force_n: s.mean_force_n,
        peak_force_n: s.peak_force_n,
        gauge_samples: s.gauge_samples,
        stale_ticks: s.stale_ticks,
        overruns: s.overruns,
        safe_stops: s.safe_stops,
        completed: s.completed,
        lateness_us: s.lateness_us,
        trot_device_time_us: s.trot_device_time_us,
        trial_device_time_us: s.trial_device_time_us,
        proxy_wear: s.proxy_wear,
        end_reason: TrialEnd::from_code(s.end_reason)
            .filter(|e| e.fall())
            .map_or_else(crate::journal::completed_name, |e| e.name().to_string()),
        fall_trot_s: (s.fall_trot_s >= 0.0).then_some(s.fall_trot_s),
        ..Figures::default()
    }
}

/// What trial comes next: its kind, parameters and support, and the model it was asked of.
pub(super) struct NextTrial {
    pub(super) kind: PlanKind,
    pub(super) x: Vec<f64>,
    pub(super) support: Option<f64>,
    pub(super) model_fit: Option<ModelSummary>,
}

/// What a cut-short summary `s` of `trial` means: `Some` ends the wait (cut short too often),
/// `None` waits on (after publishing the plan again when the controller holds).
fn on_cut_short(
    link: &Link,
    plan: TrialPlan,
    s: EpisodeSummary,
    cut_short: &mut u32,
    max_cut_short: u32,
) -> Result<Option<Waited>, DaemonError> {
    let trial = plan.trial;
    let end = TrialEnd::from_code(s.end_reason);
    let reason = match end {
        // Cut short, yet "completed": a controller that does not say why.
        Some(TrialEnd::Completed) => "cut-short".to_string(),
        Some(e) => e.name().to_string(),
        None => format!("unknown-end-{}", s.end_reason),
    };
    if end == Some(TrialEnd::Terminated) {
        tracing::warn!(
            "optimizer: trial {trial}: the controller was stopped during the trial; waiting for it to run the trial again (not counted against the parameters)"
        );
        return Ok(None);
    }
    if end.is_some_and(TrialEnd::sensor_fault) {
        tracing::warn!(
            "optimizer: trial {trial}: a sensor failed ({reason}); not scored, not counted against the parameters: the trial runs again once the sensor is fixed"
        );
        return Ok(None);
    }
    *cut_short += 1;
    let cut_short = *cut_short;
    if cut_short >= max_cut_short {
        tracing::warn!(
            "optimizer: trial {trial}: cut short {cut_short} times in a row (last: {reason}); told as a failure, fitness 0"
        );
        return Ok(Some(Waited::Failed(Box::new(s), cut_short, reason)));
    }
    if end.is_some_and(TrialEnd::retryable) {
        tracing::warn!(
            "optimizer: trial {trial}: cut short ({reason}, {cut_short} of {max_cut_short}); the controller is holding, publishing the plan again"
        );
        link.publish(plan)?;
    } else {
        tracing::warn!(
            "optimizer: trial {trial}: cut short ({reason}, {cut_short} of {max_cut_short}); not retryable: waiting for the controller to run it again"
        );
    }
    Ok(None)
}

/// Wait for the summary of the trial `plan` asks for.
fn wait_for_summary(link: &Link, spec: &RunSpec, plan: TrialPlan) -> Result<Waited, DaemonError> {
    let trial = plan.trial;
    let max_cut_short = spec.experiment.optimizer.max_cut_short.max(1);
    let mut cut_short = 0u32;
    loop {
        if SignalHandler::termination_requested() {
            return Ok(Waited::Interrupted);
        }
        match link.summaries.receive() {
            Ok(Some(s)) => {
                let s = *s.payload();
                if s.run_id != link.run_id || s.trial != trial {
                    continue;
                }
                if s.completed != 0 {
                    return Ok(Waited::Completed(Box::new(s), cut_short));
                }
                if let Some(w) = on_cut_short(link, plan, s, &mut cut_short, max_cut_short)? {
                    return Ok(w);
                }
            }
            Ok(None) => {
                // A controller that subscribed after the plan went out gets it from the
                // history only when the publisher updates its connections.
                if let Err(e) = link.plans.update_connections() {
                    tracing::warn!("optimizer: updating the plan connections failed: {e:?}");
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(DaemonError::Ipc(format!("receive: {e:?}"))),
        }
    }
}

/// Run `trial` as `next` says: its journal record, or `None` when termination was requested.
pub(super) fn run_trial(
    link: &Link,
    spec: &RunSpec,
    trial: u32,
    next: &NextTrial,
) -> Result<Option<TrialRecord>, DaemonError> {
    let (kind, x, support) = (next.kind, &next.x, next.support);
    let plan = link.plan(spec, trial, kind, x, support);
    link.publish(plan)?;
    tracing::info!("optimizer: trial {trial} planned ({kind:?}): x = {x:?}, support {support:?}");
    let (y, figures) = match wait_for_summary(link, spec, plan)? {
        Waited::Interrupted => return Ok(None),
        Waited::Completed(s, cut) => {
            let mut f = figures_of(&s);
            f.cut_short = cut;
            (s.fitness_pct, f)
        }
        Waited::Failed(s, cut, reason) => {
            let mut f = figures_of(&s);
            f.cut_short = cut;
            f.end_reason = reason;
            f.fitness_pct = 0.0;
            (0.0, f)
        }
    };
    Ok(Some(TrialRecord {
        trial,
        kind: if kind == PlanKind::Search {
            "search"
        } else {
            "replay"
        }
        .to_string(),
        x: x.clone(),
        support_m: support,
        y,
        figures: Figures {
            model: next.model_fit.clone(),
            ..figures
        },
    }))
}
