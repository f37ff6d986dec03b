//! `slimdog-sim`: the simulated Slimdog behind the serial protocol on a pseudo-terminal.
//!
//! ```text
//! slimdog-sim [--mode lockstep|realtime] [--physics rapier|mujoco] [--seed N] [--instance NAME] [--link-file PATH] [--robot PATH]
//!             [--truth-csv FILE] [--wear-file FILE] [--carry-over] [--firmware ELF]
//!             [--usb-cdc-latency-ms 4] [--reset-on-open [--bootloader-s 1.5]]
//! slimdog-sim selftest [--json] [--physics rapier|mujoco] [--seed N] [--robot PATH] [--rig NAME|PATH]
//! slimdog-sim engines
//! slimdog-sim mjcf [--robot PATH] [--rig NAME|PATH] [--support-cm CM] [--out FILE]
//! ```

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use slimdog_config::{Mode, Physics, RobotConfig};
use slimdog_sim::device::Clocking;
use slimdog_sim::link::{ServeOptions, serve};

/// The simulated Slimdog on its rope, speaking the robot's serial protocol on a pseudo-terminal.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    robot: slimdog_config::cli::RobotArg,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1, global = true)]
    seed: u64,
    /// lockstep: each command advances the world one control period (deterministic, as fast as
    /// the CPU allows); realtime: physics paced by the monotonic clock.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// The physics engine: rapier (always built) or mujoco (built with the `mujoco` feature:
    /// the same robot file as an MJCF model in MuJoCo 3.17.0, the same servo model and
    /// sensors). The self-test tests this engine.
    #[arg(long, value_enum, default_value_t = Physics::Rapier, global = true)]
    physics: Physics,
    /// Publish ground truth on slimdog/<INSTANCE>/ground-truth.
    #[arg(long)]
    instance: Option<String>,
    /// Write the path of the serial port to this file once it is open.
    #[arg(long)]
    link_file: Option<PathBuf>,
    /// Also write the ground truth (one row a control period) to this CSV file.
    #[arg(long)]
    truth_csv: Option<PathBuf>,
    /// Append each trial's wear from the ground truth (one JSON line a trial: falls, impacts,
    /// servo saturation, work and heat, joint-limit hits, rope) to this file.
    #[arg(long)]
    wear_file: Option<PathBuf>,
    /// The session number stamped on each line of --wear-file (`slimdog run`'s invocation).
    #[arg(long, default_value_t = 1)]
    wear_session: u32,
    /// Let each trial start from whatever the last one left (a robot tipped over on its rope
    /// included) instead of standing it up at the rig's centre first, as the paper's operator
    /// did: the experiment's `timing.re_stand = false`.
    #[arg(long)]
    carry_over: bool,
    /// Run this firmware ELF (firmware/, built by `cargo build -p slimdog-sim-avr`) in an
    /// emulated ATmega2560 instead of the Rust device model (needs the `firmware` feature).
    #[arg(long)]
    firmware: Option<PathBuf>,
    /// Real time: release the answers on a USB-CDC flush timer of this period, ms (a genuine
    /// Mega's own USB: its ATmega16U2 flushes about every 4 ms).
    #[arg(long)]
    usb_cdc_latency_ms: Option<f64>,
    /// Real time: the board resets whenever the port is opened (a genuine Mega's DTR), its
    /// bootloader holding it for --bootloader-s before the firmware answers, its clock new.
    #[arg(long)]
    reset_on_open: bool,
    /// How long the bootloader holds the board after a reset, s (with --reset-on-open).
    #[arg(long, default_value_t = 1.5)]
    bootloader_s: f64,
    /// Real time: take the operator's actions on the calibration bench from standard input,
    /// one a line: `hold` (the robot held level in the air, legs free), `release`, `hang KG` (a
    /// known mass on the gauge's hook; `hang 0` takes it off). `slimdog calibrate` asks for them.
    #[arg(long)]
    operator_stdin: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the physical self-checks of the model and print the measured figures.
    Selftest {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Test the robot on another rig: a shipped layout by name (two-ropes-four-lines,
        /// single-belly, two-lines-centreline, two-sliding-slings) or a file with a `[rig]` table.
        #[arg(long)]
        rig: Option<String>,
    },
    /// Write the robot and its rig as an MJCF model for MuJoCo (its own viewer:
    /// `python -m mujoco.viewer --mjcf FILE`), standing, the rope at --support-cm.
    Mjcf {
        /// The rig: a shipped layout by name or a file with a `[rig]` table.
        #[arg(long)]
        rig: Option<String>,
        /// The support height, cm (the body's bottom at which the lines go taut); without it,
        /// the lines are slack.
        #[arg(long)]
        support_cm: Option<f64>,
        /// Write to this file instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print the physics engines this build has, one a line (`rapier`, and `mujoco` when built
    /// with the `mujoco` feature).
    Engines,
    /// Time a scripted trot period by period and print where rapier spends it (its stage
    /// counters need the `profiler` feature: `cargo run --release -p slimdog-sim --features
    /// profiler -- profile`).
    Profile {
        /// Control periods to run.
        #[arg(long, default_value_t = 2000)]
        periods: u32,
    },
}

#[cfg(feature = "firmware")]
fn serve_firmware(
    robot: &RobotConfig,
    options: &ServeOptions,
    elf: &std::path::Path,
) -> anyhow::Result<slimdog_sim::link::ServeReport> {
    Ok(slimdog_sim::link::serve_firmware(robot, options, elf)?)
}

#[cfg(not(feature = "firmware"))]
fn serve_firmware(
    _robot: &RobotConfig,
    _options: &ServeOptions,
    elf: &std::path::Path,
) -> anyhow::Result<slimdog_sim::link::ServeReport> {
    anyhow::bail!(
        "slimdog-sim: --firmware {}: this slimdog-sim was built without the `firmware` feature; \
         install gcc-avr avr-libc libsimavr-dev and build it with \
         `cargo build -p slimdog-sim --features firmware`",
        elf.display()
    )
}

/// The self-test on `physics`.
fn selftest(
    robot: &RobotConfig,
    seed: u64,
    physics: Physics,
) -> anyhow::Result<slimdog_sim::selftest::SelfTest> {
    use slimdog_sim::selftest::run_on;
    Ok(match physics {
        Physics::Rapier => run_on::<slimdog_sim::model::World>(robot, seed, physics.name())?,
        #[cfg(feature = "mujoco")]
        Physics::Mujoco => run_on::<slimdog_sim::mujoco::MjWorld>(robot, seed, physics.name())?,
        #[cfg(not(feature = "mujoco"))]
        Physics::Mujoco => anyhow::bail!(
            "slimdog-sim selftest --physics mujoco: this slimdog-sim was built without the `mujoco` feature (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo build --release -p slimdog-sim --features mujoco)"
        ),
    })
}

fn main() -> anyhow::Result<()> {
    slimdog_config::logging::init();
    let cli = Cli::parse();
    let robot = cli.robot.load()?;
    match cli.command {
        Some(Command::Selftest { json, rig }) => {
            let robot = match rig {
                Some(rig) => robot.with_rig(&rig)?,
                None => robot,
            };
            let report = selftest(&robot, cli.seed, cli.physics).context("self-test")?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("{}", serde_json::to_string_pretty(&report)?);
            }
        }
        Some(Command::Mjcf {
            rig,
            support_cm,
            out,
        }) => {
            let robot = match rig {
                Some(rig) => robot.with_rig(&rig)?,
                None => robot,
            };
            if let Some(cm) = support_cm
                && !(cm.is_finite() && (0.0..=100.0 * robot.robot.extended_height_m).contains(&cm))
            {
                anyhow::bail!(
                    "slimdog-sim mjcf: --support-cm {cm} is not between 0 and the robot's extended height ({:.1} cm)",
                    100.0 * robot.robot.extended_height_m
                );
            }
            let text = slimdog_sim::mjcf::mjcf(
                &robot,
                support_cm.map(|cm| cm / 100.0),
                slimdog_sim::mjcf::Drive::PositionServos,
            )?;
            match out {
                Some(path) => std::fs::write(&path, text)
                    .with_context(|| format!("slimdog-sim mjcf: writing {}", path.display()))?,
                None => print!("{text}"),
            }
        }
        Some(Command::Engines) => {
            println!("{}", Physics::Rapier.name());
            if cfg!(feature = "mujoco") {
                println!("{}", Physics::Mujoco.name());
            }
        }
        Some(Command::Profile { periods }) => {
            let report = slimdog_sim::selftest::profile(&robot, cli.seed, periods)?;
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        None => {
            if cli.physics == Physics::Mujoco && (cli.firmware.is_some() || cli.operator_stdin) {
                anyhow::bail!(
                    "slimdog-sim: --physics mujoco runs the Rust device model on MuJoCo; the emulated firmware (--firmware) and the operator's bench (--operator-stdin) run on rapier only"
                );
            }
            let options = ServeOptions {
                physics: cli.physics,
                clocking: match cli.mode {
                    Mode::Lockstep => Clocking::Lockstep,
                    Mode::Realtime => Clocking::Realtime,
                },
                seed: cli.seed,
                link_file: cli.link_file,
                truth_csv: cli.truth_csv,
                wear_file: cli.wear_file.map(|p| (p, cli.wear_session)),
                re_stand_each_trial: !cli.carry_over,
                instance: cli.instance,
                stop: None,
                usb_cdc_latency_ms: cli.usb_cdc_latency_ms,
                reset_on_open_s: cli.reset_on_open.then_some(cli.bootloader_s),
                operator_stdin: cli.operator_stdin,
            };
            let report = match &cli.firmware {
                None => serve(&robot, &options)?,
                Some(elf) => serve_firmware(&robot, &options, elf)?,
            };
            tracing::info!(
                "slimdog-sim: done: {:.1} s simulated in {:.1} s, {} commands, {} bad frames, {} ground-truth samples, {} re-stands",
                report.simulated_s,
                report.wall_s,
                report.stats.commands,
                report.stats.bad_frames,
                report.truth_published,
                report.stats.re_stands
            );
        }
    }
    Ok(())
}
