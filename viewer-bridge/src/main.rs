//! `viewer-bridge`: one run's iceoryx2 services into a Rerun recording.
//!
//! ```text
//! viewer-bridge --instance NAME [--rrd runs/NAME/recording.rrd] [--connect [URL]] [--robot PATH]
//!               [--recording-id ID] [--scene-hz HZ] [--series-hz HZ] [--status-hz HZ] [--full-rate]
//! viewer-bridge bench [--samples N]      # sustained samples/s and bytes per simulated minute
//! viewer-bridge sizes FILE.rrd [--sim-minutes M]   # what each entity costs in the file
//! viewer-bridge views                    # the layout's views as JSON, for the viewer check
//! ```
//!
//! Exit codes: 0 on SIGINT/SIGTERM after flushing; `slimdog_protocol::exit::RECORDING_LOST`
//! when the recording file cannot be written (said on stderr); 1 on any other error.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;
use slimdog_config::RobotConfig;
use slimdog_protocol::exit::RECORDING_LOST;
use slimdog_protocol::shm::{ServiceKind, Telemetry, open_service};
use viewer_bridge::{Bridge, BridgeError, Rates, RecordingIdentity, Sinks, Subscriptions, run};

/// Forward a run's telemetry, plans, summaries and ground truth into a Rerun recording.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The run's instance name.
    #[arg(long)]
    instance: Option<String>,
    /// Write the recording to this .rrd file.
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Create this file once subscribed to every service (so a launcher can wait for it).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// Stream to a running viewer (default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 0..=1, default_missing_value = "rerun+http://127.0.0.1:9876/proxy")]
    connect: Option<String>,
    /// The robot description (default: the shipped config/slimdog.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Rerun's recording id (default: a random one). Give the same id to every recording of
    /// one run (`slimdog run` gives its run's) and the viewer merges them into one.
    #[arg(long)]
    recording_id: Option<String>,
    /// Rate of the 3-D scene in device time, Hz.
    #[arg(long, default_value_t = Rates::default().scene_hz)]
    scene_hz: f64,
    /// Rate of the attitude, joint, force and CoG series and of the per-trial traces, Hz.
    #[arg(long, default_value_t = Rates::default().series_hz)]
    series_hz: f64,
    /// Rate of the loop's health and the controller's state series, Hz.
    #[arg(long, default_value_t = Rates::default().status_hz)]
    status_hz: f64,
    /// Every series sample (the 200 Hz of the loop), whatever the series and status rates.
    #[arg(long)]
    full_rate: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Publish telemetry as fast as possible and bridge it to a temporary file.
    Bench {
        /// Telemetry samples to publish.
        #[arg(long, default_value_t = 120_000)]
        samples: u64,
        /// Keep the recording at this path (default: a temporary file, removed).
        #[arg(long)]
        keep: Option<PathBuf>,
    },
    /// The views of the layout as JSON (for `tests/viewer/check_viewer.py`).
    Views,
    /// What each entity of a recording costs in the file, largest first.
    Sizes {
        /// The .rrd file.
        rrd: PathBuf,
        /// Simulated minutes it holds (prints bytes per simulated minute too).
        #[arg(long)]
        sim_minutes: Option<f64>,
    },
}

fn main() -> anyhow::Result<()> {
    slimdog_config::logging::init();
    let cli = Cli::parse();
    match bridge(cli) {
        Err(e) if matches!(e.downcast_ref(), Some(BridgeError::RecordingLost { .. })) => {
            eprintln!("{e}; the bridge stops (exit code {RECORDING_LOST})");
            std::process::exit(RECORDING_LOST);
        }
        other => other,
    }
}

fn bridge(cli: Cli) -> anyhow::Result<()> {
    let robot = RobotConfig::load_or_default(cli.robot.as_deref())?;
    match cli.command {
        Some(Command::Bench { samples, keep }) => bench(&robot, samples, keep),
        Some(Command::Views) => {
            print!("{}", viewer_bridge::blueprint::views_json(&[]));
            Ok(())
        }
        Some(Command::Sizes { rrd, sim_minutes }) => {
            let sizes = viewer_bridge::sizes::entity_sizes(&rrd)?;
            let total: u64 = sizes.iter().map(|(_, b)| b).sum();
            let file = std::fs::metadata(&rrd)
                .with_context(|| format!("viewer-bridge: {}", rrd.display()))?
                .len();
            let mut out = std::io::stdout().lock();
            writeln!(out, "{:>12}  {:>6}  entity", "bytes", "share")?;
            for (entity, bytes) in &sizes {
                writeln!(
                    out,
                    "{bytes:>12}  {:>5.1}%  {entity}",
                    100.0 * *bytes as f64 / total.max(1) as f64
                )?;
            }
            writeln!(
                out,
                "{total:>12}  in all the messages; the file is {file} bytes (the rest: its header and the footer's index of the chunks)"
            )?;
            if let Some(m) = sim_minutes.filter(|m| *m > 0.0) {
                writeln!(out, "{:.0} bytes per simulated minute", file as f64 / m)?;
            }
            Ok(())
        }
        None => {
            let instance = cli
                .instance
                .context("viewer-bridge: --instance NAME is required")?;
            let sinks = Sinks {
                rrd: cli.rrd,
                connect: cli.connect,
            };
            let subs = Subscriptions::open(&instance)?;
            let identity = RecordingIdentity {
                name: instance.clone(),
                id: cli.recording_id,
            };
            let rates = if cli.full_rate {
                Rates::full(cli.scene_hz)
            } else {
                Rates {
                    scene_hz: cli.scene_hz,
                    series_hz: cli.series_hz,
                    status_hz: cli.status_hz,
                }
            };
            let mut bridge = Bridge::new(&robot, &sinks, &identity, rates)?;
            tracing::info!("viewer-bridge: recording slimdog/{instance}/* to {sinks:?}");
            if let Some(path) = &cli.ready_file {
                std::fs::write(path, "ready\n")
                    .with_context(|| format!("viewer-bridge: writing {}", path.display()))?;
            }
            let stats = run(&subs, &mut bridge, Duration::from_secs(1), &|| false)?;
            tracing::info!("viewer-bridge: done: {stats:?}");
            println!(
                "{{\"telemetry\":{},\"telemetry_dropped\":{},\"truth\":{},\"truth_dropped\":{},\"plans\":{},\"summaries\":{}}}",
                stats.telemetry,
                stats.telemetry_dropped,
                stats.truth,
                stats.truth_dropped,
                stats.plans,
                stats.summaries
            );
            Ok(())
        }
    }
}

fn bench(robot: &RobotConfig, samples: u64, keep: Option<PathBuf>) -> anyhow::Result<()> {
    let instance = format!("bench-{}-bridge", std::process::id());
    let dir = std::env::temp_dir().join(&instance);
    std::fs::create_dir_all(&dir)?;
    let path = keep.clone().unwrap_or_else(|| dir.join("bench.rrd"));
    let subs = Subscriptions::open(&instance)?;
    let mut bridge = Bridge::new(
        robot,
        &Sinks {
            rrd: Some(path.clone()),
            connect: None,
        },
        &RecordingIdentity {
            name: instance.clone(),
            id: None,
        },
        Rates::default(),
    )?;
    let publisher_instance = instance.clone();
    let publisher = std::thread::spawn(move || -> anyhow::Result<()> {
        let node = NodeBuilder::new().create::<ipc::Service>()?;
        let service =
            open_service::<Telemetry>(&node, &publisher_instance, ServiceKind::Telemetry)?;
        let p = service.publisher_builder().create()?;
        for k in 0..samples {
            let t = Telemetry {
                tick: k,
                device_time_us: k * 5000,
                roll_rad: (k as f32 * 0.01).sin() * 0.05,
                gauge_force_n: 5.0,
                // The gauge's 80 Hz on the 200 Hz loop.
                gauge_new: u8::from((k * 80) / 200 != (k.max(1) - 1) * 80 / 200),
                ..Default::default()
            };
            p.loan_uninit()?.write_payload(t).send()?;
            // 20,000 samples/s: a lockstep run at 100x real time.
            if k % 100 == 99 {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        Ok(())
    });
    let start = Instant::now();
    while !publisher.is_finished() || subs.drain(&mut bridge)? > 0 {
        if subs.drain(&mut bridge)? == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    publisher
        .join()
        .map_err(|_| anyhow::anyhow!("publisher panicked"))??;
    subs.drain(&mut bridge)?;
    bridge.finish()?;
    let wall = start.elapsed().as_secs_f64();
    let stats = bridge.stats();
    drop(bridge);
    let bytes = std::fs::metadata(&path)?.len();
    let sim_minutes = samples as f64 * 0.005 / 60.0;
    println!(
        "{{\"samples\":{},\"received\":{},\"dropped\":{},\"wall_s\":{:.3},\"samples_per_s\":{:.0},\"rrd_bytes\":{},\"bytes_per_sim_minute\":{:.0}}}",
        samples,
        stats.telemetry,
        stats.telemetry_dropped,
        wall,
        stats.telemetry as f64 / wall,
        bytes,
        bytes as f64 / sim_minutes
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
