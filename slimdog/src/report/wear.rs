//! The wear ledger section of report.md: its figures per schedule, the paper's claim of less
//! wear with more support (tested on two figures, Holm-adjusted together), and how the real
//! robot's proxies track the ground truth.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::tables::{cell, num};
use super::verdicts::judge_family;
use super::{ByVariant, RunData, variant_title};
use crate::stats::{self, median};
use crate::wear::WearRow;

/// A figure of the wear ledger, per run.
struct WearMetric {
    name: &'static str,
    /// Whether the claim ("less wear with more support... reducing below minimum below none")
    /// is tested on it (the others are shown).
    tested: bool,
    per_run: fn(&RunData) -> f64,
}

/// The figures of the wear ledger compared between schedules, each summed over a run's trials.
/// Two are tested (the falls, and the impact impulse on the robot: the paper's "protection"
/// and "wear and tear"); three comparisons each make a family of six, small enough that five
/// runs a side can show a comparison after Holm's adjustment (the smallest exact p at 5 against
/// 5 is 0.008, below 0.05 / 6). The others are shown, not tested.
const WEAR_METRICS: [WearMetric; 17] = [
    WearMetric {
        name: "trials with ground truth (the sums are over these)",
        tested: false,
        per_run: |r| r.wear_sum(&|w| Some(f64::from(u8::from(w.truth.is_some())))),
    },
    WearMetric {
        name: "falls (ground truth)",
        tested: true,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| f64::from(t.falls))),
    },
    WearMetric {
        name: "impact impulse on the robot (feet and other parts), N·s",
        tested: true,
        per_run: |r| {
            r.wear_sum(&|w| {
                w.truth
                    .as_ref()
                    .map(|t| t.foot_impact_sum_n_s + t.link_impact_sum_n_s)
            })
        },
    },
    WearMetric {
        name: "falls in trials 1-50 (before the final support; shown, not tested)",
        tested: false,
        per_run: |r| {
            let early = r.early_trials;
            r.wear_sum(&|w| {
                w.truth
                    .as_ref()
                    .filter(|_| w.trial < early && w.kind == "search")
                    .map(|t| f64::from(t.falls))
            })
        },
    },
    WearMetric {
        name: "trials with a fall",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| f64::from(u8::from(t.falls > 0)))),
    },
    WearMetric {
        name: "time fallen, s",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| t.fallen_s)),
    },
    WearMetric {
        name: "foot impact impulse, N·s",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| t.foot_impact_sum_n_s)),
    },
    WearMetric {
        name: "other parts on the ground, impulse N·s",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| t.link_impact_sum_n_s)),
    },
    WearMetric {
        name: "servo time at the torque limit, s (sum of 12)",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| t.servo_saturated_s.iter().sum())),
    },
    WearMetric {
        name: "servo work, J",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| t.servo_work_j)),
    },
    WearMetric {
        name: "servo heat, ∫τ² dt, N²·m²·s (sum of 12)",
        tested: false,
        per_run: |r| {
            r.wear_sum(&|w| {
                w.truth
                    .as_ref()
                    .map(|t| t.servo_thermal_n2m2_s.iter().sum())
            })
        },
    },
    WearMetric {
        name: "joint-limit hits",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| f64::from(t.joint_limit_hits))),
    },
    WearMetric {
        name: "rope impulse, N·s",
        tested: false,
        per_run: |r| r.wear_sum(&|w| w.truth.as_ref().map(|t| t.rope_impulse_n_s)),
    },
    WearMetric {
        name: "falls the attitude estimate shows (proxy)",
        tested: false,
        per_run: |r| r.wear_sum(&|w| Some(f64::from(w.proxy.attitude_falls))),
    },
    WearMetric {
        name: "IMU samples saturated (proxy)",
        tested: false,
        per_run: |r| r.wear_sum(&|w| Some(f64::from(w.proxy.imu_saturated_samples))),
    },
    WearMetric {
        name: "gauge over capacity, s (proxy)",
        tested: false,
        per_run: |r| r.wear_sum(&|w| Some(w.proxy.gauge_over_capacity_s)),
    },
    WearMetric {
        name: "safe stops (proxy)",
        tested: false,
        per_run: |r| r.wear_sum(&|w| Some(f64::from(w.safe_stops))),
    },
];

/// A figure of a trial in the wear ledger.
type Pick = fn(&WearRow) -> f64;

/// The proxies of the real robot beside the ground truth they stand for: (proxy, its figure,
/// ground truth, its figure).
const PROXY_PAIRS: [(&str, Pick, &str, Pick); 7] = [
    (
        "attitude-estimate falls",
        |w| f64::from(w.proxy.attitude_falls),
        "falls",
        |w| w.truth.as_ref().map_or(f64::NAN, |t| f64::from(t.falls)),
    ),
    (
        "attitude-estimate tilted time",
        |w| w.proxy.tilted_s,
        "time fallen",
        |w| w.truth.as_ref().map_or(f64::NAN, |t| t.fallen_s),
    ),
    (
        "accelerometer peak",
        |w| w.proxy.accel_peak_m_s2,
        "largest foot impact",
        |w| {
            w.truth
                .as_ref()
                .map_or(f64::NAN, |t| t.foot_impact_peak_n_s)
        },
    ),
    (
        "accelerometer RMS",
        |w| w.proxy.accel_rms_m_s2,
        "foot impact impulse",
        |w| w.truth.as_ref().map_or(f64::NAN, |t| t.foot_impact_sum_n_s),
    ),
    (
        "accelerometer RMS",
        |w| w.proxy.accel_rms_m_s2,
        "other parts' ground impulse",
        |w| w.truth.as_ref().map_or(f64::NAN, |t| t.link_impact_sum_n_s),
    ),
    (
        "gauge peak",
        |w| w.proxy.gauge_peak_n,
        "rope force peak",
        |w| w.truth.as_ref().map_or(f64::NAN, |t| t.rope_force_peak_n),
    ),
    (
        "gauge peak",
        |w| w.proxy.gauge_peak_n,
        "falls",
        |w| w.truth.as_ref().map_or(f64::NAN, |t| f64::from(t.falls)),
    ),
];

/// The wear ledger: per schedule, the paper's claim, and how the proxies track the truth.
pub(super) fn write_wear(
    md: &mut String,
    data: &[RunData],
    by_variant: &ByVariant<'_>,
) -> anyhow::Result<()> {
    writeln!(md, "\n## Wear ledger\n")?;
    if data.iter().all(|r| r.wear.is_empty()) {
        writeln!(
            md,
            "No run has a wear ledger (wear.csv: runs made before it, or damaged)."
        )?;
        return Ok(());
    }
    writeln!(
        md,
        "Each figure is summed over a run's journaled trials (settle, trot and rest of each; `wear.csv` has the trials, `summary.json` the totals with what fell outside any trial), then median [min, max] over the runs of a schedule. What they mean physically: docs/ARCHITECTURE.md, \"Wear ledger\". Ground-truth figures exist only with the simulator; the proxies are what a real robot's IMU and gauge show.\n"
    )?;
    for (variant, groups) in by_variant {
        let title = variant_title(variant, by_variant.len());
        write_schedule_table(md, groups, &title)?;
        write_wear_claim(md, groups, &title)?;
    }
    write_proxies(md, data)
}

/// The table of the wear figures, median [min, max] per schedule.
fn write_schedule_table(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
    title: &str,
) -> anyhow::Result<()> {
    let names: Vec<&String> = groups.keys().collect();
    writeln!(md, "### Per schedule{title}\n")?;
    writeln!(
        md,
        "| figure | {} |",
        names
            .iter()
            .map(|n| format!("{n} (n = {})", groups[*n].len()))
            .collect::<Vec<_>>()
            .join(" | ")
    )?;
    writeln!(md, "|---|{}", "---|".repeat(names.len()))?;
    for m in &WEAR_METRICS {
        let cells: Vec<String> = names
            .iter()
            .map(|n| {
                let v: Vec<f64> = groups[*n].iter().map(|r| (m.per_run)(r)).collect();
                cell(&v, 2)
            })
            .collect();
        writeln!(md, "| {} | {} |", m.name, cells.join(" | "))?;
    }
    Ok(())
}

/// One comparison of the wear claim: its label, the figure, and the two schedules' values.
type WearTest = (String, &'static str, Vec<f64>, Vec<f64>);

/// The comparisons of the wear claim: reducing below minimum, and both below no support, on
/// each tested figure.
fn wear_tests(groups: &BTreeMap<String, Vec<&RunData>>) -> Vec<WearTest> {
    let (min, red, no) = ("minimum-support", "reducing-support", "no-support");
    let values = |name: &str, m: &WearMetric| -> Vec<f64> {
        groups
            .get(name)
            .map(|runs| runs.iter().map(|r| (m.per_run)(r)).collect())
            .unwrap_or_default()
    };
    let mut tests: Vec<WearTest> = Vec::new();
    for m in WEAR_METRICS.iter().filter(|m| m.tested) {
        for (a, b, label) in [
            (red, min, "Red < Min"),
            (red, no, "Red < No"),
            (min, no, "Min < No"),
        ] {
            tests.push((label.to_string(), m.name, values(a, m), values(b, m)));
        }
    }
    tests
}

/// The claim: "the reducing support provides more protection to the robot during the
/// learning process, and there is less wear and tear": reducing below minimum, and both
/// below no support, on each tested figure; Holm-adjusted over all of them together.
fn write_wear_claim(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
    title: &str,
) -> anyhow::Result<()> {
    let tests = wear_tests(groups);
    let verdicts = judge_family(
        tests
            .iter()
            .map(|(_, _, a, b)| (a.as_slice(), b.as_slice(), -1.0)),
    );
    writeln!(
        md,
        "\n### The paper's claim{title}: less wear with reducing support than with minimum support, and less with either than with none\n"
    )?;
    writeln!(
        md,
        "The {} comparisons are one family (Holm-adjusted together); the effect is the difference of the medians (first minus second), negative when the first wears less.\n",
        tests.len()
    )?;
    writeln!(
        md,
        "| claim | figure | n | medians | effect [95 % interval] | p | p (Holm) | verdict |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    let mut shown = 0;
    let mut all_shown = true;
    for ((label, metric, a, b), verdict) in tests.iter().zip(verdicts) {
        let na = a.iter().filter(|v| v.is_finite()).count();
        let nb = b.iter().filter(|v| v.is_finite()).count();
        match verdict {
            Some((v, adj)) => {
                if v.text == "shown" {
                    shown += 1;
                } else {
                    all_shown = false;
                }
                writeln!(
                    md,
                    "| {label} | {metric} | {na}, {nb} | {}, {} | {} [{}, {}] | {:.3} | {:.3} | {} |",
                    num(median(a), 2),
                    num(median(b), 2),
                    num(v.effect, 2),
                    num(v.low, 2),
                    num(v.high, 2),
                    v.p,
                    adj,
                    v.text
                )?;
            }
            None => {
                all_shown = false;
                writeln!(
                    md,
                    "| {label} | {metric} | {na}, {nb} | - | - | - | - | not tested (a schedule has no runs with this figure) |"
                )?;
            }
        }
    }
    writeln!(
        md,
        "\nOf {} comparisons, {shown} shown: the claim as a whole is {}.",
        tests.len(),
        if all_shown {
            "**shown**"
        } else {
            "**not shown**"
        }
    )?;
    Ok(())
}

/// How well the proxies track the truth: Spearman's rank correlation over every trial of
/// every run that has both.
fn write_proxies(md: &mut String, data: &[RunData]) -> anyhow::Result<()> {
    let trials: Vec<&WearRow> = data
        .iter()
        .flat_map(|r| &r.wear)
        .filter(|w| w.truth.is_some())
        .collect();
    if !trials.is_empty() {
        writeln!(
            md,
            "\n### How the real robot's proxies track the ground truth\n\nSpearman's rank correlation over the {} trials with both (1: the proxy orders the trials as the truth does; 0: it tells nothing).\n",
            trials.len()
        )?;
        writeln!(md, "| proxy | ground truth | rank correlation |")?;
        writeln!(md, "|---|---|---|")?;
        for (pn, p, tn, t) in PROXY_PAIRS {
            let x: Vec<f64> = trials.iter().map(|w| p(w)).collect();
            let y: Vec<f64> = trials.iter().map(|w| t(w)).collect();
            writeln!(
                md,
                "| {pn} | {tn} | {} |",
                stats::spearman(&x, &y).map_or("- (a side is constant)".to_string(), |r| num(r, 3))
            )?;
        }
    }
    Ok(())
}
