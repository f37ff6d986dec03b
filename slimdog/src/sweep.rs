//! `slimdog sweep`: the entries of a sweep file (experiments × robot variants × seeds), each a
//! complete `slimdog run` and the replays of its P1 and P3, on a local pool, one entry alone
//! (`--entry I`, what a cluster's task runs), or handed to a scheduler (`--emit slurm|k8s`).
//!
//! The output directory:
//!
//! ```text
//! OUT/runs/<entry>/        the run directory of each entry (and sweep-entry.json, replays/,
//!                          entry-report/)
//! OUT/work/<entry>/        its inputs (robot.toml, experiment.toml) and the logs of its processes
//! OUT/report/              `slimdog report` over all the entries
//! OUT/slurm/, OUT/*.sbatch, OUT/sweep-k8s*.yaml   what --emit wrote
//! ```
//!
//! An entry is finished when its run's summary says complete and its replays are done (its
//! `entry-report/`): a finished
//! entry is never repeated; a broken one is resumed (`slimdog run --resume`), so a second
//! invocation, or a scheduler's retry of a task, continues where the first stopped.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use serde_json::json;
use slimdog_config::{RobotOverride, Sweep, SweepEntry};

use crate::run;

/// The file in each entry's run directory that says which entry of which sweep it is.
pub const SWEEP_ENTRY_FILE: &str = "sweep-entry.json";

/// What `sweep-entry.json` holds: which entry of which sweep a run directory is (the report
/// groups the runs by experiment and variant with it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepEntryRecord {
    /// The sweep's name.
    pub sweep: String,
    /// The entry's index in the sweep's expansion.
    pub index: usize,
    /// The experiment's name.
    pub experiment: String,
    /// The robot variant's name.
    pub variant: String,
    /// The run's seed.
    pub seed: u64,
    /// The variant's overrides of the robot description (the resolved description is the run
    /// directory's robot.toml).
    pub overrides: Vec<RobotOverride>,
}

impl SweepEntryRecord {
    /// The record of `dir`, if it has one.
    pub fn load(dir: &Path) -> Option<Self> {
        std::fs::read_to_string(dir.join(SWEEP_ENTRY_FILE))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
    }
}

/// Which scheduler `--emit` writes for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Emit {
    /// A Slurm job-array script (and a report job to run after it).
    Slurm,
    /// A Kubernetes Indexed Job (and the ConfigMap with the sweep file, and a report Job).
    K8s,
}

/// What `slimdog sweep` was asked.
#[derive(Debug)]
pub struct SweepRequest {
    /// The sweep file.
    pub file: PathBuf,
    /// The output directory.
    pub out: PathBuf,
    /// Entries at once (None: the number of cores).
    pub jobs: Option<usize>,
    /// Run this entry only.
    pub entry: Option<usize>,
    /// Write a scheduler's job instead of running.
    pub emit: Option<Emit>,
    /// Only the report over the (finished) entries.
    pub report_only: bool,
    /// Print the entries and stop.
    pub list: bool,
    /// No report at the end.
    pub no_report: bool,
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

struct Layout {
    out: PathBuf,
}

impl Layout {
    fn run_dir(&self, e: &SweepEntry) -> PathBuf {
        self.out.join("runs").join(&e.dir_name)
    }
    fn work_dir(&self, e: &SweepEntry) -> PathBuf {
        self.out.join("work").join(&e.dir_name)
    }
}

/// The entry's own report (of its run alone), whose making replays P1 and P3 as the sweep's
/// report will ask for them; written last, atomically: its report.md says the replays are done.
const ENTRY_REPORT: &str = "entry-report";

fn replay_done(run_dir: &Path) -> bool {
    run_dir.join(ENTRY_REPORT).join("report.md").exists()
}

fn entry_finished(run_dir: &Path) -> bool {
    run::finished(run_dir) && replay_done(run_dir)
}

fn record_of(sweep: &Sweep, e: &SweepEntry) -> SweepEntryRecord {
    SweepEntryRecord {
        sweep: sweep.name.clone(),
        index: e.index,
        experiment: sweep.experiments[e.experiment].name.clone(),
        variant: sweep.variants[e.variant].name.clone(),
        seed: e.seed,
        overrides: sweep.variants[e.variant].overrides.clone(),
    }
}

/// The exit code of a child (128 + the signal that ended it).
fn code(status: std::process::ExitStatus) -> i32 {
    use std::os::unix::process::ExitStatusExt;
    status
        .code()
        .unwrap_or_else(|| 128 + status.signal().unwrap_or(0))
}

/// Send SIGTERM to `procs` at once, wait up to `limit` for them all, then kill what is left.
fn stop_all(procs: &mut [&mut run::Proc], limit: Duration) {
    for p in procs.iter_mut() {
        if p.child.try_wait().ok().flatten().is_none() {
            // SAFETY: kill with a pid we spawned and a standard signal.
            unsafe {
                libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
    }
    let start = Instant::now();
    while start.elapsed() < limit {
        if procs
            .iter_mut()
            .all(|p| p.child.try_wait().ok().flatten().is_some())
        {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    for p in procs.iter_mut() {
        let _ = p.child.kill();
        let _ = p.child.wait();
    }
}

/// How long a stopped child may take to stop its own children and write its files.
const STOP_WAIT: Duration = Duration::from_secs(60);

/// Run `slimdog ARGS` as child `name` (stderr in `work/<name>.log`) until it exits or a stop is
/// asked; its exit code (130 after a stop).
fn supervise(name: &'static str, args: &[String], work: &Path) -> anyhow::Result<i32> {
    let mut p = run::spawn(name, "slimdog", args, work, false, false)?;
    loop {
        if let Some(status) = p.child.try_wait()? {
            return Ok(code(status));
        }
        if run::stop_requested() {
            stop_all(&mut [&mut p], STOP_WAIT);
            return Ok(130);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A run directory that a fresh `slimdog run` may use: absent, empty, or holding only the files
/// such a run writes before its run.json (an earlier attempt killed at its start), which go.
fn prepare_fresh(run_dir: &Path) -> anyhow::Result<()> {
    let Ok(entries) = std::fs::read_dir(run_dir) else {
        return Ok(());
    };
    let mut names = Vec::new();
    for e in entries.filter_map(Result::ok) {
        names.push(e.file_name().to_string_lossy().into_owned());
    }
    let early = |n: &str| {
        matches!(n, "experiment.toml" | "robot.toml" | SWEEP_ENTRY_FILE) || n.starts_with('.')
    };
    if let Some(other) = names.iter().find(|n| !early(n)) {
        bail!(
            "slimdog sweep: {} holds {other} but no run.json: it is not a run directory of this sweep; move it away",
            run_dir.display()
        );
    }
    for n in names {
        let path = run_dir.join(&n);
        std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
    }
    Ok(())
}

/// Run (or resume) entry `e`, then its replays; the exit code.
fn run_entry(sweep: &Sweep, file: &Path, e: &SweepEntry, layout: &Layout) -> anyhow::Result<i32> {
    run::install_signal_handlers();
    let run_dir = layout.run_dir(e);
    let work = layout.work_dir(e);
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    // One process at a time on an entry (two pools on one --out, a scheduler's duplicate task):
    // the lock goes with the process, however it ends.
    let lock_path = work.join("entry.lock");
    let lock = std::fs::File::create(&lock_path)
        .with_context(|| format!("creating {}", lock_path.display()))?;
    // SAFETY: flock on a descriptor we own; it stays open (and locked) until `lock` drops.
    if unsafe {
        libc::flock(
            std::os::fd::AsRawFd::as_raw_fd(&lock),
            libc::LOCK_EX | libc::LOCK_NB,
        )
    } != 0
    {
        bail!(
            "slimdog sweep: entry {} ({}) is being run by another process (it holds {})",
            e.index,
            e.dir_name,
            lock_path.display()
        );
    }
    let record = record_of(sweep, e);
    if let Some(found) = SweepEntryRecord::load(&run_dir)
        && found != record
    {
        bail!(
            "slimdog sweep: {} is entry {} of sweep {} ({}, {}, seed {}), not entry {} of {} ({}, {}, seed {}) as {} now says: give another --out",
            run_dir.display(),
            found.index,
            found.sweep,
            found.experiment,
            found.variant,
            found.seed,
            record.index,
            record.sweep,
            record.experiment,
            record.variant,
            record.seed,
            file.display()
        );
    }
    let write_record = || -> anyhow::Result<()> {
        if run_dir.join("run.json").exists() {
            run::write_atomic(
                &run_dir.join(SWEEP_ENTRY_FILE),
                (serde_json::to_string_pretty(&record)? + "\n").as_bytes(),
            )?;
        }
        Ok(())
    };
    let label = format!("entry {} ({})", e.index, e.dir_name);
    if entry_finished(&run_dir) {
        write_record()?;
        eprintln!("slimdog sweep: {label} is finished: nothing to do");
        return Ok(0);
    }
    // The entry's inputs: this variant's robot, this experiment with the sweep's run options.
    let robot = work.join("robot.toml");
    run::write_atomic(&robot, sweep.variants[e.variant].robot_toml.as_bytes())?;
    let experiment = work.join("experiment.toml");
    run::write_atomic(&experiment, sweep.experiments[e.experiment].text.as_bytes())?;

    if !run::finished(&run_dir) {
        let args: Vec<String> = if run_dir.join("run.json").exists() {
            eprintln!(
                "slimdog sweep: {label}: resuming {} (log in {})",
                run_dir.display(),
                work.join("run.log").display()
            );
            vec![
                "run".into(),
                "--resume".into(),
                run_dir.display().to_string(),
            ]
        } else {
            prepare_fresh(&run_dir)?;
            eprintln!(
                "slimdog sweep: {label}: running into {} (log in {})",
                run_dir.display(),
                work.join("run.log").display()
            );
            let mut a = vec![
                "run".to_string(),
                experiment.display().to_string(),
                "--robot".into(),
                robot.display().to_string(),
                "--out".into(),
                run_dir.display().to_string(),
                "--seed".into(),
                e.seed.to_string(),
            ];
            if let Some(t) = sweep.run.trials {
                a.extend(["--trials".into(), t.to_string()]);
            }
            if let Some(t) = sweep.run.trot_seconds {
                a.extend(["--trot-seconds".into(), t.to_string()]);
            }
            if !sweep.run.recording {
                a.push("--no-viewer".into());
            }
            a
        };
        let c = supervise("run", &args, &work)?;
        write_record()?;
        if c != 0 {
            eprintln!(
                "slimdog sweep: {label}: slimdog run exited with {c}; see {}",
                work.join("run.log").display()
            );
            return Ok(c);
        }
        if !run::finished(&run_dir) {
            bail!(
                "slimdog sweep: {label}: slimdog run exited 0 but {} does not say complete",
                run_dir.join("summary.json").display()
            );
        }
    }
    write_record()?;
    if !replay_done(&run_dir) {
        // The replays of P1 and P3 the sweep's report asks for (the same parameters, length
        // and seeds: it reuses them), made here on the entry's CPUs by a report of this run.
        let args = vec![
            "report".to_string(),
            run_dir.display().to_string(),
            "--out".into(),
            run_dir.join(ENTRY_REPORT).display().to_string(),
        ];
        let c = supervise("replay", &args, &work)?;
        if c != 0 {
            eprintln!(
                "slimdog sweep: {label}: the replays (its report) exited with {c}; see {}",
                work.join("replay.log").display()
            );
            return Ok(c);
        }
    }
    eprintln!("slimdog sweep: {label}: finished");
    Ok(0)
}

/// Best fitness of a finished run, %.
fn best_of(run_dir: &Path) -> Option<f64> {
    std::fs::read_to_string(run_dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["best_fitness_pct"].as_f64())
}

/// The whole sweep's progress: a bar on a terminal, one line an event otherwise.
struct Display {
    bar: Option<indicatif::ProgressBar>,
}

impl Display {
    fn new(total: usize, done: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} entries  {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_position(done as u64);
            bar.enable_steady_tick(Duration::from_millis(500));
            bar
        });
        Self { bar }
    }

    fn line(&self, text: &str) {
        match &self.bar {
            Some(bar) => bar.println(format!("slimdog sweep: {text}")),
            None => eprintln!("slimdog sweep: {text}"),
        }
    }

    fn status(&self, done: usize, text: &str) {
        if let Some(bar) = &self.bar {
            bar.set_position(done as u64);
            bar.set_message(text.to_string());
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// The local pool: every unfinished entry as `slimdog sweep FILE --entry I`, `jobs` at once.
fn run_pool(
    sweep: &Sweep,
    file: &Path,
    layout: &Layout,
    jobs: usize,
) -> anyhow::Result<(Vec<usize>, bool)> {
    run::install_signal_handlers();
    let entries = sweep.entries();
    let total = entries.len();
    let todo: Vec<&SweepEntry> = entries
        .iter()
        .filter(|e| !entry_finished(&layout.run_dir(e)))
        .collect();
    let mut done = total - todo.len();
    let display = Display::new(total, done);
    display.line(&format!(
        "{total} entries, {done} finished before, {} to run, {jobs} at once; results in {}",
        todo.len(),
        layout.out.display()
    ));
    let mut next = 0usize;
    let mut running: Vec<(&SweepEntry, run::Proc, Instant)> = Vec::new();
    let mut failed: Vec<usize> = Vec::new();
    let mut stopped = false;
    let mut last_status = Instant::now() - Duration::from_secs(10);
    loop {
        if run::stop_requested() {
            stopped = true;
            break;
        }
        while running.len() < jobs && next < todo.len() {
            let e = todo[next];
            next += 1;
            let work = layout.work_dir(e);
            std::fs::create_dir_all(&work)
                .with_context(|| format!("creating {}", work.display()))?;
            let args = vec![
                "sweep".to_string(),
                file.display().to_string(),
                "--entry".into(),
                e.index.to_string(),
                "--out".into(),
                layout.out.display().to_string(),
            ];
            let p = run::spawn("entry", "slimdog", &args, &work, false, false)?;
            display.line(&format!("entry {} ({}) started", e.index, e.dir_name));
            running.push((e, p, Instant::now()));
        }
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].1.child.try_wait()? {
                let (e, _p, started) = running.remove(i);
                let c = code(status);
                let secs = started.elapsed().as_secs_f64();
                if c == 0 {
                    done += 1;
                    let best = best_of(&layout.run_dir(e))
                        .map_or(String::new(), |b| format!(", best {b:.2}%"));
                    display.line(&format!(
                        "entry {} ({}) finished in {secs:.0} s{best} [{done}/{total}]",
                        e.index, e.dir_name
                    ));
                } else {
                    failed.push(e.index);
                    display.line(&format!(
                        "entry {} ({}) FAILED (exit {c}) after {secs:.0} s; its log: {}",
                        e.index,
                        e.dir_name,
                        layout.work_dir(e).join("entry.log").display()
                    ));
                }
            } else {
                i += 1;
            }
        }
        if running.is_empty() && next >= todo.len() {
            break;
        }
        if last_status.elapsed() > Duration::from_secs(1) {
            last_status = Instant::now();
            let parts: Vec<String> = running
                .iter()
                .map(|(e, _, _)| {
                    let trials = run::read_journal(&layout.run_dir(e)).len();
                    format!("{} ({trials} trials)", e.index)
                })
                .collect();
            display.status(
                done,
                &format!(
                    "running {}{}",
                    parts.join(", "),
                    if failed.is_empty() {
                        String::new()
                    } else {
                        format!("; {} failed", failed.len())
                    }
                ),
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    if stopped {
        display.line(&format!(
            "stopping the {} running entries (they stay resumable)",
            running.len()
        ));
        let mut procs: Vec<&mut run::Proc> = running.iter_mut().map(|(_, p, _)| p).collect();
        stop_all(&mut procs, STOP_WAIT);
    }
    display.finish();
    Ok((failed, stopped))
}

/// `slimdog report` over the entries, in order; refused while some are not finished.
fn report_all(sweep: &Sweep, layout: &Layout) -> anyhow::Result<PathBuf> {
    let entries = sweep.entries();
    let unfinished: Vec<&str> = entries
        .iter()
        .filter(|e| !entry_finished(&layout.run_dir(e)))
        .map(|e| e.dir_name.as_str())
        .collect();
    if !unfinished.is_empty() {
        let shown = unfinished.len().min(5);
        bail!(
            "slimdog sweep: {} of {} entries are not finished ({}{}): no report; run the sweep again to resume them",
            unfinished.len(),
            entries.len(),
            unfinished[..shown].join(", "),
            if unfinished.len() > shown {
                ", ..."
            } else {
                ""
            }
        );
    }
    let dirs: Vec<PathBuf> = entries.iter().map(|e| layout.run_dir(e)).collect();
    let out = layout.out.join("report");
    crate::report::report(&dirs, &out, None)?;
    Ok(out)
}

/// Run the sweep as asked; the exit code.
pub fn sweep(r: &SweepRequest) -> anyhow::Result<i32> {
    let file = absolute(&r.file);
    let sweep = Sweep::load(&file)?;
    let layout = Layout {
        out: absolute(&r.out),
    };
    let entries = sweep.entries();
    if r.list {
        for e in &entries {
            println!(
                "{}\t{}\t{}\t{}\tseed {}",
                e.index,
                e.dir_name,
                sweep.experiments[e.experiment].name,
                sweep.variants[e.variant].name,
                e.seed
            );
        }
        return Ok(0);
    }
    if let Some(which) = r.emit {
        let written = match which {
            Emit::Slurm => emit_slurm(&sweep, &file, &layout)?,
            Emit::K8s => emit_k8s(&sweep, &file, &layout)?,
        };
        for (path, what) in written {
            println!("{}: {what}", path.display());
        }
        return Ok(0);
    }
    if let Some(i) = r.entry {
        let e = entries.get(i).with_context(|| {
            format!(
                "slimdog sweep: --entry {i}: {} has entries 0..={}",
                file.display(),
                entries.len().saturating_sub(1)
            )
        })?;
        return run_entry(&sweep, &file, e, &layout);
    }
    if !r.report_only {
        let jobs = r.jobs.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
        });
        if jobs == 0 {
            bail!("slimdog sweep: --jobs 0 runs nothing: give at least 1");
        }
        let start = Instant::now();
        let (failed, stopped) = run_pool(&sweep, &file, &layout, jobs)?;
        let wall = start.elapsed().as_secs_f64();
        write_times(&layout, jobs, wall)?;
        if stopped {
            eprintln!(
                "slimdog sweep: interrupted after {wall:.0} s: run the same command again to continue (finished entries are kept, broken ones resumed)"
            );
            return Ok(130);
        }
        if !failed.is_empty() {
            eprintln!(
                "slimdog sweep: {} entries failed ({}): run the same command again to resume them",
                failed.len(),
                failed
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            return Ok(1);
        }
        eprintln!(
            "slimdog sweep: all {} entries finished in {wall:.0} s with {jobs} jobs",
            entries.len()
        );
        if r.no_report {
            return Ok(0);
        }
    }
    let out = report_all(&sweep, &layout)?;
    eprintln!(
        "slimdog sweep: the report over {} runs is in {}",
        entries.len(),
        out.display()
    );
    Ok(0)
}

/// The wall time of this invocation of the pool, appended to OUT/sweep-times.jsonl.
fn write_times(layout: &Layout, jobs: usize, wall_s: f64) -> anyhow::Result<()> {
    use std::io::Write;
    std::fs::create_dir_all(&layout.out)?;
    let path = layout.out.join("sweep-times.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    writeln!(
        f,
        "{}",
        json!({ "ended_unix_s": unix_s, "jobs": jobs, "wall_s": wall_s })
    )
    .with_context(|| format!("writing {}", path.display()))
}

/// A task's time limit, s: the largest entry's simulated time at the measured pace, with the
/// margin and the overhead.
fn time_limit_s(sweep: &Sweep) -> anyhow::Result<u64> {
    let s = scheduler(sweep)?;
    let most = sweep
        .entries()
        .iter()
        .map(|e| sweep.simulated_s(e))
        .fold(0.0, f64::max);
    Ok((most * s.wall_s_per_simulated_s * s.time_margin + s.overhead_s).ceil() as u64)
}

fn scheduler(sweep: &Sweep) -> anyhow::Result<&slimdog_config::SchedulerSettings> {
    sweep.scheduler.as_ref().with_context(|| {
        format!(
            "slimdog sweep --emit: {} has no [scheduler] table (cpus_per_task, memory_mb, wall_s_per_simulated_s, time_margin, overhead_s): a scheduler needs them",
            sweep.file.display()
        )
    })
}

/// Slurm's D-HH:MM:SS, rounded up to the minute.
fn slurm_time(secs: u64) -> String {
    let minutes = secs.div_ceil(60);
    format!(
        "{}-{:02}:{:02}:00",
        minutes / (24 * 60),
        (minutes / 60) % 24,
        minutes % 60
    )
}

/// A word quoted for the shell.
fn sh(word: &str) -> String {
    format!("'{}'", word.replace('\'', "'\\''"))
}

fn emit_slurm(
    sweep: &Sweep,
    file: &Path,
    layout: &Layout,
) -> anyhow::Result<Vec<(PathBuf, String)>> {
    let s = scheduler(sweep)?;
    let n = sweep.entries().len();
    let exe = absolute(&std::env::current_exe().context("slimdog: its own executable")?);
    let logs = layout.out.join("slurm");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let limit = time_limit_s(sweep)?;
    let job = format!("slimdog-{}", sweep.name);
    let partition = s
        .partition
        .as_ref()
        .map_or(String::new(), |p| format!("#SBATCH --partition={p}\n"));
    let throttle = s.parallelism.map_or(String::new(), |p| format!("%{p}"));
    let array = format!(
        "#!/bin/bash\n\
         # Sweep {name} ({file}): {n} entries, one per array task; each runs (or resumes) one\n\
         # `slimdog run` and its replays into {out}/runs/. Written by `slimdog sweep --emit slurm`.\n\
         # The time limit is the largest entry's {sim:.0} s of simulated time x {pace} s/s x {margin}\n\
         # + {overhead:.0} s (the sweep file's [scheduler]). Submit it and the report after it:\n\
         #   jid=$(sbatch --parsable {script}) && sbatch --dependency=afterany:$jid {report}\n\
         #SBATCH --job-name={job}\n\
         #SBATCH --array=0-{last}{throttle}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --mem={mem}M\n\
         #SBATCH --time={time}\n\
         #SBATCH --output={logs}/%A_%a.out\n\
         {partition}\
         set -eu\n\
         exec {exe} sweep {qfile} --entry \"$SLURM_ARRAY_TASK_ID\" --out {qout}\n",
        name = sweep.name,
        file = file.display(),
        out = layout.out.display(),
        sim = sweep
            .entries()
            .iter()
            .map(|e| sweep.simulated_s(e))
            .fold(0.0, f64::max),
        pace = s.wall_s_per_simulated_s,
        margin = s.time_margin,
        overhead = s.overhead_s,
        script = sh(&layout.out.join("sweep.sbatch").display().to_string()),
        report = sh(&layout.out.join("sweep-report.sbatch").display().to_string()),
        last = n.saturating_sub(1),
        cpus = s.cpus_per_task,
        mem = s.memory_mb,
        time = slurm_time(limit),
        logs = logs.display(),
        exe = sh(&exe.display().to_string()),
        qfile = sh(&file.display().to_string()),
        qout = sh(&layout.out.display().to_string()),
    );
    let report = format!(
        "#!/bin/bash\n\
         # The report over sweep {name}, after its array (sbatch --dependency=afterany:JOBID).\n\
         #SBATCH --job-name={job}-report\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem={mem}M\n\
         #SBATCH --time={time}\n\
         #SBATCH --output={logs}/%j-report.out\n\
         {partition}\
         set -eu\n\
         exec {exe} sweep {qfile} --out {qout} --report-only\n",
        name = sweep.name,
        mem = s.memory_mb,
        time = slurm_time((s.overhead_s + 60.0 + 5.0 * n as f64).ceil() as u64),
        logs = logs.display(),
        exe = sh(&exe.display().to_string()),
        qfile = sh(&file.display().to_string()),
        qout = sh(&layout.out.display().to_string()),
    );
    let a = layout.out.join("sweep.sbatch");
    run::write_atomic(&a, array.as_bytes())?;
    let b = layout.out.join("sweep-report.sbatch");
    run::write_atomic(&b, report.as_bytes())?;
    Ok(vec![
        (
            a.clone(),
            format!(
                "the job array ({n} tasks, {} CPUs, {} each)",
                s.cpus_per_task,
                slurm_time(limit)
            ),
        ),
        (
            b.clone(),
            format!(
                "the report; submit both: jid=$(sbatch --parsable {}) && sbatch --dependency=afterany:$jid {}",
                a.display(),
                b.display()
            ),
        ),
    ])
}

/// A Kubernetes object name (RFC 1123 label) from `s`.
fn k8s_name(s: &str) -> String {
    let mut out: String = s
        .to_ascii_lowercase()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    out.truncate(50);
    out.trim_matches('-').to_string()
}

/// The Kubernetes Job (and its ConfigMap) of a sweep, as JSON documents.
pub fn k8s_documents(sweep: &Sweep, sweep_text: &str) -> anyhow::Result<[serde_json::Value; 3]> {
    let s = scheduler(sweep)?;
    let image = s.image.as_deref().with_context(|| {
        format!(
            "slimdog sweep --emit k8s: {} has no scheduler.image (the image with the slimdog binaries)",
            sweep.file.display()
        )
    })?;
    let claim = s.results_claim.as_deref().with_context(|| {
        format!(
            "slimdog sweep --emit k8s: {} has no scheduler.results_claim (the volume claim the results go to)",
            sweep.file.display()
        )
    })?;
    let n = sweep.entries().len();
    let name = k8s_name(&format!("slimdog-sweep-{}", sweep.name));
    let out = format!("/results/{}", sweep.name);
    let labels =
        json!({ "app.kubernetes.io/name": "slimdog", "slimdog/sweep": k8s_name(&sweep.name) });
    let config_map = json!({
        "apiVersion": "v1",
        "kind": "ConfigMap",
        "metadata": { "name": name, "labels": labels },
        "data": { "sweep.toml": sweep_text },
    });
    let volumes = json!([
        { "name": "sweep", "configMap": { "name": name } },
        { "name": "results", "persistentVolumeClaim": { "claimName": claim } },
    ]);
    let mounts = json!([
        { "name": "sweep", "mountPath": "/sweep", "readOnly": true },
        { "name": "results", "mountPath": "/results" },
    ]);
    let resources = json!({
        "requests": { "cpu": s.cpus_per_task.to_string(), "memory": format!("{}Mi", s.memory_mb) },
        "limits": { "memory": format!("{}Mi", s.memory_mb) },
    });
    let job = json!({
        "apiVersion": "batch/v1",
        "kind": "Job",
        "metadata": { "name": name, "labels": labels },
        "spec": {
            "completionMode": "Indexed",
            "completions": n,
            "parallelism": s.parallelism.map_or(n, |p| (p as usize).min(n)),
            // A failed index is retried on its own; the retry resumes the entry's run.
            "backoffLimitPerIndex": 2,
            "maxFailedIndexes": n,
            "template": {
                "metadata": { "labels": labels },
                "spec": {
                    "restartPolicy": "Never",
                    "activeDeadlineSeconds": time_limit_s(sweep)?,
                    "containers": [{
                        "name": "entry",
                        "image": image,
                        "command": ["slimdog"],
                        "args": ["sweep", "/sweep/sweep.toml", "--entry", "$(JOB_COMPLETION_INDEX)", "--out", out],
                        "env": [{
                            "name": "JOB_COMPLETION_INDEX",
                            "valueFrom": { "fieldRef": { "fieldPath": "metadata.annotations['batch.kubernetes.io/job-completion-index']" } },
                        }],
                        "resources": resources,
                        "volumeMounts": mounts,
                    }],
                    "volumes": volumes,
                },
            },
        },
    });
    let report = json!({
        "apiVersion": "batch/v1",
        "kind": "Job",
        "metadata": { "name": format!("{name}-report"), "labels": labels },
        "spec": {
            "completions": 1,
            "backoffLimit": 1,
            "template": {
                "metadata": { "labels": labels },
                "spec": {
                    "restartPolicy": "Never",
                    "containers": [{
                        "name": "report",
                        "image": image,
                        "command": ["slimdog"],
                        "args": ["sweep", "/sweep/sweep.toml", "--out", out, "--report-only"],
                        "resources": { "requests": { "cpu": "1", "memory": format!("{}Mi", s.memory_mb) }, "limits": { "memory": format!("{}Mi", s.memory_mb) } },
                        "volumeMounts": mounts,
                    }],
                    "volumes": volumes,
                },
            },
        },
    });
    Ok([config_map, job, report])
}

fn emit_k8s(sweep: &Sweep, file: &Path, layout: &Layout) -> anyhow::Result<Vec<(PathBuf, String)>> {
    // A pod sees only the sweep file (in the ConfigMap): it must not refer to other files.
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let raw: toml::Table = text
        .parse()
        .with_context(|| format!("parsing {}", file.display()))?;
    let header = raw.get("sweep").and_then(toml::Value::as_table);
    let mut files: Vec<String> = Vec::new();
    if let Some(r) = header
        .and_then(|h| h.get("robot"))
        .and_then(toml::Value::as_str)
    {
        files.push(r.to_string());
    }
    for e in header
        .and_then(|h| h.get("experiments"))
        .and_then(toml::Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(toml::Value::as_str)
    {
        if slimdog_config::embedded_experiment_text(e).is_none() {
            files.push(e.to_string());
        }
    }
    if !files.is_empty() {
        bail!(
            "slimdog sweep --emit k8s: {} refers to files ({}) that a pod does not see (it gets the sweep file alone, in a ConfigMap): use the shipped experiments and robot, or build the files into the image and refer to them by absolute path",
            file.display(),
            files.join(", ")
        );
    }
    let docs = k8s_documents(sweep, &text)?;
    std::fs::create_dir_all(&layout.out)
        .with_context(|| format!("creating {}", layout.out.display()))?;
    let mut sweep_yaml = String::new();
    for d in &docs[..2] {
        sweep_yaml.push_str("---\n");
        sweep_yaml.push_str(&serde_json::to_string_pretty(d)?);
        sweep_yaml.push('\n');
    }
    let a = layout.out.join("sweep-k8s.yaml");
    run::write_atomic(&a, sweep_yaml.as_bytes())?;
    let b = layout.out.join("sweep-k8s-report.yaml");
    run::write_atomic(
        &b,
        format!("---\n{}\n", serde_json::to_string_pretty(&docs[2])?).as_bytes(),
    )?;
    let job = docs[1]["metadata"]["name"].as_str().unwrap_or_default();
    Ok(vec![
        (
            a.clone(),
            format!(
                "the ConfigMap and the Indexed Job ({} completions); kubectl apply -f {}",
                sweep.entries().len(),
                a.display()
            ),
        ),
        (
            b.clone(),
            format!(
                "the report, after it: kubectl wait --for=condition=complete --timeout=-1s job/{job} && kubectl apply -f {}",
                b.display()
            ),
        ),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_times_round_up_to_the_minute() {
        assert_eq!(slurm_time(1), "0-00:01:00");
        assert_eq!(slurm_time(60), "0-00:01:00");
        assert_eq!(slurm_time(61), "0-00:02:00");
        assert_eq!(slurm_time(25 * 3600 + 30), "1-01:01:00");
    }

    #[test]
    fn shell_words_and_kubernetes_names() {
        assert_eq!(sh("a b"), "'a b'");
        assert_eq!(sh("it's"), "'it'\\''s'");
        assert_eq!(
            k8s_name("slimdog-sweep-Paper_1.2"),
            "slimdog-sweep-paper-1-2"
        );
    }
}
