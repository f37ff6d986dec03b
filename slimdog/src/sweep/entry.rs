//! One entry of a sweep (`slimdog sweep FILE --entry I`, what the pool and a cluster's task
//! run): its run (or its resumption) as a child `slimdog run`, then the replays of P1 and P3
//! by its own report, under a lock so that two processes never run one entry.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use slimdog_config::{Sweep, SweepEntry};
use slimdog_rundir::{RunDir, names};

use super::{Layout, STOP_WAIT, SweepEntryRecord, code, entry_finished, replay_done, stop_all};
use crate::run;

fn record_of(sweep: &Sweep, e: &SweepEntry) -> SweepEntryRecord {
    SweepEntryRecord {
        sweep: sweep.name.clone(),
        index: e.index,
        experiment: sweep.experiments[e.experiment].name.clone(),
        variant: sweep.variants[e.variant].name.clone(),
        seed: e.seed,
        overrides: sweep.variants[e.variant].overrides.clone(),
        physics: sweep.variants[e.variant].physics,
    }
}

/// Run `slimdog ARGS` as child `name` (stderr in `work/<name>.log`) until it exits or a stop is
/// asked; its exit code (130 after a stop).
pub(super) fn supervise(name: &'static str, args: &[String], work: &Path) -> anyhow::Result<i32> {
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
        matches!(n, names::EXPERIMENT | names::ROBOT | names::SWEEP_ENTRY) || n.starts_with('.')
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

/// Take the entry's lock in its work directory: one process at a time on an entry (two pools
/// on one --out, a scheduler's duplicate task). The lock goes with the process, however it
/// ends; it is held while the returned file is open.
fn lock_entry(work: &Path, e: &SweepEntry) -> anyhow::Result<File> {
    let lock_path = work.join("entry.lock");
    let lock =
        File::create(&lock_path).with_context(|| format!("creating {}", lock_path.display()))?;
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
    Ok(lock)
}

/// A run directory that already names another entry (or sweep) is refused.
fn check_record(run_dir: &Path, record: &SweepEntryRecord, file: &Path) -> anyhow::Result<()> {
    if let Some(found) = SweepEntryRecord::load(run_dir)
        && found != *record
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
    Ok(())
}

/// One entry being run: its directories and its record.
struct EntryJob<'a> {
    sweep: &'a Sweep,
    e: &'a SweepEntry,
    run_dir: PathBuf,
    work: PathBuf,
    record: SweepEntryRecord,
    /// The entry for the operator: "entry I (DIR)".
    label: String,
}

impl EntryJob<'_> {
    /// Write the entry's record into its run directory, once `slimdog run` made it one.
    fn write_record(&self) -> anyhow::Result<()> {
        if RunDir::new(&self.run_dir).run_args().exists() {
            self.record.write(&self.run_dir)?;
        }
        Ok(())
    }

    /// The arguments of `slimdog run`: a resumption of a started run, else a fresh run on the
    /// entry's inputs (`robot`, `experiment`).
    fn run_args(&self, robot: &Path, experiment: &Path) -> anyhow::Result<Vec<String>> {
        let (run_dir, work, label) = (&self.run_dir, &self.work, &self.label);
        if RunDir::new(run_dir).run_args().exists() {
            eprintln!(
                "slimdog sweep: {label}: resuming {} (log in {})",
                run_dir.display(),
                work.join("run.log").display()
            );
            return Ok(vec![
                "run".into(),
                "--resume".into(),
                run_dir.display().to_string(),
            ]);
        }
        prepare_fresh(run_dir)?;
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
            self.e.seed.to_string(),
        ];
        if let Some(t) = self.sweep.run.trials {
            a.extend(["--trials".into(), t.to_string()]);
        }
        if let Some(t) = self.sweep.run.trot_seconds {
            a.extend(["--trot-seconds".into(), t.to_string()]);
        }
        if !self.sweep.run.recording {
            a.push("--no-viewer".into());
        }
        let physics = self.sweep.variants[self.e.variant].physics;
        if physics != slimdog_config::Physics::Rapier {
            a.extend(["--physics".into(), physics.name().into()]);
        }
        Ok(a)
    }

    /// Run (or resume) the entry's `slimdog run`; its exit code.
    fn run(&self, robot: &Path, experiment: &Path) -> anyhow::Result<i32> {
        let args = self.run_args(robot, experiment)?;
        let c = supervise("run", &args, &self.work)?;
        self.write_record()?;
        if c != 0 {
            eprintln!(
                "slimdog sweep: {}: slimdog run exited with {c}; see {}",
                self.label,
                self.work.join("run.log").display()
            );
            return Ok(c);
        }
        if !run::finished(&self.run_dir) {
            bail!(
                "slimdog sweep: {}: slimdog run exited 0 but {} does not say complete",
                self.label,
                RunDir::new(&self.run_dir).summary().display()
            );
        }
        Ok(0)
    }

    /// The replays of P1 and P3 the sweep's report asks for (the same parameters, length and
    /// seeds: it reuses them), made here on the entry's CPUs by a report of this run; the
    /// exit code.
    fn replay(&self) -> anyhow::Result<i32> {
        let mut args = vec![
            "report".to_string(),
            self.run_dir.display().to_string(),
            "--out".into(),
            RunDir::new(&self.run_dir)
                .entry_report()
                .display()
                .to_string(),
        ];
        if !self.sweep.run.across_engines {
            args.push("--no-across-engines".into());
        }
        let c = supervise("replay", &args, &self.work)?;
        if c != 0 {
            eprintln!(
                "slimdog sweep: {}: the replays (its report) exited with {c}; see {}",
                self.label,
                self.work.join("replay.log").display()
            );
        }
        Ok(c)
    }
}

/// Run (or resume) entry `e`, then its replays; the exit code.
pub(super) fn run_entry(
    sweep: &Sweep,
    file: &Path,
    e: &SweepEntry,
    layout: &Layout,
) -> anyhow::Result<i32> {
    run::install_signal_handlers();
    let run_dir = layout.run_dir(e);
    let work = layout.work_dir(e);
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let _lock = lock_entry(&work, e)?;
    let record = record_of(sweep, e);
    check_record(&run_dir, &record, file)?;
    let job = EntryJob {
        sweep,
        e,
        run_dir,
        work,
        record,
        label: format!("entry {} ({})", e.index, e.dir_name),
    };
    if entry_finished(&job.run_dir) {
        job.write_record()?;
        eprintln!("slimdog sweep: {} is finished: nothing to do", job.label);
        return Ok(0);
    }
    // The entry's inputs: this variant's robot, this experiment with the sweep's run options.
    let robot = RunDir::new(&job.work).robot();
    run::write_atomic(&robot, sweep.variants[e.variant].robot_toml.as_bytes())?;
    let experiment = RunDir::new(&job.work).experiment();
    run::write_atomic(&experiment, sweep.experiments[e.experiment].text.as_bytes())?;

    if !run::finished(&job.run_dir) {
        let c = job.run(&robot, &experiment)?;
        if c != 0 {
            return Ok(c);
        }
    }
    job.write_record()?;
    if !replay_done(&job.run_dir) {
        let c = job.replay()?;
        if c != 0 {
            return Ok(c);
        }
    }
    eprintln!("slimdog sweep: {}: finished", job.label);
    Ok(0)
}
