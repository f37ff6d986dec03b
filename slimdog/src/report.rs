//! `slimdog replay` (one parameter set, with ground truth) and `slimdog report` (the paper's
//! Fig. 2-4 and Table 2 for run directories, as PNG figures and report.md).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow, bail};
use plotters::prelude::*;
use slimdog_config::{ExperimentConfig, RobotConfig, Support};
use slimdog_optimizer::journal::TrialRecord;

use crate::run::{FixedRun, Mode, RunArgs, read_journal};

/// What `slimdog replay` was asked.
#[derive(Debug)]
pub struct ReplayRequest<'a> {
    /// best.toml of a run.
    pub best: &'a Path,
    /// p1, p2 or p3.
    pub params: &'a str,
    /// Support, cm, or "none"; None: the experiment's final support.
    pub support: Option<&'a str>,
    /// Trot time, s.
    pub seconds: Option<f64>,
    /// Run directory.
    pub out: Option<PathBuf>,
    /// Experiment file for the timing.
    pub experiment: Option<&'a Path>,
    /// Robot description path.
    pub robot: Option<PathBuf>,
    /// The robot.
    pub robot_cfg: &'a RobotConfig,
    /// Simulator seed.
    pub seed: Option<u64>,
    /// No recording.
    pub no_viewer: bool,
}

/// One of best.toml's parameter sets.
#[derive(Debug, Clone, PartialEq)]
pub struct Merit {
    /// Its trial.
    pub trial: u32,
    /// Its fitness, %.
    pub fitness_pct: f64,
    /// h (mm), kp1, kv1, kp2, kv2.
    pub x: [f64; 5],
}

pub(crate) fn merit(table: &toml::Table, key: &str, file: &Path) -> anyhow::Result<Option<Merit>> {
    let Some(m) = table.get(key) else {
        return Ok(None);
    };
    let num = |k: &str| -> anyhow::Result<f64> {
        m.get(k)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .with_context(|| format!("{}: [{key}] has no number {k}", file.display()))
    };
    Ok(Some(Merit {
        trial: num("trial")? as u32,
        fitness_pct: num("fitness_pct")?,
        x: [
            num("h_mm")?,
            num("kp1")?,
            num("kv1")?,
            num("kp2")?,
            num("kv2")?,
        ],
    }))
}

pub(crate) fn read_best(file: &Path) -> anyhow::Result<toml::Table> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    toml::from_str(&text).with_context(|| format!("{} is not a best.toml", file.display()))
}

/// The experiment a run directory ran (its copy; older runs kept it under its own name).
fn run_experiment(
    dir: &Path,
    name: &str,
    robot: &RobotConfig,
) -> anyhow::Result<(String, ExperimentConfig)> {
    for candidate in [
        dir.join("experiment.toml"),
        dir.join(format!("{name}.toml")),
    ] {
        if candidate.exists() {
            let text = std::fs::read_to_string(&candidate)
                .with_context(|| format!("reading {}", candidate.display()))?;
            let e = ExperimentConfig::from_toml_str(&candidate, &text, robot)?;
            return Ok((text, e));
        }
    }
    let e = ExperimentConfig::embedded(name, robot).with_context(|| {
        format!(
            "{}: no experiment.toml and no shipped experiment {name}",
            dir.display()
        )
    })??;
    let text = slimdog_config::embedded_experiment_text(name)
        .unwrap_or_default()
        .to_string();
    Ok((text, e))
}

/// The run arguments of a replay.
pub fn replay_args(r: &ReplayRequest<'_>) -> anyhow::Result<RunArgs> {
    let best = read_best(r.best)?;
    let params = match r.params {
        "p1" | "p2" | "p3" => r.params,
        other => bail!("slimdog replay: --params is p1, p2 or p3, not {other:?}"),
    };
    let m = merit(&best, params, r.best)?
        .with_context(|| format!("{} has no [{params}]", r.best.display()))?;
    let name = best
        .get("experiment")
        .and_then(toml::Value::as_str)
        .unwrap_or_default()
        .to_string();
    let run_dir = r.best.parent().unwrap_or(Path::new("."));
    let text = match r.experiment {
        Some(p) => {
            ExperimentConfig::load(p, r.robot_cfg)?;
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => run_experiment(run_dir, &name, r.robot_cfg)?.0,
    };
    if let Some(s) = r.support
        && s != "none"
        && !s.parse::<f64>().is_ok_and(|v| v.is_finite() && v > 0.0)
    {
        bail!("slimdog replay: --support {s:?} is neither a height in cm nor \"none\"");
    }
    if let Some(t) = r.seconds
        && !(t.is_finite() && t > 0.0)
    {
        bail!("slimdog replay: --seconds {t} is not a positive time");
    }
    let out = r
        .out
        .clone()
        .unwrap_or_else(|| run_dir.join(format!("replay-{params}")));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let experiment = out.join("experiment.toml");
    std::fs::write(&experiment, text)
        .with_context(|| format!("writing {}", experiment.display()))?;
    Ok(RunArgs {
        experiment,
        robot: r.robot.clone(),
        out,
        seed: r.seed,
        trials: None,
        trot_seconds: r.seconds,
        no_viewer: r.no_viewer,
        mode: Mode::Lockstep,
        serial: None,
        fixed: Some(FixedRun {
            x: m.x,
            support: r.support.map(str::to_string),
        }),
        truth_csv: true,
        pin: false,
    })
}

/// The trot of a replay, from the simulator's ground truth.
#[derive(Debug, Clone)]
struct Trot {
    /// Time since the trot began, s.
    t_s: Vec<f64>,
    /// Front-left hip pitch, deg.
    hip_deg: Vec<f64>,
    /// Front-left knee, deg.
    knee_deg: Vec<f64>,
    /// Centre-of-gravity height, m.
    cog_m: Vec<f64>,
    /// The replay's fitness, %.
    fitness_pct: f64,
}

impl Trot {
    /// max - min of the CoG height, mm (the paper's "Delta").
    fn delta_mm(&self) -> f64 {
        let max = self.cog_m.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = self.cog_m.iter().copied().fold(f64::INFINITY, f64::min);
        (max - min) * 1000.0
    }
}

fn read_trot(dir: &Path) -> anyhow::Result<Trot> {
    let records = read_journal(dir);
    let r = records
        .first()
        .with_context(|| format!("{}: the replay journaled no trial", dir.display()))?;
    let [t0, t1] = r.figures.trot_device_time_us;
    if t1 <= t0 {
        bail!("{}: the replay's journal has no trot times", dir.display());
    }
    let path = dir.join("ground_truth.csv");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut trot = Trot {
        t_s: Vec::new(),
        hip_deg: Vec::new(),
        knee_deg: Vec::new(),
        cog_m: Vec::new(),
        fitness_pct: r.y,
    };
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}: not a row of numbers", path.display(), i + 1))?;
        if v.len() < 23 {
            bail!(
                "{}:{}: {} columns, 23 expected",
                path.display(),
                i + 1,
                v.len()
            );
        }
        let t = v[0] as u64;
        if (t0..=t1).contains(&t) {
            trot.t_s.push((t - t0) as f64 / 1e6);
            trot.cog_m.push(v[1]);
            trot.hip_deg.push(v[12].to_degrees());
            trot.knee_deg.push(v[13].to_degrees());
        }
    }
    if trot.t_s.is_empty() {
        bail!("{}: no ground truth inside the trot", path.display());
    }
    Ok(trot)
}

/// One run directory, read.
#[derive(Debug)]
struct RunData {
    dir: PathBuf,
    name: String,
    seed: u64,
    records: Vec<TrialRecord>,
    p1: Merit,
    p2: Merit,
    p3: Option<Merit>,
    final_support: String,
    trot: Trot,
}

/// The median of the finite values of `v` (NaN when none).
fn median(v: &[f64]) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    slimdog_optimizer::bench::median(&mut v)
}

/// How much a run learned: the mean fitness of the last third of its search trials minus that
/// of the first sixth, points (for 60 trials: trials 41-60 against 1-10). None below 6 trials.
fn learning_gain(records: &[TrialRecord]) -> Option<f64> {
    let y: Vec<f64> = records
        .iter()
        .filter(|r| r.kind == "search")
        .map(|r| r.y)
        .collect();
    let n = y.len();
    if n < 6 {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    Some(mean(&y[n - n / 3..]) - mean(&y[..n / 6]))
}

fn spread(v: &[f64]) -> (f64, f64) {
    v.iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
}

/// Replay p1 of `dir` for the experiment's trot time at its final support (once).
fn ensure_replay(dir: &Path, seed: u64, robot: Option<&Path>) -> anyhow::Result<PathBuf> {
    let out = dir.join("replay-p1");
    let done = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|s| s["complete"] == true);
    if done && out.join("ground_truth.csv").exists() {
        return Ok(out);
    }
    eprintln!(
        "slimdog report: replaying the best parameters of {} (15 s trot) for Fig. 3 and 4",
        dir.display()
    );
    let exe = std::env::current_exe().context("slimdog: cannot find its own executable")?;
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("replay")
        .arg(dir.join("best.toml"))
        .args([
            "--params",
            "p1",
            "--no-viewer",
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(&out);
    if let Some(robot) = robot {
        // The robot the run was made with.
        cmd.arg("--robot").arg(robot);
    }
    let status = cmd
        .status()
        .context("slimdog report: cannot start slimdog replay")?;
    if !status.success() {
        bail!(
            "slimdog report: the replay of {} failed ({status}); its logs are in {}",
            dir.display(),
            out.join("logs").display()
        );
    }
    Ok(out)
}

fn load_run(dir: &Path) -> anyhow::Result<RunData> {
    // The robot the run was made with (run.json), else the shipped one.
    let robot_path = RunArgs::load(dir).ok().and_then(|a| a.robot);
    let robot = &RobotConfig::load_or_default(robot_path.as_deref())?;
    let best_path = dir.join("best.toml");
    let best = read_best(&best_path)
        .with_context(|| format!("{} is not a finished run (no best.toml)", dir.display()))?;
    let name = best
        .get("experiment")
        .and_then(toml::Value::as_str)
        .unwrap_or("?")
        .to_string();
    let summary: serde_json::Value = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let seed = summary["seed"]
        .as_u64()
        .or_else(|| {
            best.get("seed")
                .and_then(toml::Value::as_integer)
                .map(|s| s as u64)
        })
        .unwrap_or(0);
    let p1 = merit(&best, "p1", &best_path)?
        .with_context(|| format!("{}: no [p1]", best_path.display()))?;
    let p2 = merit(&best, "p2", &best_path)?
        .with_context(|| format!("{}: no [p2]", best_path.display()))?;
    let p3 = merit(&best, "p3", &best_path)?;
    let (_, experiment) = run_experiment(dir, &name, robot)?;
    let final_support = match experiment.final_support() {
        Some(Support::Height(cm)) => format!("{cm} cm"),
        _ => "none".to_string(),
    };
    let replay = ensure_replay(dir, seed, robot_path.as_deref())?;
    let trot = read_trot(&replay)?;
    Ok(RunData {
        dir: dir.to_path_buf(),
        name,
        seed,
        records: read_journal(dir),
        p1,
        p2,
        p3,
        final_support,
        trot,
    })
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The colour of a schedule: the paper's green for no support, then blue and red.
fn colour_of(name: &str, index: usize) -> RGBColor {
    match name {
        "minimum-support" => COLOURS[0],
        "reducing-support" => COLOURS[1],
        "no-support" => COLOURS[2],
        _ => COLOURS[(3 + index) % COLOURS.len()],
    }
}

fn short(name: &str) -> String {
    match name {
        "minimum-support" => "Min".into(),
        "reducing-support" => "Red".into(),
        "no-support" => "No".into(),
        other => other.into(),
    }
}

/// Register a TrueType font for the figures' text: `SLIMDOG_FONT`, or a usual system path.
fn register_font() -> anyhow::Result<PathBuf> {
    let mut candidates: Vec<PathBuf> = std::env::var_os("SLIMDOG_FONT")
        .map(PathBuf::from)
        .into_iter()
        .collect();
    candidates.extend(
        [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            "/Library/Fonts/Arial.ttf",
        ]
        .map(PathBuf::from),
    );
    for path in candidates {
        if let Ok(bytes) = std::fs::read(&path) {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return Ok(path);
            }
        }
    }
    bail!(
        "slimdog report: no TrueType font for the figures' text: install one (Debian: apt install fonts-dejavu-core) or set SLIMDOG_FONT to a .ttf file"
    )
}

fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing a figure: {e:?}")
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
        let column = |i: usize| -> Vec<f64> { runs.iter().map(|r| r.records[i].y).collect() };
        if runs.len() > 1 {
            let mut band: Vec<(f64, f64)> = (0..len)
                .map(|i| ((i + 1) as f64, spread(&column(i)).1))
                .collect();
            band.extend(
                (0..len)
                    .rev()
                    .map(|i| ((i + 1) as f64, spread(&column(i)).0)),
            );
            chart
                .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15))))
                .map_err(pe)?;
        }
        let line: Vec<(f64, f64)> = (0..len)
            .map(|i| ((i + 1) as f64, median(&column(i))))
            .collect();
        let label = if runs.len() > 1 {
            format!("{name} (median of {} seeds, band: min-max)", runs.len())
        } else {
            name.clone()
        };
        chart
            .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))
            .map_err(pe)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(line.iter().map(|p| Circle::new(*p, 2, colour.filled())))
            .map_err(pe)?;
        // P1, P2, P3 of the group's median run (by P1).
        if let Some(r) = median_run(runs) {
            let marks = [
                Some(("P1", &r.p1, 0)),
                Some(("P2", &r.p2, 1)),
                r.p3.as_ref().map(|p| ("P3", p, 2)),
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
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(())
}

/// The run of a group whose P1 fitness is the median (the lower middle of an even count).
fn median_run<'a>(runs: &[&'a RunData]) -> Option<&'a RunData> {
    let mut sorted: Vec<&RunData> = runs.to_vec();
    sorted.sort_by(|a, b| a.p1.fitness_pct.total_cmp(&b.p1.fitness_pct));
    sorted.get((sorted.len().saturating_sub(1)) / 2).copied()
}

/// Draw one time series per shown run into `area`.
fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    shown: &[(String, RGBColor, &RunData)],
    series: &dyn Fn(&Trot) -> Vec<f64>,
    legend: &dyn Fn(&str, &Trot) -> String,
) -> anyhow::Result<()> {
    let t_max = shown
        .iter()
        .filter_map(|(_, _, r)| r.trot.t_s.last().copied())
        .fold(1.0, f64::max);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, r) in shown {
        let (a, b) = spread(&series(&r.trot));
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
        let ys = series(&r.trot);
        chart
            .draw_series(LineSeries::new(
                r.trot.t_s.iter().copied().zip(ys),
                colour.stroke_width(2),
            ))
            .map_err(pe)?
            .label(legend(label, &r.trot))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(pe)?;
    Ok(())
}

/// Write the report of `runs` into `out`.
pub fn report(runs: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let font = register_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let data: Vec<RunData> = runs
        .iter()
        .map(|d| load_run(d).with_context(|| format!("slimdog report: {}", d.display())))
        .collect::<anyhow::Result<_>>()?;
    let mut groups: BTreeMap<String, Vec<&RunData>> = BTreeMap::new();
    for r in &data {
        groups.entry(r.name.clone()).or_default().push(r);
    }
    // Fig. 3 and 4 show each schedule's median run (by P1), as the paper shows one run each.
    let shown: Vec<(String, RGBColor, &RunData)> = groups
        .iter()
        .enumerate()
        .filter_map(|(gi, (name, runs))| {
            median_run(runs).map(|r| {
                (
                    format!("{}_P1 (seed {})", short(name), r.seed),
                    colour_of(name, gi),
                    r,
                )
            })
        })
        .collect();

    fig2(&out.join("fig2-fitness.png"), &groups)?;
    {
        let path = out.join("fig3-joint-angles.png");
        let root = BitMapBackend::new(&path, (1100, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let (top, bottom) = root.split_vertically(380);
        time_panel(
            &top,
            "Fig. 3a: front-left hip pitch over the 15 s trot of P1",
            "hip pitch, deg",
            &shown,
            &|t| t.hip_deg.clone(),
            &|l, _| l.to_string(),
        )?;
        time_panel(
            &bottom,
            "Fig. 3b: front-left knee over the 15 s trot of P1",
            "knee, deg",
            &shown,
            &|t| t.knee_deg.clone(),
            &|l, _| l.to_string(),
        )?;
        root.present().map_err(pe)?;
    }
    {
        let path = out.join("fig4-cog-height.png");
        let root = BitMapBackend::new(&path, (1100, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        time_panel(
            &root,
            "Fig. 4: height of the centre of gravity over the 15 s trot of P1",
            "CoG height, mm",
            &shown,
            &|t| t.cog_m.iter().map(|m| m * 1000.0).collect(),
            &|l, t| format!("{l}: Delta {:.1} mm", t.delta_mm()),
        )?;
        root.present().map_err(pe)?;
    }

    let mut md = String::new();
    writeln!(md, "# slimdog report\n")?;
    writeln!(
        md,
        "Runs: {}. Figures drawn with the font {}. Fig. 3 and 4 come from a 15 s replay of each shown run's P1 parameters at its experiment's final support, cut to the trot, from the simulator's ground truth (`replay-p1/ground_truth.csv` in each run directory).\n",
        data.len(),
        font.display()
    )?;
    writeln!(md, "## Runs\n")?;
    writeln!(
        md,
        "| run | experiment | seed | trials | P1 fitness (trial) | P2 fitness (trial) | P3 fitness | replay of P1 | Delta, mm |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|")?;
    for r in &data {
        writeln!(
            md,
            "| {} | {} | {} | {} | {:.2}% ({}) | {:.2}% ({}) | {} | {:.2}% at {} | {:.1} |",
            r.dir.display(),
            r.name,
            r.seed,
            r.records.len(),
            r.p1.fitness_pct,
            r.p1.trial + 1,
            r.p2.fitness_pct,
            r.p2.trial + 1,
            r.p3.as_ref()
                .map_or("-".to_string(), |p| format!("{:.2}%", p.fitness_pct)),
            r.trot.fitness_pct,
            r.final_support,
            r.trot.delta_mm()
        )?;
    }
    writeln!(md, "\n## Per schedule (median, and min-max over seeds)\n")?;
    writeln!(
        md,
        "Learning gain: the mean fitness of a run's last third of search trials minus that of its first sixth (for 60 trials: trials 41-60 against 1-10), points.\n"
    )?;
    writeln!(
        md,
        "| experiment | seeds | best fitness P1, % | P2, % | P3, % | Delta, mm | learning gain, points |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    // (name, median P1, median Delta, P1 range, Delta range)
    type Range = (f64, f64);
    let mut medians: Vec<(String, f64, f64, Range, Range)> = Vec::new();
    for (name, runs) in &groups {
        let p1: Vec<f64> = runs.iter().map(|r| r.p1.fitness_pct).collect();
        let p2: Vec<f64> = runs.iter().map(|r| r.p2.fitness_pct).collect();
        let p3: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.p3.as_ref().map(|p| p.fitness_pct))
            .collect();
        let delta: Vec<f64> = runs.iter().map(|r| r.trot.delta_mm()).collect();
        let gain: Vec<f64> = runs
            .iter()
            .filter_map(|r| learning_gain(&r.records))
            .collect();
        let cell = |v: &[f64], digits: usize| -> String {
            if v.is_empty() {
                return "-".into();
            }
            let (lo, hi) = spread(v);
            format!("{:.d$} [{:.d$}-{:.d$}]", median(v), lo, hi, d = digits)
        };
        writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            runs.len(),
            cell(&p1, 2),
            cell(&p2, 2),
            cell(&p3, 2),
            cell(&delta, 1),
            cell(&gain, 1)
        )?;
        medians.push((
            name.clone(),
            median(&p1),
            median(&delta),
            spread(&p1),
            spread(&delta),
        ));
    }
    writeln!(md, "\n## Table 2: the best parameters (P1)\n")?;
    writeln!(md, "| run | h, mm | kp1 | kv1 | kp2 | kv2 | fitness |")?;
    writeln!(md, "|---|---|---|---|---|---|---|")?;
    for r in &data {
        let x = r.p1.x;
        writeln!(
            md,
            "| {} (seed {}) | {:.1} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2}% |",
            r.name, r.seed, x[0], x[1], x[2], x[3], x[4], r.p1.fitness_pct
        )?;
    }
    writeln!(
        md,
        "\nThe paper's Table 2 (Red_P1 = Min_P1): h = 78.0 mm, kp1 = -0.083, kv1 = 0.172, kp2 = 0.486, kv2 = -0.052.\n"
    )?;
    writeln!(md, "## The paper's claim\n")?;
    let get = |n: &str| medians.iter().find(|m| m.0 == n);
    let overlap = |a: (f64, f64), b: (f64, f64)| {
        if a.0 <= b.1 && b.0 <= a.1 {
            " (but the min-max ranges over seeds overlap)"
        } else {
            ""
        }
    };
    let yes = |b: bool| if b { "yes" } else { "no" };
    match (
        get("reducing-support"),
        get("minimum-support"),
        get("no-support"),
    ) {
        (Some(red), Some(min), no) => {
            writeln!(
                md,
                "- Reducing support learns a more stable gait (smaller median Delta) than minimum support: {} ({:.1} mm against {:.1} mm){}.",
                yes(red.2 < min.2),
                red.2,
                min.2,
                overlap(red.4, min.4)
            )?;
            writeln!(
                md,
                "- Its median best fitness is higher: {} ({:.2}% against {:.2}%){}.",
                yes(red.1 > min.1),
                red.1,
                min.1,
                overlap(red.3, min.3)
            )?;
            if let Some(no) = no {
                let both_overlap = |a: Range, b: Range, c: Range| {
                    if overlap(a, c).is_empty() && overlap(b, c).is_empty() {
                        ""
                    } else {
                        " (ranges overlap)"
                    }
                };
                writeln!(
                    md,
                    "- Both beat no support (median fitness {:.2}%, Delta {:.1} mm) in best fitness: {}{}; in Delta: {}{}.",
                    no.1,
                    no.2,
                    yes(red.1 > no.1 && min.1 > no.1),
                    both_overlap(red.3, min.3, no.3),
                    yes(red.2 < no.2 && min.2 < no.2),
                    both_overlap(red.4, min.4, no.4)
                )?;
            }
        }
        _ => writeln!(
            md,
            "Give runs of both minimum-support and reducing-support to judge it."
        )?,
    }
    writeln!(md, "\n## Figures\n")?;
    writeln!(md, "![Fig. 2](fig2-fitness.png)\n")?;
    writeln!(md, "![Fig. 3](fig3-joint-angles.png)\n")?;
    writeln!(md, "![Fig. 4](fig4-cog-height.png)")?;
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "slimdog report: {} and three figures written",
        path.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(kind: &str, y: f64) -> TrialRecord {
        TrialRecord {
            trial: 0,
            kind: kind.to_string(),
            x: vec![0.0; 5],
            support_m: None,
            y,
            figures: Default::default(),
        }
    }

    #[test]
    fn learning_gain_compares_the_last_third_with_the_first_sixth_of_the_search_trials() {
        // 60 search trials: 1-10 score 10, 11-40 score 50, 41-60 score 40; a replay of 90 is
        // not a search trial.
        let mut records: Vec<TrialRecord> = (0..60)
            .map(|i| {
                record(
                    "search",
                    if i < 10 {
                        10.0
                    } else if i < 40 {
                        50.0
                    } else {
                        40.0
                    },
                )
            })
            .collect();
        records.push(record("replay", 90.0));
        assert_eq!(learning_gain(&records), Some(30.0));
        assert_eq!(learning_gain(&records[..5]), None);
    }
}
