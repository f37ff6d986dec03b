//! The wear section of the recording: the ground truth's wear as it happens (each foot impact
//! on `wear/foot_impact_n_s`, each contact of another part with the ground and each fall as a
//! warning, each fall a marker on the CoG plot), and each trial's wear on the `trial` timeline
//! (the proxies of its summary beside the ground truth's segment of its trot).

use std::collections::VecDeque;

use rerun::RecordingStream;
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::{EpisodeSummary, GroundTruth, WearCounters};
use slimdog_protocol::wear::{TruthLedger, TruthWear};

use crate::error::{BridgeError, rr};
use crate::sinks::at;
use crate::trials;

/// Closed segments of the ledger kept for a summary that comes late.
const CLOSED_KEPT: usize = 4;

/// The wear seen so far.
pub(crate) struct Wear {
    /// The wear ledger cut from the ground truth (per-trial wear on the trial timeline).
    ledger: TruthLedger,
    /// Its last closed segments (a summary may come after the next trial's first samples).
    closed: VecDeque<TruthWear>,
    /// The wear counters of the last sample (new impacts are the counts' increments).
    last: Option<WearCounters>,
}

impl Wear {
    pub(crate) fn new(robot: &RobotConfig) -> Self {
        Self {
            ledger: TruthLedger::new(robot.wear.fall_up_z(), robot.wear.fall_recovery_s),
            closed: VecDeque::new(),
            last: None,
        }
    }

    /// The wear in a ground-truth sample: the ledger's segments, each foot impact as a point
    /// of `wear/foot_impact_n_s` at its time, each contact of another part with the ground and
    /// each fall as a warning in `log/wear`, each fall also a marker on the CoG plot.
    pub(crate) fn on_truth(
        &mut self,
        rec: &RecordingStream,
        g: &GroundTruth,
    ) -> Result<(), BridgeError> {
        let falls_before = self.ledger.total_falls();
        if let Some(closed) = self.ledger.push(g) {
            if self.closed.len() >= CLOSED_KEPT {
                self.closed.pop_front();
            }
            self.closed.push_back(closed);
        }
        let new_fall = self.ledger.total_falls() > falls_before;
        let w = g.wear;
        let last = self.last.replace(w);
        // A new simulator (a resumed run) starts its counts again: nothing new until they rise.
        let Some(last) = last.filter(|l| l.foot_impacts <= w.foot_impacts) else {
            return Ok(());
        };
        let foot = w.foot_impacts > last.foot_impacts;
        let link = w.link_impacts > last.link_impacts;
        if !(foot || link || new_fall) {
            return Ok(());
        }
        at(rec, None, Some(g.device_time_us), None);
        if foot {
            rec.log(
                "wear/foot_impact_n_s",
                &rerun::Scalars::new([w.foot_impact_last_n_s]),
            )
            .map_err(rr)?;
        }
        if link {
            rec.log(
                "log/wear",
                &rerun::TextLog::new(format!(
                    "a part other than a foot was on the ground: {:.3} N·s",
                    w.link_impact_last_n_s
                ))
                .with_level("WARN"),
            )
            .map_err(rr)?;
        }
        if new_fall {
            log_fall(rec, g)?;
        }
        Ok(())
    }

    /// The trial's wear on the `trial` timeline: the proxies of its summary, and the ground
    /// truth's segment that holds its trot (when the simulator's is here).
    pub(crate) fn log_trial(
        &self,
        rec: &RecordingStream,
        s: &EpisodeSummary,
    ) -> Result<(), BridgeError> {
        let p = s.proxy_wear;
        let proxies = [
            ("accel_peak_m_s2", p.accel_peak_m_s2),
            ("accel_rms_m_s2", p.accel_rms_m_s2),
            ("imu_saturated_samples", f64::from(p.imu_saturated_samples)),
            ("gauge_peak_n", p.gauge_peak_n),
            ("gauge_over_capacity_s", p.gauge_over_capacity_s),
            ("attitude_falls", f64::from(p.attitude_falls)),
        ];
        for (name, v) in proxies {
            rec.log(
                format!("trial/wear/proxy/{name}"),
                &rerun::Scalars::new([v]),
            )
            .map_err(rr)?;
        }
        let [t0, t1] = s.trot_device_time_us;
        let segment = self
            .ledger
            .current()
            .into_iter()
            .chain(self.closed.iter().rev().cloned())
            .find(|w| t1 > 0 && w.device_time_us[0] <= t0 && t1 <= w.device_time_us[1]);
        if let Some(w) = segment {
            let truth = [
                ("falls", f64::from(w.falls)),
                ("impact_n_s", w.foot_impact_sum_n_s + w.link_impact_sum_n_s),
                ("servo_saturated_s", w.servo_saturated_s.iter().sum()),
                ("servo_work_j", w.servo_work_j),
                ("servo_heat_n2m2_s", w.servo_thermal_n2m2_s.iter().sum()),
                ("joint_limit_hits", f64::from(w.joint_limit_hits)),
            ];
            for (name, v) in truth {
                rec.log(
                    format!("trial/wear/truth/{name}"),
                    &rerun::Scalars::new([v]),
                )
                .map_err(rr)?;
            }
        }
        Ok(())
    }
}

/// A fall of the ground truth: a marker on the CoG plot and a warning in `log/falls`.
fn log_fall(rec: &RecordingStream, g: &GroundTruth) -> Result<(), BridgeError> {
    rec.log(
        trials::TRUTH_FALL_ENTITY,
        &rerun::Scalars::new([g.cog_height_m]),
    )
    .map_err(rr)?;
    rec.log(
        "log/falls",
        &rerun::TextLog::new(format!(
            "fall (ground truth): up axis at z = {:.2}{}",
            slimdog_protocol::wear::up_z(g.body_orientation_xyzw),
            if g.wear.link_on_ground != 0 {
                ", a part other than a foot on the ground"
            } else {
                ""
            }
        ))
        .with_level("WARN"),
    )
    .map_err(rr)
}
