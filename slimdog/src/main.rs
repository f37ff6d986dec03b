//! `slimdog`: the command line users run. The subcommands come with the experiment issue.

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
    Ok(match path {
        Some(p) => RobotConfig::load(p)?,
        None => RobotConfig::embedded_default()?,
    })
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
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
