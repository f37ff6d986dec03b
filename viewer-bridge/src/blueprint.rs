//! The layout the recording opens with. Every view shows data on `device_time`, the timeline
//! it opens on (the per-trial figures are logged there too, at each trial's end), and each view's
//! title names what it shows and its unit. [`views`] lists them for the tests that open the
//! recording in a viewer.

use rerun::RecordingStream;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial3DView, TextDocumentView,
    TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use slimdog_config::SERVO_COUNT;

use crate::error::{BridgeError, rr};
use crate::trials::{CONTROLLER_FALL_ENTITY, FL_HIP_PITCH, FL_KNEE, TRUTH_FALL_ENTITY};

/// The timeline the recording opens on.
pub const TIMELINE: &str = "device_time";

/// One view of the layout: its kind, its title and the entity queries it shows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewSpec {
    /// `3d`, `series`, `text` or `log`.
    pub kind: &'static str,
    /// Its title.
    pub title: String,
    /// Its contents (Rerun entity path queries).
    pub contents: Vec<String>,
    /// Those of its contents that are events (falls): they have rows only when one happened.
    pub events: Vec<String>,
}

fn spec(kind: &'static str, title: &str, contents: &[&str]) -> ViewSpec {
    ViewSpec {
        kind,
        title: title.to_string(),
        contents: contents.iter().map(|c| c.to_string()).collect(),
        events: contents
            .iter()
            .filter(|c| c.starts_with("/events/"))
            .map(|c| c.to_string())
            .collect(),
    }
}

/// The title of the view that lays trials over each other.
pub const COMPARE_TITLE: &str = "two trials' FL hip pitch and knee (rad): choose trial_time";

/// Every view, in layout order; `compared` are the trials the comparison view lays over each
/// other (none yet: every trial).
pub fn views(compared: &[u32]) -> Vec<ViewSpec> {
    let compare: Vec<String> = if compared.is_empty() {
        // Before any trial ended: every trial's traces (Rerun's queries take `**` only at
        // the end).
        vec!["/trials/**".into()]
    } else {
        compared
            .iter()
            .map(|k| format!("/{}", crate::trials::hip_knee_entity(*k)))
            .collect()
    };
    let cog = format!("/{TRUTH_FALL_ENTITY}");
    let called = format!("/{CONTROLLER_FALL_ENTITY}");
    vec![
        spec(
            "3d",
            "robot on its ropes (ground truth)",
            &["/robot/**", "/rig/**", "/ground"],
        ),
        spec("text", "trial being watched", &["/trial/info"]),
        spec(
            "series",
            "fitness per trial (%)",
            &["/trial/fitness_pct", "/trial/best_fitness_pct"],
        ),
        spec("series", "attitude (rad, rad/s)", &["/telemetry/attitude"]),
        spec(
            "series",
            "gauge force and line tensions (N)",
            &["/telemetry/gauge_force_n", "/truth/rope_force_n"],
        ),
        spec(
            "series",
            "CoG height (m), falls marked",
            &["/truth/cog_height_m", &cog, &called],
        ),
        spec(
            "series",
            "FL hip pitch and knee, true and commanded (rad)",
            &["/truth/joints_rad", "/telemetry/joints_cmd_rad"],
        ),
        ViewSpec {
            kind: "series",
            title: COMPARE_TITLE.to_string(),
            contents: compare,
            events: Vec::new(),
        },
        spec("log", "log: trials, falls, wear", &["/log/**"]),
    ]
}

/// The views as JSON (`{"timeline": …, "views": [{"kind", "title", "contents", "events"}]}`),
/// for the
/// checks that open a recording in a viewer (`viewer-bridge views`).
pub fn views_json(compared: &[u32]) -> String {
    let quote = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""));
    let views: Vec<String> = views(compared)
        .iter()
        .map(|v| {
            let list = |l: &[String]| l.iter().map(|c| quote(c)).collect::<Vec<_>>().join(", ");
            format!(
                "{{\"kind\": {}, \"title\": {}, \"contents\": [{}], \"events\": [{}]}}",
                quote(v.kind),
                quote(&v.title),
                list(&v.contents),
                list(&v.events)
            )
        })
        .collect();
    format!(
        "{{\"timeline\": {}, \"views\": [\n  {}\n]}}\n",
        quote(TIMELINE),
        views.join(",\n  ")
    )
}

/// Send the layout with `compared` in the comparison view, made the active and default one.
pub(crate) fn send(rec: &RecordingStream, compared: &[u32]) -> Result<(), BridgeError> {
    let built: Vec<ContainerLike> = views(compared).iter().map(view).collect();
    let mut it = built.into_iter();
    let mut next = || it.next().ok_or_else(|| rr("the layout lost a view"));
    let (scene, info, fitness, attitude, force, cog, joints, compare, log) = (
        next()?,
        next()?,
        next()?,
        next()?,
        next()?,
        next()?,
        next()?,
        next()?,
        next()?,
    );
    let top = Horizontal::new([
        scene,
        Vertical::new([info, fitness])
            .with_row_shares([0.35, 0.65])
            .into(),
        Vertical::new([attitude, force, cog]).into(),
    ])
    .with_column_shares([0.45, 0.22, 0.33]);
    let bottom = Horizontal::new([joints, compare, log]).with_column_shares([0.36, 0.36, 0.28]);
    let root = Vertical::new([top.into(), bottom.into()]).with_row_shares([0.62, 0.38]);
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

/// The viewer's view for `s`, of its kind, with its title and contents.
fn view(s: &ViewSpec) -> ContainerLike {
    match s.kind {
        "3d" => Spatial3DView::new(s.title.clone())
            .with_contents(s.contents.clone())
            .into(),
        "text" => TextDocumentView::new(s.title.clone())
            .with_contents(s.contents.clone())
            .into(),
        "log" => TextLogView::new(s.title.clone())
            .with_contents(s.contents.clone())
            .into(),
        _ => series_view(s),
    }
}

/// A time-series view for `s`: of the joints' series only FL hip pitch and knee shown, and
/// falls as coloured markers.
fn series_view(s: &ViewSpec) -> ContainerLike {
    // FL hip pitch and knee of the 12 joints.
    let fl_hip_knee = rerun::SeriesLines::new()
        .with_visible_series((0..SERVO_COUNT).map(|j| j == FL_HIP_PITCH || j == FL_KNEE));
    let falls = |colour: [u8; 3], name: &str| {
        rerun::SeriesPoints::new()
            .with_colors([rerun::Color::from_rgb(colour[0], colour[1], colour[2])])
            .with_marker_sizes([6.0])
            .with_names([name.to_string()])
    };
    let mut v = TimeSeriesView::new(s.title.clone()).with_contents(s.contents.clone());
    if s.contents.iter().any(|c| c == "/truth/joints_rad") {
        v = v
            .with_override("/truth/joints_rad", &fl_hip_knee)
            .with_override("/telemetry/joints_cmd_rad", &fl_hip_knee);
    }
    if s.contents.iter().any(|c| c.ends_with(TRUTH_FALL_ENTITY)) {
        v = v
            .with_override(
                format!("/{TRUTH_FALL_ENTITY}"),
                &falls([230, 40, 40], "fall (ground truth)"),
            )
            .with_override(
                format!("/{CONTROLLER_FALL_ENTITY}"),
                &falls([250, 170, 30], "fall called by the controller"),
            );
    }
    v.into()
}
