//! `slimdog`: the command line users run.

mod bench;
mod calibrate;
mod drive;
mod fall_detection;
mod firmware;
mod report;
mod run;
mod stats;
mod sweep;
mod term;
mod wear;

use slimdog_rundir::RunDir;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use slimdog_config::{ExperimentConfig, RobotConfig};

/// Learn an in-place trot for the Slimdog quadruped with scaffolded Bayesian optimisation.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run an experiment: slimdog-sim (or a real robot on --serial), rt-controller, optimizer
    /// and viewer-bridge on one instance; results in the run directory.
    Run {
        /// The experiment file, or the name of a shipped one (minimum-support,
        /// reducing-support, no-support).
        #[arg(required_unless_present = "resume")]
        experiment: Option<String>,
        /// Continue an interrupted run directory with the arguments it was started with.
        #[arg(long, conflicts_with_all = ["experiment", "out", "seed", "trials", "trot_seconds", "no_viewer", "robot", "serial", "mode", "pin"])]
        resume: Option<PathBuf>,
        /// The run directory (default runs/<experiment>-<unix time>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the experiment's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Run only this many search trials (the schedule is compressed to fit).
        #[arg(long)]
        trials: Option<u32>,
        /// Override the trot time, s.
        #[arg(long)]
        trot_seconds: Option<f64>,
        /// No Rerun recording.
        #[arg(long)]
        no_viewer: bool,
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// lockstep (the simulator only; default) or realtime (the default with --serial).
        #[arg(long, value_enum)]
        mode: Option<run::Mode>,
        /// A real robot's serial port (e.g. /dev/ttyUSB0): no simulator is started, and before
        /// each new support height you are asked to set the rope and press Enter.
        #[arg(long)]
        serial: Option<String>,
        /// Pin slimdog-sim and rt-controller to CPU 0 and optimizer and viewer-bridge to CPU 1
        /// (in lockstep the first two take turns, and a pty round trip within one core is
        /// cheaper than across cores).
        #[arg(long)]
        pin: bool,
        /// Run the simulator with this firmware ELF in an emulated ATmega2560 instead of its
        /// Rust device model (`slimdog-sim --firmware`; kept in run.json for --resume, and
        /// given again with --resume it replaces the kept one).
        #[arg(long, conflicts_with = "serial")]
        firmware: Option<PathBuf>,
        /// The simulator's link releases its answers on a USB-CDC flush timer of this period,
        /// ms, as a genuine Mega's own USB port does (about 4; real time only).
        #[arg(long, conflicts_with = "serial")]
        sim_usb_cdc_latency_ms: Option<f64>,
        /// The simulated board resets whenever its port is opened, as a genuine Mega's does
        /// (DTR; its bootloader holds it 1.5 s; real time only).
        #[arg(long, conflicts_with = "serial")]
        sim_reset_on_open: bool,
        /// With --serial: run even though the robot description's servo table is the shipped
        /// placeholder (not calibrated for any real robot).
        #[arg(long)]
        uncalibrated: bool,
    },
    /// Run one parameter set of a run's best.toml once (the paper's P3 evaluation, and the runs
    /// behind Fig. 3 and 4), with the simulator's ground truth in ground_truth.csv.
    Replay {
        /// A best.toml written by `slimdog run`.
        best: PathBuf,
        /// Which of its parameter sets: p1 (best of all trials), p2 (best of the first 50) or p3.
        #[arg(long, default_value = "p1")]
        params: String,
        /// The support height, cm, or "none" (default: the experiment's final support).
        #[arg(long)]
        support: Option<String>,
        /// The trot time, s (default: the experiment's, 15 s).
        #[arg(long)]
        seconds: Option<f64>,
        /// The run directory (default: replay-<params> beside best.toml).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The experiment (timing) to use (default: the one of best.toml's run directory).
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The simulator's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// No Rerun recording.
        #[arg(long)]
        no_viewer: bool,
    },
    /// The paper's results for run directories: Fig. 2-4 as PNG and report.md, its claims
    /// checked with a rank test and a bootstrap interval on fresh replays of each run's P1 and
    /// P3 (made first, unless made before with the same parameters, length and seed).
    Report {
        /// Run directories of `slimdog run`.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Where report.md and the figures go (default: report/ in the current directory).
        #[arg(long, default_value = "report")]
        out: PathBuf,
        /// Replays of each run's P1 and P3, each with its own sensor-noise seed (default: the
        /// experiment's `evaluation.replays`, 3).
        #[arg(long)]
        replays: Option<u32>,
    },
    /// Drive the robot live from this terminal: one parameter set trots in real time on the
    /// simulator (or a robot on --serial); keys stand, trot, stop and change the parameters
    /// within Table 1's bounds; the view shows attitude, rope force, round trip, lateness,
    /// stale ticks and the controller's state.
    Drive {
        /// A robot's serial port (e.g. /dev/ttyUSB0); default: the real-time simulator.
        #[arg(long)]
        serial: Option<String>,
        /// With --serial: drive even though the robot description's servo table is the shipped
        /// placeholder (not calibrated for any real robot).
        #[arg(long)]
        uncalibrated: bool,
        /// Take the parameters from a run's best.toml ...
        #[arg(long, conflicts_with = "params")]
        best: Option<PathBuf>,
        /// ... which of its sets (p1, p2, p3).
        #[arg(long, default_value = "p1")]
        which: String,
        /// Or give them: h (mm), kp1, kv1, kp2, kv2, comma-separated (default: the centre of
        /// the bounds).
        #[arg(long, allow_hyphen_values = true)]
        params: Option<String>,
        /// The support height, cm, or "none" (default: 39 cm).
        #[arg(long, default_value = "39")]
        support: String,
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Calibrate a robot: jog each servo (only it powered) to its neutral and its ends, tare
    /// and scale the gauge with a known mass, read the IMU's bias and level at rest; writes a
    /// robot description with what was measured (give it to the other commands with --robot).
    /// On the simulator, `slimdog-sim --mode realtime --operator-stdin` is the operator's hands.
    Calibrate {
        /// The device's serial port: a robot's (/dev/ttyACM0), or the simulator's pty.
        #[arg(long)]
        serial: String,
        /// The robot description to start from (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Where to write the calibrated description.
        #[arg(long)]
        out: PathBuf,
        /// Only these steps (default: servos, gauge, imu).
        #[arg(long, value_enum, value_delimiter = ',')]
        only: Vec<calibrate::Step>,
    },
    /// Run a sweep file's entries (experiments x robot variants x seeds, each a `slimdog run`
    /// and its P1 replay) on a local pool, resumably, then `slimdog report` over them; or one
    /// entry (`--entry I`, what a cluster's task runs); or write a Slurm job array or a
    /// Kubernetes Indexed Job that runs them (`--emit`).
    Sweep {
        /// The sweep file (e.g. config/sweeps/paper.toml).
        file: PathBuf,
        /// The sweep's directory: runs/, work/, report/.
        #[arg(long, required_unless_present = "list")]
        out: Option<PathBuf>,
        /// Entries at once (default: the number of cores).
        #[arg(long, conflicts_with_all = ["entry", "emit", "report_only"])]
        jobs: Option<usize>,
        /// Run (or resume) this entry only, 0-based (a Slurm array task's or a Kubernetes
        /// Indexed Job's index).
        #[arg(long, conflicts_with_all = ["emit", "report_only"])]
        entry: Option<usize>,
        /// Write a scheduler's job for the sweep into --out instead of running it.
        #[arg(long, value_enum, conflicts_with = "report_only")]
        emit: Option<sweep::Emit>,
        /// Only the report over the entries (all must be finished).
        #[arg(long)]
        report_only: bool,
        /// Print the entries (index, directory, experiment, variant, seed) and stop.
        #[arg(long)]
        list: bool,
        /// No report at the end.
        #[arg(long, conflicts_with = "report_only")]
        no_report: bool,
    },
    /// Benchmarks of the whole chain.
    Bench {
        #[command(subcommand)]
        which: bench::Which,
    },
    /// Load and validate a robot description and experiments; print what they say.
    Check {
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Experiment files to check against the robot.
        experiments: Vec<PathBuf>,
    },
    /// The Arduino Mega 2560 firmware (firmware/): build it for a robot description (ELF and
    /// Intel HEX, with its flash and RAM use), or flash it with avrdude.
    Firmware {
        #[command(subcommand)]
        which: firmware::Which,
    },
    /// Print the serial link budget of the robot's baud rate and loop rate.
    LinkBudget {
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Baud rates to show instead of the configured one.
        #[arg(long)]
        baud: Vec<u32>,
    },
}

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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            experiment,
            resume,
            out,
            seed,
            trials,
            trot_seconds,
            no_viewer,
            robot,
            mode,
            serial,
            pin,
            firmware,
            sim_usb_cdc_latency_ms,
            sim_reset_on_open,
            uncalibrated,
        } => {
            let firmware = firmware.map(absolute);
            let args = match resume {
                Some(dir) => {
                    if run::finished(&dir) {
                        eprintln!(
                            "slimdog: {} is a finished run (its summary.json says complete): nothing to resume, nothing changed",
                            dir.display()
                        );
                        std::process::exit(0);
                    }
                    let mut args = run::RunArgs::load(&dir).with_context(|| {
                        format!("slimdog: {} is not a run directory", dir.display())
                    })?;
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
                    args
                }
                None => {
                    let experiment = experiment.context("slimdog run: give an experiment")?;
                    let robot_cfg = load_robot(robot.as_ref())?;
                    let (text, name) = experiment_text(&experiment, &robot_cfg)?;
                    let out = out.unwrap_or_else(|| {
                        let secs = std::time::SystemTime::now()
                            .duration_since(std::time::UNIX_EPOCH)
                            .map_or(0, |d| d.as_secs());
                        PathBuf::from(format!("runs/{name}-{secs}"))
                    });
                    refuse_used_directory(&out)?;
                    std::fs::create_dir_all(&out)
                        .with_context(|| format!("creating {}", out.display()))?;
                    let path = RunDir::new(&out).experiment();
                    run::write_atomic(&path, text.as_bytes())?;
                    // The robot description goes with the run: a resume, a replay or a reader
                    // a year later finds the robot the run ran, whatever became of the file.
                    let robot_text = match &robot {
                        Some(p) => std::fs::read_to_string(p)
                            .with_context(|| format!("reading {}", p.display()))?,
                        None => slimdog_config::DEFAULT_ROBOT_TOML.to_string(),
                    };
                    let robot_copy = RunDir::new(&out).robot();
                    run::write_atomic(&robot_copy, robot_text.as_bytes())?;
                    let mode = mode.unwrap_or(if serial.is_some() {
                        run::Mode::Realtime
                    } else {
                        run::Mode::Lockstep
                    });
                    run::RunArgs {
                        experiment: path,
                        robot: Some(absolute(robot_copy)),
                        out,
                        seed,
                        trials,
                        trot_seconds,
                        no_viewer,
                        mode,
                        serial,
                        fixed: None,
                        truth_csv: false,
                        pin,
                        firmware,
                        sim_link: run::SimLink {
                            usb_cdc_latency_ms: sim_usb_cdc_latency_ms,
                            reset_on_open: sim_reset_on_open,
                        },
                        uncalibrated,
                    }
                }
            };
            std::process::exit(run::run(&args)?);
        }
        Command::Calibrate {
            serial,
            robot,
            out,
            only,
        } => {
            let args = calibrate::CalibrateArgs {
                serial,
                robot: robot.map(absolute),
                out,
                only,
            };
            std::process::exit(calibrate::calibrate(&args)?);
        }
        Command::Drive {
            serial,
            uncalibrated,
            best,
            which,
            params,
            support,
            robot,
        } => {
            let args = drive::DriveArgs {
                serial,
                best,
                which,
                params: params.as_deref().map(drive::parse_params).transpose()?,
                support_m: drive::parse_support(&support)?,
                robot: robot.map(absolute),
                uncalibrated,
            };
            std::process::exit(drive::drive(&args)?);
        }
        Command::Replay {
            best,
            params,
            support,
            seconds,
            out,
            experiment,
            robot,
            seed,
            no_viewer,
        } => {
            let robot_cfg = load_robot(robot.as_ref())?;
            let args = report::replay_args(&report::ReplayRequest {
                best: &best,
                params: &params,
                support: support.as_deref(),
                seconds,
                out,
                experiment: experiment.as_deref(),
                robot: robot.map(absolute),
                robot_cfg: &robot_cfg,
                seed,
                no_viewer,
            })?;
            std::process::exit(run::run(&args)?);
        }
        Command::Report { runs, out, replays } => {
            if replays == Some(0) {
                anyhow::bail!("slimdog report: --replays 0: at least one replay is needed");
            }
            report::report(&runs, &out, replays)?;
        }
        Command::Sweep {
            file,
            out,
            jobs,
            entry,
            emit,
            report_only,
            list,
            no_report,
        } => {
            let code = sweep::sweep(&sweep::SweepRequest {
                file,
                out: out.unwrap_or_else(|| PathBuf::from(".")),
                jobs,
                entry,
                emit,
                report_only,
                list,
                no_report,
            })?;
            std::process::exit(code);
        }
        Command::Bench { which } => {
            bench::run(&which)?;
        }
        Command::Firmware { which } => {
            firmware::run(&which)?;
        }
        Command::Check { robot, experiments } => {
            let robot_cfg = load_robot(robot.as_ref()).context("robot description")?;
            println!(
                "robot {}: {} kg, {} servos, {} Hz loop, {} baud",
                robot_cfg.robot.name,
                robot_cfg.robot.total_mass_kg,
                robot_cfg.servos.len(),
                robot_cfg.controller.rate_hz,
                robot_cfg.serial.baud
            );
            for path in &experiments {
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
        }
        Command::LinkBudget { robot, baud } => {
            let robot_cfg = load_robot(robot.as_ref())?;
            let bauds = if baud.is_empty() {
                vec![robot_cfg.serial.baud]
            } else {
                baud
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
        }
    }
    Ok(())
}
