//! `rt-controller`: the 200 Hz control daemon.
//!
//! ```text
//! rt-controller --experiment config/experiments/reducing-support.toml --instance NAME
//!               (--port /dev/ttyACM0 | --link-file PATH) [--mode realtime|lockstep]
//!               [--robot config/slimdog.toml] [--cpu N] [--report PATH]
//! ```
//!
//! Exit status: 0 when the experiment is done or on SIGINT/SIGTERM (after the robot was brought
//! to standing and its servos disabled), 2 after a safe stop (link lost, device watchdog, device
//! reset), 1 on any other error (a refused plan, a failed sensor, a probe that found the link too
//! slow, ...).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::bail;
use clap::Parser;
use rt_controller::clock::{LockstepClock, MonotonicClock};
use rt_controller::device::{FramedDevice, SerialLink};
use rt_controller::ipc::{BusCounts, WorkerBus};
use rt_controller::report::StopKind;
use rt_controller::runtime::{
    Pacing, RunStats, Runtime, RuntimeConfig, RuntimeError, Stop, latency_timer_fix,
    latency_timer_ms,
};
use slimdog_config::{ExperimentConfig, Mode, RobotConfig, TransportUse};
use slimdog_protocol::files::LinkFile;
use slimdog_protocol::shm::TrialEnd;

/// The 200 Hz controller: Raibert in-place trot through the serial link.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(flatten)]
    robot: slimdog_config::cli::RobotArg,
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

fn read_link_file(path: &Path) -> anyhow::Result<LinkFile> {
    for _ in 0..3000 {
        if let Ok(Some(link)) = LinkFile::read(path) {
            return Ok(link);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    bail!(
        "rt-controller: no serial port path appeared in {} within 30 s",
        path.display()
    )
}

/// Start the session and run it; the stats and the bus's counts whatever the outcome.
fn drive<C, D>(
    mut rt: Runtime<C, D, WorkerBus>,
) -> (Result<Stop, RuntimeError>, RunStats, BusCounts)
where
    C: rt_controller::clock::Clock,
    D: rt_controller::device::Device,
{
    let result = rt.start().and_then(|()| rt.run(None));
    let stats = rt.stats().clone();
    let counts = rt.bus_mut().close();
    (result, stats, counts)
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

/// Parse the command line, run the experiment and print (and with `--report` write) the
/// shutdown report; the run's error, if any, after the report.
fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let robot = cli.robot.load()?;
    let experiment = ExperimentConfig::load(&cli.experiment, &robot)?;
    let (port, peer_pid) = serial_port(&cli, &robot)?;
    // The bus's worker thread first: it keeps the normal scheduling policy (threads started
    // after the set-up below would inherit SCHED_FIFO).
    let bus = WorkerBus::open(&cli.instance)?;
    let fifo = set_up_scheduling(&cli, &robot);
    let transport = robot.serial.transport_for(&port);
    let device = open_device(&robot, &port, peer_pid, &transport)?;
    let cfg = runtime_config(&cli, &robot, &experiment, &port, &transport);
    tracing::info!(
        "rt-controller: {:?} on {port}, instance {}",
        cli.mode,
        cli.instance
    );
    let memory = match rt_controller::rt::lock_memory() {
        Ok(m) => m,
        Err(w) => {
            tracing::warn!("rt-controller: {w}");
            w
        }
    };
    let (result, stats, bus) = run_session(cli.mode, &robot, cfg, device, bus)?;
    let (stop, safe_stop) = stop_of(&result);
    let report = rt_controller::report::of_run(&stats, stop, safe_stop, fifo, memory, bus);
    println!("{}", serde_json::to_string(&report)?);
    if let Some(path) = &cli.report {
        report.write(path)?;
    }
    result?;
    Ok(())
}

/// The serial port to open and the process behind it, if known: `--port`, the port a
/// `--link-file` names, or the robot description's `serial.port`.
fn serial_port(cli: &Cli, robot: &RobotConfig) -> anyhow::Result<(String, Option<u32>)> {
    // The simulator's link file also names its process, which a lockstep wait looks at.
    Ok(match (&cli.port, &cli.link_file) {
        (Some(p), _) => (p.clone(), None),
        (None, Some(f)) => {
            let link = read_link_file(f)?;
            (link.port, link.pid)
        }
        (None, None) => {
            if robot.serial.port.is_empty() {
                bail!(
                    "rt-controller: no serial port: give --port, --link-file, or serial.port in the robot description"
                )
            }
            (robot.serial.port.clone(), None)
        }
    })
}

/// Set up real-time scheduling (realtime mode) or only the CPU pinning (lockstep with
/// `--cpu`), warning about what could not be had; whether the loop runs under SCHED_FIFO.
fn set_up_scheduling(cli: &Cli, robot: &RobotConfig) -> bool {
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
    fifo
}

/// Open the serial link on `port`, wait out its transport's settling time and drop what
/// arrived meanwhile where the transport asks for it; the framed device on it.
fn open_device(
    robot: &RobotConfig,
    port: &str,
    peer_pid: Option<u32>,
    transport: &TransportUse,
) -> anyhow::Result<FramedDevice<SerialLink>> {
    let write_timeout =
        Duration::from_secs_f64(robot.controller.write_timeout_share * robot.controller.period_s());
    let mut link =
        SerialLink::open(port, robot.serial.baud, write_timeout)?.with_peer_pid(peer_pid);
    if transport.settle_ms > 0 {
        tracing::info!(
            "rt-controller: {port} is a {} link: waiting {} ms after opening it{}",
            transport.transport.name(),
            transport.settle_ms,
            if transport.flush_input {
                " (the board resets when the port opens; what its bootloader sends is dropped)"
            } else {
                ""
            }
        );
        std::thread::sleep(Duration::from_millis(transport.settle_ms));
    }
    if transport.flush_input {
        link.discard_input()?;
    }
    Ok(FramedDevice::new(link))
}

/// The loop's configuration for this robot, experiment and port: the transport's answer lag
/// (realtime), the adapter's latency timer (warned about above 1 ms) and how to reflash.
fn runtime_config(
    cli: &Cli,
    robot: &RobotConfig,
    experiment: &ExperimentConfig,
    port: &str,
    transport: &TransportUse,
) -> RuntimeConfig {
    let mut cfg = RuntimeConfig::new(robot, experiment);
    if cli.mode == Mode::Realtime {
        cfg.answer_lag = transport.answer_lag_periods;
    }
    cfg.adapter_latency_timer_ms = latency_timer_ms(port);
    // What to run when the device's firmware was built for other robot numbers: the
    // simulator's port (its link file) runs an emulated firmware ELF, a robot's is flashed.
    cfg.firmware = if cli.link_file.is_some() {
        cfg.firmware.emulated(cli.robot.path())
    } else {
        cfg.firmware.board(port, cli.robot.path())
    };
    if let Some(ms) = cfg.adapter_latency_timer_ms {
        let fix = latency_timer_fix(port);
        if ms > 1 {
            tracing::warn!(
                "rt-controller: {port} is a USB-serial adapter with a {ms} ms latency timer: every answer may wait that long; set it to 1 ms with `{fix}`"
            );
        }
        cfg.port_fix = Some(fix);
    }
    cfg
}

/// Build the runtime on the clock `mode` calls for and drive it (see [`drive`]).
fn run_session(
    mode: Mode,
    robot: &RobotConfig,
    cfg: RuntimeConfig,
    device: FramedDevice<SerialLink>,
    bus: WorkerBus,
) -> anyhow::Result<(Result<Stop, RuntimeError>, RunStats, BusCounts)> {
    Ok(match mode {
        Mode::Realtime => {
            let rt = Runtime::new(
                robot,
                cfg,
                MonotonicClock::new(),
                device,
                bus,
                Pacing::Realtime,
            )?;
            drive(rt)
        }
        Mode::Lockstep => {
            let timeout = Duration::from_secs_f64(robot.controller.lockstep_timeout_s);
            let rt = Runtime::new(
                robot,
                cfg,
                LockstepClock::new(),
                device,
                bus,
                Pacing::Lockstep { timeout },
            )?;
            drive(rt)
        }
    })
}

/// How the run stopped, for the report, and for a safe stop or sensor fault its reason and
/// cause.
fn stop_of(result: &Result<Stop, RuntimeError>) -> (StopKind, Option<(String, TrialEnd)>) {
    let stop = match result {
        Ok(Stop::Done) => StopKind::Done,
        Ok(Stop::Terminated) => StopKind::Terminated,
        Ok(Stop::TickLimit) => StopKind::TickLimit,
        Err(RuntimeError::SafeStop { .. }) => StopKind::SafeStop,
        Err(RuntimeError::PlanRefused { .. }) => StopKind::PlanRefused,
        Err(RuntimeError::SensorFault { .. }) => StopKind::SensorFault,
        Err(_) => StopKind::Error,
    };
    let safe_stop = match result {
        Err(RuntimeError::SafeStop { reason, cause, .. }) => Some((reason.clone(), *cause)),
        Err(RuntimeError::SensorFault { what, cause, .. }) => Some((what.clone(), *cause)),
        _ => None,
    };
    (stop, safe_stop)
}
