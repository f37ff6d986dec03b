//! The text entries of `log/trials`: the line of a plan (a trial starts, or the experiment is
//! done) and the line of a summary (how the trial went), with its level.

use slimdog_protocol::shm::{EpisodeSummary, PlanKind, TrialPlan};

/// The line of a plan.
pub(crate) fn plan(p: &TrialPlan) -> String {
    match PlanKind::from_code(p.kind) {
        Some(PlanKind::Done) => "experiment done".to_string(),
        kind => format!(
            "trial {} starts ({}): h {:.1} mm, kp1 {:.3}, kv1 {:.3}, kp2 {:.3}, kv2 {:.3}, support {}",
            p.trial,
            kind.map_or_else(|| format!("kind {}", p.kind), |k| format!("{k:?}")),
            p.params[0],
            p.params[1],
            p.params[2],
            p.params[3],
            p.params[4],
            if p.has_support == 1 {
                format!("{:.1} cm", p.support_height_m * 100.0)
            } else {
                "none".into()
            }
        ),
    }
}

/// The level and the line of a summary: a warning when the trial was cut short or stopped.
pub(crate) fn summary(s: &EpisodeSummary) -> (&'static str, String) {
    let level = if s.safe_stops > 0 || s.completed == 0 {
        "WARN"
    } else {
        "INFO"
    };
    let text = format!(
        "trial {} {}: fitness {:.2}% (mean rope force {:.2} N, peak {:.2} N), {} stale ticks, {} overruns, {} safe stops",
        s.trial,
        if s.completed == 1 {
            "done"
        } else {
            "cut short by a safe stop"
        },
        s.fitness_pct,
        s.mean_force_n,
        s.peak_force_n,
        s.stale_ticks,
        s.overruns,
        s.safe_stops
    );
    (level, text)
}
