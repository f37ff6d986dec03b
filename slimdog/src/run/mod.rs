//! `slimdog run` and `slimdog replay`: the paper's experiment (or one parameter set) end to end.
//! It starts `slimdog-sim` (unless a real robot is on `--serial`), `viewer-bridge`, `optimizer`
//! and `rt-controller` (the binaries built beside this one) on one fresh instance name, follows
//! the trials in the optimizer's journal, and when the optimizer is done stops the others and
//! writes `summary.json` and `trials.csv`. What it was asked is kept in `run.json`, so
//! `slimdog run --resume DIR` continues an interrupted run exactly.

//!
//! [`launch`] starts the children, [`supervise`] watches them (and asks the operator for the
//! support heights on a real robot), [`finish`] stops them and writes the results.

mod finish;
mod launch;
mod operator;
mod progress;
mod signal;
mod supervise;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use slimdog_config::{ExperimentConfig, RobotConfig};
use slimdog_rundir::summary::Summary;
use slimdog_rundir::{RunDir, TrialRecord};

pub(crate) use launch::{Proc, RobotLink, controller_args, sim_base_args, spawn};
pub(crate) use signal::{install_signal_handlers, stop_requested};
pub use slimdog_rundir::run_args::{FixedRun, Mode, RunArgs, SimLink};

/// Write `bytes` to `path` atomically ([`slimdog_protocol::files::write_atomic`]), the error
/// naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    slimdog_protocol::files::write_atomic(path, bytes)
        .with_context(|| format!("writing {}", path.display()))
}

/// A real robot (`--serial`) with the shipped placeholder servo table is refused unless
/// `uncalibrated`: every servo at 1500 µs and 636.6 µs/rad with guessed directions and limits
/// would drive a real joint into its stop.
pub(crate) fn refuse_placeholder_servos(
    robot: &RobotConfig,
    serial: Option<&str>,
    uncalibrated: bool,
) -> anyhow::Result<()> {
    let Some(port) = serial else { return Ok(()) };
    let shipped = RobotConfig::embedded_default()?;
    if robot.servos == shipped.servos && !uncalibrated {
        bail!(
            "slimdog: --serial {port}: the robot description's servo table ([[servos]]) is the shipped placeholder (every servo at 1500 µs, 636.6 µs/rad, guessed directions and limits), which would drive a real joint into its stop: calibrate your robot first with `slimdog calibrate --serial {port} --out my-slimdog.toml` (docs/HARDWARE.md, \"3. Calibrate\") and give that file with --robot, or pass --uncalibrated to run with the placeholder anyway"
        );
    }
    if robot.gauge == shipped.gauge {
        eprintln!(
            "slimdog: warning: the gauge's tare and scale (gauge.offset_counts, counts_per_newton) are the shipped placeholders: the fitness will be wrong until they are measured (`slimdog calibrate --serial {port} --only gauge`; docs/HARDWARE.md, \"3. Calibrate\")"
        );
    }
    Ok(())
}

/// The journal's trial records (none before the optimizer wrote one; a torn last line, one
/// being written, left out; a damaged line is an error naming it).
pub fn read_journal(dir: &Path) -> anyhow::Result<Vec<TrialRecord>> {
    Ok(slimdog_rundir::journal::read(&RunDir::new(dir).journal())?)
}

/// Which invocation on `dir` this is: 1 for a fresh directory, then 2, 3, ... for each
/// resumption (the first N whose logs/N/ and recording-N.rrd are both free).
fn invocation_number(dir: &Path) -> u32 {
    if !RunDir::new(dir).logs().exists() {
        return 1;
    }
    (2..)
        .find(|n| {
            !RunDir::new(dir).logs().join(n.to_string()).exists()
                && !RunDir::new(dir).recording_of(*n).exists()
        })
        .unwrap_or(2)
}

/// Whether `dir` holds a finished run (its summary says complete).
pub fn finished(dir: &Path) -> bool {
    Summary::is_complete(dir)
}

/// One invocation of `slimdog run` on its run directory: what it was asked, and the paths and
/// names its children share.
struct Invocation<'a> {
    args: &'a RunArgs,
    robot: RobotConfig,
    experiment: ExperimentConfig,
    dir: &'a Path,
    /// 1 for a fresh directory, then 2, 3, ... ([`invocation_number`]).
    invocation: u32,
    logs: PathBuf,
    recording: PathBuf,
    /// Where this invocation's controller writes its report.
    report_path: PathBuf,
    /// The run's instance name (kept in the run directory for a resume).
    instance: String,
    seed: u64,
    /// The experiment file, as the optimizer and the controller are given it.
    exp: String,
    /// The simulator's link file.
    link: PathBuf,
    /// `--robot FILE` for every child, when one was given.
    robot_args: Vec<String>,
    mode: String,
}

/// One instance name per run directory, kept for a resume.
fn instance_name(dir: &Path) -> anyhow::Result<String> {
    let instance_file = RunDir::new(dir).instance();
    Ok(match std::fs::read_to_string(&instance_file) {
        Ok(s) if !s.trim().is_empty() => s.trim().to_string(),
        _ => {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() % 1_000_000_000);
            let name = format!("run-{}-{nanos}", std::process::id());
            write_atomic(&instance_file, name.as_bytes())?;
            name
        }
    })
}

impl<'a> Invocation<'a> {
    /// Check what was asked, keep it in `run.json`, and set out this invocation's files.
    fn prepare(
        args: &'a RunArgs,
        robot: RobotConfig,
        experiment: ExperimentConfig,
    ) -> anyhow::Result<Self> {
        let dir = args.out.as_path();
        // The first invocation writes logs/ and recording.rrd; each resumption its own logs/N/
        // and recording-N.rrd (N = 2, 3, ...), so that nothing of an earlier one is overwritten.
        let invocation = invocation_number(dir);
        let (logs, recording) = if invocation == 1 {
            (RunDir::new(dir).logs(), RunDir::new(dir).recording())
        } else {
            (
                RunDir::new(dir).logs().join(invocation.to_string()),
                RunDir::new(dir).recording_of(invocation),
            )
        };
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        if args.serial.is_some() && args.mode == Mode::Lockstep {
            bail!("slimdog: a real robot runs in real time: --serial needs --mode realtime");
        }
        args.save()?;
        // The wear ledger's session: this invocation, and the trials journaled before it (the
        // simulator stamps its segments with the number; wear.csv matches each trial with its
        // own session's segments).
        crate::wear::note_session(dir, invocation, read_journal(dir)?.len())?;
        // Each invocation's controller writes its own report: the first into the run
        // directory, a resumption N into logs/N/ (nothing of an earlier invocation is removed).
        let report_path = if invocation == 1 {
            RunDir::new(dir).controller_report()
        } else {
            logs.join(slimdog_rundir::names::CONTROLLER_REPORT)
        };
        let instance = instance_name(dir)?;
        let seed = args.seed.unwrap_or(experiment.seed);
        let link = RunDir::new(dir).serial_link();
        let _ = std::fs::remove_file(&link);
        let robot_args: Vec<String> = args
            .robot
            .as_ref()
            .map(|p| vec!["--robot".to_string(), p.display().to_string()])
            .unwrap_or_default();
        Ok(Self {
            args,
            robot,
            experiment,
            dir,
            invocation,
            logs,
            recording,
            report_path,
            instance,
            seed,
            exp: args.experiment.display().to_string(),
            link,
            robot_args,
            mode: args.mode.name().to_string(),
        })
    }

    /// How many trials the progress counts: one for a fixed parameter set, else the search
    /// (perhaps cut by `--trials`) and P3's evaluation.
    fn trial_total(&self) -> u32 {
        let experiment = &self.experiment;
        match &self.args.fixed {
            Some(_) => 1,
            None => {
                self.args.trials.map_or(experiment.trial_count(), |t| {
                    t.min(experiment.trial_count())
                }) + u32::from(experiment.evaluation.p3)
            }
        }
    }
}

/// Run the experiment; returns the process exit code.
pub fn run(args: &RunArgs) -> anyhow::Result<i32> {
    install_signal_handlers();
    let robot = RobotConfig::load_or_default(args.robot.as_deref())?;
    refuse_placeholder_servos(&robot, args.serial.as_deref(), args.uncalibrated)?;
    let experiment = ExperimentConfig::load(&args.experiment, &robot)?;
    let inv = Invocation::prepare(args, robot, experiment)?;
    let start = Instant::now();

    let mut procs: Vec<Proc> = Vec::new();
    if args.serial.is_none() {
        launch::start_sim(&mut procs, &inv)?;
    }
    // Why the recording was lost, if it was (the bridge's exit).
    let mut bridge_lost: Option<String> = None;
    if !args.no_viewer {
        bridge_lost = launch::start_bridge(&mut procs, &inv)?;
    }
    let (prompt_tx, prompt_rx) = std::sync::mpsc::channel();
    let optimizer = launch::Optimizer::new(&inv, prompt_tx);
    procs.push(optimizer.start()?);
    procs.push(launch::start_controller(&inv)?);

    let mut progress = progress::Progress::new(inv.trial_total());
    let supervisor = supervise::Supervisor {
        inv: &inv,
        prompts: prompt_rx,
        optimizer,
    };
    let outcome = supervisor.watch(&mut procs, &mut progress, bridge_lost)?;
    finish::finish(&inv, start, &mut procs, &mut progress, outcome)
}
