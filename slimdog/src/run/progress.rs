//! The operator's view of the trials: a progress bar on a terminal, one line a trial otherwise.

use std::io::IsTerminal;

use slimdog_rundir::TrialRecord;

/// A support height for the operator (`none` without one).
pub(super) fn support_text(m: Option<f64>) -> String {
    m.map_or("none".to_string(), |m| format!("{:.1} cm", m * 100.0))
}

/// Trial lines: a progress bar on a terminal, one line a trial otherwise.
pub(super) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u32,
    shown: usize,
    best: f64,
}

impl Progress {
    pub(super) fn new(total: u32) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(u64::from(total));
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} trials  {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self {
            bar,
            total,
            shown: 0,
            best: f64::NEG_INFINITY,
        }
    }

    pub(super) fn update(&mut self, records: &[TrialRecord]) {
        for r in records.iter().skip(self.shown) {
            if r.kind == "search" {
                self.best = self.best.max(r.y);
            }
            let best = if self.best.is_finite() {
                format!("  best {:6.2}%", self.best)
            } else {
                String::new()
            };
            let line = format!(
                "trial {:>3}/{} ({}) support {:>7}: fitness {:6.2}%{best}",
                r.trial + 1,
                self.total,
                r.kind,
                support_text(r.support_m),
                r.y,
            );
            match &self.bar {
                Some(bar) => {
                    bar.set_position(u64::from(r.trial + 1));
                    bar.set_message(line);
                }
                None => eprintln!("slimdog: {line}"),
            }
        }
        self.shown = records.len();
    }

    /// Run `f` with the bar out of the way (a prompt).
    pub(super) fn suspend<T>(&self, f: impl FnOnce() -> T) -> T {
        match &self.bar {
            Some(bar) => bar.suspend(f),
            None => f(),
        }
    }

    pub(super) fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}
