//! End to end through all the processes: `slimdog run` on the simulated robot in lockstep.
//! Needs the workspace's binaries (`cargo test --workspace` builds them).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;

fn run(out: &Path) {
    slimdog_tests::slimdog_run(&["--trials", "3", "--trot-seconds", "2"], out);
}

#[test]
fn a_three_trial_lockstep_run_completes_and_repeats_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    run(&a);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    // The robot the run ran is in its directory (the shipped one here).
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/slimdog.toml"),
    )
    .unwrap();
    assert_eq!(
        std::fs::read_to_string(a.join("robot.toml")).unwrap(),
        shipped
    );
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
    // The wear ledger: one row a journaled trial, each with the simulator's ground truth (its
    // segment) and the controller's proxies; the totals in the summary.
    let wear = slimdog_tests::CsvTable::read(&a.join("wear.csv"));
    assert_eq!(wear.rows.len(), 4, "{}", wear.text);
    for i in 0..wear.rows.len() {
        assert!(
            !wear.cell(i, "segment").is_empty(),
            "a segment holds each trot: {}",
            wear.text
        );
        let imu: u32 = wear.cell(i, "imu_samples").parse().unwrap();
        assert!(imu > 0, "{}", wear.text);
        let work: f64 = wear.cell(i, "servo_work_j").parse().unwrap();
        assert!(work > 0.0, "{}", wear.text);
    }
    assert_eq!(summary["wear"]["trials"], 4, "{summary}");
    assert!(summary["wear"]["truth"]["servo_work_j"].as_f64().unwrap() > 0.0);

    let b = dir.path().join("b");
    run(&b);
    assert_eq!(
        csv,
        std::fs::read_to_string(b.join("trials.csv")).unwrap(),
        "same seed, same trials"
    );
    assert_eq!(
        wear.text,
        std::fs::read_to_string(b.join("wear.csv")).unwrap(),
        "same seed, same wear"
    );
}

#[test]
fn replay_and_report_draw_the_papers_figures_from_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    run(&a);
    // The replay of P1 for 2 s, with ground truth.
    let r = dir.path().join("replay");
    let status = Command::new(slimdog_tests::bin("slimdog"))
        .arg("replay")
        .arg(a.join("best.toml"))
        .args(["--seconds", "2", "--support", "40", "--no-viewer", "--out"])
        .arg(&r)
        .status()
        .unwrap();
    assert!(status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["trials"], 1);
    let journal = std::fs::read_to_string(r.join("journal.jsonl")).unwrap();
    let trial: serde_json::Value = serde_json::from_str(journal.lines().nth(1).unwrap()).unwrap();
    assert_eq!(trial["kind"], "replay");
    assert!((trial["support_m"].as_f64().unwrap() - 0.40).abs() < 1e-12);
    let best: toml::Table = std::fs::read_to_string(a.join("best.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        trial["x"][0].as_f64().unwrap(),
        best["p1"]["h_mm"].as_float().unwrap(),
        "P1's parameters"
    );
    let truth = std::fs::read_to_string(r.join("ground_truth.csv")).unwrap();
    // A second replay into the same directory is refused and leaves the first one's truth.
    let again = Command::new(slimdog_tests::bin("slimdog"))
        .arg("replay")
        .arg(a.join("best.toml"))
        .args(["--seconds", "1", "--no-viewer", "--out"])
        .arg(&r)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("is not empty"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(r.join("ground_truth.csv")).unwrap(),
        truth
    );
    // The soft start first (the legs enabled one at a time, controller.soft_start_leg_interval_s
    // apart, then soft_start_hold_s and soft_start_ramp_s at 200 Hz, and the period that reaches
    // standing), settle 2 s + trot 2 s + rest 1 s, one row a period,
    // then the stop (1 s of ramp and 0.5 s of hold to standing, controller.stop_*, and the
    // standing command sent with the disable), and the header.
    let c = slimdog_config::RobotConfig::embedded_default()
        .unwrap()
        .controller;
    let soft = ((3.0 * c.soft_start_leg_interval_s + c.soft_start_hold_s + c.soft_start_ramp_s)
        * c.rate_hz)
        .round() as usize
        + 1;
    assert_eq!(
        truth.lines().count(),
        1 + soft + 1000 + 300 + 1,
        "{}",
        truth.lines().count()
    );

    // The report (it replays P1 and P3 of the run for 15 s itself, once each here).
    let out = dir.path().join("report");
    let report = || {
        Command::new(slimdog_tests::bin("slimdog"))
            .arg("report")
            .arg(&a)
            .args(["--replays", "1", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let first = report();
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    // Fig. 3 and 4 come only from a replay in which the robot stayed upright: with every
    // replay of P1 fallen (a 3-trial run's P1 may not trot 15 s) the report says so instead.
    let p1_fell = md
        .lines()
        .filter(|l| l.contains("/replays/p1-"))
        .all(|l| l.contains("| yes |"));
    let mut pngs = vec!["fig2-fitness.png"];
    if p1_fell {
        assert!(md.contains("every replay of P1 fell"), "{md}");
        assert!(!out.join("fig3-joint-angles.png").exists());
    } else {
        pngs.extend(["fig3-joint-angles.png", "fig4-cog-height.png"]);
    }
    for png in pngs {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
        assert!(bytes.len() > 10_000, "{png} has content");
    }
    assert!(md.contains("## Table 2"), "{md}");
    assert!(md.contains("## The paper's claims"), "{md}");
    // The fall watch against the ground truth: a row for the run, its trials counted, and the
    // policy the run used.
    assert!(md.contains("## Fall detection"), "{md}");
    let section = md.split("## Fall detection").nth(1).unwrap_or_default();
    let row = section
        .lines()
        .find(|l| l.starts_with(&format!("| {} |", a.display())))
        .unwrap_or_default();
    let trials: usize = row
        .split('|')
        .nth(2)
        .and_then(|c| c.trim().parse().ok())
        .unwrap_or(0);
    assert!(
        trials >= 3,
        "the run's trials in the fall table: {row:?}\n{section}"
    );
    assert!(
        md.contains("Fall policy (`[falls] policy` of the runs' robot): fallen-carries-nothing"),
        "{md}"
    );
    let p1 = best["p1"]["fitness_pct"].as_float().unwrap();
    assert!(md.contains(&format!("{p1:.2}%")), "P1 in the report: {md}");
    // One schedule only: every comparison says it cannot be made.
    assert!(md.contains("not tested: Min has no value"), "{md}");
    let replays: Vec<_> = std::fs::read_dir(a.join("replays"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    // One replay of each distinct parameter set of P1, P2 (for report.rrd) and P3: where two
    // of them are the same request, the replay is reused.
    let x = |p: &str| -> Vec<String> {
        ["h_mm", "kp1", "kv1", "kp2", "kv2"]
            .iter()
            .map(|k| format!("{:?}", best[p][*k].as_float()))
            .collect()
    };
    let distinct: std::collections::BTreeSet<Vec<String>> =
        ["p1", "p2", "p3"].iter().map(|p| x(p)).collect();
    assert_eq!(replays.len(), distinct.len(), "{replays:?}");
    let p1_replay = replays
        .iter()
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with("p1-"))
        .unwrap();
    let truth = std::fs::read_to_string(p1_replay.join("ground_truth.csv")).unwrap();
    assert!(
        truth.lines().count() > 15 * 200,
        "the 15 s replay behind Fig. 3 and 4"
    );
    // A second report reuses the replays: same parameters, length and seed.
    let second = report();
    assert!(second.status.success());
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(!stderr.contains("replaying"), "{stderr}");
}

#[test]
fn a_real_robot_run_over_serial_asks_the_operator_for_each_support_height() {
    // The real-time simulator on its own stands in for the robot at the end of the serial port.
    // This machine is shared and its wake-ups can be late by tens of ms: the test's robot
    // tolerates a second of silence before it holds and two before it goes limp (the shipped
    // one holds after 20 ms and goes limp after 100 ms), and its start-up probe accepts round
    // trips up to 10 periods (the shipped one half a period): this test is about the operator's
    // prompts, not the machine's timing.
    let dir = tempfile::tempdir().unwrap();
    let robot = slimdog_tests::tolerant_robot(dir.path());
    let link = dir.path().join("link");
    let sim_exe = slimdog_tests::bin("slimdog-sim");
    let mut sim = Command::new(sim_exe)
        .args(["--mode", "realtime", "--link-file"])
        .arg(&link)
        .arg("--robot")
        .arg(&robot)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !link.exists() {
        assert!(start.elapsed() < std::time::Duration::from_secs(30));
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let port = slimdog_protocol::files::LinkFile::read(&link)
        .unwrap()
        .expect("the simulator's link file")
        .port;
    let out = dir.path().join("robot");
    let mut child = Command::new(slimdog_tests::bin("slimdog"))
        .args([
            "run",
            "reducing-support",
            "--trials",
            "1",
            "--trot-seconds",
            "1",
            "--no-viewer",
            "--serial",
            &port,
            // The test's robot has the shipped placeholder servo table.
            "--uncalibrated",
            "--out",
        ])
        .arg(&out)
        .arg("--robot")
        .arg(&robot)
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // One Enter per new support: 47.5 cm for the search trial, 32.5 cm for P3.
    std::io::Write::write_all(child.stdin.as_mut().unwrap(), b"\n\n").unwrap();
    let output = child.wait_with_output().unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert_eq!(
        stderr.matches("set the rope for trial").count(),
        2,
        "{stderr}"
    );
    assert!(
        stderr.contains("47.5 cm above the ground") && stderr.contains("32.5 cm above the ground")
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["mode"], "realtime");
    assert_eq!(summary["serial"], port.as_str());
    assert_eq!(summary["trials"], 2);
    // A real robot has no ground truth: the wear ledger holds the proxies alone.
    let wear = slimdog_tests::CsvTable::read(&out.join("wear.csv"));
    assert_eq!(wear.rows.len(), 2, "{}", wear.text);
    for i in 0..wear.rows.len() {
        assert_eq!(wear.cell(i, "falls"), "", "{}", wear.text);
        let imu: u32 = wear.cell(i, "imu_samples").parse().unwrap();
        assert!(imu > 0, "{}", wear.text);
    }
    assert_eq!(
        summary["wear"]["truth"],
        serde_json::Value::Null,
        "{summary}"
    );
}

#[test]
fn a_run_over_a_megas_own_usb_link_with_its_reset_on_open_and_4ms_flush_completes() {
    // The simulator as a genuine Mega on its own USB port: it resets when the controller opens
    // the port (its bootloader silent for 1.5 s, its clock new) and its answers leave on a 4 ms
    // flush timer. The robot file says `serial.transport = "mega-usb"`: the controller waits
    // out the reset, drops the bootloader's bytes and takes answers a period late as fresh.
    // The shared machine's own stalls are tolerated as in the serial test above.
    let dir = tempfile::tempdir().unwrap();
    let robot = slimdog_tests::tolerant_robot(dir.path());
    let text = std::fs::read_to_string(&robot).unwrap();
    assert!(text.contains("transport = \"auto\""));
    std::fs::write(
        &robot,
        text.replace("transport = \"auto\"", "transport = \"mega-usb\""),
    )
    .unwrap();
    let out = dir.path().join("mega-usb");
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args([
            "run",
            "reducing-support",
            "--trials",
            "1",
            "--trot-seconds",
            "2",
            "--no-viewer",
            "--mode",
            "realtime",
            "--sim-usb-cdc-latency-ms",
            "4",
            "--sim-reset-on-open",
            "--out",
        ])
        .arg(&out)
        .arg("--robot")
        .arg(&robot)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["trials"], 2, "{summary}");
    let sim_log = std::fs::read_to_string(out.join("logs").join("sim.log")).unwrap();
    assert!(
        sim_log.contains("the port was opened: the board resets"),
        "{sim_log}"
    );
    let ctl_log = std::fs::read_to_string(out.join("logs").join("controller.log")).unwrap();
    assert!(
        ctl_log.contains("is a mega-usb link: waiting 2000 ms after opening it"),
        "{ctl_log}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("controller-report.json")).unwrap())
            .unwrap();
    // Answers a period late are the design here, not stale ticks: a pseudo-terminal-style
    // rule would find nearly every tick stale (each answer comes 4-8 ms after its command).
    let ticks = report["ticks"].as_u64().unwrap();
    let stale = report["stale_ticks"].as_u64().unwrap();
    assert!(ticks > 1000, "{report}");
    assert!(
        stale * 4 < ticks,
        "{stale} stale of {ticks} ticks: {report}"
    );
}

#[test]
fn a_real_robot_with_the_placeholder_servo_table_is_refused_unless_told_uncalibrated() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("refused");
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args([
            "run",
            "reducing-support",
            "--serial",
            "/dev/ttyACM0",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("servo table ([[servos]]) is the shipped placeholder")
            && stderr.contains("--uncalibrated")
            && stderr.contains("docs/HARDWARE.md"),
        "{stderr}"
    );
    // Refused before anything was started: no controller log.
    assert!(!out.join("logs").join("controller.log").exists());
}
