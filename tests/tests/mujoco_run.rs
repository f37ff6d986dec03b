//! `slimdog run --physics mujoco`: the paper's experiment, cut to two trials, with MuJoCo moving
//! the robot behind the same serial link, controller, optimizer and bridge: it completes, scores
//! its trials, and repeats exactly; `slimdog report` on it replays its P1, P2 and P3 on both
//! engines and sets them side by side. Skips, saying why, where slimdog-sim was built without the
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

    // The report replays P1 (P2, P3) on MuJoCo, the run's engine, and on rapier, the same
    // seed, and sets them side by side with their difference.
    let report = dir.path().join("report");
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .arg("report")
        .arg(&a)
        .args(["--replays", "1", "--out"])
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    for engine in ["mujoco", "rapier"] {
        assert!(
            stderr.contains(&format!("(15 s trot, sensor seed 1001, {engine})")),
            "a replay on {engine}: {stderr}"
        );
    }
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    let rows: Vec<&str> = md
        .lines()
        .filter(|l| l.starts_with(&format!("| {} | mujoco | P", a.display())))
        .collect();
    assert!(rows.len() >= 2, "P1 and P2 at least:\n{md}");
    for row in rows {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let pct = |c: &str| -> f64 { c.trim_end_matches('%').parse().unwrap() };
        let (rapier, mujoco, diff) = (pct(cells[4]), pct(cells[5]), pct(cells[6]));
        assert!(
            (0.0..=100.0).contains(&rapier) && (0.0..=100.0).contains(&mujoco),
            "{row}"
        );
        assert!((mujoco - rapier - diff).abs() < 0.011, "{row}");
        for upright in [cells[7], cells[8]] {
            assert!(
                (0.0..=1.0).contains(&upright.parse::<f64>().unwrap()),
                "{row}"
            );
        }
    }
}

/// A sweep whose one variant names MuJoCo: one entry, 2 trials of 2 s, one replay.
const MUJOCO_SWEEP: &str = r#"
[sweep]
name = "engines"
experiments = ["reducing-support"]
seeds = [1]

[run]
trials = 2
trot_seconds = 2.0
replays = 1

[[variants]]
name = "mujoco"
physics = "mujoco"
"#;

#[test]
fn a_sweep_entry_runs_on_the_engine_its_variant_names_or_is_refused_without_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sweep.toml");
    std::fs::write(&file, MUJOCO_SWEEP).unwrap();
    let out = dir.path().join("out");
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .arg("sweep")
        .arg(&file)
        .args(["--entry", "0", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !has_mujoco() {
        // Without the engine the sweep says which variant asks for it, before any run.
        assert!(!output.status.success(), "{stderr}");
        assert!(
            stderr.contains("variant \"mujoco\" has physics = \"mujoco\"")
                && stderr.contains("this slimdog-sim has no mujoco"),
            "{stderr}"
        );
        assert!(!out.join("runs").exists(), "nothing was run");
        return;
    }
    assert!(output.status.success(), "{stderr}");
    let run_dir = out.join("runs").join("000-reducing-support-mujoco-seed1");
    let read = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(run_dir.join(name)).unwrap()).unwrap()
    };
    assert_eq!(read("run.json")["physics"], "mujoco");
    assert_eq!(read("sweep-entry.json")["physics"], "mujoco");
    assert_eq!(read("summary.json")["complete"], true);
}

#[test]
fn the_engines_bench_runs_the_job_on_both_and_splits_a_tick_by_process() {
    if !has_mujoco() {
        eprintln!(
            "the_engines_bench_runs_the_job_on_both_and_splits_a_tick_by_process: skipped: slimdog-sim was built without the `mujoco` feature"
        );
        return;
    }
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args([
            "bench",
            "engines",
            "--",
            "--trials",
            "2",
            "--trot-seconds",
            "2",
        ])
        .arg("--no-viewer")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let j: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    for engine in ["rapier", "mujoco"] {
        let e = &j["engines"][engine];
        assert!(e["wall_median_s"].as_f64().unwrap() > 0.0, "{e}");
        assert!(e["ticks"].as_f64().unwrap() > 1000.0, "{e}");
        let t = &e["per_tick_us"];
        // Each process's CPU time per tick was read (a wall-clock figure: only its presence
        // and sign are checked, never its size).
        for k in ["sim_cpu", "controller_cpu", "round_trip_p50", "wall"] {
            assert!(t[k].as_f64().unwrap() > 0.0, "{engine} {k}: {t}");
        }
    }
    assert!(
        j["wall_ratio_rapier_over_mujoco"].as_f64().unwrap() > 0.0,
        "{j}"
    );
}
