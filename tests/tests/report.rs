//! `slimdog report` on a fixture of run directories with a known answer: written by this test
//! (trials, best.toml and finished replays with their ground truth), so the report makes no
//! replay of its own and its claims can be checked against what the fixture was built to show.
//!
//! The fixture: five seeds each of minimum, reducing and no support, and one damaged directory.
//! - trials 1-50: minimum 60-64 %, reducing 30-34 % -> "Min above Red" is shown (exact p 2/252);
//! - trials 51-60: reducing 80-84 %, minimum 50-54 % -> "Red above Min" is shown;
//! - replayed P1: reducing 70, 72, ..., minimum 71, 73, ... (interleaved) -> not shown at n = 5;
//! - Delta: reducing 10-14 mm, minimum 20-24 mm -> "Delta Red < Min" is shown; every replay of
//!   no support falls (up_z 0.2) -> its Delta is not tested, and its falls are counted;
//! - the front-left hip and knee of every replay swing with a period of 3 s -> holds;
//! - Red_P1 differs from Min_P1 of the same seed by 0.01 in kp1 -> the same parameters.
//! - the wear ledger: impact impulse per trial reducing 1.0 N·s, minimum 2.0, none 3.0 (+ a
//!   thousandth per seed, no ties) -> Red < Min, Red < No, Min < No shown on it; falls: none
//!   for reducing and minimum, 50 + seed a run for no support -> Red < No and Min < No shown,
//!   Red < Min not shown (all zero) -> the claim as a whole not shown; the accelerometer peak
//!   rises with the largest impact -> a rank correlation of 1.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;

use serde_json::json;

const SECONDS: f64 = 15.0;
const REPLAYS: u64 = 2;

fn experiment_text(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/experiments")
            .join(format!("{name}.toml")),
    )
    .unwrap()
}

fn merit_toml(trial: u32, fitness: f64, x: [f64; 5]) -> String {
    format!(
        "trial = {trial}\nfitness_pct = {fitness:?}\nh_mm = {:?}\nkp1 = {:?}\nkv1 = {:?}\nkp2 = {:?}\nkv2 = {:?}\n",
        x[0], x[1], x[2], x[3], x[4]
    )
}

/// The columns of ground_truth.csv: the simulator's own header.
fn truth_header() -> String {
    slimdog_sim::truth::header()
}

/// A finished replay of `x` with `fitness`, a CoG that swings by `delta_mm` and an up axis at
/// `up_z`, hip and knee at a 3 s period.
fn write_replay(dir: &Path, x: [f64; 5], seed: u64, fitness: f64, delta_mm: f64, up_z: f64) {
    std::fs::create_dir_all(dir).unwrap();
    let t0: u64 = 2_000_000;
    let rows = 1800u64; // 9 s at 200 Hz
    let t1 = t0 + (rows - 1) * 5000;
    let mut truth = truth_header() + "\n";
    for i in 0..rows {
        let t = i as f64 * 0.005;
        let phase = std::f64::consts::TAU * t / 3.0;
        let cog = 0.2 + delta_mm / 2000.0 * phase.sin();
        let mut q = [0.0f64; 12];
        q[1] = 0.4 + 0.2 * phase.sin();
        q[2] = -0.8 + 0.3 * phase.cos();
        let qs: Vec<String> = q.iter().map(|v| format!("{v:.5}")).collect();
        truth.push_str(&format!(
            "{},{cog:.6},{cog:.6},5.0,0.325,1,1,1,1,1,1,{},0.0,0.0,{up_z:.5},0,0,0,0,0,0,0,0,0.000\n",
            t0 + i * 5000,
            qs.join(",")
        ));
    }
    std::fs::write(dir.join("ground_truth.csv"), truth).unwrap();
    let figures = json!({
        "fitness_pct": fitness, "inverse_force_sum": 0.0, "mean_force_n": 5.0,
        "peak_force_n": 9.0, "gauge_samples": 1200, "stale_ticks": 0, "overruns": 0,
        "safe_stops": 0, "completed": 1, "lateness_us": [0, 0, 0, 0],
        "trot_device_time_us": [t0, t1]
    });
    let record = json!({"trial": 0, "kind": "replay", "x": x, "support_m": 0.325,
                        "y": fitness, "figures": figures});
    // The journal's header as the optimizer writes it (the report reads the journal through
    // slimdog-rundir's journal reader, which refuses a line that is not one).
    let header = json!({"journal": "slimdog-optimizer", "version": 2, "experiment": "replay",
                        "run_id": "fixture", "seed": seed, "trials": 1});
    std::fs::write(dir.join("journal.jsonl"), format!("{header}\n{record}\n")).unwrap();
    let run = json!({
        "experiment": dir.join("experiment.toml"), "robot": null, "out": dir, "seed": seed,
        "trials": null, "trot_seconds": SECONDS, "no_viewer": true, "mode": "lockstep",
        "serial": null, "fixed": {"x": x, "support": null}, "truth_csv": true, "pin": false
    });
    std::fs::write(dir.join("run.json"), run.to_string()).unwrap();
    write_summary(dir, seed, "replay");
}

fn write_summary(dir: &Path, seed: u64, experiment: &str) {
    let summary = json!({
        "experiment": experiment, "seed": seed, "mode": "lockstep", "serial": null,
        "pinned": false, "fixed": null, "instance": "fixture", "trials": 1,
        "best_fitness_pct": null, "best_params": null, "p1": null, "p2": null, "p3": null,
        "wall_s": 1.0, "simulated_s": 1.0, "realtime_factor": 1.0, "control_ticks": 200,
        "overruns": 0, "stale_ticks": 0, "safe_stops": 0, "safe_stop_reason": null,
        "lateness_us": {"p50": 0, "p99": 0, "max": 0}, "optimizer_restarts": 0,
        "repeated_summaries": 0, "recording_lost": null, "complete": true, "error": null
    });
    std::fs::write(dir.join("summary.json"), summary.to_string()).unwrap();
}

/// One trial's row of wear.csv: every column the ledger has (the arrays as name_0 ...).
fn wear_row(trial: u32, impact_n_s: f64, fell: bool) -> serde_json::Map<String, serde_json::Value> {
    let mut row = json!({
        "trial": trial, "kind": "search", "support_cm": 40.0, "fitness_pct": 50.0,
        "safe_stops": 0, "cut_short": 0,
        "accel_peak_m_s2": 9.81 + 5.0 * impact_n_s, "accel_rms_m_s2": 1.0,
        "imu_saturated_samples": 0, "imu_samples": 3400, "gauge_peak_n": 20.0,
        "gauge_over_capacity_s": 0.0,
        "segment": trial + 1, "device_time_us_0": 0, "device_time_us_1": 20_000_000,
        "falls": u32::from(fell), "fallen_s": if fell { 1.0 } else { 0.0 },
        "foot_impacts": 10, "foot_impact_sum_n_s": impact_n_s,
        "foot_impact_peak_n_s": impact_n_s / 10.0,
        "link_impacts": 0, "link_impact_sum_n_s": 0.0, "link_impact_peak_n_s": 0.0,
        "servo_work_j": 10.0, "joint_limit_hits": 0, "rope_impulse_n_s": 100.0,
        "rope_force_peak_n": 12.0,
    });
    let obj = row.as_object_mut().unwrap();
    if fell {
        obj.insert("time_to_fall_s".into(), json!(3.0));
        obj.insert("first_fall_device_time_us".into(), json!(5_000_000));
    }
    for i in 0..12 {
        obj.insert(format!("servo_saturated_s_{i}"), json!(0.0));
        obj.insert(format!("servo_thermal_n2m2_s_{i}"), json!(1.0));
    }
    obj.clone()
}

/// wear.csv for 60 trials, `falls` of them fallen.
fn write_wear(dir: &Path, impact_n_s: f64, falls: u32) {
    let rows: Vec<_> = (0..60u32)
        .map(|i| wear_row(i, impact_n_s, i < falls))
        .collect();
    let mut columns: Vec<String> = rows[rows.len() - 1]
        .keys()
        .chain(rows[0].keys())
        .cloned()
        .collect();
    columns.sort();
    columns.dedup();
    let mut csv = columns.join(",") + "\n";
    for r in &rows {
        let cells: Vec<String> = columns
            .iter()
            .map(|c| match r.get(c) {
                Some(serde_json::Value::String(s)) => s.clone(),
                Some(v) => v.to_string(),
                None => String::new(),
            })
            .collect();
        csv.push_str(&(cells.join(",") + "\n"));
    }
    std::fs::write(dir.join("wear.csv"), csv).unwrap();
}

struct Plan {
    impact_n_s: f64,
    falls: u32,
    early: f64,
    late: f64,
    p1_fitness: f64,
    delta_mm: f64,
    up_z: f64,
    x: [f64; 5],
}

fn write_run(dir: &Path, name: &str, seed: u64, plan: &Plan) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("experiment.toml"), experiment_text(name)).unwrap();
    let mut csv = String::from(
        "trial,kind,support_cm,h_mm,kp1,kv1,kp2,kv2,fitness_pct,mean_force_n,peak_force_n,inverse_force_sum,gauge_samples,stale_ticks,overruns,safe_stops\n",
    );
    for i in 0..60u32 {
        let y = if i < 50 { plan.early } else { plan.late };
        csv.push_str(&format!(
            "{i},search,40.0,90,0,0,0,0,{y},5,9,0.1,1200,0,0,0\n"
        ));
    }
    std::fs::write(dir.join("trials.csv"), csv).unwrap();
    let p3_x = [plan.x[0], plan.x[1], plan.x[2], plan.x[3], 0.5];
    std::fs::write(
        dir.join("best.toml"),
        format!(
            "experiment = \"{name}\"\nseed = {seed}\nrun_id = \"fixture\"\ntrials = 60\n\n[p1]\n{}\n[p2]\n{}\n[p3]\n{}",
            merit_toml(55, plan.late, plan.x),
            merit_toml(40, plan.early, p3_x),
            merit_toml(60, plan.late, p3_x),
        ),
    )
    .unwrap();
    write_summary(dir, seed, name);
    write_wear(dir, plan.impact_n_s, plan.falls);
    for k in 0..REPLAYS {
        // Any name: the report finds a replay by what its run.json says it ran.
        let s = seed * 1000 + k + 1;
        for (which, x) in [("p1", plan.x), ("p3", p3_x)] {
            write_replay(
                &dir.join("replays").join(format!("fixture-{which}-{k}")),
                x,
                s,
                plan.p1_fitness,
                plan.delta_mm,
                plan.up_z,
            );
        }
    }
}

#[test]
fn the_report_claims_what_the_fixture_shows_and_no_more() {
    let tmp = tempfile::tempdir().unwrap();
    let mut dirs = Vec::new();
    for seed in 1..=5u64 {
        let i = seed as f64;
        let base = [90.0, 0.2, 0.1, -0.3, 0.4];
        let mut red_x = base;
        red_x[1] += 0.01;
        let plans = [
            (
                "minimum-support",
                Plan {
                    impact_n_s: 2.0 + i / 1000.0,
                    falls: 0,
                    early: 59.0 + i,
                    late: 49.0 + i,
                    p1_fitness: 69.0 + 2.0 * i,
                    delta_mm: 19.0 + i,
                    up_z: 0.98,
                    x: base,
                },
            ),
            (
                "reducing-support",
                Plan {
                    impact_n_s: 1.0 + i / 1000.0,
                    falls: 0,
                    early: 29.0 + i,
                    late: 79.0 + i,
                    p1_fitness: 68.0 + 2.0 * i,
                    delta_mm: 9.0 + i,
                    up_z: 0.97,
                    x: red_x,
                },
            ),
            (
                "no-support",
                Plan {
                    impact_n_s: 3.0 + i / 1000.0,
                    falls: 50 + seed as u32,
                    early: 10.0 + i,
                    late: 12.0 + i,
                    p1_fitness: 5.0 + i,
                    delta_mm: 150.0,
                    up_z: 0.2,
                    x: base,
                },
            ),
        ];
        for (name, plan) in plans {
            let d = tmp.path().join(format!("{name}-{seed}"));
            write_run(&d, name, seed, &plan);
            dirs.push(d);
        }
    }
    // A replay of one run's P1 on MuJoCo (its first seed): the report sets it beside the run's
    // own (rapier) replay; it fell there.
    let red1 = tmp.path().join("reducing-support-1");
    let mj = red1.join("replays").join("fixture-p1-mujoco");
    let mut red1_x = [90.0, 0.2, 0.1, -0.3, 0.4];
    red1_x[1] += 0.01; // reducing support's parameters, as above
    write_replay(&mj, red1_x, 1001, 75.5, 12.0, 0.2);
    let mut run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mj.join("run.json")).unwrap()).unwrap();
    run["physics"] = json!("mujoco");
    std::fs::write(mj.join("run.json"), run.to_string()).unwrap();
    // A damaged run: no best.toml.
    let damaged = tmp.path().join("damaged");
    std::fs::create_dir_all(&damaged).unwrap();
    std::fs::write(damaged.join("journal.jsonl"), "{}\n").unwrap();
    dirs.push(damaged);

    let out = tmp.path().join("report");
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .arg("report")
        .args(&dirs)
        .args([
            "--replays",
            &REPLAYS.to_string(),
            "--no-across-engines",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(
        !stderr.contains("replaying"),
        "the fixture's replays are used, none is made: {stderr}"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let line = |claim: &str| -> String {
        md.lines()
            .find(|l| l.contains(claim))
            .unwrap_or_else(|| panic!("no line for {claim:?} in:\n{md}"))
            .to_string()
    };
    let early = line("Minimum support scores above reducing support over trials 1-50");
    assert!(early.ends_with("| shown |"), "{early}");
    assert!(early.contains("| 5, 5 |"), "{early}");
    // Complete separation, 5 against 5: the exact two-sided p is 2/252 = 0.008.
    assert!(early.contains("| 0.008 |"), "{early}");
    // Medians 62 and 32: the effect is 30 points.
    assert!(early.contains("| 30.00 ["), "{early}");
    let late = line("Reducing support scores above minimum support over trials 51-60");
    assert!(late.ends_with("| shown |"), "{late}");
    let p1 = line("Red_P1 scores above Min_P1");
    assert!(p1.ends_with("| not shown at n = 5, 5 |"), "{p1}");
    let delta = line("(Delta Red < Min)");
    assert!(delta.ends_with("| shown |"), "{delta}");
    // Every replay of no support fell: no Delta to compare.
    let no = line("(Delta Min < No)");
    assert!(no.contains("not tested: No has no value"), "{no}");
    let period = line("Red_P1's joint angles have a period of about 3 s");
    assert!(period.contains(": 3.00 s"), "{period}");
    assert!(period.contains("holds"), "{period}");
    let same = line("Red_P1 and Min_P1 are the same parameters");
    assert!(same.contains("pairs of the same seed"), "{same}");
    assert!(same.contains("the same within 0.1"), "{same}");
    // Falls per schedule: all 10 replays of P1 of no support, none of the others.
    let no_row = md
        .lines()
        .find(|l| l.starts_with("| no-support | 5 |"))
        .unwrap_or_else(|| panic!("no per-schedule row of no-support:\n{md}"));
    assert!(no_row.contains("| 10 of 10 |"), "{no_row}");
    let red_row = md
        .lines()
        .find(|l| l.starts_with("| reducing-support | 5 |"))
        .unwrap();
    assert!(red_row.contains("| 0 of 10 |"), "{red_row}");
    // Across engines: the MuJoCo replay beside the rapier one (seed 1's first replay: 70 %,
    // up_z 0.97 throughout) with their difference; the others were not made, and say why.
    let across = md
        .lines()
        .find(|l| l.contains("reducing-support-1 | rapier | P1 |"))
        .unwrap_or_else(|| panic!("no across-engines row:\n{md}"));
    assert!(
        across.ends_with("| 70.00% | 75.50% | +5.50 | 1.000 | 0.000 |"),
        "{across}"
    );
    let p2 = md
        .lines()
        .find(|l| l.contains("reducing-support-1 | rapier | P2 |"))
        .unwrap();
    assert!(p2.contains("| - | - |"), "{p2}");
    assert!(
        md.contains("P2 on MuJoCo: not made (--no-across-engines)"),
        "{md}"
    );
    // The damaged run is named and skipped, not fatal.
    assert!(md.contains("15 read, 1 skipped"), "{md}");
    assert!(
        md.lines()
            .any(|l| l.contains("damaged") && l.contains("not a finished run")),
        "{md}"
    );
    // The wear ledger. Impact impulse per run: 60 trials of 1.00x, 2.00x, 3.00x N·s.
    let wear = |claim: &str, figure: &str| -> String {
        md.lines()
            .find(|l| l.starts_with(&format!("| {claim} | {figure}")))
            .unwrap_or_else(|| panic!("no wear line {claim} {figure}:\n{md}"))
            .to_string()
    };
    let impact = "impact impulse on the robot";
    for claim in ["Red < Min", "Red < No", "Min < No"] {
        let l = wear(claim, impact);
        assert!(l.ends_with("| shown |"), "{l}");
        assert!(l.contains("| 5, 5 |"), "{l}");
    }
    assert!(wear("Red < Min", impact).contains("| 60.18, 120.18 | -60.00 ["));
    for claim in ["Red < No", "Min < No"] {
        let l = wear(claim, "falls");
        assert!(l.ends_with("| shown |"), "{l}");
    }
    let l = wear("Red < Min", "falls");
    assert!(
        l.ends_with("| not shown at n = 5, 5 |"),
        "no falls either side: {l}"
    );
    assert!(
        md.contains("Of 6 comparisons, 5 shown: the claim as a whole is **not shown**."),
        "{md}"
    );
    let per_schedule = md
        .lines()
        .find(|l| l.starts_with("| falls (ground truth) |"))
        .unwrap();
    assert!(
        per_schedule.ends_with("| 0.00 [0.00, 0.00] | 53.00 [51.00, 55.00] | 0.00 [0.00, 0.00] |"),
        "minimum, no, reducing: {per_schedule}"
    );
    let rho = md
        .lines()
        .find(|l| l.starts_with("| accelerometer peak | largest foot impact |"))
        .unwrap();
    assert!(rho.ends_with("| 1.000 |"), "{rho}");
    for png in [
        "fig2-wear.png",
        "fig2-fitness.png",
        "fig3-joint-angles.png",
        "fig4-cog-height.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
    // report.rrd: a replay of each run's P1, P2 (the fixture's P2 is its P3's parameters, so
    // the P3 replay serves) and P3 laid over the others on `trial_time`.
    let entities: Vec<String> = viewer_bridge::sizes::entity_sizes(&out.join("report.rrd"))
        .unwrap()
        .into_iter()
        .map(|(e, _)| e)
        .collect();
    for e in [
        "/compare/run0/p1/hip_knee_rad",
        "/compare/run0/p1/cog_height_m",
        "(blueprint)",
    ] {
        assert!(entities.iter().any(|x| x == e), "{e} not in {entities:?}");
    }
}
