//! `slimdog run`: the paper's experiment on the simulated robot, end to end. It starts
//! `slimdog-sim`, `viewer-bridge`, `optimizer` and `rt-controller` (the binaries built beside this
//! one) on one fresh instance name, follows the trials in the optimizer's journal, and when the
//! optimizer is done stops the others and writes `summary.json` and `trials.csv`.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde_json::json;
use slimdog_config::{ExperimentConfig, RobotConfig};
use slimdog_optimizer::journal::TrialRecord;

/// Set by SIGINT/SIGTERM.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// What `slimdog run` was asked.
#[derive(Debug, Clone)]
pub struct RunArgs {
    /// The experiment file.
    pub experiment: PathBuf,
    /// The robot description (None: the shipped one).
    pub robot: Option<PathBuf>,
    /// The run directory.
    pub out: PathBuf,
    /// Seed override.
    pub seed: Option<u64>,
    /// Search trials override.
    pub trials: Option<u32>,
    /// Trot time override, s.
    pub trot_seconds: Option<f64>,
    /// Skip the Rerun recording.
    pub no_viewer: bool,
}

struct Proc {
    name: &'static str,
    child: Child,
    log: PathBuf,
}

impl Proc {
    fn tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }

    fn terminate(&mut self) {
        if self.child.try_wait().ok().flatten().is_some() {
            return;
        }
        // SAFETY: kill with a pid we spawned and a standard signal.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("slimdog: cannot find its own executable")?;
    let dir = exe
        .parent()
        .context("slimdog: its executable has no directory")?;
    let path = dir.join(name);
    if !path.exists() {
        bail!(
            "slimdog: {} is not built beside {} (build the workspace: cargo build --release)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

fn spawn(name: &'static str, binary: &str, args: &[String], dir: &Path) -> anyhow::Result<Proc> {
    let log = dir.join("logs").join(format!("{name}.log"));
    let err = File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let out = File::create(dir.join("logs").join(format!("{name}.out")))?;
    let child = Command::new(sibling(binary)?)
        .args(args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .with_context(|| format!("slimdog: cannot start {binary}"))?;
    Ok(Proc { name, child, log })
}

fn read_journal(dir: &Path) -> Vec<TrialRecord> {
    let Ok(text) = std::fs::read_to_string(dir.join("journal.jsonl")) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn write_trials_csv(dir: &Path, records: &[TrialRecord]) -> anyhow::Result<()> {
    let mut f = File::create(dir.join("trials.csv"))?;
    writeln!(
        f,
        "trial,kind,support_cm,h_mm,kp1,kv1,kp2,kv2,fitness_pct,mean_force_n,peak_force_n,inverse_force_sum,gauge_samples,stale_ticks,overruns,safe_stops"
    )?;
    for r in records {
        let support = r
            .support_m
            .map_or(String::from("none"), |m| format!("{:.1}", m * 100.0));
        let g = &r.figures;
        writeln!(
            f,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.trial,
            r.kind,
            support,
            r.x[0],
            r.x[1],
            r.x[2],
            r.x[3],
            r.x[4],
            g.fitness_pct,
            g.mean_force_n,
            g.peak_force_n,
            g.inverse_force_sum,
            g.gauge_samples,
            g.stale_ticks,
            g.overruns,
            g.safe_stops
        )?;
    }
    Ok(())
}

/// Run the experiment; returns the process exit code.
pub fn run(args: &RunArgs) -> anyhow::Result<i32> {
    install_signal_handlers();
    let robot = RobotConfig::load_or_default(args.robot.as_deref())?;
    let experiment = ExperimentConfig::load(&args.experiment, &robot)?;
    let dir = &args.out;
    std::fs::create_dir_all(dir.join("logs"))
        .with_context(|| format!("creating {}", dir.display()))?;
    // One instance name per run directory, kept for a resume.
    let instance_file = dir.join("instance");
    let instance = match std::fs::read_to_string(&instance_file) {
        Ok(s) if !s.trim().is_empty() => s.trim().to_string(),
        _ => {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() % 1_000_000_000);
            let name = format!("run-{}-{nanos}", std::process::id());
            std::fs::write(&instance_file, &name)?;
            name
        }
    };
    let seed = args.seed.unwrap_or(experiment.seed);
    let exp = args.experiment.display().to_string();
    let link = dir.join("serial.link");
    let _ = std::fs::remove_file(&link);
    let robot_args: Vec<String> = args
        .robot
        .as_ref()
        .map(|p| vec!["--robot".to_string(), p.display().to_string()])
        .unwrap_or_default();
    let start = Instant::now();

    let mut procs: Vec<Proc> = Vec::new();
    let mut sim_args = vec![
        "--mode".into(),
        "lockstep".into(),
        "--instance".into(),
        instance.clone(),
        "--link-file".into(),
        link.display().to_string(),
        "--seed".into(),
        seed.to_string(),
    ];
    sim_args.extend(robot_args.clone());
    procs.push(spawn("sim", "slimdog-sim", &sim_args, dir)?);
    let ready = Instant::now();
    while !link.exists() {
        if let Some(status) = procs[0].child.try_wait()? {
            bail!(
                "slimdog: slimdog-sim exited ({status}) before its link was up:\n{}",
                procs[0].tail()
            );
        }
        if ready.elapsed() > Duration::from_secs(30) {
            bail!("slimdog: slimdog-sim did not open its link within 30 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    if !args.no_viewer {
        let mut a = vec![
            "--instance".into(),
            instance.clone(),
            "--rrd".into(),
            dir.join("recording.rrd").display().to_string(),
        ];
        a.extend(robot_args.clone());
        procs.push(spawn("bridge", "viewer-bridge", &a, dir)?);
    }
    let mut opt_args = vec![
        "--experiment".into(),
        exp.clone(),
        "--instance".into(),
        instance.clone(),
        "--run-dir".into(),
        dir.display().to_string(),
        "--seed".into(),
        seed.to_string(),
    ];
    if let Some(t) = args.trials {
        opt_args.extend(["--trials".into(), t.to_string()]);
    }
    if let Some(t) = args.trot_seconds {
        opt_args.extend(["--trot-seconds".into(), t.to_string()]);
    }
    opt_args.extend(robot_args.clone());
    procs.push(spawn("optimizer", "optimizer", &opt_args, dir)?);
    let mut ctl_args = vec![
        "--experiment".into(),
        exp,
        "--instance".into(),
        instance.clone(),
        "--link-file".into(),
        link.display().to_string(),
        "--mode".into(),
        "lockstep".into(),
        "--report".into(),
        dir.join("controller-report.json").display().to_string(),
    ];
    ctl_args.extend(robot_args);
    procs.push(spawn("controller", "rt-controller", &ctl_args, dir)?);

    let total = args.trials.map_or(experiment.trial_count(), |t| {
        t.min(experiment.trial_count())
    }) + u32::from(experiment.evaluation.p3);
    let mut shown = 0usize;
    let mut best = f64::NEG_INFINITY;
    let mut failure: Option<String> = None;
    let mut optimizer_done = false;
    loop {
        let records = read_journal(dir);
        for r in records.iter().skip(shown) {
            if r.kind == "search" {
                best = best.max(r.y);
            }
            eprintln!(
                "slimdog: trial {:>3}/{} ({}) support {:>6}: fitness {:6.2}%  best {:6.2}%",
                r.trial + 1,
                total,
                r.kind,
                r.support_m
                    .map_or("none".to_string(), |m| format!("{:.1} cm", m * 100.0)),
                r.y,
                best
            );
        }
        shown = records.len();
        if STOP.load(Ordering::SeqCst) {
            failure = Some(format!(
                "interrupted: the run directory is resumable with `slimdog run {} --out {}`",
                args.experiment.display(),
                dir.display()
            ));
            break;
        }
        let mut ended = None;
        for p in procs.iter_mut() {
            if let Some(status) = p.child.try_wait()? {
                ended = Some((p.name, status));
                break;
            }
        }
        if let Some((name, status)) = ended {
            if name == "optimizer" && status.success() {
                optimizer_done = true;
                break;
            }
            if name == "controller" && status.success() {
                // The controller stops on the optimizer's Done plan: the optimizer follows.
                std::thread::sleep(Duration::from_millis(50));
                continue;
            }
            let p = procs
                .iter()
                .find(|p| p.name == name)
                .map(Proc::tail)
                .unwrap_or_default();
            failure = Some(format!(
                "{name} exited ({status}); the last lines of its log:\n{p}"
            ));
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if optimizer_done {
        // Let the controller take the Done plan and stop on its own.
        let wait = Instant::now();
        while wait.elapsed() < Duration::from_secs(10) {
            if let Some(c) = procs.iter_mut().find(|p| p.name == "controller")
                && c.child.try_wait()?.is_some()
            {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    for p in procs.iter_mut().rev() {
        p.terminate();
    }
    let wall_s = start.elapsed().as_secs_f64();
    let records = read_journal(dir);
    write_trials_csv(dir, &records)?;
    let report: serde_json::Value = std::fs::read_to_string(dir.join("controller-report.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(json!({}));
    let period_s = robot.controller.period_s();
    let ticks = report["ticks"].as_u64().unwrap_or(0);
    let simulated_s = ticks as f64 * period_s;
    let best_file: serde_json::Value =
        std::fs::read_to_string(dir.join("logs").join("optimizer.out"))
            .ok()
            .and_then(|t| t.lines().last().and_then(|l| serde_json::from_str(l).ok()))
            .unwrap_or(json!(null));
    let summary = json!({
        "experiment": experiment.name,
        "seed": seed,
        "mode": "lockstep",
        "instance": instance,
        "trials": records.len(),
        "best_fitness_pct": best_file["p1"]["fitness_pct"],
        "best_params": best_file["p1"],
        "p1": best_file["p1"],
        "p2": best_file["p2"],
        "p3": best_file["p3"],
        "wall_s": wall_s,
        "simulated_s": simulated_s,
        "realtime_factor": if wall_s > 0.0 { simulated_s / wall_s } else { 0.0 },
        "control_ticks": ticks,
        "overruns": report["overruns"],
        "stale_ticks": report["stale_ticks"],
        "safe_stops": report["safe_stops"],
        "lateness_us": { "p50": report["lateness_us"][0], "p99": report["lateness_us"][1], "max": report["lateness_us"][3] },
        "complete": failure.is_none() && optimizer_done,
        "error": failure,
    });
    std::fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    match failure {
        Some(f) => {
            eprintln!("slimdog: {f}");
            Ok(if STOP.load(Ordering::SeqCst) { 130 } else { 1 })
        }
        None => {
            eprintln!(
                "slimdog: done: {} trials, best fitness {:.2}%, {:.0} s simulated in {:.1} s ({:.1}x real time); results in {}",
                records.len(),
                best_file["p1"]["fitness_pct"].as_f64().unwrap_or(f64::NAN),
                simulated_s,
                wall_s,
                simulated_s / wall_s.max(1e-9),
                dir.display()
            );
            Ok(0)
        }
    }
}
