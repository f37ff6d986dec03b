//! The subcommands' work: each `slimdog` subcommand's arguments turned into its module's
//! request and run.

use std::path::PathBuf;

use anyhow::Context;
use slimdog_config::{ExperimentConfig, RobotConfig};
use slimdog_rundir::RunDir;

use crate::{
    CalibrateCmd, CheckCmd, DriveCmd, LinkBudgetCmd, ReplayCmd, ReportCmd, RunCmd, SweepCmd,
    calibrate, drive, report, run, sweep,
};

/// The robot description at `path`, or the shipped one.
fn load_robot(path: Option<&PathBuf>) -> anyhow::Result<RobotConfig> {
    Ok(RobotConfig::load_or_default(path.map(PathBuf::as_path))?)
}

/// A path that still holds after a change of directory (run.json keeps it).
fn absolute(p: PathBuf) -> PathBuf {
    std::path::absolute(&p).unwrap_or(p)
}

/// The text and name of an experiment file, or of a shipped experiment of that name.
fn experiment_text(given: &str, robot: &RobotConfig) -> anyhow::Result<(String, String)> {
    let path = PathBuf::from(given);
    if path.exists() {
        let e = ExperimentConfig::load(&path, robot)?;
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        return Ok((text, e.name));
    }
    let e = ExperimentConfig::embedded(given, robot).with_context(|| {
        format!("slimdog: no experiment file {given} and no shipped experiment of that name")
    })??;
    let text = slimdog_config::embedded_experiment_text(given)
        .unwrap_or_default()
        .to_string();
    Ok((text, e.name))
}

/// `--out` must be a new or empty directory: a second run there would overwrite the first's
/// files (resume it with `--resume` instead).
fn refuse_used_directory(out: &std::path::Path) -> anyhow::Result<()> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    let mut names: Vec<String> = entries
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    if names.is_empty() {
        return Ok(());
    }
    names.sort();
    let shown = names.len().min(6);
    anyhow::bail!(
        "slimdog run: --out {} is not empty (it holds {}{}): a new run there would overwrite it; continue it with `slimdog run --resume {}` or choose another directory",
        out.display(),
        names[..shown].join(", "),
        if names.len() > shown {
            format!(" and {} more", names.len() - shown)
        } else {
            String::new()
        },
        out.display()
    )
}

/// `slimdog run`: a new run, or `--resume` of an interrupted one; exits with the run's status.
pub(crate) fn cmd_run(mut c: RunCmd) -> anyhow::Result<()> {
    let firmware = c.firmware.take().map(absolute);
    let args = match c.resume.take() {
        Some(dir) => resume_args(dir, firmware)?,
        None => new_run_args(c, firmware)?,
    };
    std::process::exit(run::run(&args)?);
}

/// The arguments of a resumed run: those of run directory `dir`, with its own copies of the
/// experiment and the robot (`firmware`, if given, replaces the kept one). A finished run
/// exits here, nothing changed.
fn resume_args(dir: PathBuf, firmware: Option<PathBuf>) -> anyhow::Result<run::RunArgs> {
    if run::finished(&dir) {
        eprintln!(
            "slimdog: {} is a finished run (its summary.json says complete): nothing to resume, nothing changed",
            dir.display()
        );
        std::process::exit(0);
    }
    let mut args = run::RunArgs::load(&dir)
        .with_context(|| format!("slimdog: {} is not a run directory", dir.display()))?;
    // The directory's own copies of the experiment and the robot, wherever it
    // is run from (runs from before the robot was copied keep their path).
    args.experiment = RunDir::new(&dir).experiment();
    if RunDir::new(&dir).robot().exists() {
        args.robot = Some(absolute(RunDir::new(&dir).robot()));
    }
    args.out = dir;
    if firmware.is_some() {
        args.firmware = firmware;
    }
    Ok(args)
}

/// The arguments of a new run: its directory made (new or empty), with copies of the
/// experiment and the robot description in it.
fn new_run_args(c: RunCmd, firmware: Option<PathBuf>) -> anyhow::Result<run::RunArgs> {
    let experiment = c.experiment.context("slimdog run: give an experiment")?;
    let robot_cfg = load_robot(c.robot.as_ref())?;
    let (text, name) = experiment_text(&experiment, &robot_cfg)?;
    let out = c.out.unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from(format!("runs/{name}-{secs}"))
    });
    refuse_used_directory(&out)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let path = RunDir::new(&out).experiment();
    run::write_atomic(&path, text.as_bytes())?;
    // The robot description goes with the run: a resume, a replay or a reader
    // a year later finds the robot the run ran, whatever became of the file.
    let robot_text = match &c.robot {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => slimdog_config::DEFAULT_ROBOT_TOML.to_string(),
    };
    let robot_copy = RunDir::new(&out).robot();
    run::write_atomic(&robot_copy, robot_text.as_bytes())?;
    let mode = c.mode.unwrap_or(if c.serial.is_some() {
        run::Mode::Realtime
    } else {
        run::Mode::Lockstep
    });
    Ok(run::RunArgs {
        experiment: path,
        robot: Some(absolute(robot_copy)),
        out,
        seed: c.seed,
        trials: c.trials,
        trot_seconds: c.trot_seconds,
        no_viewer: c.no_viewer,
        mode,
        serial: c.serial,
        fixed: None,
        truth_csv: false,
        pin: c.pin,
        firmware,
        sim_link: run::SimLink {
            usb_cdc_latency_ms: c.sim_usb_cdc_latency_ms,
            reset_on_open: c.sim_reset_on_open,
        },
        uncalibrated: c.uncalibrated,
        physics: c.physics.unwrap_or_default(),
    })
}

/// `slimdog calibrate`; exits with its status.
pub(crate) fn cmd_calibrate(c: CalibrateCmd) -> anyhow::Result<()> {
    let args = calibrate::CalibrateArgs {
        serial: c.serial,
        robot: c.robot.map(absolute),
        out: c.out,
        only: c.only,
    };
    std::process::exit(calibrate::calibrate(&args)?);
}

/// `slimdog drive`; exits with its status.
pub(crate) fn cmd_drive(c: DriveCmd) -> anyhow::Result<()> {
    let args = drive::DriveArgs {
        serial: c.serial,
        best: c.best,
        which: c.which,
        params: c.params.as_deref().map(drive::parse_params).transpose()?,
        support_m: drive::parse_support(&c.support)?,
        robot: c.robot.map(absolute),
        uncalibrated: c.uncalibrated,
    };
    std::process::exit(drive::drive(&args)?);
}

/// `slimdog replay`: one parameter set of a best.toml run once; exits with the run's status.
pub(crate) fn cmd_replay(c: ReplayCmd) -> anyhow::Result<()> {
    let robot_cfg = load_robot(c.robot.as_ref())?;
    let args = report::replay_args(&report::ReplayRequest {
        best: &c.best,
        params: &c.params,
        support: c.support.as_deref(),
        seconds: c.seconds,
        out: c.out,
        experiment: c.experiment.as_deref(),
        robot: c.robot.map(absolute),
        robot_cfg: &robot_cfg,
        seed: c.seed,
        no_viewer: c.no_viewer,
        physics: c.physics,
    })?;
    std::process::exit(run::run(&args)?);
}

/// `slimdog report`.
pub(crate) fn cmd_report(c: ReportCmd) -> anyhow::Result<()> {
    if c.replays == Some(0) {
        anyhow::bail!("slimdog report: --replays 0: at least one replay is needed");
    }
    report::report(&c.runs, &c.out, c.replays, !c.no_across_engines)?;
    Ok(())
}

/// `slimdog sweep`; exits with its status.
pub(crate) fn cmd_sweep(c: SweepCmd) -> anyhow::Result<()> {
    let code = sweep::sweep(&sweep::SweepRequest {
        file: c.file,
        out: c.out.unwrap_or_else(|| PathBuf::from(".")),
        jobs: c.jobs,
        entry: c.entry,
        emit: c.emit,
        report_only: c.report_only,
        list: c.list,
        no_report: c.no_report,
    })?;
    std::process::exit(code);
}

/// `slimdog check`: the robot description and each experiment, loaded and summarised.
pub(crate) fn cmd_check(c: CheckCmd) -> anyhow::Result<()> {
    let robot_cfg = load_robot(c.robot.as_ref()).context("robot description")?;
    println!(
        "robot {}: {} kg, {} servos, {} Hz loop, {} baud",
        robot_cfg.robot.name,
        robot_cfg.robot.total_mass_kg,
        robot_cfg.servos.len(),
        robot_cfg.controller.rate_hz,
        robot_cfg.serial.baud
    );
    for path in &c.experiments {
        let e = ExperimentConfig::load(path, &robot_cfg)?;
        let blocks: Vec<String> = e
            .schedule
            .iter()
            .map(|b| format!("{} x {}", b.trials, b.support_cm))
            .collect();
        println!(
            "{}: {} trials ({}), seed {}",
            path.display(),
            e.trial_count(),
            blocks.join(", "),
            e.seed
        );
    }
    Ok(())
}

/// `slimdog link-budget`: the budget at each baud rate, and whether it fits.
pub(crate) fn cmd_link_budget(c: LinkBudgetCmd) -> anyhow::Result<()> {
    let robot_cfg = load_robot(c.robot.as_ref())?;
    let bauds = if c.baud.is_empty() {
        vec![robot_cfg.serial.baud]
    } else {
        c.baud
    };
    for b in bauds {
        let budget = slimdog_protocol::LinkBudget::new(b, robot_cfg.controller.rate_hz);
        let share = robot_cfg.controller.link_share;
        let verdict = if budget.fits(share) {
            "fits".to_string()
        } else {
            format!(
                "does NOT fit {:.0} % of the period (controller.link_share)",
                share * 100.0
            )
        };
        println!("{budget}: {verdict}");
    }
    Ok(())
}
