//! The paper's claims for the runs of one robot: the comparisons between schedules (judged
//! together, Holm-adjusted), the period of Red_P1's joint angles, and whether Red_P1 and
//! Min_P1 are the same parameters.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::RunData;
use super::tables::{cell, num};
use super::verdicts::judge_family;
use crate::stats::median;

/// The paper's claims about the period of Red_P1's joint angles (Sec. 4, Fig. 3: "about 3 s")
/// and the tolerance within which a measured period counts as "about" it, s.
const PAPER_PERIOD_S: f64 = 3.0;
const PERIOD_TOLERANCE_S: f64 = 0.5;

/// Red_P1 and Min_P1 count as "the same parameters" (the paper's Table 2 has one row for both)
/// within this distance in the unit cube of the bounds (0.1: a tenth of every range at once,
/// or a third of one range).
const SAME_PARAMS_DISTANCE: f64 = 0.1;

/// One comparison between two schedules on one figure per run.
struct Comparison {
    /// The paper's claim, in words.
    claim: String,
    /// What is compared.
    metric: &'static str,
    /// The two schedules (short names) and their values, one per run.
    a: (String, Vec<f64>),
    b: (String, Vec<f64>),
    /// +1: the claim is a > b; -1: a < b.
    direction: f64,
}

/// The values of `f` for the runs of schedule `name` (none without such runs).
fn values(
    groups: &BTreeMap<String, Vec<&RunData>>,
    name: &str,
    f: &dyn Fn(&RunData) -> f64,
) -> Vec<f64> {
    groups
        .get(name)
        .map(|runs| runs.iter().map(|r| f(r)).collect())
        .unwrap_or_default()
}

/// The paper's claims for the runs of one robot, each a comparison between two schedules
/// (`groups` keyed by experiment name).
pub(super) fn write_claims(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
    title: &str,
) -> anyhow::Result<()> {
    write_comparisons(md, &comparisons(groups), title)?;
    write_period_claim(md, groups)?;
    write_same_params_claim(md, groups)?;
    Ok(())
}

/// The paper's claims, each a comparison between two schedules.
fn comparisons(groups: &BTreeMap<String, Vec<&RunData>>) -> [Comparison; 5] {
    let values = |name: &str, f: &dyn Fn(&RunData) -> f64| values(groups, name, f);
    let (min, red, no) = ("minimum-support", "reducing-support", "no-support");
    [
        Comparison {
            claim: "Minimum support scores above reducing support over trials 1-50".into(),
            metric: "mean search fitness, trials 1-50, %",
            a: ("Min".into(), values(min, &RunData::early_mean)),
            b: ("Red".into(), values(red, &RunData::early_mean)),
            direction: 1.0,
        },
        Comparison {
            claim: "Reducing support scores above minimum support over trials 51-60".into(),
            metric: "mean search fitness, trials 51-60, %",
            a: ("Red".into(), values(red, &RunData::late_mean)),
            b: ("Min".into(), values(min, &RunData::late_mean)),
            direction: 1.0,
        },
        Comparison {
            claim: "Red_P1 scores above Min_P1".into(),
            metric: "replayed P1 fitness, %",
            a: ("Red".into(), values(red, &|r| r.p1.fitness())),
            b: ("Min".into(), values(min, &|r| r.p1.fitness())),
            direction: 1.0,
        },
        Comparison {
            claim:
                "Reducing support learns a more stable gait than minimum support (Delta Red < Min)"
                    .into(),
            metric: "Delta of replayed P1, mm (upright replays)",
            a: ("Red".into(), values(red, &|r| r.p1.delta_mm())),
            b: ("Min".into(), values(min, &|r| r.p1.delta_mm())),
            direction: -1.0,
        },
        Comparison {
            claim: "Minimum support learns a more stable gait than no support (Delta Min < No)"
                .into(),
            metric: "Delta of replayed P1, mm (upright replays)",
            a: ("Min".into(), values(min, &|r| r.p1.delta_mm())),
            b: ("No".into(), values(no, &|r| r.p1.delta_mm())),
            direction: -1.0,
        },
    ]
}

/// The table of the comparisons.
fn write_comparisons(
    md: &mut String,
    comparisons: &[Comparison],
    title: &str,
) -> anyhow::Result<()> {
    writeln!(md, "\n## The paper's claims{title}\n")?;
    writeln!(
        md,
        "| claim | compared | n | medians | effect [95 % interval] | p | p (Holm) | verdict |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    // The claims are a family: their p-values are Holm-adjusted before the verdict (five tests
    // at 5 % each would give a false "shown" one time in five).
    let verdicts = judge_family(
        comparisons
            .iter()
            .map(|c| (c.a.1.as_slice(), c.b.1.as_slice(), c.direction)),
    );
    for (c, verdict) in comparisons.iter().zip(verdicts) {
        let na = c.a.1.iter().filter(|v| v.is_finite()).count();
        let nb = c.b.1.iter().filter(|v| v.is_finite()).count();
        match verdict {
            Some((v, adj)) => writeln!(
                md,
                "| {} | {}: {} - {} | {na}, {nb} | {}, {} | {} [{}, {}] | {:.3} | {:.3} | {} |",
                c.claim,
                c.metric,
                c.a.0,
                c.b.0,
                num(median(&c.a.1), 2),
                num(median(&c.b.1), 2),
                num(v.effect, 2),
                num(v.low, 2),
                num(v.high, 2),
                v.p,
                adj,
                v.text
            )?,
            None => writeln!(
                md,
                "| {} | {}: {} - {} | {na}, {nb} | - | - | - | - | not tested: {} has no value (no runs, or every replay fell) |",
                c.claim,
                c.metric,
                c.a.0,
                c.b.0,
                if na == 0 { &c.a.0 } else { &c.b.0 }
            )?,
        }
    }
    Ok(())
}

/// The period of Red_P1's joint angles.
fn write_period_claim(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
) -> anyhow::Result<()> {
    let periods = values(groups, "reducing-support", &|r| r.p1.period_s());
    let finite_periods: Vec<f64> = periods.iter().copied().filter(|p| p.is_finite()).collect();
    if finite_periods.is_empty() {
        writeln!(
            md,
            "\n- Red_P1's joint angles have a period of about {PAPER_PERIOD_S} s: not tested (no upright replay of a reducing-support run)."
        )?;
    } else {
        let m = median(&finite_periods);
        writeln!(
            md,
            "\n- Red_P1's joint angles have a period of about {PAPER_PERIOD_S} s (the dominant period of the spectrum of the front-left hip and knee angles, median over upright replays, then over runs): {} s (over runs, median [min, max]: {}) at n = {}: {}.",
            num(m, 2),
            cell(&finite_periods, 2),
            finite_periods.len(),
            if (m - PAPER_PERIOD_S).abs() <= PERIOD_TOLERANCE_S {
                format!("holds (within {PERIOD_TOLERANCE_S} s)")
            } else {
                format!("does not hold (more than {PERIOD_TOLERANCE_S} s away)")
            }
        )?;
    }
    Ok(())
}

/// The distance of two runs' P1 in the unit cube of the bounds.
fn p1_distance(a: &RunData, b: &RunData) -> f64 {
    let (x, y) = (a.p1_unit(), b.p1_unit());
    x.iter()
        .zip(&y)
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The distances between Red_P1 and Min_P1: of the pairs of the same seed, or of all pairs when
/// no seed is in common (then false).
fn red_min_distances(reds: &[&RunData], mins: &[&RunData]) -> (Vec<f64>, bool) {
    let dist = p1_distance;
    let mut pairs: Vec<f64> = Vec::new();
    for a in reds {
        for b in mins.iter().filter(|b| b.seed == a.seed) {
            pairs.push(dist(a, b));
        }
    }
    let paired = !pairs.is_empty();
    if !paired {
        for a in reds {
            for b in mins {
                pairs.push(dist(a, b));
            }
        }
    }
    (pairs, paired)
}

/// Red_P1 = Min_P1: distances in the unit cube, pairs of the same seed where there are.
fn write_same_params_claim(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
) -> anyhow::Result<()> {
    let (min, red) = ("minimum-support", "reducing-support");
    let reds = groups.get(red).cloned().unwrap_or_default();
    let mins = groups.get(min).cloned().unwrap_or_default();
    let (pairs, paired) = red_min_distances(&reds, &mins);
    let dist = p1_distance;
    if pairs.is_empty() {
        writeln!(
            md,
            "- Red_P1 and Min_P1 are the same parameters (Table 2): not tested (give runs of both schedules)."
        )?;
    } else {
        let mut within: Vec<f64> = Vec::new();
        for (i, a) in reds.iter().enumerate() {
            for b in reds.iter().skip(i + 1) {
                within.push(dist(a, b));
            }
        }
        let m = median(&pairs);
        writeln!(
            md,
            "- Red_P1 and Min_P1 are the same parameters (Table 2): their distance in the unit cube of the bounds is {} (median [min, max]: {}) over {} {} (between reducing-support runs of different seeds: {}): {}.",
            num(m, 3),
            cell(&pairs, 3),
            pairs.len(),
            if paired {
                "pairs of the same seed"
            } else {
                "pairs (no seed in common)"
            },
            if within.is_empty() {
                "-".to_string()
            } else {
                num(median(&within), 3)
            },
            if m < SAME_PARAMS_DISTANCE {
                format!("the same within {SAME_PARAMS_DISTANCE}")
            } else {
                format!(
                    "not the same (the paper's equality is not reproduced; {SAME_PARAMS_DISTANCE} would count as the same)"
                )
            }
        )?;
    }

    Ok(())
}
