//! The report's unit tests: the learning gain, the verdicts and Holm's adjustment.

use slimdog_rundir::trials::TrialRow;

use super::learning_gain;
use super::verdicts::{judge, judge_at};
use crate::stats::holm;

fn record(kind: &str, y: f64) -> TrialRow {
    TrialRow {
        trial: 0,
        kind: kind.to_string(),
        support_cm: None,
        x: [0.0; 5],
        fitness_pct: y,
        mean_force_n: 0.0,
        peak_force_n: 0.0,
        inverse_force_sum: 0.0,
        gauge_samples: 0,
        stale_ticks: 0,
        overruns: 0,
        safe_stops: 0,
    }
}

#[test]
fn learning_gain_compares_the_last_third_with_the_first_sixth_of_the_search_trials() {
    // 60 search trials: 1-10 score 10, 11-40 score 50, 41-60 score 40; a replay of 90 is
    // not a search trial.
    let mut records: Vec<TrialRow> = (0..60)
        .map(|i| {
            record(
                "search",
                if i < 10 {
                    10.0
                } else if i < 40 {
                    50.0
                } else {
                    40.0
                },
            )
        })
        .collect();
    records.push(record("replay", 90.0));
    assert_eq!(learning_gain(&records), Some(30.0));
    assert_eq!(learning_gain(&records[..5]), None);
}

#[test]
fn a_verdict_needs_the_test_and_the_interval() {
    // Separated, 6 a side: shown (exact p = 2 / 924).
    let a = [60.0, 61.0, 62.0, 63.0, 64.0, 65.0];
    let b = [40.0, 41.0, 42.0, 43.0, 44.0, 45.0];
    let v = judge(&a, &b, 1.0).unwrap();
    assert_eq!(v.text, "shown");
    assert!((v.p - 2.0 / 924.0).abs() < 1e-12);
    assert_eq!(v.effect, 20.0);
    // The claim the other way round: contradicted.
    assert_eq!(
        judge(&a, &b, -1.0).unwrap().text,
        "contradicted (the opposite is shown)"
    );
    // Separated but 3 a side: p = 0.1, not shown.
    let v = judge(&a[..3], &b[..3], 1.0).unwrap();
    assert_eq!(v.text, "not shown at n = 3, 3");
    // NaN (a run whose replays all fell) is left out of n.
    let v = judge(&[1.0, f64::NAN, 2.0], &[1.5, 2.5], 1.0).unwrap();
    assert_eq!(v.text, "not shown at n = 2, 2");
    assert_eq!(judge(&[], &b, 1.0), None);
}

#[test]
fn holm_adjusts_a_family_step_down() {
    // p = 0.01, 0.04, 0.03 of three tests (one not tested): 0.03, 0.06, 0.06.
    let adj = holm(&[Some(0.01), Some(0.04), None, Some(0.03)]);
    let round = |v: Option<f64>| v.map(|x| (x * 1e9).round() / 1e9);
    assert_eq!(
        adj.into_iter().map(round).collect::<Vec<_>>(),
        vec![Some(0.03), Some(0.06), None, Some(0.06)]
    );
    // A shown claim needs its adjusted p: 0.03 alone shows, adjusted to 0.06 it does not.
    let a = [60.0, 61.0, 62.0, 63.0, 64.0, 65.0];
    let b = [40.0, 41.0, 42.0, 43.0, 44.0, 45.0];
    assert_eq!(
        judge_at(&a, &b, 1.0, Some(0.06)).unwrap().text,
        "not shown at n = 6, 6"
    );
}
