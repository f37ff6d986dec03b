//! The controller's fall watch against the simulator's ground truth, per run (`slimdog report`):
//! from each trial's `wear.csv` row, the falls the ledger saw (any part but the feet on the
//! ground, or the body past the ledger's angle) and the falls the controller called
//! (`end_reason` fall-*, and when).

use crate::stats::median;
use crate::wear::WearRow;

/// One run's fall detection.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detection {
    /// Trials with a ground truth.
    pub trials: usize,
    /// Trials whose robot fell during the trot, by the ground truth.
    pub truth_falls: usize,
    /// Trials the controller called fallen, and the ground truth has a fall in the trial.
    pub caught: usize,
    /// Trials that fell during the trot (ground truth) that the controller did not call.
    pub missed: usize,
    /// Trials the controller called fallen with no fall in the ground truth.
    pub false_alarms: usize,
    /// Caught trials: the controller's fall time minus the ground truth's, s (negative: the
    /// controller called it first, the ledger's fall coming later in the trial).
    pub delays_s: Vec<f64>,
}

/// The detection over `rows` of trots `trot_s` long.
pub fn score(rows: &[WearRow], trot_s: f64) -> Detection {
    let mut d = Detection::default();
    for r in rows.iter().filter(|r| r.truth.is_some()) {
        d.trials += 1;
        // The ledger's first fall, s from the trot's start (0: before it).
        let truth = r.time_to_fall_s.filter(|t| *t > 0.0);
        let called = r
            .controller_fall_s
            .filter(|_| r.end_reason.starts_with("fall-"));
        let in_trot = truth.is_some_and(|t| t <= trot_s);
        if in_trot {
            d.truth_falls += 1;
        }
        match (called, truth) {
            (Some(c), Some(t)) => {
                d.caught += 1;
                d.delays_s.push(c - t);
            }
            (Some(_), None) => d.false_alarms += 1,
            (None, Some(_)) if in_trot => d.missed += 1,
            (None, _) => {}
        }
    }
    d
}

/// The report's section: a row a run.
pub fn section(runs: &[(String, Detection)]) -> String {
    let mut md = String::from("## Fall detection\n\n");
    md.push_str(
        "The controller's fall watch (`[falls]`: the IMU's attitude, the gauge and its own stance corrections, as a real robot has them) against the simulator's ground truth (the wear ledger: any part but the feet on the ground, or the body past `wear.fall_tilt_deg`). *Caught*: the controller called the fall and the ground truth has one in the trial; *missed*: the ground truth fell in the trot and the controller did not call it; *false alarms*: called, and no fall in the ground truth; *delay*: the controller's time minus the ground truth's, median [min, max] (negative: the controller called it first, before any part touched).\n\n",
    );
    if runs.iter().all(|(_, d)| d.trials == 0) {
        md.push_str("No run has a ground truth (a real robot): nothing to compare.\n\n");
        return md;
    }
    md.push_str(
        "| run | trials | fell in the trot (truth) | caught | missed | false alarms | delay, s |\n",
    );
    md.push_str("|---|---|---|---|---|---|---|\n");
    let mut all = Detection::default();
    for (name, d) in runs {
        md.push_str(&row(name, d));
        all.trials += d.trials;
        all.truth_falls += d.truth_falls;
        all.caught += d.caught;
        all.missed += d.missed;
        all.false_alarms += d.false_alarms;
        all.delays_s.extend(&d.delays_s);
    }
    if runs.len() > 1 {
        md.push_str(&row("all runs", &all));
    }
    md.push('\n');
    md
}

fn row(name: &str, d: &Detection) -> String {
    let delay = if d.delays_s.is_empty() {
        "-".to_string()
    } else {
        let lo = d.delays_s.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = d.delays_s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        format!("{:+.2} [{lo:+.2}, {hi:+.2}]", median(&d.delays_s))
    };
    format!(
        "| {name} | {} | {} | {} | {} | {} | {delay} |\n",
        d.trials, d.truth_falls, d.caught, d.missed, d.false_alarms
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use slimdog_protocol::wear::TruthWear;

    fn row(ledger_s: Option<f64>, called: Option<(&str, f64)>) -> WearRow {
        WearRow {
            trial: 0,
            kind: "search".to_string(),
            support_cm: Some(32.5),
            fitness_pct: 50.0,
            safe_stops: 0,
            cut_short: 0,
            proxy: Default::default(),
            time_to_fall_s: ledger_s,
            end_reason: called.map_or("completed".to_string(), |c| c.0.to_string()),
            controller_fall_s: called.map(|c| c.1),
            truth: Some(TruthWear::default()),
        }
    }

    #[test]
    fn caught_missed_and_false_alarms_are_told_apart() {
        let rows = [
            row(Some(4.0), Some(("fall-tilted", 4.5))), // caught, 0.5 s late
            row(Some(9.0), Some(("fall-tilted", 8.0))), // caught first (the ledger later)
            row(Some(6.0), None),                       // missed
            row(Some(16.0), None),                      // fell in the rest: not the watch's
            row(None, Some(("fall-saturated", 3.0))),   // false alarm
            row(None, None),                            // upright
            row(Some(0.0), None),                       // fell before the trot
        ];
        let d = score(&rows, 15.0);
        assert_eq!(d.trials, 7);
        assert_eq!(d.truth_falls, 3);
        assert_eq!((d.caught, d.missed, d.false_alarms), (2, 1, 1));
        assert_eq!(d.delays_s, vec![0.5, -1.0]);
        let md = section(&[("a".to_string(), d)]);
        assert!(
            md.contains("| a | 7 | 3 | 2 | 1 | 1 | -0.25 [-1.00, +0.50] |"),
            "{md}"
        );
    }

    #[test]
    fn a_real_robot_has_nothing_to_compare() {
        let mut r = row(None, Some(("fall-tilted", 2.0)));
        r.truth = None;
        let d = score(&[r], 15.0);
        assert_eq!(d.trials, 0);
        assert!(section(&[("a".to_string(), d)]).contains("nothing to compare"));
    }
}
