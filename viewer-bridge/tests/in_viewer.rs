//! The recording in the real viewer: one simulated minute through the bridge into an .rrd,
//! served by the pinned rerun-sdk's `rerun --serve-web` and loaded in headless Chromium by
//! `tests/viewer/check_viewer.py`, which checks with the dataframe API that every view's
//! entities have rows on the timeline the recording opens on, waits until the viewer has
//! drawn it all, screenshots the window and each view, and finds no error the viewer reports.
//!
//! Needs a Python with `rerun-sdk[datafusion]==0.36.3` and `playwright` (`SLIMDOG_PYTHON`, else
//! the workspace's `.venv/bin/python`; `.ci/run` makes it) and Debian's Chromium
//! (`SLIMDOG_CHROMIUM`, else /usr/bin/chromium); skips, saying why, without them. The
//! screenshots stay in `target/viewer-check/` for a person to look at.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::{Path, PathBuf};
use std::process::Command;

use slimdog_config::RobotConfig;
use viewer_bridge::{Bridge, Rates, RecordingIdentity, Sinks};

mod support;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The Python that has what the check needs, or why there is none.
fn python() -> Result<PathBuf, String> {
    let py = std::env::var_os("SLIMDOG_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join(".venv/bin/python"));
    if !py.exists() {
        return Err(format!(
            "no Python at {} (set SLIMDOG_PYTHON, or make the venv as .ci/run does)",
            py.display()
        ));
    }
    let probe = Command::new(&py)
        .args([
            "-c",
            "import rerun, playwright, datafusion; assert rerun.__version__ == '0.36.3', rerun.__version__",
        ])
        .output()
        .map_err(|e| format!("{}: {e}", py.display()))?;
    if !probe.status.success() {
        return Err(format!(
            "{} lacks rerun-sdk[datafusion]==0.36.3 or playwright: {}",
            py.display(),
            String::from_utf8_lossy(&probe.stderr).trim()
        ));
    }
    Ok(py)
}

#[test]
fn the_recording_opens_in_the_stock_web_viewer_with_every_view_filled() {
    let py = match python() {
        Ok(p) => p,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let chromium = std::env::var("SLIMDOG_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    if !Path::new(&chromium).exists() {
        eprintln!("skipped: no Chromium at {chromium} (Debian's chromium; .ci/run installs it)");
        return;
    }
    let out = workspace().join("target/viewer-check");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let rrd = out.join("minute.rrd");
    let robot = RobotConfig::embedded_default().unwrap();
    let mut b = Bridge::new(
        &robot,
        &Sinks {
            rrd: Some(rrd.clone()),
            connect: None,
        },
        &RecordingIdentity {
            name: "viewer-check".into(),
            id: Some("viewer-check".into()),
        },
        Rates::default(),
    )
    .unwrap();
    support::one_sim_minute(&mut b);
    b.finish().unwrap();
    // The layout as the bridge sent it last: the first trial beside the best.
    let compared = b.compared_trials();
    assert_eq!(compared, vec![0, 2]);
    drop(b);
    let views = out.join("views.json");
    std::fs::write(&views, viewer_bridge::blueprint::views_json(&compared)).unwrap();
    let run = Command::new(&py)
        .arg(workspace().join("viewer-bridge/tests/viewer/check_viewer.py"))
        .arg(&rrd)
        .arg("--views")
        .arg(&views)
        .arg("--out")
        .arg(&out)
        .args(["--chromium", &chromium, "--timeout-s", "240"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    eprintln!("{stdout}\n{stderr}");
    assert_eq!(
        run.status.code(),
        Some(0),
        "the viewer check failed:\n{stdout}\n{stderr}"
    );
    // The viewer's server (a Python wrapper and its native child) is gone with the check.
    let left: Vec<String> = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| std::fs::read(e.ok()?.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains("--serve-web") && c.contains(&*rrd.to_string_lossy()))
        .collect();
    assert!(
        left.is_empty(),
        "the viewer's server is still running: {left:?}"
    );
    // The window and each of the layout's nine views, as PNG files.
    for name in
        std::iter::once("viewer.png".to_string()).chain((0..9).map(|k| format!("view-{k}.png")))
    {
        let png = std::fs::read(out.join(&name)).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{name}");
    }
    assert_eq!(viewer_bridge::blueprint::views(&[]).len(), 9);
}
