//! The report's figures (PNG): Fig. 2 (fitness per trial) and the cumulative wear beside it,
//! Fig. 3 (joint angles) and Fig. 4 (CoG height) of each schedule's median run; their colours,
//! names, font and legend.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{anyhow, bail};
use plotters::coord::CoordTranslate;
use plotters::prelude::*;

use super::tables::num;
use super::{Replay, RunData};
use crate::stats::{median, spread};
use crate::wear::WearRow;

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The colour of a schedule: the paper's green for no support, then blue and red.
pub(super) fn colour_of(name: &str, index: usize) -> RGBColor {
    match name {
        "minimum-support" => COLOURS[0],
        "reducing-support" => COLOURS[1],
        "no-support" => COLOURS[2],
        _ => COLOURS[(3 + index) % COLOURS.len()],
    }
}

/// The short name of a schedule (Red, Min, No; others as they are).
pub(super) fn short(name: &str) -> String {
    match name {
        "minimum-support" => "Min".into(),
        "reducing-support" => "Red".into(),
        "no-support" => "No".into(),
        other => other.into(),
    }
}

/// The figures' font, in the binary: DejaVu Sans (Bitstream Vera licence, beside it in
/// `slimdog/assets/DejaVuSans.LICENSE`), so that no system package is needed.
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Make the embedded font the figures' "sans-serif".
pub(super) fn register_font() -> anyhow::Result<()> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("slimdog report: the embedded font did not load"))
}

/// A drawing error, as an error of the report.
fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing a figure: {e:?}")
}

/// The legend's mark of a series: a short line of its colour.
fn legend_mark(colour: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
}

/// The legend of a chart's labelled series: at `position`, on a white box with a black
/// border, in `font_size`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_size: f64,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", font_size))
        .draw()
        .map_err(pe)
}

/// Fig. 2: fitness per trial, P1/P2/P3 marked; a group of seeds as its median and min-max band.
fn fig2(path: &Path, groups: &BTreeMap<String, Vec<&RunData>>) -> anyhow::Result<()> {
    let n = groups
        .values()
        .flatten()
        .map(|r| r.records.len())
        .max()
        .unwrap_or(1)
        .max(2);
    let root = BitMapBackend::new(path, (1100, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Fig. 2: fitness per trial", ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5f64..n as f64 + 4.5, 0f64..100f64)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("trial")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_desc("fitness (% of the weight carried by the robot)")
        .draw()
        .map_err(pe)?;
    for (gi, (name, runs)) in groups.iter().enumerate() {
        let colour = colour_of(name, gi);
        let len = runs.iter().map(|r| r.records.len()).min().unwrap_or(0);
        let column =
            |i: usize| -> Vec<f64> { runs.iter().map(|r| r.records[i].fitness_pct).collect() };
        let (line, band) = median_and_band(len, &column);
        if runs.len() > 1 {
            chart
                .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15))))
                .map_err(pe)?;
        }
        let label = if runs.len() > 1 {
            format!("{name} (median of {} seeds, band: min-max)", runs.len())
        } else {
            name.clone()
        };
        chart
            .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))
            .map_err(pe)?
            .label(label)
            .legend(legend_mark(colour));
        chart
            .draw_series(line.iter().map(|p| Circle::new(*p, 2, colour.filled())))
            .map_err(pe)?;
        // P1, P2, P3 of the group's median run (by P1).
        if let Some(r) = median_run(runs) {
            let marks = [
                Some(("P1", &r.best.p1, 0)),
                Some(("P2", &r.best.p2, 1)),
                r.best.p3.as_ref().map(|p| ("P3", p, 2)),
            ];
            for (label, m, k) in marks.into_iter().flatten() {
                let p = ((m.trial + 1) as f64, m.fitness_pct);
                let text = format!("{}_{label}", short(name));
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at(p)
                            + TriangleMarker::new((0, 0), 7, colour.filled())
                            + Text::new(text, (6, -16 - 14 * k), ("sans-serif", 14)),
                    ))
                    .map_err(pe)?;
            }
        }
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 15.0)?;
    root.present().map_err(pe)?;
    Ok(())
}

/// A schedule's curves of cumulative wear: its name, its colour, and each run's running sum.
type Curves = (String, RGBColor, Vec<Vec<f64>>);

/// Per schedule, each run's running sum of `pick` over its trials.
fn cumulative_curves(
    groups: &BTreeMap<String, Vec<&RunData>>,
    pick: fn(&WearRow) -> f64,
) -> Vec<Curves> {
    groups
        .iter()
        .enumerate()
        .map(|(gi, (name, runs))| {
            let cums = runs
                .iter()
                .map(|r| {
                    r.wear
                        .iter()
                        .scan(0.0, |acc, w| {
                            *acc += pick(w);
                            Some(*acc)
                        })
                        .collect()
                })
                .collect();
            (name.clone(), colour_of(name, gi), cums)
        })
        .collect()
}

/// Beside Fig. 2: the cumulative wear over the trials, the median run of each schedule per
/// trial with the min-max band: the impact impulse on the robot (feet and other parts) and
/// the falls.
fn fig2_wear(path: &Path, groups: &BTreeMap<String, Vec<&RunData>>) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1100, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let (top, bottom) = root.split_vertically(380);
    type Pick = fn(&WearRow) -> f64;
    let panels: [(&str, &str, Pick); 2] = [
        (
            "Cumulative impact impulse on the robot (feet and other parts)",
            "N·s",
            |w| {
                w.truth
                    .as_ref()
                    .map_or(0.0, |t| t.foot_impact_sum_n_s + t.link_impact_sum_n_s)
            },
        ),
        ("Cumulative falls", "falls", |w| {
            w.truth.as_ref().map_or(0.0, |t| f64::from(t.falls))
        }),
    ];
    for (area, (caption, unit, pick)) in [top, bottom].iter().zip(panels) {
        let curves = cumulative_curves(groups, pick);
        let n = curves
            .iter()
            .flat_map(|c| c.2.iter().map(Vec::len))
            .max()
            .unwrap_or(1)
            .max(2);
        let top_y = curves
            .iter()
            .flat_map(|c| c.2.iter().flatten())
            .fold(1.0f64, |a, b| a.max(*b))
            * 1.05;
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5f64..n as f64 + 0.5, 0f64..top_y)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("trial")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_desc(unit)
            .draw()
            .map_err(pe)?;
        for (name, colour, cums) in &curves {
            let len = cums.iter().map(Vec::len).min().unwrap_or(0);
            let column = |i: usize| -> Vec<f64> { cums.iter().map(|c| c[i]).collect() };
            let (line, band) = median_and_band(len, &column);
            if cums.len() > 1 {
                chart
                    .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15))))
                    .map_err(pe)?;
            }
            let colour = *colour;
            chart
                .draw_series(LineSeries::new(line, colour.stroke_width(2)))
                .map_err(pe)?
                .label(format!("{name} (median of {}, band: min-max)", cums.len()))
                .legend(legend_mark(colour));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 14.0)?;
    }
    root.present().map_err(pe)?;
    Ok(())
}

/// Points of a chart, (trial, value).
type Points = Vec<(f64, f64)>;

/// Over trials 1..=len, where `column(i)` holds the runs' values of trial i + 1: the median line
/// and the min-max band (its upper edge forwards, its lower edge back, a closed polygon).
fn median_and_band(len: usize, column: &dyn Fn(usize) -> Vec<f64>) -> (Points, Points) {
    let x = |i: usize| (i + 1) as f64;
    let line = (0..len).map(|i| (x(i), median(&column(i)))).collect();
    let mut band: Vec<(f64, f64)> = (0..len).map(|i| (x(i), spread(&column(i)).1)).collect();
    band.extend((0..len).rev().map(|i| (x(i), spread(&column(i)).0)));
    (line, band)
}

/// The run of a group whose replayed P1 fitness is the median (the lower middle of an even
/// count).
pub(super) fn median_run<'a>(runs: &[&'a RunData]) -> Option<&'a RunData> {
    let mut sorted: Vec<&RunData> = runs.to_vec();
    sorted.sort_by(|a, b| a.p1.fitness().total_cmp(&b.p1.fitness()));
    sorted.get((sorted.len().saturating_sub(1)) / 2).copied()
}

/// Draw one time series per shown run into `area`.
fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    shown: &[(String, RGBColor, &Replay)],
    series: &dyn Fn(&Replay) -> Vec<f64>,
    legend: &dyn Fn(&str, &Replay) -> String,
) -> anyhow::Result<()> {
    let t_max = shown
        .iter()
        .filter_map(|(_, _, r)| r.t_s.last().copied())
        .fold(1.0, f64::max);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, r) in shown {
        let (a, b) = spread(&series(r));
        lo = lo.min(a);
        hi = hi.max(b);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        bail!("slimdog report: no data for {caption}");
    }
    let pad = ((hi - lo) * 0.15).max(1e-3);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(65)
        .build_cartesian_2d(0f64..t_max, (lo - pad)..(hi + pad * 2.0))
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("time in the trot, s")
        .y_desc(y_desc)
        .draw()
        .map_err(pe)?;
    for (label, colour, r) in shown {
        let colour = *colour;
        let ys = series(r);
        chart
            .draw_series(LineSeries::new(
                r.t_s.iter().copied().zip(ys),
                colour.stroke_width(2),
            ))
            .map_err(pe)?
            .label(legend(label, r))
            .legend(legend_mark(colour));
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 14.0)?;
    Ok(())
}

/// A replay shown in Fig. 3 and 4: its legend label, its colour, the replay.
type Shown<'a> = (String, RGBColor, &'a Replay);

/// Fig. 3 and 4 show each schedule's median run (by replayed P1 fitness), its first upright
/// replay, as the paper shows one run each.
fn shown_replays<'a>(groups: &BTreeMap<String, Vec<&'a RunData>>) -> Vec<Shown<'a>> {
    groups
        .iter()
        .enumerate()
        .filter_map(|(gi, (name, runs))| {
            let r = median_run(runs)?;
            let rep = r.p1.upright().next()?;
            Some((
                format!("{}_P1 (seed {})", short(name), r.seed),
                colour_of(name, gi),
                rep,
            ))
        })
        .collect()
}

/// Draw the figures into `out`; their lines of report.md (a figure, or why it is not drawn).
pub(super) fn draw_figures(
    out: &Path,
    data: &[RunData],
    groups: &BTreeMap<String, Vec<&RunData>>,
) -> anyhow::Result<Vec<String>> {
    let shown = shown_replays(groups);
    fig2(&out.join("fig2-fitness.png"), groups)?;
    let mut figures = vec!["![Fig. 2](fig2-fitness.png)".to_string()];
    if data
        .iter()
        .any(|r| r.wear.iter().any(|w| w.truth.is_some()))
    {
        fig2_wear(&out.join("fig2-wear.png"), groups)?;
        figures.push("![Cumulative wear beside Fig. 2](fig2-wear.png)".to_string());
    }
    if shown.is_empty() {
        figures.push("Fig. 3 and 4 are not drawn: every replay of P1 fell.".to_string());
    } else {
        fig3(&out.join("fig3-joint-angles.png"), &shown)?;
        fig4(&out.join("fig4-cog-height.png"), &shown)?;
        figures.push("![Fig. 3](fig3-joint-angles.png)".into());
        figures.push("![Fig. 4](fig4-cog-height.png)".into());
    }
    Ok(figures)
}

/// Fig. 3: the front-left hip and knee angles of the shown replays.
fn fig3(path: &Path, shown: &[Shown<'_>]) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1100, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let (top, bottom) = root.split_vertically(380);
    time_panel(
        &top,
        "Fig. 3a: front-left hip pitch over the trot of a replay of P1",
        "hip pitch, deg",
        shown,
        &|t| t.hip_deg.clone(),
        &|l, t| {
            format!(
                "{l}: period {} s",
                num(t.hip_period_s.unwrap_or(f64::NAN), 2)
            )
        },
    )?;
    time_panel(
        &bottom,
        "Fig. 3b: front-left knee over the trot of a replay of P1",
        "knee, deg",
        shown,
        &|t| t.knee_deg.clone(),
        &|l, t| {
            format!(
                "{l}: period {} s",
                num(t.knee_period_s.unwrap_or(f64::NAN), 2)
            )
        },
    )?;
    root.present().map_err(pe)?;
    Ok(())
}

/// Fig. 4: the CoG height of the shown replays.
fn fig4(path: &Path, shown: &[Shown<'_>]) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1100, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    time_panel(
        &root,
        "Fig. 4: height of the centre of gravity over the trot of a replay of P1",
        "CoG height, mm",
        shown,
        &|t| t.cog_m.iter().map(|m| m * 1000.0).collect(),
        &|l, t| {
            format!(
                "{l}: Delta {:.1} mm, lowest up_z {:.2}",
                t.delta_mm(),
                t.min_up_z
            )
        },
    )?;
    root.present().map_err(pe)?;
    Ok(())
}
