//! `rt-controller`: the 200 Hz control daemon.
//!
//! ```text
//! rt-controller --experiment config/experiments/reducing-support.toml --instance NAME
//!               (--port /dev/ttyACM0 | --link-file PATH) [--mode realtime|lockstep]
//!               [--robot config/slimdog.toml] [--cpu N] [--report PATH]
//! ```
//!
//! Exit status: 0 when the experiment is done or on SIGINT/SIGTERM (after a safe shutdown),
//! 2 after a safe stop (link lost, device watchdog), 1 on any other error.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use rt_controller::clock::{LockstepClock, MonotonicClock};
use rt_controller::device::{FramedDevice, SerialLink};
use rt_controller::ipc::IpcBus;
use rt_controller::runtime::{Pacing, RunStats, Runtime, RuntimeConfig, RuntimeError, Stop};
use slimdog_config::{ExperimentConfig, RobotConfig};

/// The 200 Hz controller: Raibert in-place trot through the serial link.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// The robot description (default: the shipped config/slimdog.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// The experiment (for the parameter bounds plans must keep).
    #[arg(long)]
    experiment: PathBuf,
    /// The run's instance name (iceoryx2 services slimdog/<instance>/...).
    #[arg(long)]
    instance: String,
    /// The serial port (a robot's /dev/ttyACM0, or the simulator's pty).
    #[arg(long, conflicts_with = "link_file")]
    port: Option<String>,
    /// Read the port's path from this file (written by slimdog-sim); waits for it to appear.
    #[arg(long)]
    link_file: Option<PathBuf>,
    /// realtime: absolute deadlines on the monotonic clock; lockstep: device time, one period
    /// per answer (with the simulator in lockstep).
    #[arg(long, value_enum, default_value_t = Mode::Realtime)]
    mode: Mode,
    /// Pin the loop thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Write the shutdown report (JSON) here too.
    #[arg(long)]
    report: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum Mode {
    Realtime,
    Lockstep,
}

fn read_link_file(path: &Path) -> anyhow::Result<String> {
    for _ in 0..3000 {
        if let Ok(text) = std::fs::read_to_string(path) {
            let t = text.trim();
            if !t.is_empty() {
                return Ok(t.to_string());
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    bail!(
        "rt-controller: no serial port path appeared in {} within 30 s",
        path.display()
    )
}

fn report_json(
    stats: &RunStats,
    stop: &str,
    reason: Option<String>,
    fifo: bool,
) -> serde_json::Value {
    serde_json::json!({
        "stop": stop,
        "safe_stop_reason": reason,
        "ticks": stats.ticks,
        "trials": stats.trials,
        "stale_ticks": stats.stale,
        "overruns": stats.overruns,
        "safe_stops": stats.safe_stops,
        "rejected_samples": stats.rejected_samples,
        "rejected_plans": stats.rejected_plans,
        "repeated_summaries": stats.repeated_summaries,
        "lateness_us": stats.lateness.percentiles(),
        "compute_us": stats.compute.percentiles(),
        "sched_fifo": fifo,
    })
}

fn main() {
    slimdog_config::logging::init();
    match run() {
        Ok(()) => {}
        Err(e) => {
            let safe_stop = e
                .downcast_ref::<RuntimeError>()
                .is_some_and(|r| matches!(r, RuntimeError::SafeStop { .. }));
            eprintln!("{e:#}");
            std::process::exit(if safe_stop { 2 } else { 1 });
        }
    }
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let robot = RobotConfig::load_or_default(cli.robot.as_deref())?;
    let experiment = ExperimentConfig::load(&cli.experiment, &robot)?;
    let port = match (&cli.port, &cli.link_file) {
        (Some(p), _) => p.clone(),
        (None, Some(f)) => read_link_file(f)?,
        (None, None) => {
            if robot.serial.port.is_empty() {
                bail!(
                    "rt-controller: no serial port: give --port, --link-file, or serial.port in the robot description"
                )
            }
            robot.serial.port.clone()
        }
    };
    let mut fifo = false;
    if cli.mode == Mode::Realtime {
        let status = rt_controller::rt::setup(robot.controller.rt_priority, cli.cpu);
        for w in &status.warnings {
            tracing::warn!("rt-controller: {w}");
        }
        if !status.fifo {
            tracing::warn!(
                "rt-controller: running without SCHED_FIFO (timer slack 1 ns: {}); expect a millisecond lateness tail",
                status.timer_slack_1ns
            );
        }
        fifo = status.fifo;
    } else if let Some(cpu) = cli.cpu {
        let status = rt_controller::rt::setup(robot.controller.rt_priority, Some(cpu));
        tracing::info!(
            "rt-controller: lockstep, pinned to CPU {:?}",
            status.pinned_cpu
        );
    }
    let link = SerialLink::open(&port, robot.serial.baud)?;
    if robot.serial.open_settle_ms > 0 {
        std::thread::sleep(Duration::from_millis(robot.serial.open_settle_ms));
    }
    let device = FramedDevice::new(link);
    let bus = IpcBus::open(&cli.instance)?;
    let cfg = RuntimeConfig::new(&robot, &experiment);
    tracing::info!(
        "rt-controller: {:?} on {port}, instance {}",
        cli.mode,
        cli.instance
    );
    let (result, stats) = match cli.mode {
        Mode::Realtime => {
            let mut rt = Runtime::new(
                &robot,
                cfg,
                MonotonicClock::new(),
                device,
                bus,
                Pacing::Realtime,
            )?;
            rt.start()?;
            let r = rt.run(None);
            (r, rt.stats().clone())
        }
        Mode::Lockstep => {
            let timeout = Duration::from_secs_f64(robot.controller.lockstep_timeout_s);
            let mut rt = Runtime::new(
                &robot,
                cfg,
                LockstepClock::new(),
                device,
                bus,
                Pacing::Lockstep { timeout },
            )?;
            rt.start()?;
            let r = rt.run(None);
            (r, rt.stats().clone())
        }
    };
    let stop = match &result {
        Ok(Stop::Done) => "done",
        Ok(Stop::Terminated) => "terminated",
        Ok(Stop::TickLimit) => "tick-limit",
        Err(RuntimeError::SafeStop { .. }) => "safe-stop",
        Err(_) => "error",
    };
    let reason = match &result {
        Err(RuntimeError::SafeStop { reason, .. }) => Some(reason.clone()),
        _ => None,
    };
    let report = report_json(&stats, stop, reason, fifo);
    println!("{report}");
    if let Some(path) = &cli.report {
        std::fs::write(path, format!("{report}\n"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    result?;
    Ok(())
}
