//! The replays: `slimdog replay` (one parameter set of a run, with ground truth) and the
//! report's replays of a run's P1, P2 and P3, each made once per request (kept under the run's
//! `replays/`) and read back from its journal and ground truth.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use slimdog_config::{ExperimentConfig, Physics, RobotConfig};
use slimdog_rundir::truth::read_truth_csv;
use slimdog_rundir::{BestFile, Merit, RunDir};

use super::Replay;
use crate::child::ChildCommand;
use crate::run::{FixedRun, Mode, RunArgs, read_journal};
use crate::stats;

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
    /// The simulator's engine (None: the run's own, from its run.json; rapier if it has
    /// none).
    pub physics: Option<slimdog_config::Physics>,
}

/// The experiment a run directory ran (its copy; older runs kept it under its own name).
pub(super) fn run_experiment(
    dir: &Path,
    name: &str,
    robot: &RobotConfig,
) -> anyhow::Result<(String, ExperimentConfig)> {
    for candidate in [
        RunDir::new(dir).experiment(),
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
        && let Err(e) = s.parse::<slimdog_config::Support>()
    {
        bail!("slimdog replay: --support {e}");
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
    let experiment = RunDir::new(&out).experiment();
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
        physics: r
            .physics
            .or_else(|| RunArgs::load(run_dir).ok().map(|a| a.physics))
            .unwrap_or_default(),
    })
}

/// The highest frequency considered for a gait's period, Hz (a trot in place is well below).
const MAX_GAIT_HZ: f64 = 5.0;

/// Joint indices of Fig. 3 in the ground truth (3 * leg + joint; leg 0 front-left; joint 1 the
/// hip pitch, 2 the knee).
const FL_HIP: usize = 1;
const FL_KNEE: usize = 2;

/// Replay `dir` (made with sensor seed `seed`), read; it fell when its body's up axis went below
/// `fall_up_z`.
pub(super) fn read_replay(dir: &Path, seed: u64, fall_up_z: f64) -> anyhow::Result<Replay> {
    let records = read_journal(dir)?;
    let r = records
        .first()
        .with_context(|| format!("{}: the replay journaled no trial", dir.display()))?;
    let [t0, t1] = r.figures.trot_device_time_us;
    if t1 <= t0 {
        bail!("{}: the replay's journal has no trot times", dir.display());
    }
    let rows = read_truth_csv(&RunDir::new(dir).ground_truth())?;
    let mut rep = Replay {
        dir: dir.to_path_buf(),
        physics: RunArgs::load(dir).map(|a| a.physics).unwrap_or_default(),
        seed,
        fitness_pct: r.y,
        min_up_z: f64::INFINITY,
        upright_share: 0.0,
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
        if row.up_z >= fall_up_z {
            rep.upright_share += 1.0;
        }
    }
    if rep.t_s.len() < 2 {
        bail!("{}: no ground truth inside the trot", dir.display());
    }
    rep.upright_share /= rep.t_s.len() as f64;
    rep.fell = rep.min_up_z < fall_up_z;
    let dt_s = (rep.t_s[rep.t_s.len() - 1] - rep.t_s[0]) / (rep.t_s.len() - 1) as f64;
    rep.hip_period_s = stats::dominant_period_s(&rep.hip_deg, dt_s, MAX_GAIT_HZ);
    rep.knee_period_s = stats::dominant_period_s(&rep.knee_deg, dt_s, MAX_GAIT_HZ);
    Ok(rep)
}

/// What the report asks of one replay: parameter set `which` (p1, p2, p3) with `merit`'s
/// parameters, a trot of `seconds` at the run's final support, sensor seed `seed`, on
/// `physics`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Want<'a> {
    pub which: &'a str,
    pub merit: &'a Merit,
    pub seconds: f64,
    pub seed: u64,
    pub physics: Physics,
}

/// Where replay `want` lives: its name carries the parameters, the trot time, the seed and
/// (off rapier) the engine, so a replay is reused only for the same request.
fn replay_dir(dir: &Path, want: &Want<'_>) -> PathBuf {
    let mut key = format!(
        "{:?}|{}|{}",
        want.merit.x().map(f64::to_bits),
        want.seconds.to_bits(),
        want.seed
    );
    // Rapier's replays keep the names they had before there was a second engine.
    if want.physics != Physics::Rapier {
        key.push('|');
        key.push_str(want.physics.name());
    }
    let hash = slimdog_rundir::identity::fnv1a_hex(&key);
    let engine = match want.physics {
        Physics::Rapier => String::new(),
        other => format!("-{}", other.name()),
    };
    RunDir::new(dir).replays().join(format!(
        "{}-{}-seed{}{engine}",
        want.which,
        &hash[..8],
        want.seed
    ))
}

/// Whether `out` holds a finished replay of exactly this request.
fn replay_matches(out: &Path, want: &Want<'_>) -> bool {
    let Ok(args) = RunArgs::load(out) else {
        return false;
    };
    crate::run::finished(out)
        && RunDir::new(out).ground_truth().exists()
        && args.fixed.as_ref().is_some_and(|f| f.x == want.merit.x())
        && args.trot_seconds == Some(want.seconds)
        && args.seed == Some(want.seed)
        && args.physics == want.physics
}

/// A finished replay of `want` in the run `dir`, if one is there (under its own name, or
/// made by hand or by an older slimdog: what it ran is in its own run.json).
pub(super) fn find_replay(dir: &Path, want: &Want<'_>) -> Option<PathBuf> {
    let out = replay_dir(dir, want);
    if replay_matches(&out, want) {
        return Some(out);
    }
    let entries = std::fs::read_dir(RunDir::new(dir).replays()).ok()?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| replay_matches(p, want))
        .collect();
    found.sort();
    found.into_iter().next()
}

/// Replay `want` of the run in `dir` (unless a matching replay is there).
pub(super) fn ensure_replay(
    dir: &Path,
    want: &Want<'_>,
    robot: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    if let Some(found) = find_replay(dir, want) {
        return Ok(found);
    }
    let out = replay_dir(dir, want);
    let Want {
        which,
        seconds,
        seed,
        ..
    } = *want;
    // A replay directory of this request that did not finish (interrupted) is a cache entry:
    // it is made again from the start, not resumed (its ground truth would be cut).
    if out.exists() {
        std::fs::remove_dir_all(&out)
            .with_context(|| format!("removing the unfinished replay {}", out.display()))?;
    }
    eprintln!(
        "slimdog report: replaying {} of {} ({seconds} s trot, sensor seed {seed}, {})",
        which.to_uppercase(),
        dir.display(),
        want.physics.name()
    );
    // The replay (and its simulator and controller) stops when the report is stopped.
    let mut cmd = ChildCommand::slimdog()?.dies_with_parent().command();
    cmd.arg("replay")
        .arg(RunDir::new(dir).best())
        .args(["--params", which, "--no-viewer", "--seconds"])
        .arg(seconds.to_string())
        .arg("--seed")
        .arg(seed.to_string())
        .args(["--physics", want.physics.name()])
        .arg("--out")
        .arg(&out);
    if let Some(robot) = robot {
        // The robot the run was made with.
        cmd.arg("--robot").arg(robot);
    }
    let status = cmd
        .status()
        .context("slimdog report: cannot start slimdog replay")?;
    if !status.success() || !replay_matches(&out, want) {
        bail!(
            "the replay of {} in {} failed ({status}); its logs are in {}",
            which.to_uppercase(),
            out.display(),
            RunDir::new(&out).logs().display()
        );
    }
    Ok(out)
}

/// The sensor seeds of a run's replays: the run's seed and the next ones, offset so that no
/// replay shares the noise of the search trials' simulator (seeded with the run's seed).
pub(super) fn replay_seeds(run_seed: u64, replays: u32) -> Vec<u64> {
    (1..=u64::from(replays))
        .map(|k| run_seed.wrapping_mul(1000).wrapping_add(k))
        .collect()
}
