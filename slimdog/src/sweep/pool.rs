//! The local pool: every unfinished entry of the sweep as a child `slimdog sweep FILE --entry
//! I`, `jobs` at once, with the sweep's progress for the operator.

use std::io::IsTerminal;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use slimdog_config::{Sweep, SweepEntry};
use slimdog_rundir::summary::Summary;

use super::{Layout, STOP_WAIT, code, entry_finished, stop_all};
use crate::run;

/// Best fitness of a finished run, %.
fn best_of(run_dir: &Path) -> Option<f64> {
    Summary::load(run_dir).ok()?.best_fitness_pct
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

/// The pool's state while it runs.
struct Pool<'a> {
    file: &'a Path,
    layout: &'a Layout,
    jobs: usize,
    total: usize,
    todo: Vec<&'a SweepEntry>,
    /// The next entry of `todo` to start.
    next: usize,
    running: Vec<(&'a SweepEntry, run::Proc, Instant)>,
    failed: Vec<usize>,
    done: usize,
    display: Display,
}

impl Pool<'_> {
    /// Start entries until `jobs` run or none is left.
    fn start_entries(&mut self) -> anyhow::Result<()> {
        while self.running.len() < self.jobs && self.next < self.todo.len() {
            let e = self.todo[self.next];
            self.next += 1;
            let work = self.layout.work_dir(e);
            std::fs::create_dir_all(&work)
                .with_context(|| format!("creating {}", work.display()))?;
            let args = vec![
                "sweep".to_string(),
                self.file.display().to_string(),
                "--entry".into(),
                e.index.to_string(),
                "--out".into(),
                self.layout.out.display().to_string(),
            ];
            let p = run::spawn("entry", "slimdog", &args, &work, false, false)?;
            self.display
                .line(&format!("entry {} ({}) started", e.index, e.dir_name));
            self.running.push((e, p, Instant::now()));
        }
        Ok(())
    }

    /// Take the entries that exited out of `running`, and say how each ended.
    fn reap(&mut self) -> anyhow::Result<()> {
        let mut i = 0;
        while i < self.running.len() {
            if let Some(status) = self.running[i].1.child.try_wait()? {
                let (e, _p, started) = self.running.remove(i);
                self.ended(e, code(status), started.elapsed().as_secs_f64());
            } else {
                i += 1;
            }
        }
        Ok(())
    }

    /// Say how entry `e` ended (exit code `c` after `secs`).
    fn ended(&mut self, e: &SweepEntry, c: i32, secs: f64) {
        if c == 0 {
            self.done += 1;
            let (done, total) = (self.done, self.total);
            let best = best_of(&self.layout.run_dir(e))
                .map_or(String::new(), |b| format!(", best {b:.2}%"));
            self.display.line(&format!(
                "entry {} ({}) finished in {secs:.0} s{best} [{done}/{total}]",
                e.index, e.dir_name
            ));
        } else {
            self.failed.push(e.index);
            self.display.line(&format!(
                "entry {} ({}) FAILED (exit {c}) after {secs:.0} s; its log: {}",
                e.index,
                e.dir_name,
                self.layout.work_dir(e).join("entry.log").display()
            ));
        }
    }

    /// The bar's message: the running entries with their trials so far, and the failures.
    fn show_status(&self) {
        let parts: Vec<String> = self
            .running
            .iter()
            .map(|(e, _, _)| {
                let trials = run::read_journal(&self.layout.run_dir(e)).map_or(0, |r| r.len());
                format!("{} ({trials} trials)", e.index)
            })
            .collect();
        self.display.status(
            self.done,
            &format!(
                "running {}{}",
                parts.join(", "),
                if self.failed.is_empty() {
                    String::new()
                } else {
                    format!("; {} failed", self.failed.len())
                }
            ),
        );
    }
}

/// The local pool: every unfinished entry as `slimdog sweep FILE --entry I`, `jobs` at once.
/// The failed entries, and whether a stop was asked.
pub(super) fn run_pool(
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
    let done = total - todo.len();
    let display = Display::new(total, done);
    display.line(&format!(
        "{total} entries, {done} finished before, {} to run, {jobs} at once; results in {}",
        todo.len(),
        layout.out.display()
    ));
    let mut pool = Pool {
        file,
        layout,
        jobs,
        total,
        todo,
        next: 0,
        running: Vec::new(),
        failed: Vec::new(),
        done,
        display,
    };
    let mut stopped = false;
    let mut last_status = Instant::now() - Duration::from_secs(10);
    loop {
        if run::stop_requested() {
            stopped = true;
            break;
        }
        pool.start_entries()?;
        pool.reap()?;
        if pool.running.is_empty() && pool.next >= pool.todo.len() {
            break;
        }
        if last_status.elapsed() > Duration::from_secs(1) {
            last_status = Instant::now();
            pool.show_status();
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    if stopped {
        pool.display.line(&format!(
            "stopping the {} running entries (they stay resumable)",
            pool.running.len()
        ));
        let mut procs: Vec<&mut run::Proc> = pool.running.iter_mut().map(|(_, p, _)| p).collect();
        stop_all(&mut procs, STOP_WAIT);
    }
    pool.display.finish();
    Ok((pool.failed, stopped))
}
