//! End to end through all the processes: `slimdog run` on the simulated robot in lockstep.
//! Needs the workspace's binaries beside `slimdog` (`cargo test --workspace` builds them).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;

fn run(out: &Path) {
    let status = Command::new(env!("CARGO_BIN_EXE_slimdog"))
        .args([
            "run",
            "reducing-support",
            "--trials",
            "3",
            "--trot-seconds",
            "2",
            "--out",
        ])
        .arg(out)
        .status()
        .unwrap();
    assert!(
        status.success(),
        "slimdog run failed; logs in {}",
        out.join("logs").display()
    );
}

#[test]
fn a_three_trial_lockstep_run_completes_and_repeats_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    run(&a);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(
        summary["trials"], 4,
        "three search trials and the P3 replay: {summary}"
    );
    assert_eq!(summary["stale_ticks"], 0);
    let csv = std::fs::read_to_string(a.join("trials.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 4, "{csv}");
    for row in &rows {
        let fitness: f64 = row.split(',').nth(8).unwrap().parse().unwrap();
        assert!((0.0..=100.0).contains(&fitness), "{row}");
    }
    let rrd = std::fs::metadata(a.join("recording.rrd")).unwrap().len();
    assert!(rrd > 100_000, "the recording holds data ({rrd} bytes)");
    assert!(a.join("best.toml").exists() && a.join("journal.jsonl").exists());

    let b = dir.path().join("b");
    run(&b);
    assert_eq!(
        csv,
        std::fs::read_to_string(b.join("trials.csv")).unwrap(),
        "same seed, same trials"
    );
}
