//! `slimdog bench engines`: the main job on each physics engine (rapier, MuJoCo), the same seed,
//! in one invocation, the engines alternating `--repeats` times; one JSON object. For each
//! engine: the wall times and their median, the simulated time and ticks, and where a control
//! period goes in the chain: each process's CPU time per tick (simulator, controller, bridge,
//! optimizer; read from /proc every 20 ms while the run goes, so up to 20 ms of a process's last
//! CPU time is missed), the controller's compute and serial round trip (its report, medians),
//! and the link's own share (the round trip less the simulator's CPU time per period: the pty
//! and the wake-ups). Then the ratio of the medians, and the target (≤ 15 s).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use slimdog_config::Physics;
use slimdog_rundir::RunDir;
use slimdog_rundir::controller_report::ControllerReport;
use slimdog_rundir::summary::Summary;

use crate::stats::median;

/// The chain's processes, as `slimdog run` names their pid files (`logs/<name>.pid`).
const PROCESSES: [&str; 4] = ["sim", "controller", "bridge", "optimizer"];

/// How often each process's CPU time is read, ms.
const SAMPLE_MS: u64 = 20;

/// The target: the whole paper experiment in this wall time, s, with the recording.
const TARGET_WALL_S: f64 = 15.0;

/// What `bench engines` is asked.
#[derive(Debug, Clone, clap::Args)]
pub struct EnginesArgs {
    /// The experiment (a shipped name or a file).
    #[arg(default_value = "reducing-support")]
    pub experiment: String,
    /// Runs on each engine (alternating: rapier, MuJoCo, rapier, ...).
    #[arg(long, default_value_t = 1)]
    pub repeats: u32,
    /// Where the runs go, and what each is given.
    #[command(flatten)]
    pub runs_out: super::RunsArgs,
}

/// One run's figures.
#[derive(Debug, Clone, serde::Serialize)]
struct RunFigures {
    wall_s: f64,
    simulated_s: f64,
    ticks: u64,
    best_fitness_pct: Option<f64>,
    /// CPU time of each process over the run, s.
    cpu_s: BTreeMap<&'static str, f64>,
    /// The controller's compute per tick and its serial round trip, medians, µs.
    controller_compute_p50_us: u32,
    round_trip_p50_us: u32,
}

/// A process's CPU time so far, s (user and system), from /proc/PID/stat; None once gone.
fn cpu_time_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The fields after the command's closing parenthesis: state is field 3, utime 14, stime 15.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // SAFETY: sysconf with a valid name has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    Some((utime + stime) / if hz > 0 { hz as f64 } else { 100.0 })
}

/// `slimdog run` on `physics` into `out`, its processes' CPU times sampled as it goes.
fn one_run(args: &EnginesArgs, physics: Physics, out: &Path) -> anyhow::Result<RunFigures> {
    let logs = RunDir::new(out).logs();
    let start = Instant::now();
    let mut run = args
        .runs_out
        .slimdog_run(&args.experiment, &["--physics", physics.name()], out)?
        .spawn()
        .context("slimdog bench engines: cannot start slimdog run")?;
    let mut pids: BTreeMap<&'static str, u32> = BTreeMap::new();
    let mut cpu_s: BTreeMap<&'static str, f64> = BTreeMap::new();
    let status = loop {
        if let Some(status) = run.try_wait()? {
            break status;
        }
        for name in PROCESSES {
            if !pids.contains_key(name)
                && let Ok(text) = std::fs::read_to_string(logs.join(format!("{name}.pid")))
                && let Ok(pid) = text.trim().parse()
            {
                pids.insert(name, pid);
            }
            if let Some(t) = pids.get(name).and_then(|p| cpu_time_s(*p)) {
                cpu_s.insert(name, t);
            }
        }
        std::thread::sleep(Duration::from_millis(SAMPLE_MS));
    };
    let wall_s = start.elapsed().as_secs_f64();
    let summary = Summary::load(out).ok();
    if !status.success() || !summary.as_ref().is_some_and(|s| s.complete) {
        bail!(
            "slimdog bench engines: slimdog run --physics {} did not complete ({status}); see {}",
            physics.name(),
            out.with_extension("log").display()
        );
    }
    let summary = summary.context("slimdog bench engines: no summary")?;
    let report = ControllerReport::load(&RunDir::new(out).controller_report())?;
    Ok(RunFigures {
        wall_s,
        simulated_s: summary.simulated_s,
        ticks: report.ticks,
        best_fitness_pct: summary.best_fitness_pct,
        cpu_s,
        controller_compute_p50_us: report.compute_us[0],
        round_trip_p50_us: report.round_trip_us[0],
    })
}

/// One engine's figures over its runs (medians).
fn engine_json(runs: &[RunFigures]) -> serde_json::Value {
    let med = |f: &dyn Fn(&RunFigures) -> f64| median(&runs.iter().map(f).collect::<Vec<_>>());
    let wall_s = med(&|r| r.wall_s);
    let ticks = med(&|r| r.ticks as f64);
    let per_tick_us = |name: &str| {
        med(&|r| r.cpu_s.get(name).copied().unwrap_or(f64::NAN) / r.ticks.max(1) as f64 * 1e6)
    };
    let sim_us = per_tick_us("sim");
    let rtt = med(&|r| f64::from(r.round_trip_p50_us));
    serde_json::json!({
        "runs": runs,
        "wall_median_s": wall_s,
        "simulated_s": med(&|r| r.simulated_s),
        "realtime_factor": med(&|r| r.simulated_s / r.wall_s),
        "ticks": ticks,
        "per_tick_us": {
            "wall": med(&|r| r.wall_s / r.ticks.max(1) as f64 * 1e6),
            "sim_cpu": sim_us,
            "controller_cpu": per_tick_us("controller"),
            "bridge_cpu": per_tick_us("bridge"),
            "optimizer_cpu": per_tick_us("optimizer"),
            "controller_compute_p50": med(&|r| f64::from(r.controller_compute_p50_us)),
            "round_trip_p50": rtt,
            // The round trip's part outside the simulator: the pty both ways and the wake-ups.
            "link_p50_estimate": rtt - sim_us,
        },
    })
}

/// Run the benchmark; prints one JSON object.
pub fn engines(args: &EnginesArgs) -> anyhow::Result<()> {
    if args.repeats == 0 {
        bail!("slimdog bench engines: --repeats 0: give at least one run on each engine");
    }
    let have = crate::child::sim_engines().context("slimdog bench engines")?;
    if let Some(missing) = Physics::ALL.into_iter().find(|p| !have.contains(p)) {
        bail!(
            "slimdog bench engines: this slimdog-sim has no {} (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo build --release --workspace --features slimdog-sim/mujoco)",
            missing.name()
        );
    }
    let runs_dir = args.runs_out.dir("engines")?;
    let dir = runs_dir.path.clone();
    let mut runs: BTreeMap<&'static str, Vec<RunFigures>> = BTreeMap::new();
    for k in 0..args.repeats {
        for physics in Physics::ALL {
            let out = dir.join(format!("{}-{k}", physics.name()));
            eprintln!(
                "slimdog bench engines: run {} of {} on {} into {}",
                k + 1,
                args.repeats,
                physics.name(),
                out.display()
            );
            let r = one_run(args, physics, &out)?;
            eprintln!(
                "slimdog bench engines: {:.1} s wall, {:.0} s simulated",
                r.wall_s, r.simulated_s
            );
            runs.entry(physics.name()).or_default().push(r);
        }
    }
    let wall = |name: &str| median(&runs[name].iter().map(|r| r.wall_s).collect::<Vec<_>>());
    let (rapier, mujoco) = (wall("rapier"), wall("mujoco"));
    let json = serde_json::json!({
        "bench": "engines",
        "experiment": args.experiment,
        "run_args": args.runs_out.run_args,
        "repeats": args.repeats,
        "engines": runs
            .iter()
            .map(|(name, r)| (name.to_string(), engine_json(r)))
            .collect::<serde_json::Map<_, _>>(),
        "wall_ratio_rapier_over_mujoco": rapier / mujoco,
        "target_wall_s": TARGET_WALL_S,
        "mujoco_meets_target": mujoco <= TARGET_WALL_S,
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    runs_dir.finish();
    Ok(())
}
