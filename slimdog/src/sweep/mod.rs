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

//!
//! [`entry`] runs one entry, [`pool`] runs the unfinished entries on this machine, [`slurm`]
//! and [`k8s`] write what a scheduler needs to run them.

mod entry;
mod k8s;
mod pool;
mod slurm;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde_json::json;
use slimdog_config::{Sweep, SweepEntry};
use slimdog_rundir::RunDir;

use crate::run;

pub use slimdog_rundir::sweep_entry::SweepEntryRecord;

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

/// Whether the entry's own report (`entry-report/`, of its run alone), whose making replays P1
/// and P3 as the sweep's report will ask for them, is written: its report.md, written last and
/// atomically, says the replays are done.
fn replay_done(run_dir: &Path) -> bool {
    RunDir::new(run_dir)
        .entry_report()
        .join("report.md")
        .exists()
}

fn entry_finished(run_dir: &Path) -> bool {
    run::finished(run_dir) && replay_done(run_dir)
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
    // The sweep's report shows the replays on the other engine already made, and makes none
    // (three more replays a run): `slimdog report` over the run directories makes them.
    crate::report::report(&dirs, &out, None, false)?;
    Ok(out)
}

/// Print the entries, one a line: index, directory, experiment, variant, seed, engine.
fn list(sweep: &Sweep, entries: &[SweepEntry]) {
    for e in entries {
        let v = &sweep.variants[e.variant];
        println!(
            "{}\t{}\t{}\t{}\tseed {}\t{}",
            e.index,
            e.dir_name,
            sweep.experiments[e.experiment].name,
            v.name,
            e.seed,
            v.physics.name()
        );
    }
}

/// Write the scheduler's files and say what each is.
fn emit(which: Emit, sweep: &Sweep, file: &Path, layout: &Layout) -> anyhow::Result<()> {
    let written = match which {
        Emit::Slurm => slurm::emit_slurm(sweep, file, layout)?,
        Emit::K8s => k8s::emit_k8s(sweep, file, layout)?,
    };
    for (path, what) in written {
        println!("{}: {what}", path.display());
    }
    Ok(())
}

/// Run the unfinished entries on the local pool; `Some(code)` when the sweep ends here (a stop,
/// a failed entry, or no report asked), `None` when the report follows.
fn run_locally(
    r: &SweepRequest,
    sweep: &Sweep,
    file: &Path,
    layout: &Layout,
    entries: &[SweepEntry],
) -> anyhow::Result<Option<i32>> {
    let jobs = r.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    if jobs == 0 {
        bail!("slimdog sweep: --jobs 0 runs nothing: give at least 1");
    }
    let start = Instant::now();
    let (failed, stopped) = pool::run_pool(sweep, file, layout, jobs)?;
    let wall = start.elapsed().as_secs_f64();
    write_times(layout, jobs, wall)?;
    if stopped {
        eprintln!(
            "slimdog sweep: interrupted after {wall:.0} s: run the same command again to continue (finished entries are kept, broken ones resumed)"
        );
        return Ok(Some(130));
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
        return Ok(Some(1));
    }
    eprintln!(
        "slimdog sweep: all {} entries finished in {wall:.0} s with {jobs} jobs",
        entries.len()
    );
    Ok(r.no_report.then_some(0))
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
        list(&sweep, &entries);
        return Ok(0);
    }
    if let Some(which) = r.emit {
        emit(which, &sweep, &file, &layout)?;
        return Ok(0);
    }
    if !r.report_only {
        check_engines(&sweep)?;
    }
    if let Some(i) = r.entry {
        let e = entries.get(i).with_context(|| {
            format!(
                "slimdog sweep: --entry {i}: {} has entries 0..={}",
                file.display(),
                entries.len().saturating_sub(1)
            )
        })?;
        return entry::run_entry(&sweep, &file, e, &layout);
    }
    if !r.report_only
        && let Some(code) = run_locally(r, &sweep, &file, &layout, &entries)?
    {
        return Ok(code);
    }
    let out = report_all(&sweep, &layout)?;
    eprintln!(
        "slimdog sweep: the report over {} runs is in {}",
        entries.len(),
        out.display()
    );
    Ok(0)
}

/// The engines the sweep's runs need (its variants' and, with `[run] across_engines`, both)
/// are in this slimdog-sim, or an error naming what asks for which.
fn check_engines(sweep: &Sweep) -> anyhow::Result<()> {
    use slimdog_config::Physics;
    let needs =
        |p: Physics| sweep.run.across_engines || sweep.variants.iter().any(|v| v.physics == p);
    if !Physics::ALL
        .into_iter()
        .any(|p| p != Physics::Rapier && needs(p))
    {
        return Ok(());
    }
    let have = crate::child::sim_engines().context("slimdog sweep")?;
    for p in Physics::ALL {
        if needs(p) && !have.contains(&p) {
            let why = match sweep.variants.iter().find(|v| v.physics == p) {
                Some(v) => format!("variant {:?} has physics = {:?}", v.name, p.name()),
                None => "[run] across_engines = true".to_string(),
            };
            bail!(
                "slimdog sweep: {}: {why}, but this slimdog-sim has no {} (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo build --release --workspace --features slimdog-sim/mujoco)",
                sweep.file.display(),
                p.name()
            );
        }
    }
    Ok(())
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
