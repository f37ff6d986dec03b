//! `slimdog bench load`: the main job on a busy machine. One quiet `slimdog run` gives the
//! reference; then `stress-ng` (Debian's) loads every core, the memory and the disk while the same
//! run is made `--runs` times, each into its own directory. One JSON object: how many completed,
//! each one's wall time and whether its `trials.csv` is byte-identical to the quiet run's (a
//! lockstep run is deterministic: load may slow it, never change it), medians and the ratio.

use slimdog_rundir::RunDir;
use slimdog_rundir::summary::Summary;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};

/// What `bench load` is asked.
#[derive(Debug, Clone, clap::Args)]
pub struct LoadArgs {
    /// The experiment (a shipped name or a file).
    #[arg(default_value = "reducing-support")]
    pub experiment: String,
    /// Loaded runs.
    #[arg(long, default_value_t = 10)]
    pub runs: u32,
    /// The load: stress-ng's arguments (its workers; `--temp-path` and `--timeout` are added).
    #[arg(
        long,
        default_value = "--cpu 2 --io 2 --vm 1 --hdd 1",
        allow_hyphen_values = true
    )]
    pub stress: String,
    /// Where the runs go, and what each is given.
    #[command(flatten)]
    pub runs_out: super::RunsArgs,
}

/// One `slimdog run`'s outcome.
#[derive(Debug, Clone, serde::Serialize)]
struct RunOutcome {
    /// Its exit status was 0 and its summary says complete.
    complete: bool,
    /// Wall time, s.
    wall_s: f64,
    /// Its trials.csv equals the quiet run's, byte for byte.
    identical_trials: bool,
    /// Its summary's error, if any.
    error: Option<String>,
}

/// A child process group that is ended when dropped (stress-ng and its workers).
struct Stressor(Child);

impl Drop for Stressor {
    fn drop(&mut self) {
        let pid = self.0.id() as libc::pid_t;
        // SAFETY: a process group this command started (stress-ng leads its own), a standard signal.
        unsafe {
            libc::kill(-pid, libc::SIGTERM);
        }
        let _ = self.0.wait();
    }
}

fn one_run(args: &LoadArgs, out: &Path, quiet: Option<&str>) -> anyhow::Result<RunOutcome> {
    let start = Instant::now();
    let status = args
        .runs_out
        .slimdog_run(&args.experiment, &[], out)?
        .status()
        .context("slimdog bench load: cannot start slimdog run")?;
    let wall_s = start.elapsed().as_secs_f64();
    let summary = Summary::load(out).ok();
    let trials = std::fs::read_to_string(RunDir::new(out).trials()).unwrap_or_default();
    Ok(RunOutcome {
        complete: status.success() && summary.as_ref().is_some_and(|s| s.complete),
        wall_s,
        identical_trials: quiet.is_none_or(|q| q == trials),
        error: summary
            .and_then(|s| s.error)
            .or_else(|| (!status.success()).then(|| format!("slimdog run exited ({status})"))),
    })
}

/// Run the benchmark; prints one JSON object. Fails (after printing it) unless every loaded
/// run completed with the quiet run's trials.
pub fn load(args: &LoadArgs) -> anyhow::Result<()> {
    if args.runs == 0 {
        bail!("slimdog bench load: --runs 0: give at least one loaded run");
    }
    let stress_ng = which("stress-ng").context(
        "slimdog bench load: stress-ng is not installed (Debian: apt-get install stress-ng)",
    )?;
    let runs_dir = args.runs_out.dir("load")?;
    let dir = runs_dir.path.clone();
    let (quiet, reference) = quiet_run(args, &dir)?;
    let scratch = dir.join("stress-scratch");
    let stressor = start_stressor(&stress_ng, args, &dir, &scratch)?;
    let runs = loaded_runs(args, &dir, &reference)?;
    drop(stressor);

    let completed = runs.iter().filter(|r| r.complete).count();
    let identical = runs.iter().filter(|r| r.identical_trials).count();
    let kept = runs_dir.kept();
    println!(
        "{}",
        load_json(args, &quiet, &runs, (completed, identical), kept)
    );
    let _ = std::fs::remove_dir_all(&scratch);
    runs_dir.finish();
    if completed as u32 != args.runs || identical as u32 != args.runs {
        bail!(
            "slimdog bench load: {completed} of {} loaded runs completed, {identical} with the quiet run's trials",
            args.runs
        );
    }
    Ok(())
}

/// The quiet run into `dir`/quiet: its outcome and its trials.csv, the reference (an error
/// when it did not complete).
fn quiet_run(args: &LoadArgs, dir: &Path) -> anyhow::Result<(RunOutcome, String)> {
    eprintln!(
        "slimdog bench load: the quiet run ({})",
        dir.join("quiet").display()
    );
    let quiet = one_run(args, &dir.join("quiet"), None)?;
    if !quiet.complete {
        bail!(
            "slimdog bench load: the quiet run did not complete: {}",
            quiet.error.as_deref().unwrap_or("(no error given)")
        );
    }
    let reference = std::fs::read_to_string(RunDir::new(dir.join("quiet")).trials())?;
    Ok((quiet, reference))
}

/// Start stress-ng with `--stress`'s workers, its scratch files in `scratch`, its log in
/// `dir`; ended when the returned guard is dropped.
fn start_stressor(
    stress_ng: &Path,
    args: &LoadArgs,
    dir: &Path,
    scratch: &Path,
) -> anyhow::Result<Stressor> {
    std::fs::create_dir_all(scratch)?;
    let mut cmd = Command::new(stress_ng);
    cmd.args(args.stress.split_whitespace())
        .arg("--temp-path")
        .arg(scratch)
        .args(["--timeout", "0"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("stress-ng.log"))?);
    // Its own process group, so that its workers end with it.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let stressor = Stressor(
        cmd.spawn()
            .context("slimdog bench load: cannot start stress-ng")?,
    );
    eprintln!(
        "slimdog bench load: stress-ng {} (pid {})",
        args.stress,
        stressor.0.id()
    );
    Ok(stressor)
}

/// The `--runs` loaded runs into `dir`/loaded-<i>, each told as it ends and compared with
/// the quiet run's trials `reference`.
fn loaded_runs(args: &LoadArgs, dir: &Path, reference: &str) -> anyhow::Result<Vec<RunOutcome>> {
    let mut runs = Vec::new();
    for i in 0..args.runs {
        let out = dir.join(format!("loaded-{i}"));
        let r = one_run(args, &out, Some(reference))?;
        eprintln!(
            "slimdog bench load: run {}/{}: {} in {:.1} s, trials {}",
            i + 1,
            args.runs,
            if r.complete { "complete" } else { "FAILED" },
            r.wall_s,
            if r.identical_trials {
                "identical"
            } else {
                "DIFFERENT"
            }
        );
        runs.push(r);
    }
    Ok(runs)
}

/// The benchmark's JSON object: the quiet run, the loaded `runs` and their (completed,
/// identical) counts; `kept`: the runs' directory when it is kept.
fn load_json(
    args: &LoadArgs,
    quiet: &RunOutcome,
    runs: &[RunOutcome],
    (completed, identical): (usize, usize),
    kept: Option<String>,
) -> serde_json::Value {
    let walls: Vec<f64> = runs.iter().map(|r| r.wall_s).collect();
    let loaded_median = crate::stats::median(&walls);
    serde_json::json!({
        "bench": "load",
        "experiment": args.experiment,
        "run_args": args.runs_out.run_args,
        "stress": args.stress,
        "cores": std::thread::available_parallelism().map_or(0, |n| n.get()),
        "quiet_wall_s": quiet.wall_s,
        "runs": runs,
        "completed": completed,
        "identical_trials": identical,
        "loaded_wall_s": {
            "min": runs.iter().map(|r| r.wall_s).fold(f64::INFINITY, f64::min),
            "median": loaded_median,
            "max": runs.iter().map(|r| r.wall_s).fold(0.0, f64::max),
        },
        "slowdown_median": loaded_median / quiet.wall_s,
        "dir": kept,
    })
}

/// The path of program `name` on PATH.
fn which(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join(name))
            .find(|p| p.is_file())
    })
}
