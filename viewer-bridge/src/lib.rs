//! The Rerun bridge: subscribes to one run's iceoryx2 services (telemetry, trial plans, episode
//! summaries, and the simulator's ground truth when there is one) and writes them into a Rerun
//! recording on timelines that carry the source's time (`tick`, `device_time`, `trial`), never
//! the time of receipt.
//!
//! It runs in its own process, so nothing it does can slow the 200 Hz loop: iceoryx2's safe
//! overflow makes a slow bridge lose the oldest samples instead of blocking the publisher, and
//! the bridge counts what it lost from gaps in the tick and step sequences. Time series go out in
//! column batches (`send_columns`); the 3-D scene is logged at `scene_hz` of device time.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use rerun::{RecordingStream, TimeColumn};
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::{
    EpisodeSummary, GroundTruth, PlanKind, ServiceKind, ShmError, Telemetry, TrialPlan,
    open_service,
};
use slimdog_robot::Geometry;

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// iceoryx2.
    #[error("viewer-bridge: {0}")]
    Shm(#[from] ShmError),
    /// iceoryx2 node or port.
    #[error("viewer-bridge: iceoryx2: {0}")]
    Ipc(String),
    /// Rerun.
    #[error("viewer-bridge: rerun: {0}")]
    Rerun(String),
    /// Nothing to write to.
    #[error("viewer-bridge: give --rrd PATH and/or --connect [ADDR]")]
    NoSink,
}

fn rr<E: std::fmt::Display>(e: E) -> BridgeError {
    BridgeError::Rerun(e.to_string())
}

/// Where the recording goes.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// Write an .rrd file here.
    pub rrd: Option<PathBuf>,
    /// Stream to a viewer at this gRPC URL (e.g. `rerun+http://127.0.0.1:9876/proxy`).
    pub connect: Option<String>,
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
    /// Ground-truth samples lost (gaps in the step sequence).
    pub truth_dropped: u64,
    /// Plans received.
    pub plans: u64,
    /// Summaries received.
    pub summaries: u64,
    /// Column batches sent.
    pub batches: u64,
}

const SCALARS: [&str; 10] = [
    "telemetry/attitude/roll_rad",
    "telemetry/attitude/pitch_rad",
    "telemetry/attitude/roll_rate_rad_s",
    "telemetry/attitude/pitch_rate_rad_s",
    "telemetry/gauge_force_n",
    "telemetry/timing/lateness_us",
    "telemetry/timing/compute_us",
    "telemetry/counters/stale",
    "telemetry/counters/overruns",
    "telemetry/gait_phase",
];

/// A batch of telemetry columns.
#[derive(Debug, Default)]
struct TelemetryBatch {
    ticks: Vec<i64>,
    times: Vec<f64>,
    values: Vec<Vec<f64>>,
    joints: Vec<Vec<f64>>,
}

impl TelemetryBatch {
    fn new() -> Self {
        Self {
            ticks: Vec::new(),
            times: Vec::new(),
            values: vec![Vec::new(); SCALARS.len()],
            joints: vec![Vec::new(); SERVO_COUNT],
        }
    }

    fn push(&mut self, t: &Telemetry) {
        self.ticks.push(t.tick as i64);
        self.times.push(t.device_time_us as f64 / 1e6);
        let v = [
            f64::from(t.roll_rad),
            f64::from(t.pitch_rad),
            f64::from(t.roll_rate_rad_s),
            f64::from(t.pitch_rate_rad_s),
            f64::from(t.gauge_force_n),
            f64::from(t.lateness_us),
            f64::from(t.compute_us),
            f64::from(t.stale_total),
            f64::from(t.overruns_total),
            f64::from(t.gait_phase),
        ];
        for (col, x) in self.values.iter_mut().zip(v) {
            col.push(x);
        }
        for (col, x) in self.joints.iter_mut().zip(t.joint_cmd_rad) {
            col.push(f64::from(x));
        }
    }

    fn len(&self) -> usize {
        self.ticks.len()
    }
}

/// Rotate `v` by the unit quaternion `q` (x, y, z, w).
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q;
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let c = cross(u, t);
    [
        v[0] + w * t[0] + c[0],
        v[1] + w * t[1] + c[1],
        v[2] + w * t[2] + c[2],
    ]
}

/// Quaternion of roll about x then pitch about y (x, y, z, w).
fn roll_pitch_quat(roll: f64, pitch: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    // q = q_pitch(y) * q_roll(x)
    [cp * sr, sp * cr, -sp * sr, cp * cr]
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// The bridge.
pub struct Bridge {
    rec: RecordingStream,
    geometry: Geometry,
    body_half: [f32; 3],
    stance_height: f64,
    platform_height: f64,
    /// Each rope line: attachment (body frame, m), anchor (world, m), name.
    rope_lines: Vec<([f64; 3], [f64; 3], String)>,
    weight_n: f64,
    scene_period_us: u64,
    next_scene_us: u64,
    batch: TelemetryBatch,
    last_tick: Option<u64>,
    last_step: Option<u64>,
    last_truth: Option<GroundTruth>,
    best_fitness: f64,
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
    /// A bridge writing to `sinks`, logging the 3-D scene at `scene_hz` of device time.
    pub fn new(
        robot: &RobotConfig,
        sinks: &Sinks,
        recording_name: &str,
        scene_hz: f64,
    ) -> Result<Self, BridgeError> {
        let builder = rerun::RecordingStreamBuilder::new("slimdog").recording_name(recording_name);
        let rec = match (&sinks.rrd, &sinks.connect) {
            (Some(path), None) => builder.save(path).map_err(rr)?,
            (None, Some(url)) => builder.connect_grpc_opts(url.clone()).map_err(rr)?,
            (Some(path), Some(url)) => {
                let rec = builder.connect_grpc_opts(url.clone()).map_err(rr)?;
                // Tee: a file sink beside the viewer.
                let file = rerun::sink::FileSink::new(path).map_err(rr)?;
                let uri = url
                    .parse::<rerun::external::re_uri::ProxyUri>()
                    .map_err(rr)?;
                rec.set_sinks((file, rerun::sink::GrpcSink::new(uri)));
                rec
            }
            (None, None) => return Err(BridgeError::NoSink),
        };
        let r = &robot.robot;
        let bridge = Self {
            rec,
            geometry: Geometry::new(robot),
            body_half: [
                (r.body_length_m / 2.0) as f32,
                robot.geometry.hip_y_m as f32,
                (r.body_thickness_m / 2.0) as f32,
            ],
            stance_height: robot.controller.stance_height_m,
            platform_height: robot.rig.platform_height_m,
            rope_lines: robot
                .rig
                .ropes
                .iter()
                .flat_map(|rope| {
                    rope.lines.iter().enumerate().map(|(k, l)| {
                        (
                            l.attach_m,
                            robot.rig.anchor_world_m(l),
                            format!("{} {}", rope.name, k),
                        )
                    })
                })
                .collect(),
            weight_n: robot.weight_n(),
            scene_period_us: (1e6 / scene_hz.max(1.0)) as u64,
            next_scene_us: 0,
            batch: TelemetryBatch::new(),
            last_tick: None,
            last_step: None,
            last_truth: None,
            best_fitness: f64::NEG_INFINITY,
            stats: BridgeStats::default(),
        };
        bridge.log_static()?;
        bridge.send_layout()?;
        Ok(bridge)
    }

    /// The counts so far.
    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    /// The default layout: the 3-D view beside the attitude and force plots, the per-trial
    /// fitness and the log below.
    fn send_layout(&self) -> Result<(), BridgeError> {
        use rerun::blueprint::{
            Blueprint, BlueprintActivation, Horizontal, Spatial3DView, TextLogView, TimeSeriesView,
            Vertical,
        };
        let top = Horizontal::new([
            Spatial3DView::new("robot and rig")
                .with_contents(["/robot/**", "/rig/**", "/ground"])
                .into(),
            Vertical::new([
                TimeSeriesView::new("attitude")
                    .with_origin("/telemetry/attitude")
                    .into(),
                TimeSeriesView::new("rope force")
                    .with_contents(["/telemetry/gauge_force_n", "/truth/rope_force_n"])
                    .into(),
            ])
            .into(),
        ])
        .with_column_shares([0.6, 0.4]);
        let bottom = Horizontal::new([
            TimeSeriesView::new("fitness per trial")
                .with_contents(["/trial/fitness_pct", "/trial/best_fitness_pct"])
                .into(),
            TextLogView::new("log").with_origin("/log").into(),
        ]);
        let root = Vertical::new([top.into(), bottom.into()]).with_row_shares([0.65, 0.35]);
        Blueprint::new(root)
            .send(
                &self.rec,
                BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )
            .map_err(rr)
    }

    fn log_static(&self) -> Result<(), BridgeError> {
        let p = self.platform_height as f32;
        self.rec
            .log_static(
                "rig/platform",
                &rerun::Boxes3D::from_centers_and_half_sizes(
                    [[0.0, 0.0, p + 0.02]],
                    [[0.3, 0.3, 0.02]],
                )
                .with_colors([rerun::Color::from_rgb(120, 120, 120)]),
            )
            .map_err(rr)?;
        self.rec
            .log_static(
                "ground",
                &rerun::Boxes3D::from_centers_and_half_sizes(
                    [[0.0, 0.0, -0.005]],
                    [[1.0, 1.0, 0.005]],
                )
                .with_colors([rerun::Color::from_rgb(60, 90, 60)]),
            )
            .map_err(rr)?;
        Ok(())
    }

    fn leg_strips(
        &self,
        position: [f64; 3],
        q: [f64; 4],
        joints: &[f64; SERVO_COUNT],
    ) -> Vec<Vec<[f32; 3]>> {
        (0..4)
            .map(|leg| {
                let angles = [joints[3 * leg], joints[3 * leg + 1], joints[3 * leg + 2]];
                let pts = self.geometry.leg_points(leg, angles);
                std::iter::once(self.geometry.hip[leg])
                    .chain(pts)
                    .map(|p| {
                        let w = rotate(q, p);
                        f32x3([position[0] + w[0], position[1] + w[1], position[2] + w[2]])
                    })
                    .collect()
            })
            .collect()
    }

    /// Log one telemetry sample (batched; the scene at the scene rate when no ground truth comes).
    pub fn on_telemetry(&mut self, t: &Telemetry) -> Result<(), BridgeError> {
        self.stats.telemetry += 1;
        if let Some(last) = self.last_tick
            && t.tick > last + 1
        {
            self.stats.telemetry_dropped += t.tick - last - 1;
        }
        self.last_tick = Some(t.tick);
        self.batch.push(t);
        if self.batch.len() >= 400 {
            self.flush_batch()?;
        }
        // Commanded legs on the true pose when there is one, else on the estimated attitude.
        if t.device_time_us >= self.next_scene_us {
            self.next_scene_us = t.device_time_us + self.scene_period_us;
            self.rec.set_time_sequence("tick", t.tick as i64);
            self.rec
                .set_duration_secs("device_time", t.device_time_us as f64 / 1e6);
            let joints: [f64; SERVO_COUNT] = t.joint_cmd_rad.map(f64::from);
            let (pos, q) = match &self.last_truth {
                Some(g) => (g.body_position_m, g.body_orientation_xyzw),
                None => (
                    [0.0, 0.0, self.stance_height],
                    roll_pitch_quat(f64::from(t.roll_rad), f64::from(t.pitch_rad)),
                ),
            };
            if self.last_truth.is_none() {
                self.log_body(pos, q, [90, 140, 220])?;
            }
            let strips = self.leg_strips(pos, q, &joints);
            self.rec
                .log(
                    "robot/legs/commanded",
                    &rerun::LineStrips3D::new(strips)
                        .with_colors([rerun::Color::from_rgb(240, 160, 40)]),
                )
                .map_err(rr)?;
        }
        Ok(())
    }

    fn log_body(&self, pos: [f64; 3], q: [f64; 4], rgb: [u8; 3]) -> Result<(), BridgeError> {
        self.rec
            .log(
                "robot/body",
                &rerun::Boxes3D::from_centers_and_half_sizes([f32x3(pos)], [self.body_half])
                    .with_quaternions([rerun::Quaternion::from_xyzw([
                        q[0] as f32,
                        q[1] as f32,
                        q[2] as f32,
                        q[3] as f32,
                    ])])
                    .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])]),
            )
            .map_err(rr)
    }

    /// Log one ground-truth sample (the scene at the scene rate; the series every sample).
    pub fn on_truth(&mut self, g: &GroundTruth) -> Result<(), BridgeError> {
        self.stats.truth += 1;
        if let Some(last) = self.last_step
            && g.step > last
        {
            // Samples come once per control period: count missing periods from the step gap.
            let per = self.last_truth.map_or(0, |p| g.step.saturating_sub(p.step));
            if per > 0 && g.step - last > per && self.stats.truth > 2 {
                self.stats.truth_dropped += (g.step - last) / per - 1;
            }
        }
        self.last_step = Some(g.step);
        self.last_truth = Some(*g);
        let secs = g.device_time_us as f64 / 1e6;
        self.rec.set_duration_secs("device_time", secs);
        self.rec
            .log("truth/cog_height_m", &rerun::Scalars::new([g.cog_height_m]))
            .map_err(rr)?;
        self.rec
            .log("truth/rope_force_n", &rerun::Scalars::new([g.rope_force_n]))
            .map_err(rr)?;
        let lines = (g.rope_line_count as usize).min(g.rope_line_tension_n.len());
        self.rec
            .log(
                "truth/rope_line_tension_n",
                &rerun::Scalars::new(g.rope_line_tension_n[..lines].iter().map(|t| f64::from(*t))),
            )
            .map_err(rr)?;
        if g.device_time_us + self.scene_period_us < self.next_scene_us {
            return Ok(());
        }
        self.log_body(g.body_position_m, g.body_orientation_xyzw, [90, 140, 220])?;
        let joints: [f64; SERVO_COUNT] = g.joint_angles_rad.map(f64::from);
        let strips = self.leg_strips(g.body_position_m, g.body_orientation_xyzw, &joints);
        let feet: Vec<[f32; 3]> = strips.iter().map(|s| s[s.len() - 1]).collect();
        let colors: Vec<rerun::Color> = g
            .foot_contact
            .iter()
            .map(|c| {
                if *c == 1 {
                    rerun::Color::from_rgb(40, 220, 80)
                } else {
                    rerun::Color::from_rgb(160, 160, 160)
                }
            })
            .collect();
        self.rec
            .log(
                "robot/legs/true",
                &rerun::LineStrips3D::new(strips)
                    .with_colors([rerun::Color::from_rgb(230, 230, 230)]),
            )
            .map_err(rr)?;
        self.rec
            .log(
                "robot/feet",
                &rerun::Points3D::new(feet)
                    .with_colors(colors)
                    .with_radii([0.02f32]),
            )
            .map_err(rr)?;
        // The rope lines, each from its anchor to its attachment on the body, green when
        // slack, red as it carries its share of the whole weight, labelled with its tension.
        let n = (g.rope_line_count as usize).min(self.rope_lines.len());
        if g.has_support == 1 {
            let mut strips = Vec::with_capacity(n);
            let mut colors = Vec::with_capacity(n);
            let mut labels = Vec::with_capacity(n);
            for (k, (attach, anchor, name)) in self.rope_lines.iter().take(n).enumerate() {
                let a = rotate(g.body_orientation_xyzw, *attach);
                let p = [0, 1, 2].map(|i| g.body_position_m[i] + a[i]);
                let tension = f64::from(g.rope_line_tension_n[k]);
                let share = (tension * n as f64 / self.weight_n).clamp(0.0, 1.0);
                strips.push([f32x3(*anchor), f32x3(p)]);
                colors.push(rerun::Color::from_rgb(
                    (80.0 + 175.0 * share) as u8,
                    (200.0 * (1.0 - share)) as u8,
                    60,
                ));
                labels.push(format!("{name}: {tension:.1} N"));
            }
            if n > 0 {
                self.rec
                    .log(
                        "rig/rope",
                        &rerun::LineStrips3D::new(strips)
                            .with_colors(colors)
                            .with_labels(labels),
                    )
                    .map_err(rr)?;
            }
            let h = g.support_height_m as f32;
            self.rec
                .log(
                    "rig/support_height",
                    &rerun::Boxes3D::from_centers_and_half_sizes(
                        [[0.0, 0.0, h]],
                        [[0.35, 0.35, 0.001]],
                    )
                    .with_colors([rerun::Color::from_unmultiplied_rgba(200, 200, 80, 60)]),
                )
                .map_err(rr)?;
        } else {
            self.rec
                .log("rig/rope", &rerun::Clear::flat())
                .map_err(rr)?;
        }
        Ok(())
    }

    /// Log a plan: the trial's parameters on the `trial` timeline and a text entry.
    pub fn on_plan(&mut self, p: &TrialPlan) -> Result<(), BridgeError> {
        self.stats.plans += 1;
        self.rec.set_time_sequence("trial", i64::from(p.trial));
        let text = match PlanKind::from_code(p.kind) {
            Some(PlanKind::Done) => "experiment done".to_string(),
            kind => format!(
                "trial {} starts ({:?}): h {:.1} mm, kp1 {:.3}, kv1 {:.3}, kp2 {:.3}, kv2 {:.3}, support {}",
                p.trial,
                kind,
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
        Ok(())
    }

    /// Log a summary: fitness and best-so-far on the `trial` timeline, and a text entry.
    pub fn on_summary(&mut self, s: &EpisodeSummary) -> Result<(), BridgeError> {
        self.stats.summaries += 1;
        self.rec.set_time_sequence("trial", i64::from(s.trial));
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
        Ok(())
    }

    /// Send the batched telemetry as columns.
    pub fn flush_batch(&mut self) -> Result<(), BridgeError> {
        if self.batch.len() == 0 {
            return Ok(());
        }
        let batch = std::mem::replace(&mut self.batch, TelemetryBatch::new());
        let times = || {
            [
                TimeColumn::new_sequence("tick", batch.ticks.clone()),
                TimeColumn::new_duration_secs("device_time", batch.times.clone()),
            ]
        };
        for (name, values) in SCALARS.iter().zip(&batch.values) {
            self.rec
                .send_columns(
                    *name,
                    times(),
                    rerun::Scalars::update_fields()
                        .with_scalars(values.clone())
                        .columns_of_unit_batches()
                        .map_err(rr)?,
                )
                .map_err(rr)?;
        }
        for (j, values) in batch.joints.iter().enumerate() {
            self.rec
                .send_columns(
                    format!("telemetry/joints_cmd_rad/{j:02}"),
                    times(),
                    rerun::Scalars::update_fields()
                        .with_scalars(values.clone())
                        .columns_of_unit_batches()
                        .map_err(rr)?,
                )
                .map_err(rr)?;
        }
        self.stats.batches += 1;
        Ok(())
    }

    /// Flush everything to the sinks.
    pub fn finish(&mut self) -> Result<(), BridgeError> {
        self.flush_batch()?;
        let s = self.stats;
        self.rec
            .log(
                "log/bridge",
                &rerun::TextLog::new(format!(
                    "bridge: {} telemetry samples ({} lost), {} ground-truth samples ({} lost), {} plans, {} summaries",
                    s.telemetry, s.telemetry_dropped, s.truth, s.truth_dropped, s.plans, s.summaries
                )),
            )
            .map_err(rr)?;
        self.rec.flush_blocking().map_err(rr)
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

    /// Drain every subscription into `bridge` once; returns the samples handled.
    pub fn drain(&self, bridge: &mut Bridge) -> Result<usize, BridgeError> {
        let mut n = 0;
        let ipc = |e: &dyn std::fmt::Debug| BridgeError::Ipc(format!("receive: {e:?}"));
        while let Some(s) = self.plans.receive().map_err(|e| ipc(&e))? {
            bridge.on_plan(s.payload())?;
            n += 1;
        }
        while let Some(s) = self.truth.receive().map_err(|e| ipc(&e))? {
            bridge.on_truth(s.payload())?;
            n += 1;
        }
        while let Some(s) = self.telemetry.receive().map_err(|e| ipc(&e))? {
            bridge.on_telemetry(s.payload())?;
            n += 1;
        }
        while let Some(s) = self.summaries.receive().map_err(|e| ipc(&e))? {
            bridge.on_summary(s.payload())?;
            n += 1;
        }
        Ok(n)
    }
}

/// Run until SIGINT/SIGTERM (or `stop` says so), flushing telemetry batches at least every
/// `flush` of wall time; returns the counts.
pub fn run(
    subs: &Subscriptions,
    bridge: &mut Bridge,
    flush: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<BridgeStats, BridgeError> {
    let mut last_flush = Instant::now();
    loop {
        let n = subs.drain(bridge)?;
        if last_flush.elapsed() >= flush {
            bridge.flush_batch()?;
            last_flush = Instant::now();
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
