//! The daemon as a process, against a scripted controller on iceoryx2: a run killed with SIGKILL
//! and resumed gives exactly the journal of an uninterrupted run (with trials cut short and
//! retried, and a parameter set told as a failure after three); a journal of another run is
//! refused; a second daemon on one run directory is refused; ask-tell speaks JSON lines.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use slimdog_protocol::shm::{
    EpisodeSummary, PlanKind, ServiceKind, TrialEnd, TrialPlan, open_service,
};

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
max_cut_short = 3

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

/// How the scripted controller ends a trial: trial 1 is cut short by a host stall on its first
/// two runs, trial 5 by a slow transport on every run; the others complete.
fn scripted_end(trial: u32, run: u32) -> TrialEnd {
    match (trial, run) {
        (1, 0 | 1) => TrialEnd::HostStall,
        (5, _) => TrialEnd::SlowTransport,
        _ => TrialEnd::Completed,
    }
}

/// A controller that answers every plan with a summary, until the experiment is done. With
/// `hold`, it answers nothing from trial 3 on until `hold` is cleared (so a test can kill the
/// daemon with exactly three trials journaled). Returns the plans it answered.
fn fake_controller(
    instance: String,
    stop: Arc<AtomicBool>,
    hold: Option<Arc<AtomicBool>>,
) -> std::thread::JoinHandle<u32> {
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
        let mut runs: std::collections::HashMap<u32, u32> = std::collections::HashMap::new();
        while !stop.load(Ordering::Relaxed) && start.elapsed() < Duration::from_secs(300) {
            match plans.receive().unwrap() {
                Some(sample) => {
                    let p = *sample.payload();
                    if p.kind == PlanKind::Done as u32 {
                        break;
                    }
                    if p.trial >= 3 && hold.as_ref().is_some_and(|h| h.load(Ordering::Relaxed)) {
                        continue;
                    }
                    let run = runs.entry(p.trial).or_insert(0);
                    let end = scripted_end(p.trial, *run);
                    *run += 1;
                    let s = EpisodeSummary {
                        trial: p.trial,
                        kind: p.kind,
                        run_id: p.run_id,
                        params: p.params,
                        support_height_m: p.support_height_m,
                        has_support: p.has_support,
                        completed: u8::from(end == TrialEnd::Completed),
                        end_reason: end as u32,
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
    let ctl = fake_controller(inst_a.clone(), Arc::new(AtomicBool::new(false)), None);
    std::thread::sleep(Duration::from_millis(100));
    let out = wait(spawn_daemon(&exp, &inst_a, &run_a));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Nine trials; trial 1 ran three times, trial 5 three times (then told as a failure).
    assert_eq!(ctl.join().unwrap(), 13, "{stderr}");
    let a = trial_lines(&run_a);
    assert_eq!(a.len(), 9, "eight search trials and the replay");
    assert_eq!(a[8]["kind"], "replay");
    // The retried trial: scored on its complete run, its two cut-short runs counted.
    assert_eq!(a[1]["figures"]["completed"], 1);
    assert_eq!(a[1]["figures"]["cut_short"], 2);
    assert_eq!(a[1]["figures"]["end_reason"], "completed");
    assert!(a[1]["y"].as_f64().unwrap() > 0.0);
    assert!(
        stderr.contains("cut short (host-stall, 1 of 3)"),
        "{stderr}"
    );
    // The parameter set that never completes: a failure with its reason, told as fitness 0.
    assert_eq!(a[5]["y"], 0.0);
    assert_eq!(a[5]["figures"]["completed"], 0);
    assert_eq!(a[5]["figures"]["cut_short"], 3);
    assert_eq!(a[5]["figures"]["end_reason"], "slow-transport");
    // Past the initial design (3 points) each search trial journals its model.
    assert!(a[2]["figures"].get("model").is_none());
    for (t, line) in a.iter().enumerate().take(8).skip(3) {
        let m = &line["figures"]["model"];
        assert_eq!(m["lengthscales"].as_array().unwrap().len(), 5, "{t}: {m}");
        assert!(m["evaluations"].as_u64().unwrap() > 0, "{t}: {m}");
    }
    let best = std::fs::read_to_string(run_a.join("best.toml")).unwrap();
    assert!(
        best.contains("[p1]") && best.contains("[p2]") && best.contains("[p3]"),
        "{best}"
    );

    // Killed after three journaled trials, then resumed.
    let inst_b = format!("test-{pid}-daemon-b");
    let run_b = dir.path().join("b");
    let stop = Arc::new(AtomicBool::new(false));
    let hold = Arc::new(AtomicBool::new(true));
    let ctl = fake_controller(inst_b.clone(), stop.clone(), Some(hold.clone()));
    std::thread::sleep(Duration::from_millis(100));
    let mut first = spawn_daemon(&exp, &inst_b, &run_b);
    let start = Instant::now();
    while trial_lines(&run_b).len() < 3 {
        assert!(start.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(1));
    }
    // The controller holds trial 3: the daemon waits on it, and the kill lands mid-run.
    first.kill().unwrap();
    first.wait().unwrap();
    assert_eq!(
        trial_lines(&run_b).len(),
        3,
        "killed with three trials journaled"
    );
    hold.store(false, Ordering::Relaxed);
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
    // "Do not retry": starting it again would only refuse again.
    assert_eq!(
        out.status.code(),
        Some(slimdog_protocol::exit::DO_NOT_RETRY),
        "{out:?}"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("belongs to another run"), "{stderr}");
}

#[test]
fn a_second_daemon_on_one_run_directory_is_refused() {
    let (dir, exp) = setup();
    let run = dir.path().join("r");
    let inst = format!("test-{}-daemon-lock", std::process::id());
    // No controller: the first daemon waits on trial 0, holding the run directory.
    let mut first = spawn_daemon(&exp, &inst, &run);
    let start = Instant::now();
    while trial_lines(&run).is_empty() && !run.join("journal.jsonl").exists() {
        assert!(start.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = wait(spawn_daemon(&exp, &format!("{inst}-2"), &run));
    first.kill().unwrap();
    first.wait().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("another optimizer is running"), "{stderr}");
    // The journal is the first daemon's, untouched by the second.
    assert_eq!(trial_lines(&run).len(), 0);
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
