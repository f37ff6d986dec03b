//! `slimdog replay` (one parameter set, with ground truth) and `slimdog report` (the paper's
//! Fig. 2-4, Table 2 and claims for run directories, as PNG figures and report.md). The report
//! judges on fresh replays of each run's P1 and P3 (several sensor-noise seeds), compares
//! schedules with a rank test and a bootstrap interval ([`crate::stats`]), and says "not shown"
//! where that is the honest answer.
//!
//! This file holds the entry point [`report`] and the types the parts share (a run directory
//! read, its replays); the parts, by job: [`replay`] (`slimdog replay` and the report's
//! replays), [`load`] (reading run directories), [`verdicts`] (judging a comparison),
//! [`claims`] (the paper's claims), [`wear`] (the wear ledger), [`tables`] (the other tables of
//! report.md), [`figures`] (the PNG figures) and [`rrd`] (report.rrd).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use slimdog_rundir::trials::TrialRow;
use slimdog_rundir::{BestFile, Merit};

use crate::stats::{median, spread};
use crate::wear::WearRow;

mod claims;
mod figures;
mod load;
mod replay;
mod rrd;
mod tables;
#[cfg(test)]
mod tests;
mod verdicts;
mod wear;

use figures::short;
pub use replay::{ReplayRequest, replay_args};

/// One replay of a parameter set, read from its journal and ground truth.
#[derive(Debug, Clone)]
struct Replay {
    /// Its directory.
    dir: PathBuf,
    /// The engine it ran on.
    physics: slimdog_config::Physics,
    /// The simulator's seed (sensor noise).
    seed: u64,
    /// Its fitness, %.
    fitness_pct: f64,
    /// The lowest world z of the body's up axis in the trot.
    min_up_z: f64,
    /// The share of the trot's ground-truth samples whose up axis is within the evaluation's
    /// fall angle of vertical (`evaluation.fall_up_z`).
    upright_share: f64,
    /// Whether it fell (min_up_z below `evaluation.fall_up_z`).
    fell: bool,
    /// Time since the trot began, s.
    t_s: Vec<f64>,
    /// Front-left hip pitch, deg.
    hip_deg: Vec<f64>,
    /// Front-left knee, deg.
    knee_deg: Vec<f64>,
    /// Centre-of-gravity height, m.
    cog_m: Vec<f64>,
    /// Dominant period of the hip and knee angles, s.
    hip_period_s: Option<f64>,
    knee_period_s: Option<f64>,
}

impl Replay {
    /// max - min of the CoG height, mm (the paper's "Delta").
    fn delta_mm(&self) -> f64 {
        let (lo, hi) = spread(&self.cog_m);
        (hi - lo) * 1000.0
    }
}

/// P1 or P3 of a run and its replays.
#[derive(Debug)]
struct Replayed {
    /// The parameters.
    merit: Merit,
    /// The replays, one per sensor-noise seed.
    replays: Vec<Replay>,
}

impl Replayed {
    fn fitness(&self) -> f64 {
        median(
            &self
                .replays
                .iter()
                .map(|r| r.fitness_pct)
                .collect::<Vec<_>>(),
        )
    }

    fn upright(&self) -> impl Iterator<Item = &Replay> {
        self.replays.iter().filter(|r| !r.fell)
    }

    fn falls(&self) -> usize {
        self.replays.iter().filter(|r| r.fell).count()
    }

    /// Median Delta of the upright replays, mm (NaN when all fell).
    fn delta_mm(&self) -> f64 {
        median(&self.upright().map(Replay::delta_mm).collect::<Vec<_>>())
    }

    /// Median dominant period of the upright replays' hip and knee angles, s.
    fn period_s(&self) -> f64 {
        let v: Vec<f64> = self
            .upright()
            .flat_map(|r| [r.hip_period_s, r.knee_period_s])
            .flatten()
            .collect();
        median(&v)
    }
}

/// One parameter set of a run replayed on both engines (the run's first replay seed): the
/// project's stand-in for the reality gap.
#[derive(Debug)]
struct AcrossEngines {
    /// p1, p2 or p3.
    which: &'static str,
    /// On rapier and on MuJoCo (None: not made, with why).
    rapier: Result<Replay, String>,
    mujoco: Result<Replay, String>,
}

/// One run directory, read.
#[derive(Debug)]
struct RunData {
    dir: PathBuf,
    /// The engine the run learnt on (its run.json).
    physics: slimdog_config::Physics,
    /// Its P1, P2 and P3 on both engines.
    across: Vec<AcrossEngines>,
    name: String,
    /// The robot variant of a sweep's entry (its sweep-entry.json), None outside a sweep.
    variant: Option<String>,
    seed: u64,
    /// What its controller did when the robot fell (`[falls] policy` of its robot).
    fall_policy: slimdog_config::FallPolicy,
    /// The run's trials (its trials.csv).
    records: Vec<TrialRow>,
    best: BestFile,
    /// The bounds of the five parameters (for distances in the unit cube).
    bounds: [[f64; 2]; slimdog_protocol::PARAM_COUNT],
    /// Search trials before this index are "trials 1-50" (the experiment's `p2_trials`, scaled
    /// as the optimizer scales it for a shorter run).
    early_trials: u32,
    final_support: String,
    p1: Replayed,
    /// One replay of P2 (for report.rrd).
    p2: Replayed,
    p3: Option<Replayed>,
    /// The run's wear ledger (its wear.csv; empty for runs made before it).
    wear: Vec<WearRow>,
    /// Its trots' length, s.
    trot_s: f64,
}

impl RunData {
    /// The run's wear summed over its trials by `f` (NaN without a ledger, or when no trial has
    /// the figure: the ground truth's are absent on a real robot).
    fn wear_sum(&self, f: &dyn Fn(&WearRow) -> Option<f64>) -> f64 {
        let v: Vec<f64> = self.wear.iter().filter_map(f).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum()
        }
    }

    fn search(&self) -> impl Iterator<Item = &TrialRow> {
        self.records.iter().filter(|r| r.kind == "search")
    }

    /// Mean search fitness over trials 1-50 (before `early_trials`), %.
    fn early_mean(&self) -> f64 {
        mean(
            self.search()
                .filter(|r| r.trial < self.early_trials)
                .map(|r| r.fitness_pct),
        )
    }

    /// Mean search fitness over trials 51-60 (from `early_trials` on), %.
    fn late_mean(&self) -> f64 {
        mean(
            self.search()
                .filter(|r| r.trial >= self.early_trials)
                .map(|r| r.fitness_pct),
        )
    }

    /// P1 in the unit cube of the bounds.
    fn p1_unit(&self) -> [f64; slimdog_protocol::PARAM_COUNT] {
        let x = self.p1.merit.x();
        std::array::from_fn(|i| {
            let [lo, hi] = self.bounds[i];
            (x[i] - lo) / (hi - lo)
        })
    }
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// How much a run learned: the mean fitness of the last third of its search trials minus that
/// of the first sixth, points (for 60 trials: trials 41-60 against 1-10). None below 6 trials.
fn learning_gain(records: &[TrialRow]) -> Option<f64> {
    let y: Vec<f64> = records
        .iter()
        .filter(|r| r.kind == "search")
        .map(|r| r.fitness_pct)
        .collect();
    let n = y.len();
    if n < 6 {
        return None;
    }
    let m = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    Some(m(&y[n - n / 3..]) - m(&y[..n / 6]))
}

/// The runs of each robot variant (None outside a sweep), each by schedule (experiment name).
type ByVariant<'a> = BTreeMap<Option<String>, BTreeMap<String, Vec<&'a RunData>>>;

/// Runs of a sweep carry their robot variant (sweep-entry.json): the claims are checked per
/// robot.
fn by_variant(data: &[RunData]) -> ByVariant<'_> {
    let mut by_variant: ByVariant<'_> = BTreeMap::new();
    for r in data {
        by_variant
            .entry(r.variant.clone())
            .or_default()
            .entry(r.name.clone())
            .or_default()
            .push(r);
    }
    by_variant
}

/// The runs by schedule for the tables and Fig. 2: each schedule of each robot when there are
/// several robots ("name (variant)"), else each schedule.
fn by_schedule(data: &[RunData], several_robots: bool) -> BTreeMap<String, Vec<&RunData>> {
    let mut groups: BTreeMap<String, Vec<&RunData>> = BTreeMap::new();
    for r in data {
        let key = match &r.variant {
            Some(v) if several_robots => format!("{} ({v})", r.name),
            _ => r.name.clone(),
        };
        groups.entry(key).or_default().push(r);
    }
    groups
}

/// The title of a robot's sections: " (robot: v)" when the runs are of several robots.
fn variant_title(variant: &Option<String>, variants: usize) -> String {
    match variant {
        Some(v) if variants > 1 => format!(" (robot: {v})"),
        _ => String::new(),
    }
}

/// Write the report of `runs` into `out`; `replays` overrides each experiment's
/// `evaluation.replays`. A run that cannot be read (or replayed) is reported and skipped.
/// With `across`, each run's P1, P2 and P3 are also replayed on the engine it did not learn on
/// where slimdog-sim has it (replays already there are shown in any case).
pub fn report(
    runs: &[PathBuf],
    out: &Path,
    replays: Option<u32>,
    across: bool,
) -> anyhow::Result<()> {
    figures::register_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let engines = if across {
        crate::child::sim_engines().context("slimdog report")?
    } else {
        Vec::new()
    };
    let (data, skipped) = load::load_runs(runs, replays, &engines)?;
    let by_variant = by_variant(&data);
    let groups = by_schedule(&data, by_variant.len() > 1);

    rrd::write_report_rrd(&out.join("report.rrd"), &data)?;
    let figures = figures::draw_figures(out, &data, &groups)?;

    let md = write_markdown(&data, &skipped, &groups, &by_variant, &figures)?;
    let path = out.join("report.md");
    crate::run::write_atomic(&path, md.as_bytes())?;
    eprintln!(
        "slimdog report: {} and {} figures written",
        path.display(),
        figures.iter().filter(|f| f.starts_with("![")).count()
    );
    Ok(())
}

/// report.md: its sections in order; `figures` are the figures' Markdown lines.
fn write_markdown(
    data: &[RunData],
    skipped: &[(PathBuf, String)],
    groups: &BTreeMap<String, Vec<&RunData>>,
    by_variant: &ByVariant<'_>,
    figures: &[String],
) -> anyhow::Result<String> {
    let mut md = String::new();
    tables::write_intro(&mut md, data, skipped)?;
    tables::write_runs(&mut md, data)?;
    tables::write_replays(&mut md, data)?;
    tables::write_across_engines(&mut md, data)?;
    tables::write_skipped(&mut md, skipped)?;
    tables::write_per_schedule(&mut md, groups)?;
    for (variant, by_experiment) in by_variant {
        claims::write_claims(
            &mut md,
            by_experiment,
            &variant_title(variant, by_variant.len()),
        )?;
    }
    wear::write_wear(&mut md, data, by_variant)?;
    tables::write_table2(&mut md, data)?;
    let detections: Vec<(String, crate::fall_detection::Detection)> = data
        .iter()
        .map(|r| {
            (
                r.dir.display().to_string(),
                crate::fall_detection::score(&r.wear, r.trot_s),
            )
        })
        .collect();
    write!(md, "{}", crate::fall_detection::section(&detections))?;
    writeln!(md, "## Figures\n")?;
    writeln!(md, "{}", figures.join("\n\n"))?;
    Ok(md)
}
