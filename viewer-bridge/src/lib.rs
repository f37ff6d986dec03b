//! The Rerun bridge: subscribes to one run's iceoryx2 services (telemetry, trial plans, episode
//! summaries, and the simulator's ground truth when there is one) and writes them into a Rerun
//! recording on timelines that carry the source's time (`tick`, `device_time`, `trial`), never
//! the time of receipt (Rerun's own `log_time` is turned off).
//!
//! It runs in its own process, so nothing it does can slow the 200 Hz loop: iceoryx2's safe
//! overflow makes a slow bridge lose the oldest samples instead of blocking the publisher, and
//! the bridge counts what it lost from gaps in the tick and step sequences. Time series go out
//! in column batches (`send_columns`), one multi-instance `Scalars` entity per group of the
//! tables in [`series`]; the 3-D scene is logged at `scene_hz` of device time, the body as a
//! `Transform3D` with its geometry (logged once, statically) in the body frame. A recording that
//! can no longer be written is detected ([`BridgeError::RecordingLost`]).

mod batch;
pub mod blueprint;
pub mod compare;
mod error;
mod rates;
mod run;
pub mod scene;
pub mod series;
mod sinks;
pub mod sizes;
mod stats;
mod texts;
pub mod trials;
mod wear;

use std::time::Duration;

use batch::{BATCH_ROWS, Batch};
pub use error::BridgeError;
use error::rr;
pub use rates::Rates;
use rates::{Due, Pace, period_us};
use rerun::RecordingStream;
pub use run::{DRAIN_MAX, Feed, SINK_CHECK, Subscriptions, run};
use scene::roll_pitch_quat;
use sinks::SinkCheck;
pub use sinks::{RecordingIdentity, Sinks};
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::{EpisodeSummary, GroundTruth, PlanKind, Telemetry, TrialPlan};
pub use stats::BridgeStats;

/// Telemetry samples without any ground truth after which the body is shown on the estimated
/// attitude (1 s of the 200 Hz loop).
const ESTIMATED_BODY_AFTER: u64 = 200;

/// The bridge.
pub struct Bridge {
    rec: RecordingStream,
    sinks: SinkCheck,
    scene: scene::Scene,
    trials: trials::Trials,
    stance_height: f64,
    steps_per_period: u64,
    scene_period_us: u64,
    next_cmd_scene_us: Option<u64>,
    next_truth_scene_us: Option<u64>,
    telemetry_series: Pace,
    telemetry_status: Pace,
    truth_series: Pace,
    telemetry: Batch<Telemetry>,
    truth: Batch<GroundTruth>,
    last_tick: Option<u64>,
    last_step: Option<u64>,
    /// The latest device time of any sample, µs (plans carry none: they are logged at it).
    last_device_time_us: Option<u64>,
    /// The CoG height of the latest ground-truth sample, m.
    last_cog_m: f64,
    best_fitness: f64,
    /// The wear seen in the ground truth (per-trial wear on the trial timeline).
    wear: wear::Wear,
    stats: BridgeStats,
}

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge")
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Bridge {
    /// A bridge writing to `sinks` at `rates`.
    pub fn new(
        robot: &RobotConfig,
        sinks: &Sinks,
        identity: &RecordingIdentity,
        rates: Rates,
    ) -> Result<Self, BridgeError> {
        let (rec, sinks) = sinks::open(sinks, identity)?;
        let bridge = Self {
            rec,
            sinks,
            scene: scene::Scene::new(robot),
            trials: trials::Trials::default(),
            stance_height: robot.controller.stance_height_m,
            steps_per_period: robot.physics_steps_per_period(),
            scene_period_us: period_us(rates.scene_hz.max(1.0)),
            next_cmd_scene_us: None,
            next_truth_scene_us: None,
            telemetry_series: Pace::new(rates.series_hz),
            telemetry_status: Pace::new(rates.status_hz),
            truth_series: Pace::new(rates.series_hz),
            telemetry: Batch::new(series::telemetry()),
            truth: Batch::new(series::truth(robot)),
            last_tick: None,
            last_step: None,
            last_device_time_us: None,
            last_cog_m: f64::NAN,
            best_fitness: f64::NEG_INFINITY,
            wear: wear::Wear::new(robot),
            stats: BridgeStats::default(),
        };
        bridge.scene.log_static(&bridge.rec, robot)?;
        bridge.telemetry.log_names(&bridge.rec)?;
        bridge.truth.log_names(&bridge.rec)?;
        blueprint::send(&bridge.rec, &[])?;
        Ok(bridge)
    }

    /// The counts so far.
    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    /// The trials the comparison view lays over each other (the first search trial and the
    /// best), as [`Bridge::finish`] sends them.
    pub fn compared_trials(&self) -> Vec<u32> {
        self.trials.compared()
    }

    /// Set the time of the next `log` calls to exactly these timelines.
    fn at(&self, tick: Option<u64>, device_time_us: Option<u64>, trial: Option<i64>) {
        sinks::at(&self.rec, tick, device_time_us, trial);
    }

    /// Whether a scene frame is due at `now_us` on the clock `next` (and advance it).
    fn due(next: &mut Option<u64>, now_us: u64, period_us: u64) -> bool {
        rates::due(next, now_us, period_us)
    }

    /// Log one telemetry sample (batched at the series and status rates; the robot drawn from
    /// the commanded joints on the estimated attitude when no ground truth comes: a real robot).
    pub fn on_telemetry(&mut self, t: &Telemetry) -> Result<(), BridgeError> {
        self.stats.telemetry += 1;
        if let Some(last) = self.last_tick
            && t.tick > last + 1
        {
            self.stats.telemetry_dropped += t.tick - last - 1;
        }
        self.last_tick = Some(t.tick);
        self.last_device_time_us = Some(t.device_time_us);
        let due = Due {
            series: self.telemetry_series.due(t.device_time_us),
            status: self.telemetry_status.due(t.device_time_us),
        };
        self.telemetry
            .push(t, Some(t.tick as i64), t.device_time_us, due);
        if self.telemetry.rows >= BATCH_ROWS {
            self.flush_batch()?;
        }
        // The estimated body only when no ground truth has come for a while (a real robot):
        // the first telemetry may come before the simulator's first truth sample.
        if self.stats.truth == 0
            && self.stats.telemetry > ESTIMATED_BODY_AFTER
            && Self::due(
                &mut self.next_cmd_scene_us,
                t.device_time_us,
                self.scene_period_us,
            )
        {
            self.at(Some(t.tick), Some(t.device_time_us), None);
            let joints: [f64; SERVO_COUNT] = t.joint_cmd_rad.map(f64::from);
            self.scene.log_robot(
                &self.rec,
                [0.0, 0.0, self.stance_height],
                roll_pitch_quat(f64::from(t.roll_rad), f64::from(t.pitch_rad)),
                &joints,
                None,
            )?;
        }
        Ok(())
    }

    /// Count the control periods lost before `g` from the gap in the step sequence.
    fn count_truth_gap(&mut self, g: &GroundTruth) {
        if let Some(last) = self.last_step
            && g.step > last
        {
            let periods = (g.step - last + self.steps_per_period / 2) / self.steps_per_period;
            self.stats.truth_dropped += periods.saturating_sub(1);
        }
        // A step going backwards is a new simulator (a resumed run): nothing is counted.
        self.last_step = Some(g.step);
    }

    /// Log one ground-truth sample (the series at their rates; the scene at the scene rate).
    pub fn on_truth(&mut self, g: &GroundTruth) -> Result<(), BridgeError> {
        self.stats.truth += 1;
        self.count_truth_gap(g);
        self.last_device_time_us = Some(g.device_time_us);
        self.last_cog_m = g.cog_height_m;
        let series_due = self.truth_series.due(g.device_time_us);
        let due = Due {
            series: series_due,
            status: series_due,
        };
        self.truth.push(g, None, g.device_time_us, due);
        if series_due {
            self.trials
                .push(g.device_time_us, &g.joint_angles_rad, g.cog_height_m);
        }
        self.wear.on_truth(&self.rec, g)?;
        if self.truth.rows >= BATCH_ROWS {
            self.flush_batch()?;
        }
        if !Self::due(
            &mut self.next_truth_scene_us,
            g.device_time_us,
            self.scene_period_us,
        ) {
            return Ok(());
        }
        self.at(None, Some(g.device_time_us), None);
        let joints: [f64; SERVO_COUNT] = g.joint_angles_rad.map(f64::from);
        self.scene.log_robot(
            &self.rec,
            g.body_position_m,
            g.body_orientation_xyzw,
            &joints,
            Some(g.foot_contact),
        )?;
        self.scene.log_rig(&self.rec, g)
    }

    /// Log a plan: the trial's parameters and a text entry on the `trial` timeline and at the
    /// latest device time seen (about when the trial starts), and the trial's text.
    pub fn on_plan(&mut self, p: &TrialPlan) -> Result<(), BridgeError> {
        self.stats.plans += 1;
        // The first plan comes before any sample: device time 0, where every simulator starts.
        let now_us = self.last_device_time_us.unwrap_or(0);
        self.at(None, Some(now_us), Some(i64::from(p.trial)));
        self.rec
            .log("log/trials", &rerun::TextLog::new(texts::plan(p)))
            .map_err(rr)?;
        if PlanKind::from_code(p.kind) == Some(PlanKind::Done) {
            return Ok(());
        }
        for (name, v) in slimdog_protocol::PARAM_NAMES.iter().zip(p.params) {
            self.rec
                .log(format!("trial/params/{name}"), &rerun::Scalars::new([v]))
                .map_err(rr)?;
        }
        let support_cm = if p.has_support == 1 {
            p.support_height_m * 100.0
        } else {
            0.0
        };
        self.rec
            .log("trial/support_cm", &rerun::Scalars::new([support_cm]))
            .map_err(rr)?;
        self.trials.on_plan(&self.rec, p, now_us)
    }

    /// Log a summary: fitness and best-so-far on the `trial` timeline and at the trial's end
    /// in device time, a text entry, the trial's trace and its fall call.
    pub fn on_summary(&mut self, s: &EpisodeSummary) -> Result<(), BridgeError> {
        self.stats.summaries += 1;
        let end_us = Some(s.trial_device_time_us[1])
            .filter(|&t| t > 0)
            .or(self.last_device_time_us);
        self.at(None, end_us, Some(i64::from(s.trial)));
        if s.completed == 1 && PlanKind::from_code(s.kind) == Some(PlanKind::Search) {
            self.best_fitness = self.best_fitness.max(s.fitness_pct);
        }
        self.rec
            .log("trial/fitness_pct", &rerun::Scalars::new([s.fitness_pct]))
            .map_err(rr)?;
        if self.best_fitness.is_finite() {
            self.rec
                .log(
                    "trial/best_fitness_pct",
                    &rerun::Scalars::new([self.best_fitness]),
                )
                .map_err(rr)?;
        }
        self.rec
            .log("trial/mean_force_n", &rerun::Scalars::new([s.mean_force_n]))
            .map_err(rr)?;
        self.wear.log_trial(&self.rec, s)?;
        let (level, text) = texts::summary(s);
        self.rec
            .log("log/trials", &rerun::TextLog::new(text).with_level(level))
            .map_err(rr)?;
        self.trials.on_summary(&self.rec, s)
    }

    /// Send the batched series as columns.
    pub fn flush_batch(&mut self) -> Result<(), BridgeError> {
        if self.telemetry.rows > 0 {
            self.telemetry.send(&self.rec)?;
            self.stats.batches += 1;
        }
        if self.truth.rows > 0 {
            self.truth.send(&self.rec)?;
            self.stats.batches += 1;
        }
        Ok(())
    }

    /// Flush everything written so far down to the sinks and check they took it: a file sink
    /// whose writer stopped (a full disk, an I/O error) is [`BridgeError::RecordingLost`]. A
    /// viewer that went away is only warned about, once.
    pub fn check_sinks(&mut self) -> Result<(), BridgeError> {
        self.sinks.check(&self.rec)
    }

    /// Flush everything to the sinks, with the layout again: its comparison view now lays the
    /// best trial over the first search trial.
    pub fn finish(&mut self) -> Result<(), BridgeError> {
        self.flush_batch()?;
        let s = self.stats;
        self.rec.reset_time();
        self.rec
            .log_static(
                "log/bridge",
                &rerun::TextLog::new(format!(
                    "bridge: {} telemetry samples ({} lost), {} ground-truth samples ({} lost), {} plans, {} summaries",
                    s.telemetry, s.telemetry_dropped, s.truth, s.truth_dropped, s.plans, s.summaries
                )),
            )
            .map_err(rr)?;
        let compared = self.trials.compared();
        if !compared.is_empty() {
            blueprint::send(&self.rec, &compared)?;
        }
        // Everything down to the file before the last check.
        let _ = self.rec.flush_with_timeout(Duration::from_secs(60));
        self.check_sinks()
    }
}

/// The loop drives the bridge through its own methods.
impl Feed for Bridge {
    fn on_telemetry(&mut self, t: &Telemetry) -> Result<(), BridgeError> {
        Bridge::on_telemetry(self, t)
    }

    fn on_truth(&mut self, g: &GroundTruth) -> Result<(), BridgeError> {
        Bridge::on_truth(self, g)
    }

    fn on_plan(&mut self, p: &TrialPlan) -> Result<(), BridgeError> {
        Bridge::on_plan(self, p)
    }

    fn on_summary(&mut self, s: &EpisodeSummary) -> Result<(), BridgeError> {
        Bridge::on_summary(self, s)
    }

    fn flush_batch(&mut self) -> Result<(), BridgeError> {
        Bridge::flush_batch(self)
    }

    fn check_sinks(&mut self) -> Result<(), BridgeError> {
        Bridge::check_sinks(self)
    }

    fn finish(&mut self) -> Result<(), BridgeError> {
        Bridge::finish(self)
    }

    fn stats(&self) -> BridgeStats {
        Bridge::stats(self)
    }
}

#[cfg(test)]
mod tests {
    use super::Bridge;

    #[test]
    fn the_scene_keeps_its_rate_when_its_period_is_not_a_multiple_of_the_samples() {
        // Samples every 5 ms for 10 s; a 60 Hz scene (16 667 µs) gets 600 frames, not the 500
        // a reschedule from each sample's time would give.
        let period_us = 1_000_000 / 60;
        let mut next = None;
        let frames = (0..2000u64)
            .filter(|i| Bridge::due(&mut next, i * 5000, period_us))
            .count();
        assert!((599..=601).contains(&frames), "{frames}");
        // Device time going back (a new simulator) starts the clock again at once.
        assert!(Bridge::due(&mut next, 0, period_us));
    }
}
