//! The tables of report.md besides the claims and the wear ledger: how to read it, the runs
//! and their replays, each schedule's figures, Table 2; and the number formats of every table.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::verdicts::ALPHA;
use super::{Replayed, RunData, learning_gain};
use crate::stats::{self, median, spread};

/// The title, and how to read the report.
pub(super) fn write_intro(
    md: &mut String,
    data: &[RunData],
    skipped: &[(PathBuf, String)],
) -> anyhow::Result<()> {
    writeln!(md, "# slimdog report\n")?;
    writeln!(
        md,
        "Runs: {} read{}. Every figure of merit below comes from fresh replays of each run's P1 (and P3) at its experiment's final support, each replay with its own sensor-noise seed (`replays/` in each run directory), not from the best observed trial: the best of some 60 noisy trials is biased upward. A replay whose body's up axis fell below `evaluation.fall_up_z` is a fall: it is counted, and its Delta and joint angles are left out.\n",
        data.len(),
        if skipped.is_empty() {
            String::new()
        } else {
            format!(", {} skipped (below)", skipped.len())
        }
    )?;
    writeln!(
        md,
        "How to read the comparisons: *n* is the number of runs (seeds) of each schedule; the effect is the difference of their medians with a 95 % percentile-bootstrap interval ({} resamples, fixed seed); *p* is the two-sided Mann-Whitney rank test (exact without ties up to 20 runs a side; with ties the normal approximation), and *p (Holm)* the same adjusted by Holm's method over the claims of the table, which are tested together. A claim is **shown** when p (Holm) < {ALPHA} and the interval excludes zero on the claimed side, **contradicted** when the same holds on the other side, and otherwise **not shown at n = a, b**: with 3 runs a side no rank test can reach p < 0.05 (the smallest possible is 0.1); 4 a side can (0.029).\n",
        stats::BOOTSTRAP_RESAMPLES
    )?;
    Ok(())
}

/// The runs: the fall policy, and a row per run.
pub(super) fn write_runs(md: &mut String, data: &[RunData]) -> anyhow::Result<()> {
    writeln!(md, "## Runs\n")?;
    let mut policies: Vec<&str> = data.iter().map(|r| r.fall_policy.name()).collect();
    policies.sort_unstable();
    policies.dedup();
    writeln!(
        md,
        "Fall policy (`[falls] policy` of the runs' robot): {} (fallen-carries-nothing: a fall ends the trot and the rest of its window is scored as the rope carrying the whole weight; paper-literal: the trot goes on, the gauge alone scores it).\n",
        policies.join(", ")
    )?;
    writeln!(
        md,
        "| run | experiment | seed | trials | replayed at | P1 observed (trial) | P1 replayed (n) | P3 observed | P3 replayed | falls (P1, P3) | Delta of P1, mm | lowest up_z | joint period, s |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    for r in data {
        let p1_fit: Vec<f64> = r.p1.replays.iter().map(|x| x.fitness_pct).collect();
        let p3_fit: Vec<f64> =
            r.p3.iter()
                .flat_map(|p| p.replays.iter().map(|x| x.fitness_pct))
                .collect();
        let up: Vec<f64> = r.p1.replays.iter().map(|x| x.min_up_z).collect();
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.2}% ({}) | {}% ({}) | {} | {} | {}, {} | {} | {} | {} |",
            r.dir.display(),
            r.name,
            r.seed,
            r.records.len(),
            r.final_support,
            r.best.p1.fitness_pct,
            r.best.p1.trial + 1,
            cell(&p1_fit, 2),
            p1_fit.len(),
            r.best
                .p3
                .as_ref()
                .map_or("-".to_string(), |p| format!("{:.2}%", p.fitness_pct)),
            if p3_fit.is_empty() {
                "-".to_string()
            } else {
                format!("{}%", cell(&p3_fit, 2))
            },
            r.p1.falls(),
            r.p3.as_ref()
                .map_or("-".to_string(), |p| p.falls().to_string()),
            num(r.p1.delta_mm(), 1),
            cell(&up, 2),
            num(r.p1.period_s(), 2),
        )?;
    }
    Ok(())
}

/// The replays, each listed once.
pub(super) fn write_replays(md: &mut String, data: &[RunData]) -> anyhow::Result<()> {
    writeln!(md, "\nThe replays:\n")?;
    writeln!(
        md,
        "| replay | engine | sensor seed | fitness | lowest up_z | fell | Delta, mm |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    let mut listed: Vec<&Path> = Vec::new();
    for r in data {
        for rep in
            r.p1.replays
                .iter()
                .chain(r.p3.iter().flat_map(|p| &p.replays))
        {
            // P3 with P1's parameters reuses P1's replays: listed once.
            if listed.contains(&rep.dir.as_path()) {
                continue;
            }
            listed.push(&rep.dir);
            writeln!(
                md,
                "| {} | {} | {} | {:.2}% | {:.3} | {} | {} |",
                rep.dir.display(),
                rep.physics.name(),
                rep.seed,
                rep.fitness_pct,
                rep.min_up_z,
                if rep.fell { "yes" } else { "no" },
                if rep.fell {
                    "- (fell)".to_string()
                } else {
                    format!("{:.1}", rep.delta_mm())
                }
            )?;
        }
    }
    Ok(())
}

/// Each run's P1, P2 and P3 replayed on both engines (its first replay seed), side by side:
/// fitness and upright share on rapier and on MuJoCo and their difference, the project's
/// stand-in for the reality gap. A replay not made says why, below the table.
pub(super) fn write_across_engines(md: &mut String, data: &[RunData]) -> anyhow::Result<()> {
    writeln!(md, "\n## Across engines\n")?;
    writeln!(
        md,
        "Each run's P1, P2 and P3 replayed at its final support on the engine it learnt on and on the other (rapier3d, MuJoCo), with the same sensor seed (`replays/`; the MuJoCo replays' names end in `-mujoco`). Upright: the share of the trot's ground-truth samples whose up axis is within the evaluation's fall angle of vertical. MuJoCo − rapier is how much of the score is the engine's.\n"
    )?;
    writeln!(
        md,
        "| run | learnt on | set | fitness rapier | fitness MuJoCo | MuJoCo − rapier, points | upright rapier | upright MuJoCo |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    let mut missing: Vec<String> = Vec::new();
    for r in data {
        for a in &r.across {
            let cell = |rep: &Result<super::Replay, String>,
                        f: &dyn Fn(&super::Replay) -> String| {
                rep.as_ref().map_or("-".to_string(), f)
            };
            let diff = match (&a.rapier, &a.mujoco) {
                (Ok(rp), Ok(mj)) => format!("{:+.2}", mj.fitness_pct - rp.fitness_pct),
                _ => "-".to_string(),
            };
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {diff} | {} | {} |",
                r.dir.display(),
                r.physics.name(),
                a.which.to_uppercase(),
                cell(&a.rapier, &|x| format!("{:.2}%", x.fitness_pct)),
                cell(&a.mujoco, &|x| format!("{:.2}%", x.fitness_pct)),
                cell(&a.rapier, &|x| format!("{:.3}", x.upright_share)),
                cell(&a.mujoco, &|x| format!("{:.3}", x.upright_share)),
            )?;
            for (engine, rep) in [("rapier", &a.rapier), ("MuJoCo", &a.mujoco)] {
                if let Err(why) = rep {
                    let line = format!("{} on {engine}: {why}", a.which.to_uppercase());
                    let line = format!("{}: {line}", r.dir.display());
                    if !missing.contains(&line) {
                        missing.push(line);
                    }
                }
            }
        }
    }
    if !missing.is_empty() {
        writeln!(md, "\nNot shown:\n")?;
        for m in missing {
            writeln!(md, "- {}", m.replace('\n', " "))?;
        }
    }
    Ok(())
}

/// The runs that could not be read, with why (nothing when none).
pub(super) fn write_skipped(md: &mut String, skipped: &[(PathBuf, String)]) -> anyhow::Result<()> {
    if !skipped.is_empty() {
        writeln!(md, "\nSkipped (damaged or unfinished):\n")?;
        for (d, why) in skipped {
            writeln!(md, "- {}: {}", d.display(), why.replace('\n', " "))?;
        }
    }
    Ok(())
}

/// The figures of each schedule, median [min, max] over its runs.
pub(super) fn write_per_schedule(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
) -> anyhow::Result<()> {
    writeln!(md, "\n## Per schedule (median [min, max] over runs)\n")?;
    writeln!(
        md,
        "Learning gain: the mean fitness of a run's last third of search trials minus that of its first sixth (for 60 trials: 41-60 against 1-10), points. Falls: replays that fell, of all replays.\n"
    )?;
    writeln!(
        md,
        "| experiment | runs | P1 replayed, % | P3 replayed, % | Delta of P1, mm (upright) | falls of P1 | falls of P3 | search mean 1-50, % | search mean 51-60, % | learning gain, points |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|")?;
    for (name, runs) in groups {
        let col = |f: &dyn Fn(&RunData) -> f64| -> Vec<f64> { runs.iter().map(|r| f(r)).collect() };
        let falls = |f: &dyn Fn(&RunData) -> Option<&Replayed>| -> String {
            let (fell, all) = runs
                .iter()
                .filter_map(|r| f(r))
                .fold((0, 0), |(a, b), p| (a + p.falls(), b + p.replays.len()));
            if all == 0 {
                "-".into()
            } else {
                format!("{fell} of {all}")
            }
        };
        let gain: Vec<f64> = runs
            .iter()
            .filter_map(|r| learning_gain(&r.records))
            .collect();
        writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            runs.len(),
            cell(&col(&|r| r.p1.fitness()), 2),
            cell(
                &col(&|r| r.p3.as_ref().map_or(f64::NAN, Replayed::fitness)),
                2
            ),
            cell(&col(&|r| r.p1.delta_mm()), 1),
            falls(&|r| Some(&r.p1)),
            falls(&|r| r.p3.as_ref()),
            cell(&col(&RunData::early_mean), 2),
            cell(&col(&RunData::late_mean), 2),
            cell(&gain, 1),
        )?;
    }
    Ok(())
}

/// Table 2: each run's P1, beside the paper's.
pub(super) fn write_table2(md: &mut String, data: &[RunData]) -> anyhow::Result<()> {
    writeln!(md, "\n## Table 2: the best parameters (P1)\n")?;
    writeln!(
        md,
        "| run | h, mm | kp1 | kv1 | kp2 | kv2 | observed fitness | replayed fitness |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    for r in data {
        let x = r.p1.merit.x();
        writeln!(
            md,
            "| {} (seed {}) | {:.1} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2}% | {}% |",
            r.name,
            r.seed,
            x[0],
            x[1],
            x[2],
            x[3],
            x[4],
            r.best.p1.fitness_pct,
            num(r.p1.fitness(), 2)
        )?;
    }
    writeln!(
        md,
        "\nThe paper's Table 2 (Red_P1 = Min_P1): h = 78.0 mm, kp1 = -0.083, kv1 = 0.172, kp2 = 0.486, kv2 = -0.052.\n"
    )?;
    Ok(())
}

/// Format a number or "-" when it is not finite.
pub(super) fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".to_string()
    }
}

/// "median [min, max]" of the finite values, or "-".
pub(super) fn cell(v: &[f64], digits: usize) -> String {
    let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return "-".into();
    }
    let (lo, hi) = spread(&finite);
    format!(
        "{} [{}, {}]",
        num(median(&finite), digits),
        num(lo, digits),
        num(hi, digits)
    )
}
