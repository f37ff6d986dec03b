//! `slimdog`: the command line users run.

mod run;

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
    /// Run an experiment on the simulated robot (lockstep): slimdog-sim, rt-controller,
    /// optimizer and viewer-bridge on one instance, results in the run directory.
    Run {
        /// The experiment file, or the name of a shipped one (minimum-support,
        /// reducing-support, no-support).
        experiment: String,
        /// The run directory (default runs/<experiment>-<unix time>). An existing one resumes.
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
    },
    /// Load and validate a robot description and experiments; print what they say.
    Check {
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Experiment files to check against the robot.
        experiments: Vec<PathBuf>,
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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            experiment,
            out,
            seed,
            trials,
            trot_seconds,
            no_viewer,
            robot,
        } => {
            let robot_cfg = load_robot(robot.as_ref())?;
            let given = PathBuf::from(&experiment);
            let (path, name) = if given.exists() {
                let e = ExperimentConfig::load(&given, &robot_cfg)?;
                (given, e.name)
            } else {
                let e = ExperimentConfig::embedded(&experiment, &robot_cfg)
                    .with_context(|| format!("slimdog: no experiment file {experiment} and no shipped experiment of that name"))??;
                (PathBuf::new(), e.name)
            };
            let out = out.unwrap_or_else(|| {
                let secs = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs());
                PathBuf::from(format!("runs/{name}-{secs}"))
            });
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let path = if path.as_os_str().is_empty() {
                // A shipped experiment: write its text into the run directory and run that.
                let text = slimdog_config::EMBEDDED_EXPERIMENTS
                    .iter()
                    .find(|(n, _)| *n == experiment)
                    .map(|(_, t)| *t)
                    .unwrap_or_default();
                let p = out.join(format!("{experiment}.toml"));
                std::fs::write(&p, text)?;
                p
            } else {
                path
            };
            let code = run::run(&run::RunArgs {
                experiment: path,
                robot,
                out,
                seed,
                trials,
                trot_seconds,
                no_viewer,
            })?;
            std::process::exit(code);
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
                let verdict = if budget.fits(0.5) {
                    "fits"
                } else {
                    "does NOT fit half the period"
                };
                println!("{budget}: {verdict}");
            }
        }
    }
    Ok(())
}
