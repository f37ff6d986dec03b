//! The command line's answers to good and bad input, without running an experiment. (Having an
//! integration test here also makes `cargo test --workspace` build the `slimdog` binary that the
//! end-to-end tests in `tests/` drive.)

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::{Command, Output};

fn slimdog(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slimdog"))
        .args(args)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn check_reads_the_shipped_experiments() {
    let o = slimdog(&[
        "check",
        "config/experiments/minimum-support.toml",
        "config/experiments/reducing-support.toml",
        "config/experiments/no-support.toml",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("robot Slimdog: 2.1 kg, 12 servos, 200 Hz loop"),
        "{out}"
    );
    assert!(
        out.contains(
            "reducing-support.toml: 60 trials (10 x 47.5, 10 x 45, 10 x 42, 20 x 39, 10 x 32.5)"
        ),
        "{out}"
    );
}

#[test]
fn a_malformed_experiment_is_refused_naming_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/experiments/reducing-support.toml"),
    )
    .unwrap()
    .replace("trot_s = 15.0", "trot_s = -1.0");
    std::fs::write(&bad, text).unwrap();
    let o = slimdog(&[
        "run",
        bad.to_str().unwrap(),
        "--no-viewer",
        "--out",
        dir.path().join("out").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("bad.toml") && e.contains("timing.trot_s"), "{e}");
    assert!(
        !dir.path().join("out").join("logs").exists(),
        "nothing started"
    );
}

#[test]
fn resume_of_a_directory_that_is_not_a_run_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let o = slimdog(&["run", "--resume", dir.path().to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("is not a run directory") && e.contains("run.json"),
        "{e}"
    );
}

#[test]
fn replay_refuses_a_parameter_set_it_does_not_know() {
    let dir = tempfile::tempdir().unwrap();
    let best = dir.path().join("best.toml");
    std::fs::write(
        &best,
        // best.toml as the optimizer writes it (BestFile: P1 and P2 always, P3 only with the
        // experiment's evaluation.p3).
        "experiment = \"reducing-support\"\nseed = 1\nrun_id = \"x\"\ntrials = 1\n[p1]\ntrial = 0\nfitness_pct = 10.0\nh_mm = 80.0\nkp1 = 0.0\nkv1 = 0.0\nkp2 = 0.0\nkv2 = 0.0\n[p2]\ntrial = 0\nfitness_pct = 10.0\nh_mm = 80.0\nkp1 = 0.0\nkv1 = 0.0\nkp2 = 0.0\nkv2 = 0.0\n",
    )
    .unwrap();
    let o = slimdog(&["replay", best.to_str().unwrap(), "--params", "p7"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--params is p1, p2 or p3"),
        "{}",
        stderr(&o)
    );
    let o = slimdog(&["replay", best.to_str().unwrap(), "--params", "p3"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("has no [p3]"), "{}", stderr(&o));
    let o = slimdog(&["replay", best.to_str().unwrap(), "--support", "low"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("neither a height in cm nor \"none\""),
        "{}",
        stderr(&o)
    );
}

#[test]
fn sweep_lists_the_shipped_sweeps_entries_and_refuses_a_malformed_file_in_one_line() {
    let o = slimdog(&["sweep", "config/sweeps/paper.toml", "--list"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 240, "{out}");
    assert_eq!(
        lines[0],
        "0\t000-minimum-support-shipped-seed1\tminimum-support\tshipped\tseed 1\trapier"
    );
    assert_eq!(
        lines[21],
        "21\t021-reducing-support-shipped-seed2\treducing-support\tshipped\tseed 2\trapier"
    );
    assert_eq!(
        lines[61],
        "61\t061-minimum-support-mass-x1.2-seed2\tminimum-support\tmass-x1.2\tseed 2\trapier"
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[sweep]\nname = \"x\"\nexperiments = [\"no-support\"]\nseeds = [1]\n[[variants]]\nname = \"v\"\nset = { \"robot.total_mass_kg\" = 3.0, \"robot.body_mass_kg\" = 1.0 }\n",
    )
    .unwrap();
    let o = slimdog(&["sweep", bad.to_str().unwrap(), "--list"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    // One line (a backtrace may follow where RUST_BACKTRACE is set).
    let first = e.lines().next().unwrap_or_default();
    assert!(
        first.contains("bad.toml variants[0] (v): robot.total_mass_kg = 3: must equal the body and the four legs")
            && first.ends_with("(they add up to 1.8000 kg)"),
        "{e}"
    );
}
