//! `slimdog`: the command line users run.

mod bench;
mod calibrate;
mod child;
mod commands;
mod drive;
mod fall_detection;
mod firmware;
mod report;
mod run;
mod stats;
mod sweep;
mod term;
mod wear;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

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
    Run(RunCmd),
    /// Run one parameter set of a run's best.toml once (the paper's P3 evaluation, and the runs
    /// behind Fig. 3 and 4), with the simulator's ground truth in ground_truth.csv.
    Replay(ReplayCmd),
    /// The paper's results for run directories: Fig. 2-4 as PNG and report.md, its claims
    /// checked with a rank test and a bootstrap interval on fresh replays of each run's P1 and
    /// P3 (made first, unless made before with the same parameters, length and seed).
    Report(ReportCmd),
    /// Drive the robot live from this terminal: one parameter set trots in real time on the
    /// simulator (or a robot on --serial); keys stand, trot, stop and change the parameters
    /// within Table 1's bounds; the view shows attitude, rope force, round trip, lateness,
    /// stale ticks and the controller's state.
    Drive(DriveCmd),
    /// Calibrate a robot: jog each servo (only it powered) to its neutral and its ends, tare
    /// and scale the gauge with a known mass, read the IMU's bias and level at rest; writes a
    /// robot description with what was measured (give it to the other commands with --robot).
    /// On the simulator, `slimdog-sim --mode realtime --operator-stdin` is the operator's hands.
    Calibrate(CalibrateCmd),
    /// Run a sweep file's entries (experiments x robot variants x seeds, each a `slimdog run`
    /// and its P1 replay) on a local pool, resumably, then `slimdog report` over them; or one
    /// entry (`--entry I`, what a cluster's task runs); or write a Slurm job array or a
    /// Kubernetes Indexed Job that runs them (`--emit`).
    Sweep(SweepCmd),
    /// Benchmarks of the whole chain.
    Bench {
        #[command(subcommand)]
        which: bench::Which,
    },
    /// Load and validate a robot description and experiments; print what they say.
    Check(CheckCmd),
    /// The Arduino Mega 2560 firmware (firmware/): build it for a robot description (ELF and
    /// Intel HEX, with its flash and RAM use), or flash it with avrdude.
    Firmware {
        #[command(subcommand)]
        which: firmware::Which,
    },
    /// Print the serial link budget of the robot's baud rate and loop rate.
    LinkBudget(LinkBudgetCmd),
}

/// The arguments of `slimdog run`.
#[derive(Debug, clap::Args)]
struct RunCmd {
    /// The experiment file, or the name of a shipped one (minimum-support,
    /// reducing-support, no-support).
    #[arg(required_unless_present = "resume")]
    experiment: Option<String>,
    /// Continue an interrupted run directory with the arguments it was started with.
    #[arg(long, conflicts_with_all = ["experiment", "out", "seed", "trials", "trot_seconds", "no_viewer", "robot", "serial", "mode", "pin", "physics"])]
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
    /// The simulator's physics engine: rapier, or mujoco (a slimdog-sim built with the
    /// `mujoco` feature).
    #[arg(long, value_enum, conflicts_with = "serial")]
    physics: Option<slimdog_config::Physics>,
}

/// The arguments of `slimdog replay`.
#[derive(Debug, clap::Args)]
struct ReplayCmd {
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
    /// The simulator's physics engine: rapier, or mujoco (a slimdog-sim built with the
    /// `mujoco` feature): a gait learnt in one engine replayed in the other (default: the
    /// engine the run ran on, from its run.json).
    #[arg(long, value_enum)]
    physics: Option<slimdog_config::Physics>,
}

/// The arguments of `slimdog report`.
#[derive(Debug, clap::Args)]
struct ReportCmd {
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
    /// Do not replay P1, P2 and P3 on the engine each run did not learn on (made by default
    /// when slimdog-sim has both engines: the "Across engines" table; replays already made are
    /// shown in any case).
    #[arg(long)]
    no_across_engines: bool,
}

/// The arguments of `slimdog drive`.
#[derive(Debug, clap::Args)]
struct DriveCmd {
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
}

/// The arguments of `slimdog calibrate`.
#[derive(Debug, clap::Args)]
struct CalibrateCmd {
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
}

/// The arguments of `slimdog sweep`.
#[derive(Debug, clap::Args)]
struct SweepCmd {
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
}

/// The arguments of `slimdog check`.
#[derive(Debug, clap::Args)]
struct CheckCmd {
    /// The robot description (default: the shipped config/slimdog.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Experiment files to check against the robot.
    experiments: Vec<PathBuf>,
}

/// The arguments of `slimdog link-budget`.
#[derive(Debug, clap::Args)]
struct LinkBudgetCmd {
    /// The robot description (default: the shipped config/slimdog.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Baud rates to show instead of the configured one.
    #[arg(long)]
    baud: Vec<u32>,
}

/// Parse the command line and run its subcommand.
fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Run(c) => commands::cmd_run(c),
        Command::Calibrate(c) => commands::cmd_calibrate(c),
        Command::Drive(c) => commands::cmd_drive(c),
        Command::Replay(c) => commands::cmd_replay(c),
        Command::Report(c) => commands::cmd_report(c),
        Command::Sweep(c) => commands::cmd_sweep(c),
        Command::Bench { which } => bench::run(&which),
        Command::Firmware { which } => firmware::run(&which),
        Command::Check(c) => commands::cmd_check(c),
        Command::LinkBudget(c) => commands::cmd_link_budget(c),
    }
}
