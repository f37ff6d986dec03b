//! The run's recommendations: P1 (the best search trial), P2 (the best of the first
//! `p2_trials`) and P3 (P2's replay at the final support), by the measured fitness
//! ([`merits`]) and by the model's posterior mean ([`mean_merits`]), and `best.toml`.

use std::path::Path;

use slimdog_rundir::RunDir;

use super::{BestFile, DaemonError, Merit, RunSpec};
use crate::bo::{BoError, Optimizer};
use crate::journal::TrialRecord;

fn merit(r: &TrialRecord) -> Merit {
    let mut x = [0.0; slimdog_protocol::PARAM_COUNT];
    for (d, s) in x.iter_mut().zip(&r.x) {
        *d = *s;
    }
    Merit::new(
        r.trial,
        r.figures.fitness_pct,
        r.support_m.map(|m| m * 100.0),
        x,
    )
}

/// P1, P2 and P3 of the journaled trials.
pub fn merits(spec: &RunSpec, records: &[TrialRecord]) -> Option<BestFile> {
    let search: Vec<&TrialRecord> = records.iter().filter(|r| r.kind == "search").collect();
    let best_of = |rs: &[&TrialRecord]| -> Option<Merit> {
        rs.iter()
            .max_by(|a, b| a.y.total_cmp(&b.y))
            .map(|r| merit(r))
    };
    if search.is_empty() {
        // A fixed run: its one trial is all three.
        let only = records.first().map(merit)?;
        return Some(BestFile {
            experiment: spec.experiment.name.clone(),
            seed: spec.experiment.seed,
            run_id: spec.run_id(),
            trials: 0,
            p1: only.clone(),
            p2: only,
            p3: None,
            p1_mean: None,
            p2_mean: None,
        });
    }
    let p1 = best_of(&search)?;
    let first: Vec<&TrialRecord> = search
        .iter()
        .copied()
        .filter(|r| r.trial < spec.p2_trials())
        .collect();
    let p2 = best_of(&first)?;
    let p3 = records.iter().find(|r| r.kind == "replay").map(merit);
    Some(BestFile {
        experiment: spec.experiment.name.clone(),
        seed: spec.experiment.seed,
        run_id: spec.run_id(),
        trials: spec.search_trials(),
        p1,
        p2,
        p3,
        p1_mean: None,
        p2_mean: None,
    })
}

/// The noise-aware recommendations: the search trials with the best posterior mean over all
/// search trials and over the first `p2_trials` (the model fitted to those trials).
pub fn mean_merits(
    spec: &RunSpec,
    records: &[TrialRecord],
) -> Result<(Option<Merit>, Option<Merit>), BoError> {
    let search: Vec<&TrialRecord> = records.iter().filter(|r| r.kind == "search").collect();
    if search.is_empty() {
        return Ok((None, None));
    }
    let mut model = Optimizer::new(spec.bo_config())?;
    for r in &search {
        model.tell(&r.x, spec.context(r.support_m), r.y)?;
    }
    let pick = |n: usize| -> Result<Option<Merit>, BoError> {
        Ok(model.best_mean(n)?.map(|rec| {
            let mut m = merit(search[rec.index]);
            m.posterior_mean_pct = Some(rec.mean);
            m
        }))
    };
    let p2_n = search.iter().filter(|r| r.trial < spec.p2_trials()).count();
    Ok((pick(search.len())?, pick(p2_n)?))
}

pub(super) fn write_best(dir: &Path, best: &BestFile) -> Result<(), DaemonError> {
    Ok(best.write(&RunDir::new(dir).best())?)
}
