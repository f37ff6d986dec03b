//! The daemon as a process, against a scripted controller on iceoryx2: a run killed with SIGKILL
//! and resumed gives exactly the journal of an uninterrupted run; a journal of another run is
//! refused; ask-tell speaks JSON lines.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use slimdog_protocol::shm::{EpisodeSummary, PlanKind, ServiceKind, TrialPlan, open_service};

const EXPERIMENT: &str = r#"
name = "daemon-test"
description = "eight trials and a replay"
seed = 4

[[schedule]]
trials = 4
support_cm = 45.0

[[schedule]]
trials = 4
support_cm = 39.0

[bounds]
h_mm = [60.0, 120.0]
kp1 = [-1.0, 1.0]
kv1 = [-1.0, 1.0]
kp2 = [-1.0, 1.0]
kv2 = [-1.0, 1.0]

[timing]
settle_s = 0.5
trot_s = 1.0
rest_s = 0.5

[optimizer]
kernel = "matern52"
kappa = 2.576
kappa_schedule = "constant"
initial_design = "sobol"
initial_points = 3
support_context = false
hyper_restarts = 1
candidates = 300

[evaluation]
p2_trials = 6
p3 = true
"#;

fn fitness(p: &TrialPlan) -> f64 {
    let x = p.params;
    let support = if p.has_support == 1 {
        p.support_height_m
    } else {
        0.0
    };
    60.0 - 0.01 * (x[0] - 78.0).powi(2)
        - 20.0 * x[1..].iter().map(|v| (v - 0.2).powi(2)).sum::<f64>()
        + 10.0 * support
}

/// A controller that answers every plan with a summary, until the experiment is done.
fn fake_controller(instance: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u32> {
    std::thread::spawn(move || {
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let plans = open_service::<TrialPlan>(&node, &instance, ServiceKind::TrialPlan)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let summaries =
            open_service::<EpisodeSummary>(&node, &instance, ServiceKind::EpisodeSummary)
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap();
        let start = Instant::now();
        let mut answered = 0;
        while !stop.load(Ordering::Relaxed) && start.elapsed() < Duration::from_secs(300) {
            match plans.receive().unwrap() {
                Some(sample) => {
                    let p = *sample.payload();
                    if p.kind == PlanKind::Done as u32 {
                        break;
                    }
                    let s = EpisodeSummary {
                        trial: p.trial,
                        kind: p.kind,
                        run_id: p.run_id,
                        params: p.params,
                        support_height_m: p.support_height_m,
                        has_support: p.has_support,
                        completed: 1,
                        fitness_pct: fitness(&p),
                        gauge_samples: 80,
                        ..Default::default()
                    };
                    summaries
                        .loan_uninit()
                        .unwrap()
                        .write_payload(s)
                        .send()
                        .unwrap();
                    answered += 1;
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        answered
    })
}

fn spawn_daemon(exp: &Path, instance: &str, run_dir: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_optimizer"))
        .arg("--experiment")
        .arg(exp)
        .args(["--instance", instance, "--run-dir"])
        .arg(run_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait(mut child: Child) -> std::process::Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the daemon did not finish"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn trial_lines(run_dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run_dir.join("journal.jsonl")).unwrap_or_default();
    text.lines()
        .skip(1)
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn setup() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("daemon-test.toml");
    std::fs::write(&exp, EXPERIMENT).unwrap();
    (dir, exp)
}

#[test]
fn a_run_killed_with_sigkill_resumes_to_the_uninterrupted_result() {
    let (dir, exp) = setup();
    let pid = std::process::id();

    // Uninterrupted.
    let inst_a = format!("test-{pid}-daemon-a");
    let run_a = dir.path().join("a");
    let ctl = fake_controller(inst_a.clone(), Arc::new(AtomicBool::new(false)));
    std::thread::sleep(Duration::from_millis(100));
    let out = wait(spawn_daemon(&exp, &inst_a, &run_a));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(ctl.join().unwrap(), 9);
    let a = trial_lines(&run_a);
    assert_eq!(a.len(), 9, "eight search trials and the replay");
    assert_eq!(a[8]["kind"], "replay");
    let best = std::fs::read_to_string(run_a.join("best.toml")).unwrap();
    assert!(
        best.contains("[p1]") && best.contains("[p2]") && best.contains("[p3]"),
        "{best}"
    );

    // Killed after three journaled trials, then resumed.
    let inst_b = format!("test-{pid}-daemon-b");
    let run_b = dir.path().join("b");
    let stop = Arc::new(AtomicBool::new(false));
    let ctl = fake_controller(inst_b.clone(), stop.clone());
    std::thread::sleep(Duration::from_millis(100));
    let mut first = spawn_daemon(&exp, &inst_b, &run_b);
    let start = Instant::now();
    while trial_lines(&run_b).len() < 3 {
        assert!(start.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(1));
    }
    first.kill().unwrap();
    first.wait().unwrap();
    let killed_at = trial_lines(&run_b).len();
    assert!(
        killed_at < 9,
        "killed mid-run ({killed_at} trials journaled)"
    );
    let out = wait(spawn_daemon(&exp, &inst_b, &run_b));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("resuming after"), "{stderr}");
    stop.store(true, Ordering::Relaxed);
    ctl.join().unwrap();
    let b = trial_lines(&run_b);
    assert_eq!(
        a, b,
        "the resumed run's journal equals the uninterrupted one"
    );
    assert_eq!(
        std::fs::read_to_string(run_b.join("best.toml"))
            .unwrap()
            .replace(&inst_b, ""),
        best.replace(&inst_a, "")
    );
}

#[test]
fn a_journal_of_another_run_is_refused() {
    let (dir, exp) = setup();
    let run = dir.path().join("r");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("journal.jsonl"),
        "{\"journal\":\"slimdog-optimizer\",\"version\":1,\"experiment\":\"other\",\"run_id\":\"0123456789abcdef\",\"seed\":9,\"trials\":3}\n",
    )
    .unwrap();
    let inst = format!("test-{}-daemon-other", std::process::id());
    let out = wait(spawn_daemon(&exp, &inst, &run));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("belongs to another run"), "{stderr}");
}

#[test]
fn ask_tell_speaks_json_lines() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_optimizer"))
        .arg("ask-tell")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut ask = |line: &str| -> serde_json::Value {
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
        let mut out = String::new();
        stdout.read_line(&mut out).unwrap();
        serde_json::from_str(&out).unwrap()
    };
    assert_eq!(
        ask(r#"{"bounds": [[-5, 10], [0, 15]], "seed": 1, "budget": 12, "maximize": false}"#)["ok"],
        true
    );
    let mut best = f64::INFINITY;
    for _ in 0..12 {
        let x = ask(r#"{"ask": true}"#)["x"].clone();
        let v: Vec<f64> = serde_json::from_value(x.clone()).unwrap();
        let y = (v[1] - 5.1 / (4.0 * std::f64::consts::PI.powi(2)) * v[0] * v[0]
            + 5.0 / std::f64::consts::PI * v[0]
            - 6.0)
            .powi(2)
            + 10.0 * (1.0 - 1.0 / (8.0 * std::f64::consts::PI)) * v[0].cos()
            + 10.0;
        best = best.min(y);
        assert_eq!(
            ask(&format!(r#"{{"tell": {{"x": {x}, "y": {y}}}}}"#))["ok"],
            true
        );
    }
    assert!(ask("not json")["error"].is_string());
    assert!(ask(r#"{"tell": {"x": [1, 2, 3], "y": 1}}"#)["error"].is_string());
    let b = ask(r#"{"best": true}"#);
    assert_eq!(b["y"].as_f64().unwrap(), best);
    drop(stdin);
    assert!(
        child.wait().unwrap().success(),
        "end of input ends with status 0"
    );
}
