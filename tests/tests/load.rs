//! The main job on a busy machine (issue 27), shortened for CI: `slimdog bench load` makes one
//! quiet run and then the same run beside stress-ng loading every core, the memory and the
//! disk; the loaded run must complete with byte-identical trials. Its own test binary, so that
//! the load meets no other test of this suite. Needs stress-ng (CI installs it); without it the
//! test says so and skips. The full figure (10 main jobs) is in docs/MEASUREMENTS.md ("The main job under load").

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::process::Command;

#[test]
fn a_short_run_beside_stress_ng_completes_with_the_quiet_runs_trials() {
    if Command::new("stress-ng").arg("--version").output().is_err() {
        eprintln!(
            "skipping: stress-ng is not installed (apt-get install stress-ng; CI installs it)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("load");
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args(["bench", "load", "reducing-support", "--runs", "1", "--out"])
        .arg(&out)
        .args(["--", "--trials", "4", "--trot-seconds", "2", "--no-viewer"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&output.stdout).trim()).unwrap();
    assert_eq!(report["completed"], 1, "{report}");
    assert_eq!(report["identical_trials"], 1, "{report}");
    assert_eq!(report["runs"][0]["complete"], true, "{report}");
    // The runs are real: the quiet one's trials (4 search trials and P3) are on the disk.
    let trials = std::fs::read_to_string(out.join("quiet").join("trials.csv")).unwrap();
    assert_eq!(trials.lines().count(), 1 + 5, "{trials}");
}
