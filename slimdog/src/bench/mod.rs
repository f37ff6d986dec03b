//! `slimdog bench jitter`: the controller in real time against the real-time simulator over the
//! pseudo-terminal, standing (no trials), for a number of seconds; one JSON object of the
//! wake-up lateness, tick compute time, overruns and stale ticks, from the controller's report.
//! `slimdog bench load` ([`load`]): the main job beside stress-ng. `slimdog bench engines`
//! ([`engines`]): the main job on each physics engine, and where a tick's time goes.

mod engines;
mod load;

use slimdog_rundir::RunDir;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use slimdog_rundir::controller_report::ControllerReport;

use crate::child::ChildCommand;

/// Benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// Wake-up jitter of the 200 Hz loop against the real-time simulator.
    Jitter {
        /// How long to run, s.
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
        /// Pin the controller to this CPU.
        #[arg(long)]
        controller_cpu: Option<usize>,
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// The main job beside stress-ng loading every core, the memory and the disk: whether
    /// every run completes with the quiet run's trials, and how much slower.
    Load(load::LoadArgs),
    /// The main job on rapier and on MuJoCo, the same seed, one invocation: wall times, and
    /// each process's CPU time per tick (simulator, controller, bridge, optimizer), the
    /// controller's compute and round trip, the link's share.
    Engines(engines::EnginesArgs),
}

/// Where a benchmark's runs of the main job go, and what each is given (`bench load`,
/// `bench engines`).
#[derive(Debug, Clone, clap::Args)]
pub struct RunsArgs {
    /// Where the runs go (default: a new directory under the system's temporary directory,
    /// removed at the end unless --keep).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep the runs' directories.
    #[arg(long)]
    pub keep: bool,
    /// Options passed to every `slimdog run` as they are (e.g. `--trials 6 --trot-seconds 3
    /// --no-viewer` for a short look; none: the main job itself, with its recording).
    #[arg(last = true)]
    pub run_args: Vec<String>,
}

/// A benchmark's runs' directory, created; removed by [`RunsDir::finish`] when it was a
/// temporary one and --keep was not given.
struct RunsDir {
    path: PathBuf,
    remove: bool,
}

impl RunsArgs {
    /// `slimdog run EXPERIMENT [the run's options] [extra] --out OUT`, its output to `OUT.out`
    /// and `OUT.log`, no input, ended with the benchmark (it was left running when one was
    /// killed).
    fn slimdog_run(
        &self,
        experiment: &str,
        extra: &[&str],
        out: &Path,
    ) -> anyhow::Result<std::process::Command> {
        let mut command = ChildCommand::slimdog()?
            .stdout_to(&out.with_extension("out"))?
            .stderr_to(&out.with_extension("log"))?
            .dies_with_parent()
            .command();
        command
            .arg("run")
            .arg(experiment)
            .args(&self.run_args)
            .args(extra)
            .arg("--out")
            .arg(out)
            .stdin(Stdio::null());
        Ok(command)
    }

    /// The runs' directory: --out, or `slimdog-BENCH-PID` under the temporary directory.
    fn dir(&self, bench: &str) -> anyhow::Result<RunsDir> {
        let (path, temporary) = match &self.out {
            Some(d) => (d.clone(), false),
            None => (
                std::env::temp_dir().join(format!("slimdog-{bench}-{}", std::process::id())),
                true,
            ),
        };
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(RunsDir {
            path,
            remove: temporary && !self.keep,
        })
    }
}

impl RunsDir {
    /// The directory's path, when it stays after the benchmark.
    fn kept(&self) -> Option<String> {
        (!self.remove).then(|| self.path.display().to_string())
    }

    /// Remove the directory if it is not kept.
    fn finish(&self) {
        if self.remove {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Run a benchmark.
pub fn run(which: &Which) -> anyhow::Result<()> {
    match which {
        Which::Jitter {
            seconds,
            controller_cpu,
            robot,
        } => jitter(*seconds, *controller_cpu, robot.as_ref()),
        Which::Load(args) => load::load(args),
        Which::Engines(args) => engines::engines(args),
    }
}

/// `slimdog bench jitter`: the chain for `seconds`, then one JSON object from the
/// controller's report.
fn jitter(seconds: f64, cpu: Option<usize>, robot: Option<&PathBuf>) -> anyhow::Result<()> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("slimdog bench jitter: --seconds {seconds} is not a positive time");
    }
    let dir = std::env::temp_dir().join(format!("slimdog-jitter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let report = RunDir::new(&dir).controller_report();
    let (mut sim, mut ctl) = start_chain(&dir, cpu, robot)?;
    let start = Instant::now();
    let early = wait_for(&mut ctl, Duration::from_secs_f64(seconds))?;
    for child in [&mut ctl, &mut sim] {
        terminate(child)?;
    }
    let r = match ControllerReport::load(&report) {
        Ok(r) => r,
        Err(e) => {
            let log = std::fs::read_to_string(dir.join("controller.log")).unwrap_or_default();
            bail!(
                "slimdog bench: rt-controller stopped ({}) without a readable report ({e}):\n{log}",
                early.map_or("terminated".to_string(), |s| s.to_string())
            );
        }
    };
    println!("{}", jitter_json(&r, start, cpu, early.is_none()));
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Start the real-time simulator and the controller (standing, on `cpu` if given) in the
/// scratch directory `dir`, their logs there; (simulator, controller).
fn start_chain(
    dir: &Path,
    cpu: Option<usize>,
    robot: Option<&PathBuf>,
) -> anyhow::Result<(Child, Child)> {
    let instance = format!("jitter-{}", std::process::id());
    let link = RunDir::new(dir).serial_link();
    let report = RunDir::new(dir).controller_report();
    let robot_args: Vec<String> = robot
        .map(|p| vec!["--robot".to_string(), p.display().to_string()])
        .unwrap_or_default();
    // Both children now die with `slimdog bench` (they were left running when it was killed).
    let sim = ChildCommand::of("slimdog-sim")?
        .stderr_to(&dir.join("sim.log"))?
        .dies_with_parent()
        .command()
        .args(["--mode", "realtime", "--link-file"])
        .arg(&link)
        .args(&robot_args)
        .stdout(Stdio::null())
        .spawn()
        .context("slimdog bench: cannot start slimdog-sim (build the workspace)")?;
    // The controller reads its trial timing from an experiment; it runs no trial here.
    let experiment = RunDir::new(dir).experiment();
    let text = slimdog_config::embedded_experiment_text("reducing-support").unwrap_or_default();
    std::fs::write(&experiment, text)?;
    let mut ctl_cmd = ChildCommand::of("rt-controller")?
        .stderr_to(&dir.join("controller.log"))?
        .dies_with_parent()
        .command();
    ctl_cmd
        .arg("--experiment")
        .arg(&experiment)
        .args(["--mode", "realtime", "--instance", &instance, "--link-file"])
        .arg(&link)
        .arg("--report")
        .arg(&report)
        .args(&robot_args)
        .stdout(Stdio::null());
    if let Some(cpu) = cpu {
        ctl_cmd.args(["--cpu", &cpu.to_string()]);
    }
    let ctl = ctl_cmd
        .spawn()
        .context("slimdog bench: cannot start rt-controller (build the workspace)")?;
    Ok((sim, ctl))
}

/// Wait up to `limit` for the controller; its exit status if it stopped before.
fn wait_for(ctl: &mut Child, limit: Duration) -> anyhow::Result<Option<ExitStatus>> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(status) = ctl.try_wait()? {
            return Ok(Some(status));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(None)
}

/// End a child: SIGTERM, up to 5 s to exit, then killed.
fn terminate(child: &mut Child) -> anyhow::Result<()> {
    // SAFETY: kill with a pid we spawned and a standard signal.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let wait = Instant::now();
    while child.try_wait()?.is_none() && wait.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    Ok(())
}

/// The benchmark's JSON object from the controller's report `r` (`start`: when the timed run
/// began; `completed`: the controller ran to the end).
fn jitter_json(
    r: &ControllerReport,
    start: Instant,
    cpu: Option<usize>,
    completed: bool,
) -> serde_json::Value {
    let pct =
        |p: [u32; 4]| serde_json::json!({"p50": p[0], "p99": p[1], "p99_9": p[2], "max": p[3]});
    serde_json::json!({
        "bench": "jitter",
        "seconds": start.elapsed().as_secs_f64(),
        "ticks": r.ticks,
        "lateness_us": pct(r.lateness_us),
        "compute_us": pct(r.compute_us),
        "round_trip_us": pct(r.round_trip_us),
        "probe_round_trip_us": pct(r.probe_round_trip_us),
        "overruns": r.overruns,
        "stale_ticks": r.stale_ticks,
        "late_answers": r.late_answers,
        // Stalls past controller.stale_limit_ticks hold (gait frozen, standing) instead of
        // stopping; each is attributed to the host, the transport or a silent link.
        "holds": r.holds,
        "hold_ticks": r.hold_ticks,
        "stalls": r.stalls,
        "sched_fifo": r.sched_fifo,
        "memory": r.memory,
        "controller_cpu": cpu,
        // A safe stop (the simulated device's watchdog after a stall of more than 100 ms, a
        // silent link) ends the run early; the figures cover the time up to it.
        "completed": completed,
        "stop": r.stop,
        "safe_stop_reason": r.safe_stop_reason,
        "safe_stop_cause": r.safe_stop_cause,
        "servos_disabled_by_a_safe_stop": r.safe_stops > 0,
        "bus": r.bus,
    })
}
