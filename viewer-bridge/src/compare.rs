//! A small recording that lays whole trials over each other, as the paper's Fig. 3 and 4 do:
//! each trace on the `trial_time` timeline (seconds from the start of its trot), its front-left
//! hip pitch and knee in one view and its CoG height in another. `slimdog report` writes one of
//! the replays of each run's P1, P2 and P3 (`report.rrd`).

use std::path::Path;

use rerun::TimeColumn;
use rerun::blueprint::{Blueprint, BlueprintActivation, TimePanel, TimeSeriesView, Vertical};

use crate::error::{BridgeError, rr};

/// One trial's trace.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Its entity name under `/compare` (path characters only: `run_a/p1`).
    pub entity: String,
    /// Its name in the legends (`run A P1, seed 2: 83.1 %`).
    pub label: String,
    /// Time since its trot began, s.
    pub t_s: Vec<f64>,
    /// Front-left hip pitch, rad.
    pub hip_rad: Vec<f64>,
    /// Front-left knee, rad.
    pub knee_rad: Vec<f64>,
    /// CoG height, m.
    pub cog_m: Vec<f64>,
}

/// The timeline the comparison opens on.
pub const TIMELINE: &str = "trial_time";

/// Write `traces` to `path` with a layout that shows them laid over each other.
pub fn write(path: &Path, traces: &[Trace]) -> Result<(), BridgeError> {
    let rec = rerun::RecordingStreamBuilder::new("slimdog-report")
        .recording_name("slimdog report: P1, P2 and P3 replays")
        .save(path)
        .map_err(|e| BridgeError::RecordingLost {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);
    for t in traces {
        log_trace(&rec, t)?;
    }
    send_layout(&rec, traces)?;
    rec.flush_with_timeout(std::time::Duration::from_secs(60))
        .map_err(rr)
}

/// One trace's hip pitch and knee, and its CoG height, on the [`TIMELINE`] (its samples up to
/// the shortest of its series; nothing for an empty trace).
fn log_trace(rec: &rerun::RecordingStream, t: &Trace) -> Result<(), BridgeError> {
    let n = t
        .t_s
        .len()
        .min(t.hip_rad.len())
        .min(t.knee_rad.len())
        .min(t.cog_m.len());
    if n == 0 {
        return Ok(());
    }
    let times = || {
        [TimeColumn::new_duration_secs(
            TIMELINE,
            t.t_s[..n].iter().copied(),
        )]
    };
    let hip_knee = format!("compare/{}/hip_knee_rad", t.entity);
    rec.log_static(
        hip_knee.as_str(),
        &rerun::SeriesLines::new().with_names([
            format!("{} FL hip pitch", t.label),
            format!("{} FL knee", t.label),
        ]),
    )
    .map_err(rr)?;
    rec.send_columns(
        hip_knee.as_str(),
        times(),
        rerun::Scalars::update_fields()
            .with_scalars((0..n).flat_map(|i| [t.hip_rad[i], t.knee_rad[i]]))
            .columns(std::iter::repeat_n(2, n))
            .map_err(rr)?,
    )
    .map_err(rr)?;
    let cog = format!("compare/{}/cog_height_m", t.entity);
    rec.log_static(
        cog.as_str(),
        &rerun::SeriesLines::new().with_names([format!("{} CoG height", t.label)]),
    )
    .map_err(rr)?;
    rec.send_columns(
        cog.as_str(),
        times(),
        rerun::Scalars::update_fields()
            .with_scalars(t.cog_m[..n].iter().copied())
            .columns(std::iter::repeat_n(1, n))
            .map_err(rr)?,
    )
    .map_err(rr)?;
    Ok(())
}

/// The layout: every trace's hip pitch and knee in one view, CoG heights in another, opening
/// on the [`TIMELINE`].
fn send_layout(rec: &rerun::RecordingStream, traces: &[Trace]) -> Result<(), BridgeError> {
    let hip_knee: Vec<String> = traces
        .iter()
        .map(|t| format!("/compare/{}/hip_knee_rad", t.entity))
        .collect();
    let cog: Vec<String> = traces
        .iter()
        .map(|t| format!("/compare/{}/cog_height_m", t.entity))
        .collect();
    let root = Vertical::new([
        TimeSeriesView::new("FL hip pitch and knee over the trot (rad), as the paper's Fig. 3")
            .with_contents(hip_knee)
            .into(),
        TimeSeriesView::new("CoG height over the trot (m), as the paper's Fig. 4")
            .with_contents(cog)
            .into(),
    ]);
    Blueprint::new(root)
        .with_time_panel(TimePanel::new().with_timeline(TIMELINE))
        .send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(rr)
}
