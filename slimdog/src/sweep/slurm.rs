//! `slimdog sweep --emit slurm`: a Slurm job-array script (one task an entry) and the report
//! job to run after it.

use std::path::{Path, PathBuf};

use anyhow::Context;
use slimdog_config::{SchedulerSettings, Sweep};

use super::{Layout, absolute, scheduler, time_limit_s};
use crate::run;

/// Slurm's D-HH:MM:SS, rounded up to the minute.
pub(super) fn slurm_time(secs: u64) -> String {
    let minutes = secs.div_ceil(60);
    format!(
        "{}-{:02}:{:02}:00",
        minutes / (24 * 60),
        (minutes / 60) % 24,
        minutes % 60
    )
}

/// A word quoted for the shell.
pub(super) fn sh(word: &str) -> String {
    format!("'{}'", word.replace('\'', "'\\''"))
}

/// The `#SBATCH --partition` line, when the sweep file names one.
fn partition_line(s: &SchedulerSettings) -> String {
    s.partition
        .as_ref()
        .map_or(String::new(), |p| format!("#SBATCH --partition={p}\n"))
}

/// The job array: each task runs (or resumes) one entry; its logs go to `logs`.
fn array_script(
    sweep: &Sweep,
    file: &Path,
    layout: &Layout,
    exe: &Path,
    logs: &Path,
) -> anyhow::Result<String> {
    let s = scheduler(sweep)?;
    let n = sweep.entries().len();
    let limit = time_limit_s(sweep)?;
    let job = format!("slimdog-{}", sweep.name);
    let partition = partition_line(s);
    let throttle = s.parallelism.map_or(String::new(), |p| format!("%{p}"));
    Ok(format!(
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
    ))
}

/// The report job, to run after the array.
fn report_script(
    sweep: &Sweep,
    file: &Path,
    layout: &Layout,
    exe: &Path,
    logs: &Path,
) -> anyhow::Result<String> {
    let s = scheduler(sweep)?;
    let n = sweep.entries().len();
    let job = format!("slimdog-{}", sweep.name);
    let partition = partition_line(s);
    Ok(format!(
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
    ))
}

/// Write the job array and the report job; what was written, each with what it is.
pub(super) fn emit_slurm(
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
    let array = array_script(sweep, file, layout, &exe, &logs)?;
    let report = report_script(sweep, file, layout, &exe, &logs)?;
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
