//! `slimdog run --physics mujoco`: the paper's experiment, cut to two trials, with MuJoCo moving
//! the robot behind the same serial link, controller, optimizer and bridge: it completes, scores
//! its trials, and repeats exactly. Skips, saying why, where slimdog-sim was built without the
//! `mujoco` feature (`.ci/run` builds it: `cargo build --workspace --features slimdog-sim/mujoco`).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;

/// Whether this build's slimdog-sim has MuJoCo (`slimdog-sim engines`).
fn has_mujoco() -> bool {
    let out = Command::new(slimdog_tests::bin("slimdog-sim"))
        .arg("engines")
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .any(|l| l == "mujoco")
}

fn run(out: &Path) {
    slimdog_tests::slimdog_run(
        &[
            "--trials",
            "2",
            "--trot-seconds",
            "2",
            "--no-viewer",
            "--physics",
            "mujoco",
        ],
        out,
    );
}

#[test]
fn a_two_trial_run_on_mujoco_completes_scores_and_repeats_exactly() {
    if !has_mujoco() {
        eprintln!(
            "a_two_trial_run_on_mujoco_completes_scores_and_repeats_exactly: skipped: slimdog-sim was built without the `mujoco` feature (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo build --workspace --features slimdog-sim/mujoco)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(&a);
    run(&b);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    let run_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("run.json")).unwrap()).unwrap();
    assert_eq!(
        run_json["physics"], "mujoco",
        "the engine is kept for a resume"
    );
    let trials = std::fs::read_to_string(a.join("trials.csv")).unwrap();
    let rows: Vec<&str> = trials.lines().skip(1).collect();
    assert!(rows.len() >= 2, "{trials}");
    for row in &rows {
        let fitness: f64 = row.split(',').nth(8).unwrap().parse().unwrap();
        assert!(fitness > 0.0 && fitness < 100.0, "{row}");
    }
    assert_eq!(
        trials,
        std::fs::read_to_string(b.join("trials.csv")).unwrap(),
        "the same seed on MuJoCo gives the same trials"
    );
}
