//! The optimizer daemon: for each trial of the schedule it asks the model, publishes the plan
//! (parameters, support height, timing) on iceoryx2, waits for the controller's episode summary,
//! journals it (fsync) and tells the model. After the search it runs the paper's P3 trial (P2's
//! parameters at the final support) when the experiment asks for it, writes `best.toml` and
//! publishes that the experiment is done. Restarted on the same run directory it resumes exactly:
//! the journal's trials are told again and the plan in flight is re-issued.
//!
//! A trial cut short (`EpisodeSummary.completed = 0`, `end_reason` a `TrialEnd` code) is not
//! scored. When its end is retryable (a host stall, a slow transport, a link loss the controller
//! came back from: it is alive and standing, waiting for a plan) the same plan is published again
//! at once; otherwise the daemon waits (a restarted controller takes the plan from the
//! service's history). Either way a parameter set cut short `max_cut_short` times in a row is
//! told as a failure, fitness 0, with the last reason in the journal. An operator's stop
//! (`terminated`) is not counted against the parameters.
//!
//! One daemon per run directory: `optimizer.lock` in it is held (flock) for the daemon's life,
//! and a second daemon is refused.
//!
//! [`spec`] is what a run is and its identity, [`best`] its recommendations (P1, P2, P3),
//! `lock` the run directory's lock, `link` the iceoryx2 ports, `retry` one trial with its
//! retries; [`run_gated`] puts them together.

mod best;
mod error;
mod link;
mod lock;
mod retry;
mod spec;
#[cfg(test)]
mod tests;

use std::time::Duration;

use slimdog_config::Support;
use slimdog_protocol::shm::PlanKind;
use slimdog_rundir::RunDir;

use crate::bo::Optimizer;
use crate::journal::{Header, JOURNAL_NAME, JOURNAL_VERSION, Journal, TrialRecord};
use error::io_err;
use link::Link;
use retry::NextTrial;

pub use best::{mean_merits, merits};
pub use error::DaemonError;
pub use slimdog_rundir::best::{BestFile, Merit};
pub use spec::{Fixed, RunSpec, Written};

/// How the daemon ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// All trials ran; best.toml written.
    Done(Box<BestFile>),
    /// SIGINT/SIGTERM: the journal is complete up to the last told trial.
    Interrupted,
}

/// Open (or create) the run's journal: the journal and the trials it holds.
fn open_journal(spec: &RunSpec, total: u32) -> Result<(Journal, Vec<TrialRecord>), DaemonError> {
    let header = Header {
        journal: JOURNAL_NAME.to_string(),
        version: JOURNAL_VERSION,
        experiment: spec.experiment.name.clone(),
        run_id: spec.run_id(),
        seed: spec.experiment.seed,
        trials: total,
    };
    let journal_path = RunDir::new(&spec.run_dir).journal();
    let (journal, opened) =
        Journal::open_accepting(&journal_path, &header, &[spec.legacy_run_id()])
            .map_err(Box::new)?;
    if let Some(torn) = &opened.dropped_torn_line {
        tracing::warn!(
            "optimizer: {}: dropped a torn last line ({} bytes, a write cut short): {torn:?}",
            journal_path.display(),
            torn.len()
        );
    }
    Ok((journal, opened.records))
}

/// The model told the journaled search trials again (a resumption), the journal checked to be
/// in sequence.
fn resume_model(spec: &RunSpec, records: &[TrialRecord]) -> Result<Optimizer, DaemonError> {
    let mut model = Optimizer::new(spec.bo_config())?;
    for (i, r) in records.iter().enumerate() {
        if r.trial != i as u32 {
            return Err(DaemonError::Sequence {
                expected: i as u32,
                found: r.trial,
            });
        }
        if r.kind == "search" {
            model.tell(&r.x, spec.context(r.support_m), r.y)?;
        }
    }
    if !records.is_empty() {
        tracing::info!(
            "optimizer: resuming after {} journaled trials",
            records.len()
        );
    }
    Ok(model)
}

/// What `trial` runs: the fixed set, the model's next search point, or P3 (P2's parameters at
/// the final support).
fn next_trial(
    spec: &RunSpec,
    model: &mut Optimizer,
    records: &[TrialRecord],
    trial: u32,
) -> Result<NextTrial, DaemonError> {
    let (kind, x, support, model_fit) = if let Some(f) = &spec.fixed {
        (PlanKind::Replay, f.x.to_vec(), f.support_m, None)
    } else if trial < spec.search_trials() {
        let support = spec.support_m(trial);
        let s = model.ask(spec.context(support))?;
        if s.model_wanted_repeat {
            tracing::info!(
                "optimizer: trial {trial}: the model's best point was already tried; took the best untried one"
            );
        }
        if let Some(m) = &s.model {
            tracing::info!(
                "optimizer: trial {trial}: {} on a model with lengthscales {:?}, signal variance {:.3}, noise std {:.3} % ({} likelihood evaluations, {} fit)",
                s.policy,
                m.lengthscales,
                m.signal_var,
                m.noise_std,
                m.evaluations,
                if m.fresh { "fresh" } else { "warm" }
            );
        }
        (PlanKind::Search, s.x, support, s.model)
    } else {
        let best = merits(spec, records).ok_or(DaemonError::Sequence {
            expected: trial,
            found: 0,
        })?;
        let p2 = best.p2;
        let support = spec.experiment.final_support().and_then(Support::height_m);
        (PlanKind::Replay, p2.x().to_vec(), support, None)
    };
    Ok(NextTrial {
        kind,
        x,
        support,
        model_fit,
    })
}

/// After the last trial: choose P1, P2 (and their posterior-mean picks), write best.toml and
/// tell the controller the experiment is done.
fn finish(
    spec: &RunSpec,
    link: &Link,
    records: &[TrialRecord],
    total: u32,
) -> Result<Outcome, DaemonError> {
    let mut best = merits(spec, records).ok_or(DaemonError::Sequence {
        expected: 0,
        found: 0,
    })?;
    let (p1_mean, p2_mean) = mean_merits(spec, records)?;
    best.p1_mean = p1_mean;
    best.p2_mean = p2_mean;
    best::write_best(&spec.run_dir, &best)?;
    let last = records
        .last()
        .map(|r| r.x.clone())
        .unwrap_or_else(|| vec![0.0; slimdog_protocol::PARAM_COUNT]);
    link.publish(link.plan(spec, total, PlanKind::Done, &last, None))?;
    // Linger a moment so the controller takes the last plan before this publisher goes away.
    std::thread::sleep(Duration::from_millis(300));
    tracing::info!(
        "optimizer: done: P1 {:.2}% (trial {}), P2 {:.2}% (trial {}){}",
        best.p1.fitness_pct,
        best.p1.trial,
        best.p2.fitness_pct,
        best.p2.trial,
        best.p3
            .as_ref()
            .map_or(String::new(), |p| format!(", P3 {:.2}%", p.fitness_pct))
    );
    Ok(Outcome::Done(Box::new(best)))
}

/// Run (or resume) the experiment.
pub fn run(spec: &RunSpec) -> Result<Outcome, DaemonError> {
    run_gated(spec, &mut |_, _| true)
}

/// Run (or resume) the experiment, asking `gate(trial, support_m)` before each trial whose
/// support differs from the one before (and before the first; before every trial with
/// `timing.re_stand`): a real robot's rope is set, and the robot stood up, by hand. `false`
/// stops the run as an interruption (the journal stays resumable).
pub fn run_gated(
    spec: &RunSpec,
    gate: &mut dyn FnMut(u32, Option<f64>) -> bool,
) -> Result<Outcome, DaemonError> {
    std::fs::create_dir_all(&spec.run_dir).map_err(io_err(&spec.run_dir))?;
    let _lock = lock::lock_run_dir(&spec.run_dir)?;
    let total = spec.total_trials();
    let (mut journal, mut records) = open_journal(spec, total)?;
    let mut model = resume_model(spec, &records)?;
    let link = Link::open(spec)?;

    let mut last_support: Option<Option<f64>> = None;
    while (records.len() as u32) < total {
        let trial = records.len() as u32;
        let next = next_trial(spec, &mut model, &records, trial)?;
        let support = next.support;
        // A new support height, or a robot to be stood up before every trial.
        if last_support != Some(support) || spec.experiment.timing.re_stand {
            if !gate(trial, support) {
                tracing::info!(
                    "optimizer: the support of trial {trial} was not confirmed; stopping (the journal holds {} trials)",
                    records.len()
                );
                return Ok(Outcome::Interrupted);
            }
            last_support = Some(support);
        }
        let Some(record) = retry::run_trial(&link, spec, trial, &next)? else {
            tracing::info!(
                "optimizer: termination requested; the journal holds {} trials",
                records.len()
            );
            return Ok(Outcome::Interrupted);
        };
        journal.append(&record).map_err(Box::new)?;
        if next.kind == PlanKind::Search {
            model.tell(&next.x, spec.context(support), record.y)?;
        }
        records.push(record);
    }
    finish(spec, &link, &records, total)
}
