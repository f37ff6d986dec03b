//! `slimdog replay` (one parameter set, with ground truth) and `slimdog report` (the paper's
//! Fig. 2-4, Table 2 and claims for run directories, as PNG figures and report.md). The report
//! judges on fresh replays of each run's P1 and P3 (several sensor-noise seeds), compares
//! schedules with a rank test and a bootstrap interval ([`crate::stats`]), and says "not shown"
//! where that is the honest answer.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow, bail};
use plotters::prelude::*;
use slimdog_config::{ExperimentConfig, RobotConfig, Support};
use slimdog_optimizer::daemon::{BestFile, Merit};
use slimdog_sim::truth::read_truth_csv;

use crate::files::{Summary, TrialRow};
use crate::run::{FixedRun, Mode, RunArgs, read_journal};
use crate::stats::{self, median, spread};
use crate::sweep::SweepEntryRecord;
use crate::wear::WearRow;

mod rrd;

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
    let best = BestFile::load(r.best)?;
    let params = match r.params {
        "p1" | "p2" | "p3" => r.params,
        other => bail!("slimdog replay: --params is p1, p2 or p3, not {other:?}"),
    };
    let m = best
        .get(params)
        .with_context(|| format!("{} has no [{params}]", r.best.display()))?;
    let name = best.experiment.clone();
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
    // A replay goes into a new or empty directory: it would overwrite another replay's ground
    // truth, or turn a run directory into a replay.
    if let Ok(mut entries) = std::fs::read_dir(&out)
        && let Some(Ok(first)) = entries.next()
    {
        bail!(
            "slimdog replay: --out {} is not empty (it holds {}, ...): choose another directory",
            out.display(),
            first.file_name().to_string_lossy()
        );
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let experiment = out.join("experiment.toml");
    crate::run::write_atomic(&experiment, text.as_bytes())?;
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
            x: m.x(),
            support: r.support.map(str::to_string),
        }),
        truth_csv: true,
        pin: false,
        // Replays run on the Rust device model (the fast default).
        firmware: None,
        sim_link: Default::default(),
        uncalibrated: false,
    })
}

/// The paper's claims about the period of Red_P1's joint angles (Sec. 4, Fig. 3: "about 3 s")
/// and the tolerance within which a measured period counts as "about" it, s.
const PAPER_PERIOD_S: f64 = 3.0;
const PERIOD_TOLERANCE_S: f64 = 0.5;

/// Red_P1 and Min_P1 count as "the same parameters" (the paper's Table 2 has one row for both)
/// within this distance in the unit cube of the bounds (0.1: a tenth of every range at once,
/// or a third of one range).
const SAME_PARAMS_DISTANCE: f64 = 0.1;

/// A difference between schedules is "shown" when the rank test's two-sided p-value is below
/// this and the bootstrap interval of the difference of medians excludes zero on the claimed
/// side.
const ALPHA: f64 = 0.05;

/// The highest frequency considered for a gait's period, Hz (a trot in place is well below).
const MAX_GAIT_HZ: f64 = 5.0;

/// Joint indices of Fig. 3 in the ground truth (3 * leg + joint; leg 0 front-left; joint 1 the
/// hip pitch, 2 the knee).
const FL_HIP: usize = 1;
const FL_KNEE: usize = 2;

/// One replay of a parameter set, read from its journal and ground truth.
#[derive(Debug, Clone)]
struct Replay {
    /// Its directory.
    dir: PathBuf,
    /// The simulator's seed (sensor noise).
    seed: u64,
    /// Its fitness, %.
    fitness_pct: f64,
    /// The lowest world z of the body's up axis in the trot.
    min_up_z: f64,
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

fn read_replay(dir: &Path, seed: u64, fall_up_z: f64) -> anyhow::Result<Replay> {
    let records = read_journal(dir);
    let r = records
        .first()
        .with_context(|| format!("{}: the replay journaled no trial", dir.display()))?;
    let [t0, t1] = r.figures.trot_device_time_us;
    if t1 <= t0 {
        bail!("{}: the replay's journal has no trot times", dir.display());
    }
    let rows = read_truth_csv(&dir.join("ground_truth.csv"))?;
    let mut rep = Replay {
        dir: dir.to_path_buf(),
        seed,
        fitness_pct: r.y,
        min_up_z: f64::INFINITY,
        fell: false,
        t_s: Vec::new(),
        hip_deg: Vec::new(),
        knee_deg: Vec::new(),
        cog_m: Vec::new(),
        hip_period_s: None,
        knee_period_s: None,
    };
    for row in rows
        .iter()
        .filter(|w| (t0..=t1).contains(&w.device_time_us))
    {
        rep.t_s.push((row.device_time_us - t0) as f64 / 1e6);
        rep.cog_m.push(row.cog_height_m);
        rep.hip_deg.push(row.joint_angles_rad[FL_HIP].to_degrees());
        rep.knee_deg
            .push(row.joint_angles_rad[FL_KNEE].to_degrees());
        rep.min_up_z = rep.min_up_z.min(row.up_z);
    }
    if rep.t_s.len() < 2 {
        bail!("{}: no ground truth inside the trot", dir.display());
    }
    rep.fell = rep.min_up_z < fall_up_z;
    let dt_s = (rep.t_s[rep.t_s.len() - 1] - rep.t_s[0]) / (rep.t_s.len() - 1) as f64;
    rep.hip_period_s = stats::dominant_period_s(&rep.hip_deg, dt_s, MAX_GAIT_HZ);
    rep.knee_period_s = stats::dominant_period_s(&rep.knee_deg, dt_s, MAX_GAIT_HZ);
    Ok(rep)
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

/// One run directory, read.
#[derive(Debug)]
struct RunData {
    dir: PathBuf,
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
    bounds: [[f64; 2]; 5],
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
    fn p1_unit(&self) -> [f64; 5] {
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

/// Where replay `k` of `which` lives: its name carries the parameters, the trot time and the
/// seed, so a replay is reused only for the same request.
fn replay_dir(dir: &Path, which: &str, merit: &Merit, seconds: f64, seed: u64) -> PathBuf {
    let key = format!(
        "{:?}|{}|{}",
        merit.x().map(f64::to_bits),
        seconds.to_bits(),
        seed
    );
    let hash = slimdog_optimizer::identity::fnv1a_hex(&key);
    dir.join("replays")
        .join(format!("{which}-{}-seed{seed}", &hash[..8]))
}

/// Whether `out` holds a finished replay of exactly this request.
fn replay_matches(out: &Path, merit: &Merit, seconds: f64, seed: u64) -> bool {
    let Ok(args) = RunArgs::load(out) else {
        return false;
    };
    crate::run::finished(out)
        && out.join("ground_truth.csv").exists()
        && args.fixed.as_ref().is_some_and(|f| f.x == merit.x())
        && args.trot_seconds == Some(seconds)
        && args.seed == Some(seed)
}

/// Replay `which` of the run in `dir` at its final support for `seconds` with `seed` (unless a
/// matching replay is there).
fn ensure_replay(
    dir: &Path,
    which: &str,
    merit: &Merit,
    seconds: f64,
    seed: u64,
    robot: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let out = replay_dir(dir, which, merit, seconds, seed);
    if replay_matches(&out, merit, seconds, seed) {
        return Ok(out);
    }
    // A matching replay under another name (made by hand, or by an older slimdog) counts too:
    // what it ran is in its own run.json.
    if let Ok(entries) = std::fs::read_dir(dir.join("replays")) {
        let mut found: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| replay_matches(p, merit, seconds, seed))
            .collect();
        found.sort();
        if let Some(p) = found.into_iter().next() {
            return Ok(p);
        }
    }
    // A replay directory of this request that did not finish (interrupted) is a cache entry:
    // it is made again from the start, not resumed (its ground truth would be cut).
    if out.exists() {
        std::fs::remove_dir_all(&out)
            .with_context(|| format!("removing the unfinished replay {}", out.display()))?;
    }
    eprintln!(
        "slimdog report: replaying {} of {} ({seconds} s trot, sensor seed {seed})",
        which.to_uppercase(),
        dir.display()
    );
    let exe = std::env::current_exe().context("slimdog: cannot find its own executable")?;
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("replay")
        .arg(dir.join(BestFile::NAME))
        .args(["--params", which, "--no-viewer", "--seconds"])
        .arg(seconds.to_string())
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--out")
        .arg(&out);
    if let Some(robot) = robot {
        // The robot the run was made with.
        cmd.arg("--robot").arg(robot);
    }
    // The replay (and its simulator and controller) stops when the report is stopped.
    crate::run::die_with_parent(&mut cmd);
    let status = cmd
        .status()
        .context("slimdog report: cannot start slimdog replay")?;
    if !status.success() || !replay_matches(&out, merit, seconds, seed) {
        bail!(
            "the replay of {} in {} failed ({status}); its logs are in {}",
            which.to_uppercase(),
            out.display(),
            out.join("logs").display()
        );
    }
    Ok(out)
}

/// The sensor seeds of a run's replays: the run's seed and the next ones, offset so that no
/// replay shares the noise of the search trials' simulator (seeded with the run's seed).
fn replay_seeds(run_seed: u64, replays: u32) -> Vec<u64> {
    (1..=u64::from(replays))
        .map(|k| run_seed.wrapping_mul(1000).wrapping_add(k))
        .collect()
}

fn load_run(dir: &Path, replays: Option<u32>) -> anyhow::Result<RunData> {
    // The robot the run was made with: its copy in the directory (wherever the directory was
    // moved), else the path run.json names, else the shipped one.
    let copy = dir.join("robot.toml");
    let robot_path = if copy.exists() {
        Some(std::path::absolute(&copy).unwrap_or(copy))
    } else {
        RunArgs::load(dir).ok().and_then(|a| a.robot)
    };
    let robot = &RobotConfig::load_or_default(robot_path.as_deref())?;
    let best = BestFile::load(&dir.join(BestFile::NAME))
        .with_context(|| format!("{} is not a finished run", dir.display()))?;
    let summary = Summary::load(dir).ok();
    let seed = summary.as_ref().map_or(best.seed, |s| s.seed);
    let (_, experiment) = run_experiment(dir, &best.experiment, robot)?;
    let final_support = match experiment.final_support() {
        Some(Support::Height(cm)) => format!("{cm} cm"),
        _ => "none".to_string(),
    };
    let records = TrialRow::load(dir)?;
    if records.is_empty() {
        bail!("{}: its trials.csv holds no trial", dir.display());
    }
    let search = records.iter().filter(|r| r.kind == "search").count() as u32;
    let all = experiment.trial_count();
    let early_trials = if search == all || all == 0 {
        experiment.evaluation.p2_trials
    } else {
        ((u64::from(experiment.evaluation.p2_trials) * u64::from(search)).div_ceil(u64::from(all)))
            as u32
    };
    let seconds = experiment.timing.trot_s;
    let seeds = replay_seeds(seed, replays.unwrap_or(experiment.evaluation.replays));
    let fall = experiment.evaluation.fall_up_z;
    let replay_set = |which: &str, merit: &Merit, seeds: &[u64]| -> anyhow::Result<Replayed> {
        let replays = seeds
            .iter()
            .map(|&s| {
                let out = ensure_replay(dir, which, merit, seconds, s, robot_path.as_deref())?;
                read_replay(&out, s, fall)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Replayed {
            merit: merit.clone(),
            replays,
        })
    };
    let p1 = replay_set("p1", &best.p1, &seeds)?;
    // P2 is replayed once, for report.rrd only (no claim is judged on it).
    let p2 = replay_set("p2", &best.p2, &seeds[..seeds.len().min(1)])?;
    let p3 = best
        .p3
        .as_ref()
        .map(|m| replay_set("p3", m, &seeds))
        .transpose()?;
    let b = &experiment.bounds;
    Ok(RunData {
        dir: dir.to_path_buf(),
        name: best.experiment.clone(),
        variant: SweepEntryRecord::load(dir).map(|e| e.variant),
        seed,
        fall_policy: robot.falls.policy,
        records,
        bounds: b.as_array(),
        best,
        early_trials,
        final_support,
        p1,
        p2,
        p3,
        // A damaged ledger is said and left out; the run's fitness claims still count.
        wear: if dir.join(WearRow::NAME).exists() {
            WearRow::load(dir).unwrap_or_else(|e| {
                eprintln!(
                    "slimdog report: {}: the wear ledger is left out: {e:#}",
                    dir.display()
                );
                Vec::new()
            })
        } else {
            Vec::new()
        },
        trot_s: seconds,
    })
}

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

/// The outcome of a comparison.
#[derive(Debug, Clone, PartialEq)]
struct Verdict {
    effect: f64,
    low: f64,
    high: f64,
    p: f64,
    text: String,
}

/// The comparison of `a` and `b` with its raw p-value; `p_adjusted` decides the verdict
/// (the Holm-adjusted p among the claims tested together, or the raw p on its own).
fn judge_at(a: &[f64], b: &[f64], direction: f64, p_adjusted: Option<f64>) -> Option<Verdict> {
    let a: Vec<f64> = a.iter().copied().filter(|v| v.is_finite()).collect();
    let b: Vec<f64> = b.iter().copied().filter(|v| v.is_finite()).collect();
    let (effect, low, high) = stats::median_difference(&a, &b)?;
    let p = stats::mann_whitney_p(&a, &b)?;
    let decide = p_adjusted.unwrap_or(p);
    let (lo_dir, hi_dir) = if direction > 0.0 {
        (low, high)
    } else {
        (-high, -low)
    };
    let text = if decide < ALPHA && lo_dir > 0.0 {
        "shown".to_string()
    } else if decide < ALPHA && hi_dir < 0.0 {
        "contradicted (the opposite is shown)".to_string()
    } else {
        format!("not shown at n = {}, {}", a.len(), b.len())
    };
    Some(Verdict {
        effect,
        low,
        high,
        p,
        text,
    })
}

fn judge(a: &[f64], b: &[f64], direction: f64) -> Option<Verdict> {
    judge_at(a, b, direction, None)
}

/// Holm's step-down adjustment of `p` (None: not tested, left out of the family).
fn holm(p: &[Option<f64>]) -> Vec<Option<f64>> {
    let mut order: Vec<(usize, f64)> = p
        .iter()
        .enumerate()
        .filter_map(|(i, v)| v.map(|v| (i, v)))
        .collect();
    order.sort_by(|x, y| x.1.total_cmp(&y.1));
    let m = order.len();
    let mut out = vec![None; p.len()];
    let mut running: f64 = 0.0;
    for (rank, (i, v)) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * v).min(1.0));
        out[*i] = Some(running);
    }
    out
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

/// The figures' font, in the binary: DejaVu Sans (Bitstream Vera licence, beside it in
/// `slimdog/assets/DejaVuSans.LICENSE`), so that no system package is needed.
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() -> anyhow::Result<()> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("slimdog report: the embedded font did not load"))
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
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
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

/// The wear ledger: per schedule, the paper's claim, and how the proxies track the truth.
fn write_wear(
    md: &mut String,
    data: &[RunData],
    by_variant: &BTreeMap<Option<String>, BTreeMap<String, Vec<&RunData>>>,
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
        let title = match variant {
            Some(v) if by_variant.len() > 1 => format!(" (robot: {v})"),
            _ => String::new(),
        };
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
        // The claim: "the reducing support provides more protection to the robot during the
        // learning process, and there is less wear and tear": reducing below minimum, and both
        // below no support, on each tested figure; Holm-adjusted over all of them together.
        let (min, red, no) = ("minimum-support", "reducing-support", "no-support");
        let values = |name: &str, m: &WearMetric| -> Vec<f64> {
            groups
                .get(name)
                .map(|runs| runs.iter().map(|r| (m.per_run)(r)).collect())
                .unwrap_or_default()
        };
        let mut tests: Vec<(String, &'static str, Vec<f64>, Vec<f64>)> = Vec::new();
        for m in WEAR_METRICS.iter().filter(|m| m.tested) {
            for (a, b, label) in [
                (red, min, "Red < Min"),
                (red, no, "Red < No"),
                (min, no, "Min < No"),
            ] {
                tests.push((label.to_string(), m.name, values(a, m), values(b, m)));
            }
        }
        let raw: Vec<Option<f64>> = tests
            .iter()
            .map(|(_, _, a, b)| judge(a, b, -1.0).map(|v| v.p))
            .collect();
        let adjusted = holm(&raw);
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
        for ((label, metric, a, b), adj) in tests.iter().zip(&adjusted) {
            let na = a.iter().filter(|v| v.is_finite()).count();
            let nb = b.iter().filter(|v| v.is_finite()).count();
            match (judge_at(a, b, -1.0, *adj), adj) {
                (Some(v), Some(adj)) => {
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
                _ => {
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
    }
    // How well the proxies track the truth: Spearman's rank correlation over every trial of
    // every run that has both.
    let trials: Vec<&WearRow> = data
        .iter()
        .flat_map(|r| &r.wear)
        .filter(|w| w.truth.is_some())
        .collect();
    if !trials.is_empty() {
        type Pick = fn(&WearRow) -> f64;
        let pairs: [(&str, Pick, &str, Pick); 7] = [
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
        writeln!(
            md,
            "\n### How the real robot's proxies track the ground truth\n\nSpearman's rank correlation over the {} trials with both (1: the proxy orders the trials as the truth does; 0: it tells nothing).\n",
            trials.len()
        )?;
        writeln!(md, "| proxy | ground truth | rank correlation |")?;
        writeln!(md, "|---|---|---|")?;
        for (pn, p, tn, t) in pairs {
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
        let curves: Vec<(String, RGBColor, Vec<Vec<f64>>)> = groups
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
            .collect();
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
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(pe)?;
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
fn median_run<'a>(runs: &[&'a RunData]) -> Option<&'a RunData> {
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

/// The paper's claims for the runs of one robot, each a comparison between two schedules
/// (`groups` keyed by experiment name).
fn write_claims(
    md: &mut String,
    groups: &BTreeMap<String, Vec<&RunData>>,
    title: &str,
) -> anyhow::Result<()> {
    // The paper's claims, each a comparison between two schedules.
    let values = |name: &str, f: &dyn Fn(&RunData) -> f64| -> Vec<f64> {
        groups
            .get(name)
            .map(|runs| runs.iter().map(|r| f(r)).collect())
            .unwrap_or_default()
    };
    let (min, red, no) = ("minimum-support", "reducing-support", "no-support");
    let comparisons = [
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
    ];
    writeln!(md, "\n## The paper's claims{title}\n")?;
    writeln!(
        md,
        "| claim | compared | n | medians | effect [95 % interval] | p | p (Holm) | verdict |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    // The claims are a family: their p-values are Holm-adjusted before the verdict (five tests
    // at 5 % each would give a false "shown" one time in five).
    let raw: Vec<Option<f64>> = comparisons
        .iter()
        .map(|c| judge(&c.a.1, &c.b.1, c.direction).map(|v| v.p))
        .collect();
    let adjusted = holm(&raw);
    for (c, adj) in comparisons.iter().zip(&adjusted) {
        let na = c.a.1.iter().filter(|v| v.is_finite()).count();
        let nb = c.b.1.iter().filter(|v| v.is_finite()).count();
        match (judge_at(&c.a.1, &c.b.1, c.direction, *adj), adj) {
            (Some(v), Some(adj)) => writeln!(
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
            _ => writeln!(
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
    // The period of Red_P1's joint angles.
    let periods = values(red, &|r| r.p1.period_s());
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
    // Red_P1 = Min_P1: distances in the unit cube, pairs of the same seed where there are.
    let reds = groups.get(red).cloned().unwrap_or_default();
    let mins = groups.get(min).cloned().unwrap_or_default();
    let dist = |a: &RunData, b: &RunData| -> f64 {
        let (x, y) = (a.p1_unit(), b.p1_unit());
        x.iter()
            .zip(&y)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut pairs: Vec<f64> = Vec::new();
    for a in &reds {
        for b in mins.iter().filter(|b| b.seed == a.seed) {
            pairs.push(dist(a, b));
        }
    }
    let paired = !pairs.is_empty();
    if !paired {
        for a in &reds {
            for b in &mins {
                pairs.push(dist(a, b));
            }
        }
    }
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

/// Format a number or "-" when it is not finite.
fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".to_string()
    }
}

/// "median [min, max]" of the finite values, or "-".
fn cell(v: &[f64], digits: usize) -> String {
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

/// Write the report of `runs` into `out`; `replays` overrides each experiment's
/// `evaluation.replays`. A run that cannot be read (or replayed) is reported and skipped.
pub fn report(runs: &[PathBuf], out: &Path, replays: Option<u32>) -> anyhow::Result<()> {
    register_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut data: Vec<RunData> = Vec::new();
    let mut skipped: Vec<(PathBuf, String)> = Vec::new();
    for d in runs {
        match load_run(d, replays) {
            Ok(r) => data.push(r),
            Err(e) => {
                eprintln!("slimdog report: skipping {}: {e:#}", d.display());
                skipped.push((d.clone(), format!("{e:#}")));
            }
        }
    }
    if data.is_empty() {
        bail!(
            "slimdog report: none of the {} run directories could be read (see above)",
            runs.len()
        );
    }
    // Runs of a sweep carry their robot variant (sweep-entry.json): the claims are checked per
    // robot, and the tables and Fig. 2 show each schedule of each robot.
    let mut by_variant: BTreeMap<Option<String>, BTreeMap<String, Vec<&RunData>>> = BTreeMap::new();
    for r in &data {
        by_variant
            .entry(r.variant.clone())
            .or_default()
            .entry(r.name.clone())
            .or_default()
            .push(r);
    }
    let several_robots = by_variant.len() > 1;
    let mut groups: BTreeMap<String, Vec<&RunData>> = BTreeMap::new();
    for r in &data {
        let key = match &r.variant {
            Some(v) if several_robots => format!("{} ({v})", r.name),
            _ => r.name.clone(),
        };
        groups.entry(key).or_default().push(r);
    }
    // Fig. 3 and 4 show each schedule's median run (by replayed P1 fitness), its first upright
    // replay, as the paper shows one run each.
    let shown: Vec<(String, RGBColor, &Replay)> = groups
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
        .collect();

    rrd::write_report_rrd(&out.join("report.rrd"), &data)?;
    fig2(&out.join("fig2-fitness.png"), &groups)?;
    let mut figures = vec!["![Fig. 2](fig2-fitness.png)".to_string()];
    if data
        .iter()
        .any(|r| r.wear.iter().any(|w| w.truth.is_some()))
    {
        fig2_wear(&out.join("fig2-wear.png"), &groups)?;
        figures.push("![Cumulative wear beside Fig. 2](fig2-wear.png)".to_string());
    }
    if shown.is_empty() {
        figures.push("Fig. 3 and 4 are not drawn: every replay of P1 fell.".to_string());
    } else {
        let path = out.join("fig3-joint-angles.png");
        let root = BitMapBackend::new(&path, (1100, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let (top, bottom) = root.split_vertically(380);
        time_panel(
            &top,
            "Fig. 3a: front-left hip pitch over the trot of a replay of P1",
            "hip pitch, deg",
            &shown,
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
            &shown,
            &|t| t.knee_deg.clone(),
            &|l, t| {
                format!(
                    "{l}: period {} s",
                    num(t.knee_period_s.unwrap_or(f64::NAN), 2)
                )
            },
        )?;
        root.present().map_err(pe)?;
        let path = out.join("fig4-cog-height.png");
        let root = BitMapBackend::new(&path, (1100, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        time_panel(
            &root,
            "Fig. 4: height of the centre of gravity over the trot of a replay of P1",
            "CoG height, mm",
            &shown,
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
        figures.push("![Fig. 3](fig3-joint-angles.png)".into());
        figures.push("![Fig. 4](fig4-cog-height.png)".into());
    }

    let mut md = String::new();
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
    for r in &data {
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
    writeln!(md, "\nThe replays:\n")?;
    writeln!(
        md,
        "| replay | sensor seed | fitness | lowest up_z | fell | Delta, mm |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|")?;
    let mut listed: Vec<&Path> = Vec::new();
    for r in &data {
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
                "| {} | {} | {:.2}% | {:.3} | {} | {} |",
                rep.dir.display(),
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
    if !skipped.is_empty() {
        writeln!(md, "\nSkipped (damaged or unfinished):\n")?;
        for (d, why) in &skipped {
            writeln!(md, "- {}: {}", d.display(), why.replace('\n', " "))?;
        }
    }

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
    for (name, runs) in &groups {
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

    for (variant, by_experiment) in &by_variant {
        let title = match variant {
            Some(v) if by_variant.len() > 1 => format!(" (robot: {v})"),
            _ => String::new(),
        };
        write_claims(&mut md, by_experiment, &title)?;
    }
    write_wear(&mut md, &data, &by_variant)?;
    writeln!(md, "\n## Table 2: the best parameters (P1)\n")?;
    writeln!(
        md,
        "| run | h, mm | kp1 | kv1 | kp2 | kv2 | observed fitness | replayed fitness |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|")?;
    for r in &data {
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
    let path = out.join("report.md");
    crate::run::write_atomic(&path, md.as_bytes())?;
    eprintln!(
        "slimdog report: {} and {} figures written",
        path.display(),
        figures.iter().filter(|f| f.starts_with("![")).count()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(kind: &str, y: f64) -> TrialRow {
        TrialRow {
            trial: 0,
            kind: kind.to_string(),
            support_cm: None,
            x: [0.0; 5],
            fitness_pct: y,
            mean_force_n: 0.0,
            peak_force_n: 0.0,
            inverse_force_sum: 0.0,
            gauge_samples: 0,
            stale_ticks: 0,
            overruns: 0,
            safe_stops: 0,
        }
    }

    #[test]
    fn learning_gain_compares_the_last_third_with_the_first_sixth_of_the_search_trials() {
        // 60 search trials: 1-10 score 10, 11-40 score 50, 41-60 score 40; a replay of 90 is
        // not a search trial.
        let mut records: Vec<TrialRow> = (0..60)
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

    #[test]
    fn a_verdict_needs_the_test_and_the_interval() {
        // Separated, 6 a side: shown (exact p = 2 / 924).
        let a = [60.0, 61.0, 62.0, 63.0, 64.0, 65.0];
        let b = [40.0, 41.0, 42.0, 43.0, 44.0, 45.0];
        let v = judge(&a, &b, 1.0).unwrap();
        assert_eq!(v.text, "shown");
        assert!((v.p - 2.0 / 924.0).abs() < 1e-12);
        assert_eq!(v.effect, 20.0);
        // The claim the other way round: contradicted.
        assert_eq!(
            judge(&a, &b, -1.0).unwrap().text,
            "contradicted (the opposite is shown)"
        );
        // Separated but 3 a side: p = 0.1, not shown.
        let v = judge(&a[..3], &b[..3], 1.0).unwrap();
        assert_eq!(v.text, "not shown at n = 3, 3");
        // NaN (a run whose replays all fell) is left out of n.
        let v = judge(&[1.0, f64::NAN, 2.0], &[1.5, 2.5], 1.0).unwrap();
        assert_eq!(v.text, "not shown at n = 2, 2");
        assert_eq!(judge(&[], &b, 1.0), None);
    }

    #[test]
    fn holm_adjusts_a_family_step_down() {
        // p = 0.01, 0.04, 0.03 of three tests (one not tested): 0.03, 0.06, 0.06.
        let adj = holm(&[Some(0.01), Some(0.04), None, Some(0.03)]);
        let round = |v: Option<f64>| v.map(|x| (x * 1e9).round() / 1e9);
        assert_eq!(
            adj.into_iter().map(round).collect::<Vec<_>>(),
            vec![Some(0.03), Some(0.06), None, Some(0.06)]
        );
        // A shown claim needs its adjusted p: 0.03 alone shows, adjusted to 0.06 it does not.
        let a = [60.0, 61.0, 62.0, 63.0, 64.0, 65.0];
        let b = [40.0, 41.0, 42.0, 43.0, 44.0, 45.0];
        assert_eq!(
            judge_at(&a, &b, 1.0, Some(0.06)).unwrap().text,
            "not shown at n = 6, 6"
        );
    }
}
