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

pub mod blueprint;
pub mod compare;
mod error;
pub mod scene;
pub mod series;
pub mod sizes;
pub mod trials;

use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use error::BridgeError;
use error::rr;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use rerun::{RecordingStream, TimeCell, TimeColumn};
use scene::roll_pitch_quat;
use series::Table;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::{
    EpisodeSummary, GroundTruth, PlanKind, ServiceKind, Telemetry, TrialPlan, open_service,
};

/// Where the recording goes.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// Write an .rrd file here.
    pub rrd: Option<PathBuf>,
    /// Stream to a viewer at this gRPC URL (e.g. `rerun+http://127.0.0.1:9876/proxy`).
    pub connect: Option<String>,
}

/// What identifies the recording.
#[derive(Debug, Clone, Default)]
pub struct RecordingIdentity {
    /// The recording's name in the viewer.
    pub name: String,
    /// Rerun's recording id: recordings with the same id (the files of a run and of its
    /// resumptions) are merged by the viewer into one. `None`: a fresh random id.
    pub id: Option<String>,
}

/// Counts of a bridge run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Telemetry samples received.
    pub telemetry: u64,
    /// Telemetry samples lost (gaps in the tick sequence).
    pub telemetry_dropped: u64,
    /// Ground-truth samples received.
    pub truth: u64,
    /// Ground-truth samples lost (gaps in the step sequence, in control periods).
    pub truth_dropped: u64,
    /// Plans received.
    pub plans: u64,
    /// Summaries received.
    pub summaries: u64,
    /// Column batches sent.
    pub batches: u64,
}

/// The rows of one entity waiting to be sent as columns.
#[derive(Debug, Default)]
struct Columns {
    ticks: Vec<i64>,
    times_ns: Vec<i64>,
    /// Row-major: one value per series of the group, row after row.
    values: Vec<f64>,
}

impl Columns {
    fn clear(&mut self) {
        self.ticks.clear();
        self.times_ns.clear();
        self.values.clear();
    }
}

/// Rows waiting to be sent, for every entity of one table.
struct Batch<T> {
    table: Table<T>,
    columns: Vec<Columns>,
    rows: usize,
}

impl<T> Batch<T> {
    fn new(table: Table<T>) -> Self {
        let columns = table.groups.iter().map(|_| Columns::default()).collect();
        Self {
            table,
            columns,
            rows: 0,
        }
    }

    fn push(&mut self, sample: &T, tick: Option<i64>, time_us: u64, due: Due) {
        for (group, cols) in self.table.groups.iter().zip(&mut self.columns) {
            if !group.takes(sample) || !due.takes(group.rate) {
                continue;
            }
            if let Some(t) = tick {
                cols.ticks.push(t);
            }
            cols.times_ns.push(time_us as i64 * 1000);
            cols.values
                .extend(group.series.iter().map(|s| s.value(sample)));
        }
        self.rows += 1;
    }

    /// Send every entity's rows as columns (the `tick` timeline only for rows that have one).
    fn send(&mut self, rec: &RecordingStream) -> Result<(), BridgeError> {
        for (group, cols) in self.table.groups.iter().zip(&mut self.columns) {
            let rows = cols.times_ns.len();
            if rows == 0 {
                continue;
            }
            let mut times = vec![TimeColumn::new_duration_nanos(
                "device_time",
                cols.times_ns.iter().copied(),
            )];
            if cols.ticks.len() == rows {
                times.push(TimeColumn::new_sequence("tick", cols.ticks.iter().copied()));
            }
            let n = group.series.len();
            rec.send_columns(
                group.entity,
                times,
                rerun::Scalars::update_fields()
                    .with_scalars(cols.values.iter().copied())
                    .columns(std::iter::repeat_n(n, rows))
                    .map_err(rr)?,
            )
            .map_err(rr)?;
            cols.clear();
        }
        self.rows = 0;
        Ok(())
    }

    /// The legend of every entity, once, statically.
    fn log_names(&self, rec: &RecordingStream) -> Result<(), BridgeError> {
        for group in &self.table.groups {
            rec.log_static(
                group.entity,
                &rerun::SeriesLines::new().with_names(group.series.iter().map(|s| s.name.clone())),
            )
            .map_err(rr)?;
        }
        Ok(())
    }
}

/// Telemetry samples without any ground truth after which the body is shown on the estimated
/// attitude (1 s of the 200 Hz loop).
const ESTIMATED_BODY_AFTER: u64 = 200;

/// Rows a batch holds before it is sent (10 s of a 200 Hz loop): every chunk carries its own
/// schema (about 1 kB), so bigger chunks make a smaller file.
const BATCH_ROWS: usize = 2000;

/// The chunk batching of a recording written only to a file: at most 5 s of wall time or 8 MiB
/// in a chunk (Rerun's default is 200 ms and 2 MiB).
const FILE_BATCHING: rerun::log::ChunkBatcherConfig = rerun::log::ChunkBatcherConfig {
    flush_tick: Duration::from_secs(5),
    flush_num_bytes: 8 * 1024 * 1024,
    ..rerun::log::ChunkBatcherConfig::DEFAULT
};

/// How often each kind of data goes into the recording, Hz of device time. A rate of 0 (or
/// below) takes every sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// The 3-D scene.
    pub scene_hz: f64,
    /// The time series of [`series::Rate::Series`] (attitude, joints, forces, CoG) and the
    /// per-trial traces.
    pub series_hz: f64,
    /// The time series of [`series::Rate::Status`] (the loop's health, the controller's state).
    pub status_hz: f64,
}

impl Default for Rates {
    /// What a recording holds unless asked: see `docs/MEASUREMENTS.md` for what each costs.
    fn default() -> Self {
        Self {
            scene_hz: 25.0,
            series_hz: 50.0,
            status_hz: 10.0,
        }
    }
}

impl Rates {
    /// Every series sample (the controller's 200 Hz), the scene at `scene_hz`.
    pub fn full(scene_hz: f64) -> Self {
        Self {
            scene_hz,
            series_hz: 0.0,
            status_hz: 0.0,
        }
    }
}

/// The period of a rate, µs (0: every sample).
fn period_us(hz: f64) -> u64 {
    if hz > 0.0 { (1e6 / hz) as u64 } else { 0 }
}

/// A device-time clock that says when the next row of a decimated stream is due.
#[derive(Debug, Clone, Copy)]
struct Pace {
    period_us: u64,
    next_us: Option<u64>,
}

impl Pace {
    fn new(hz: f64) -> Self {
        Self {
            period_us: period_us(hz),
            next_us: None,
        }
    }

    /// Whether a row is due at `now_us` (and advance).
    fn due(&mut self, now_us: u64) -> bool {
        self.period_us == 0 || Bridge::due(&mut self.next_us, now_us, self.period_us)
    }
}

/// Which rates are due for one sample.
#[derive(Debug, Clone, Copy)]
struct Due {
    series: bool,
    status: bool,
}

impl Due {
    fn takes(self, rate: series::Rate) -> bool {
        match rate {
            series::Rate::Every => true,
            series::Rate::Series => self.series,
            series::Rate::Status => self.status,
        }
    }
}

/// How a failed flush is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SinkKind {
    File,
    Grpc,
    FileAndGrpc,
}

/// The bridge.
pub struct Bridge {
    rec: RecordingStream,
    sink: SinkKind,
    rrd: Option<PathBuf>,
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
    /// The wear ledger cut from the ground truth (per-trial wear on the trial timeline).
    wear: slimdog_protocol::wear::TruthLedger,
    /// Its last closed segments (a summary may come after the next trial's first samples).
    wear_closed: std::collections::VecDeque<slimdog_protocol::wear::TruthWear>,
    /// The wear counters of the last sample (new impacts are the counts' increments).
    last_wear: Option<slimdog_protocol::shm::WearCounters>,
    grpc_warned: bool,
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
        let mut builder =
            rerun::RecordingStreamBuilder::new("slimdog").recording_name(identity.name.clone());
        if let Some(id) = &identity.id {
            builder = builder.recording_id(id.clone());
        }
        let lost = |path: &PathBuf, e: &dyn std::fmt::Display| BridgeError::RecordingLost {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let (rec, sink) = match (&sinks.rrd, &sinks.connect) {
            // A file alone is read after the run: its rows go in bigger chunks (each chunk
            // carries its own schema and index, so this makes the file smaller and faster to
            // load); a viewer that watches live keeps Rerun's 200 ms.
            (Some(path), None) => (
                builder
                    .batcher_config(FILE_BATCHING)
                    .save(path)
                    .map_err(|e| lost(path, &e))?,
                SinkKind::File,
            ),
            (None, Some(url)) => (
                builder.connect_grpc_opts(url.clone()).map_err(rr)?,
                SinkKind::Grpc,
            ),
            (Some(path), Some(url)) => {
                let rec = builder.connect_grpc_opts(url.clone()).map_err(rr)?;
                // Tee: a file sink beside the viewer.
                let file = rerun::sink::FileSink::new(path).map_err(|e| lost(path, &e))?;
                let uri = url
                    .parse::<rerun::external::re_uri::ProxyUri>()
                    .map_err(rr)?;
                rec.set_sinks((file, rerun::sink::GrpcSink::new(uri)));
                (rec, SinkKind::FileAndGrpc)
            }
            (None, None) => return Err(BridgeError::NoSink),
        };
        // Source timelines only: no time of receipt on every log call.
        rec.set_log_time_enabled(false);
        rec.set_log_tick_enabled(false);
        let bridge = Self {
            rec,
            sink,
            rrd: sinks.rrd.clone(),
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
            wear: slimdog_protocol::wear::TruthLedger::new(
                robot.wear.fall_up_z(),
                robot.wear.fall_recovery_s,
            ),
            wear_closed: std::collections::VecDeque::new(),
            last_wear: None,
            grpc_warned: false,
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
        self.rec.reset_time();
        if let Some(t) = tick {
            self.rec.set_time("tick", TimeCell::from_sequence(t as i64));
        }
        if let Some(us) = device_time_us {
            self.rec.set_time(
                "device_time",
                TimeCell::from_duration_nanos(us as i64 * 1000),
            );
        }
        if let Some(k) = trial {
            self.rec.set_time("trial", TimeCell::from_sequence(k));
        }
    }

    /// Whether a scene frame is due at `now_us` on the clock `next` (and advance it).
    fn due(next: &mut Option<u64>, now_us: u64, period_us: u64) -> bool {
        match *next {
            Some(n) if now_us < n && now_us + period_us >= n => false,
            // A frame due on schedule: the next one a period after this one was due, so a
            // period that is not a multiple of the samples' spacing keeps its mean rate.
            Some(n) if now_us >= n && now_us < n + period_us => {
                *next = Some(n + period_us);
                true
            }
            // The first sample, a gap of more than a period, or device time gone backwards (a
            // new simulator): start again from now.
            _ => {
                *next = Some(now_us + period_us);
                true
            }
        }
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
        self.on_wear(g)?;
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

    /// The wear in a ground-truth sample: the ledger's segments, each foot impact as a point
    /// of `wear/foot_impact_n_s` at its time, each contact of another part with the ground and
    /// each fall as a warning in `log/wear`, each fall also a marker on the CoG plot.
    fn on_wear(&mut self, g: &GroundTruth) -> Result<(), BridgeError> {
        let falls_before = self.wear.total_falls();
        if let Some(closed) = self.wear.push(g) {
            if self.wear_closed.len() >= 4 {
                self.wear_closed.pop_front();
            }
            self.wear_closed.push_back(closed);
        }
        let new_fall = self.wear.total_falls() > falls_before;
        let w = g.wear;
        let last = self.last_wear.replace(w);
        // A new simulator (a resumed run) starts its counts again: nothing new until they rise.
        let Some(last) = last.filter(|l| l.foot_impacts <= w.foot_impacts) else {
            return Ok(());
        };
        let foot = w.foot_impacts > last.foot_impacts;
        let link = w.link_impacts > last.link_impacts;
        if !(foot || link || new_fall) {
            return Ok(());
        }
        self.at(None, Some(g.device_time_us), None);
        if foot {
            self.rec
                .log(
                    "wear/foot_impact_n_s",
                    &rerun::Scalars::new([w.foot_impact_last_n_s]),
                )
                .map_err(rr)?;
        }
        if link {
            self.rec
                .log(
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
            self.rec
                .log(
                    trials::TRUTH_FALL_ENTITY,
                    &rerun::Scalars::new([g.cog_height_m]),
                )
                .map_err(rr)?;
            self.rec
                .log(
                    "log/falls",
                    &rerun::TextLog::new(format!(
                        "fall (ground truth): up axis at z = {:.2}{}",
                        slimdog_protocol::wear::up_z(g.body_orientation_xyzw),
                        if w.link_on_ground != 0 {
                            ", a part other than a foot on the ground"
                        } else {
                            ""
                        }
                    ))
                    .with_level("WARN"),
                )
                .map_err(rr)?;
        }
        Ok(())
    }

    /// The trial's wear on the `trial` timeline: the proxies of its summary, and the ground
    /// truth's segment that holds its trot (when the simulator's is here).
    fn log_trial_wear(&mut self, s: &EpisodeSummary) -> Result<(), BridgeError> {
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
            self.rec
                .log(
                    format!("trial/wear/proxy/{name}"),
                    &rerun::Scalars::new([v]),
                )
                .map_err(rr)?;
        }
        let [t0, t1] = s.trot_device_time_us;
        let segment = self
            .wear
            .current()
            .into_iter()
            .chain(self.wear_closed.iter().rev().cloned())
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
                self.rec
                    .log(
                        format!("trial/wear/truth/{name}"),
                        &rerun::Scalars::new([v]),
                    )
                    .map_err(rr)?;
            }
        }
        Ok(())
    }

    /// Log a plan: the trial's parameters and a text entry on the `trial` timeline and at the
    /// latest device time seen (about when the trial starts), and the trial's text.
    pub fn on_plan(&mut self, p: &TrialPlan) -> Result<(), BridgeError> {
        self.stats.plans += 1;
        // The first plan comes before any sample: device time 0, where every simulator starts.
        let now_us = self.last_device_time_us.unwrap_or(0);
        self.at(None, Some(now_us), Some(i64::from(p.trial)));
        let text = match PlanKind::from_code(p.kind) {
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
        };
        self.rec
            .log("log/trials", &rerun::TextLog::new(text))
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
        self.log_trial_wear(s)?;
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
        // A short wait: a stopped writer fails the flush at once, and a long blocking flush would
        // leave the subscriptions undrained (their buffers hold about 1 s of a lockstep run).
        let err = match self.rec.flush_with_timeout(Duration::from_millis(100)) {
            Ok(()) => return Ok(()),
            // A slow disk is not a lost recording (the next check looks again).
            Err(rerun::sink::SinkFlushError::Timeout) => return Ok(()),
            Err(e) => e.to_string(),
        };
        // Rerun's file sink says "File-writer thread shut down prematurely" once its writer
        // stopped, "Failed to flush log stream to <path>" when the flush itself failed.
        let file_failed = match self.sink {
            SinkKind::File => true,
            SinkKind::FileAndGrpc => err.contains("File-writer") || err.contains("log stream to"),
            SinkKind::Grpc => false,
        };
        if file_failed {
            return Err(BridgeError::RecordingLost {
                path: self
                    .rrd
                    .as_ref()
                    .map_or_else(String::new, |p| p.display().to_string()),
                reason: err,
            });
        }
        if !self.grpc_warned {
            self.grpc_warned = true;
            tracing::warn!("viewer-bridge: the viewer does not take the stream: {err}");
        }
        Ok(())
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

/// The subscriptions of one instance.
pub struct Subscriptions {
    _node: Node<ipc::Service>,
    telemetry: Subscriber<ipc::Service, Telemetry, ()>,
    truth: Subscriber<ipc::Service, GroundTruth, ()>,
    plans: Subscriber<ipc::Service, TrialPlan, ()>,
    summaries: Subscriber<ipc::Service, EpisodeSummary, ()>,
}

impl std::fmt::Debug for Subscriptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriptions").finish_non_exhaustive()
    }
}

fn sub<T: ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<ipc::Service>,
    instance: &str,
    kind: ServiceKind,
) -> Result<Subscriber<ipc::Service, T, ()>, BridgeError> {
    open_service::<T>(node, instance, kind)?
        .subscriber_builder()
        .create()
        .map_err(|e| BridgeError::Ipc(format!("{} subscriber: {e:?}", kind.suffix())))
}

impl Subscriptions {
    /// Subscribe to every service of `instance` (creating those not there yet: the bridge may
    /// start before or after the others).
    pub fn open(instance: &str) -> Result<Self, BridgeError> {
        let node = NodeBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| BridgeError::Ipc(format!("node: {e:?}")))?;
        Ok(Self {
            telemetry: sub(&node, instance, ServiceKind::Telemetry)?,
            truth: sub(&node, instance, ServiceKind::GroundTruth)?,
            plans: sub(&node, instance, ServiceKind::TrialPlan)?,
            summaries: sub(&node, instance, ServiceKind::EpisodeSummary)?,
            _node: node,
        })
    }

    /// Take what waits on every subscription into `bridge`, at most [`DRAIN_MAX`] samples of
    /// each (so that a publisher faster than the bridge cannot keep it from its flushes, its
    /// sink checks and its signals); returns the samples handled.
    pub fn drain(&self, bridge: &mut Bridge) -> Result<usize, BridgeError> {
        fn take<T: ZeroCopySend + std::fmt::Debug + 'static>(
            sub: &Subscriber<ipc::Service, T, ()>,
            mut handle: impl FnMut(&T) -> Result<(), BridgeError>,
        ) -> Result<usize, BridgeError> {
            let mut n = 0;
            while n < DRAIN_MAX {
                let Some(s) = sub
                    .receive()
                    .map_err(|e| BridgeError::Ipc(format!("receive: {e:?}")))?
                else {
                    break;
                };
                handle(s.payload())?;
                n += 1;
            }
            Ok(n)
        }
        Ok(take(&self.plans, |p| bridge.on_plan(p))?
            + take(&self.truth, |g| bridge.on_truth(g))?
            + take(&self.telemetry, |t| bridge.on_telemetry(t))?
            + take(&self.summaries, |s| bridge.on_summary(s))?)
    }
}

/// Most samples of one service [`Subscriptions::drain`] takes at a time.
pub const DRAIN_MAX: usize = 1024;

/// How often (wall time) the bridge checks that its sinks still take the recording.
pub const SINK_CHECK: Duration = Duration::from_secs(2);

/// Run until SIGINT/SIGTERM (or `stop` says so), flushing telemetry batches at least every
/// `flush` of wall time and checking the sinks every [`SINK_CHECK`]; returns the counts, or
/// [`BridgeError::RecordingLost`] as soon as the recording file cannot be written.
pub fn run(
    subs: &Subscriptions,
    bridge: &mut Bridge,
    flush: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<BridgeStats, BridgeError> {
    let mut last_flush = Instant::now();
    let mut last_check = Instant::now();
    loop {
        let n = subs.drain(bridge)?;
        if last_flush.elapsed() >= flush {
            bridge.flush_batch()?;
            last_flush = Instant::now();
        }
        if last_check.elapsed() >= SINK_CHECK {
            bridge.check_sinks()?;
            last_check = Instant::now();
        }
        if SignalHandler::termination_requested() || stop() {
            // What arrived meanwhile goes in too.
            subs.drain(bridge)?;
            bridge.finish()?;
            return Ok(bridge.stats());
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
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
