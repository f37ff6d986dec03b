//! The wear ledger of a run directory, built by `slimdog run` from the journal (the proxies a
//! real robot's sensors give, in every trial's episode summary) and, with the simulator, from
//! its `wear_truth.jsonl` (the ground truth's figures of each trial): each journaled trial's
//! [`WearRow`] joined with its segment of the truth, and the run's [`WearTotals`]. The files'
//! types and codecs are `slimdog_rundir::wear`'s.

use std::path::Path;

use anyhow::Context;
use slimdog_protocol::wear::{Session, TruthWear};
pub use slimdog_rundir::wear::{WearRow, WearTotals, load_sessions, load_truth, note_session};
use slimdog_rundir::{RunDir, TrialRecord};

/// Join the journal's trials with the simulator's segments. Each trial belongs to the session
/// (`slimdog run`'s invocation) it was journaled in, by `sessions`' record counts; it takes the
/// first of that session's segments after the last one taken that holds its trot (segments
/// and trials are in the order they happened). Without sessions (a directory from before
/// them), all are one. The segments no trial takes (the runs of trials cut short and run again,
/// a stand before the first trial, a limp robot after the servos went off) are summed as
/// unattributed. With no segments at all (a real robot), the rows carry the proxies alone.
pub fn join(
    records: &[TrialRecord],
    segments: &[TruthWear],
    sessions: &[Session],
) -> (Vec<WearRow>, WearTotals) {
    // The session of record i: the last one that started at or before it.
    let session_of = |i: usize| -> Option<u32> {
        sessions
            .iter()
            .filter(|s| s.records_before <= i)
            .max_by_key(|s| (s.records_before, s.session))
            .map(|s| s.session)
    };
    let mut rows = Vec::with_capacity(records.len());
    let mut taken = vec![false; segments.len()];
    let mut next = 0;
    for (i, r) in records.iter().enumerate() {
        let [t0, t1] = r.figures.trot_device_time_us;
        let session = session_of(i);
        let same = |k: usize| session.is_none_or(|s| segments[k].session == s);
        let found =
            (next..segments.len()).find(|&k| t1 > 0 && same(k) && segments[k].holds(t0, t1));
        let truth = found.map(|k| {
            taken[k] = true;
            next = k + 1;
            segments[k].clone()
        });
        rows.push(WearRow::new(r, truth));
    }
    let mut unattributed: Option<TruthWear> = None;
    for (s, _) in segments.iter().zip(&taken).filter(|(_, t)| !**t) {
        match &mut unattributed {
            Some(u) => u.absorb(s),
            None => unattributed = Some(s.clone()),
        }
    }
    let totals = totals(&rows, unattributed);
    (rows, totals)
}

/// The totals of `rows`.
pub fn totals(rows: &[WearRow], unattributed: Option<TruthWear>) -> WearTotals {
    let mut t = WearTotals {
        trials: rows.len(),
        unattributed,
        ..WearTotals::default()
    };
    for r in rows {
        if let Some(w) = &r.truth {
            if w.falls > 0 {
                t.trials_fallen += 1;
            }
            match &mut t.truth {
                Some(sum) => sum.absorb(w),
                None => t.truth = Some(w.clone()),
            }
        }
        t.accel_peak_m_s2 = t.accel_peak_m_s2.max(r.proxy.accel_peak_m_s2);
        t.imu_saturated_samples += u64::from(r.proxy.imu_saturated_samples);
        t.gauge_over_capacity_s += r.proxy.gauge_over_capacity_s;
        t.safe_stops += u64::from(r.safe_stops);
        t.attitude_falls += u64::from(r.proxy.attitude_falls);
    }
    t
}

/// Write `dir`'s wear.csv from its journal records and the simulator's segments; the totals.
pub fn write(dir: &Path, records: &[TrialRecord]) -> anyhow::Result<WearTotals> {
    let segments = load_truth(dir)?;
    let (rows, totals) = join(records, &segments, &load_sessions(dir));
    let path = RunDir::new(dir).wear();
    slimdog_protocol::files::write_atomic(&path, WearRow::to_csv(&rows)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(totals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use slimdog_rundir::Figures;

    fn record(trial: u32, trot: [u64; 2]) -> TrialRecord {
        TrialRecord {
            trial,
            kind: "search".into(),
            x: vec![80.0, 0.5, -0.25, 1.0, 0.0],
            support_m: Some(0.45),
            y: 50.0,
            figures: Figures {
                fitness_pct: 50.0,
                trot_device_time_us: trot,
                proxy_wear: slimdog_protocol::shm::ProxyWear {
                    accel_peak_m_s2: 14.5,
                    accel_rms_m_s2: 1.25,
                    imu_saturated_samples: 2,
                    imu_samples: 3400,
                    gauge_peak_n: 30.5,
                    gauge_over_capacity_s: 0.0125,
                    gauge_samples: 1360,
                    attitude_falls: 1,
                    tilted_s: 0.5,
                },
                ..Figures::default()
            },
        }
    }

    fn segment(segment: u32, span: [u64; 2], falls: u32, work: f64) -> TruthWear {
        TruthWear {
            segment,
            device_time_us: span,
            falls,
            first_fall_device_time_us: (falls > 0).then_some(span[0] + 3_000_000),
            servo_work_j: work,
            servo_saturated_s: std::array::from_fn(|i| i as f64 * 0.5),
            ..TruthWear::default()
        }
    }

    #[test]
    fn trials_take_their_segments_in_order_and_the_rest_is_unattributed() {
        // Segment 0: the stand; 1: trial 0; 2: a run cut short; 3: trial 1 run again; then the
        // simulator restarted (device time from 0): 0 again, and trial 2 in segment 1.
        let segments = vec![
            segment(0, [0, 0], 0, 0.5),
            segment(1, [5000, 20_000_000], 0, 10.0),
            segment(2, [20_005_000, 21_000_000], 1, 2.0),
            segment(3, [21_005_000, 40_000_000], 1, 10.0),
            segment(0, [0, 0], 0, 0.25),
            segment(1, [5000, 20_000_000], 0, 10.0),
        ];
        let records = vec![
            record(0, [2_000_000, 17_000_000]),
            record(1, [23_000_000, 38_000_000]),
            record(2, [2_000_000, 17_000_000]),
        ];
        let (rows, t) = join(&records, &segments, &[]);
        assert_eq!(rows[0].truth.as_ref().unwrap().segment, 1);
        assert_eq!(
            rows[1].truth.as_ref().unwrap().device_time_us[0],
            21_005_000
        );
        assert_eq!(
            rows[1].time_to_fall_s,
            Some(1.005),
            "the fall at 24.005 s, the trot from 23 s"
        );
        assert_eq!(rows[2].truth.as_ref().unwrap().servo_work_j, 10.0);
        assert_eq!(rows[0].time_to_fall_s, None);
        let u = t.unattributed.as_ref().unwrap();
        assert_eq!(
            u.servo_work_j,
            0.5 + 2.0 + 0.25,
            "the stands and the cut run"
        );
        assert_eq!(u.falls, 1);
        assert_eq!(t.truth.as_ref().unwrap().servo_work_j, 30.0);
        assert_eq!(t.trials_fallen, 1);
        assert_eq!(t.imu_saturated_samples, 6);
        assert!((t.gauge_over_capacity_s - 0.0375).abs() < 1e-12);
        // A real robot: no segments, the proxies alone.
        let (rows, t) = join(&records, &[], &[]);
        assert!(rows.iter().all(|r| r.truth.is_none()));
        assert_eq!(t.truth, None);
        assert_eq!(t.accel_peak_m_s2, 14.5);
    }

    #[test]
    fn a_resumed_run_matches_each_trial_within_its_own_session() {
        // Session 1 journaled trials 0 and 1, but the simulator was killed before trial 1's
        // segment was written; session 2 (device time from 0 again, the same windows in
        // lockstep) ran trials 2 and 3.
        let stamp = |session: u32, mut w: TruthWear| {
            w.session = session;
            w
        };
        let segments = vec![
            stamp(1, segment(1, [5000, 20_000_000], 0, 1.0)),
            stamp(2, segment(1, [5000, 20_000_000], 0, 2.0)),
            stamp(2, segment(2, [20_005_000, 40_000_000], 0, 3.0)),
        ];
        let records = vec![
            record(0, [2_000_000, 17_000_000]),
            record(1, [23_000_000, 38_000_000]),
            record(2, [2_000_000, 17_000_000]),
            record(3, [23_000_000, 38_000_000]),
        ];
        let sessions = [
            Session {
                session: 1,
                records_before: 0,
            },
            Session {
                session: 2,
                records_before: 2,
            },
        ];
        let (rows, t) = join(&records, &segments, &sessions);
        let work: Vec<Option<f64>> = rows
            .iter()
            .map(|r| r.truth.as_ref().map(|w| w.servo_work_j))
            .collect();
        assert_eq!(work, [Some(1.0), None, Some(2.0), Some(3.0)]);
        assert_eq!(t.unattributed, None);
        // Without the sessions, trial 1 would take session 2's second segment.
        let (rows, _) = join(&records, &segments, &[]);
        assert_eq!(rows[1].truth.as_ref().unwrap().servo_work_j, 3.0);
    }

    #[test]
    fn wear_csv_reads_back_through_its_serde_type() {
        let records = vec![record(0, [2_000_000, 17_000_000]), record(1, [0, 0])];
        let (mut rows, _) = join(&records, &[segment(1, [5000, 20_000_000], 2, 7.5)], &[]);
        rows[1].support_cm = None;
        let text = WearRow::to_csv(&rows).unwrap();
        assert!(text.starts_with("trial,kind,support_cm,"), "{text}");
        assert!(text.contains(",servo_saturated_s_11,"), "{text}");
        let back = WearRow::parse(Path::new("w.csv"), &text).unwrap();
        assert_eq!(back, rows);
        assert!(back[1].truth.is_none());
        // Columns found by name: reversed, the same rows.
        let rev: String = text
            .lines()
            .map(|l| {
                let mut c: Vec<&str> = l.split(',').collect();
                c.reverse();
                c.join(",") + "\n"
            })
            .collect();
        assert_eq!(WearRow::parse(Path::new("w.csv"), &rev).unwrap(), rows);
        let e = WearRow::parse(Path::new("w.csv"), &text.replacen("kind", "kinds", 1));
        assert_eq!(
            e.unwrap_err().to_string(),
            "w.csv: no column kind in the header"
        );
        let bad = text
            .replacen("search", "search,x", 1)
            .replace(",2,", ",two,");
        assert!(WearRow::parse(Path::new("w.csv"), &bad).is_err());
    }
}
