//! Faults through all the processes of `slimdog run` (lockstep, simulated robot): a child
//! killed with SIGKILL in the middle of a run, and Ctrl-C followed by `--resume`. Needs the
//! workspace's binaries beside `slimdog` (`cargo test --workspace` builds them).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::{Child, Command, ExitStatus};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const ARGS: [&str; 8] = [
    "run",
    "reducing-support",
    "--trials",
    "8",
    "--trot-seconds",
    "2",
    "--seed",
    "3",
];

fn start(out: &Path, viewer: bool) -> Child {
    let mut cmd = Command::new(slimdog_tests::bin("slimdog"));
    cmd.args(ARGS).arg("--out").arg(out);
    if !viewer {
        cmd.arg("--no-viewer");
    }
    cmd.spawn().unwrap()
}

fn finish(mut child: Child) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "slimdog run did not end"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn journaled(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("journal.jsonl"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// Wait until `trials` trials are journaled, then SIGKILL (or `signal`) the child `name`.
fn kill_after(dir: &Path, trials: usize, name: &str, signal: libc::c_int) {
    let start = Instant::now();
    while journaled(dir) < trials {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no progress in {}",
            dir.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let pid: i32 = std::fs::read_to_string(dir.join("logs").join(format!("{name}.pid")))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    // SAFETY: a pid of a process this run started, and a standard signal.
    let r = unsafe { libc::kill(pid, signal) };
    assert_eq!(r, 0, "{name} (pid {pid}) was still running when killed");
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn csv(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("trials.csv")).unwrap()
}

/// The trials of an uninterrupted run, computed once for the tests of this file.
fn reference() -> String {
    static REFERENCE: Mutex<Option<String>> = Mutex::new(None);
    let mut guard = REFERENCE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(r) = guard.as_ref() {
        return r.clone();
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("reference");
    assert!(finish(start(&out, false)).success());
    let text = csv(&out);
    assert_eq!(
        text.lines().count(),
        1 + 9,
        "8 search trials and P3: {text}"
    );
    *guard = Some(text.clone());
    text
}

#[test]
fn the_optimizer_killed_mid_run_is_restarted_from_its_journal_and_the_result_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed-optimizer");
    let child = start(&out, false);
    kill_after(&out, 3, "optimizer", libc::SIGKILL);
    assert!(finish(child).success());
    let s = summary(&out);
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["optimizer_restarts"], 1, "{s}");
    assert_eq!(
        csv(&out),
        reference(),
        "the same trials as an uninterrupted run"
    );
    assert!(out.join("logs").join("optimizer.1.log").exists());
}

#[test]
fn the_bridge_killed_mid_run_costs_the_recording_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed-bridge");
    let child = start(&out, true);
    kill_after(&out, 2, "bridge", libc::SIGKILL);
    assert!(finish(child).success());
    let s = summary(&out);
    assert_eq!(s["complete"], true, "{s}");
    assert!(s["recording_lost"].is_string(), "{s}");
    assert_eq!(s["overruns"], 0, "{s}");
    assert_eq!(s["stale_ticks"], 0, "{s}");
    assert_eq!(s["safe_stops"], 0, "{s}");
    assert_eq!(csv(&out), reference());
}

#[test]
fn the_simulator_killed_mid_run_makes_the_controller_stop_safely_and_the_run_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed-sim");
    let child = start(&out, false);
    kill_after(&out, 2, "sim", libc::SIGKILL);
    let status = finish(child);
    assert_eq!(status.code(), Some(1), "a failed run");
    let s = summary(&out);
    assert_eq!(s["complete"], false, "{s}");
    let error = s["error"].as_str().unwrap();
    assert!(error.starts_with("sim exited"), "{error}");
    assert!(error.contains("the controller made a safe stop"), "{error}");
    assert_eq!(s["safe_stops"], 1, "{s}");
    // Noticed by the port failing (or the pid gone), not by waiting out a timeout.
    assert!(!error.contains("lockstep timeout"), "{error}");
    // Nothing of the finished trials is lost.
    let rows = csv(&out).lines().count() - 1;
    assert!(rows >= 2, "{rows} trials kept");
}

#[test]
fn a_simulator_stopped_for_ten_seconds_in_lockstep_is_waited_for_and_the_run_is_unchanged() {
    // Issue 27: a lockstep run died when its simulator did not answer for 5 s of wall time
    // (the machine busy). The simulator's link file names its pid; a controller waiting for
    // an answer from a live simulator waits (warning) instead of calling the link lost.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stopped-sim");
    let child = start(&out, false);
    kill_after(&out, 3, "sim", libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(10));
    kill_after(&out, 0, "sim", libc::SIGCONT);
    assert!(finish(child).success());
    let s = summary(&out);
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["safe_stops"], 0, "{s}");
    assert_eq!(
        csv(&out),
        reference(),
        "the same trials as an uninterrupted run"
    );
    let log = std::fs::read_to_string(out.join("logs").join("controller.log")).unwrap();
    assert!(
        log.contains("is alive, stopped by a signal (T): lockstep waits for it"),
        "the controller said why it waited: {log}"
    );
}

#[test]
fn an_interrupted_run_resumes_with_its_journal_intact() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("interrupted");
    let child = start(&out, true);
    let start_wait = Instant::now();
    while journaled(&out) < 3 {
        assert!(start_wait.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: our child's pid and a standard signal (Ctrl-C).
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let status = finish(child);
    assert_eq!(status.code(), Some(130), "interrupted");
    let s = summary(&out);
    assert_eq!(s["complete"], false);
    assert!(s["error"].as_str().unwrap().contains("--resume"), "{s}");
    let before: Vec<String> = csv(&out).lines().map(str::to_string).collect();
    assert!(before.len() > 3, "a header and at least 3 trials");
    let first_recording = std::fs::read(out.join("recording.rrd")).unwrap();
    assert!(!first_recording.is_empty());

    let status = Command::new(slimdog_tests::bin("slimdog"))
        .args(["run", "--resume"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let s = summary(&out);
    assert_eq!(s["complete"], true, "{s}");
    let after: Vec<String> = csv(&out).lines().map(str::to_string).collect();
    assert_eq!(after.len(), 1 + 9);
    assert_eq!(
        after[..before.len()],
        before[..],
        "the journaled trials are kept as they were"
    );
    // The resumption recorded into its own file and logged into its own folder: the first
    // invocation's recording and logs are as they were.
    assert_eq!(
        std::fs::read(out.join("recording.rrd")).unwrap(),
        first_recording,
        "the first recording is kept"
    );
    assert!(
        std::fs::metadata(out.join("recording-2.rrd"))
            .unwrap()
            .len()
            > 0
    );
    assert!(out.join("logs").join("2").join("controller.log").exists());
    // Before the interruption the run was the reference run.
    let reference: Vec<String> = reference().lines().map(str::to_string).collect();
    assert_eq!(before[..], reference[..before.len()]);
    // The wear ledger: two sessions noted, and every journaled trial matched with a segment of
    // the session it ran in (the resumed simulator's clock starts again).
    let sessions = std::fs::read_to_string(out.join("wear_sessions.jsonl")).unwrap();
    let sessions: Vec<serde_json::Value> = sessions
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(sessions.len(), 2, "{sessions:?}");
    assert_eq!(sessions[0]["records_before"], 0);
    let resumed_at = sessions[1]["records_before"].as_u64().unwrap() as usize;
    assert!(resumed_at >= 3, "{sessions:?}");
    let wear = slimdog_tests::CsvTable::read(&out.join("wear.csv"));
    assert_eq!(wear.rows.len(), 9, "{}", wear.text);
    for i in 0..wear.rows.len() {
        let session = if i < resumed_at { "1" } else { "2" };
        assert_eq!(wear.cell(i, "session"), session, "trial {i}: {}", wear.text);
    }
}

/// Every file under `dir` with its bytes, for "nothing changed" checks.
fn snapshot(dir: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn a_run_on_a_used_directory_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("used");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "someone's notes\n").unwrap();
    let before = snapshot(&out);
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args(ARGS)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("is not empty")
            && stderr.contains("notes.txt")
            && stderr.contains("--resume"),
        "{stderr}"
    );
    assert_eq!(snapshot(&out), before, "nothing written");
}

/// A finished two-trial run of 1 s trots into `out`, without a recording.
fn finished_short_run(out: &Path) {
    let first = Command::new(slimdog_tests::bin("slimdog"))
        .args([
            "run",
            "reducing-support",
            "--trials",
            "2",
            "--trot-seconds",
            "1",
            "--no-viewer",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
}

#[test]
fn resuming_a_finished_run_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("finished");
    finished_short_run(&out);
    let before = snapshot(&out);
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args(["run", "--resume"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("is a finished run"), "{stderr}");
    assert_eq!(snapshot(&out), before, "every file as it was");
}

#[test]
fn a_resume_the_optimizer_refuses_is_not_retried_and_rewrites_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("edited");
    finished_short_run(&out);
    // As if it had been interrupted, and then its experiment edited: another run's journal.
    let summary_text = std::fs::read_to_string(out.join("summary.json"))
        .unwrap()
        .replace("\"complete\": true", "\"complete\": false");
    std::fs::write(out.join("summary.json"), &summary_text).unwrap();
    let exp = std::fs::read_to_string(out.join("experiment.toml")).unwrap();
    std::fs::write(
        out.join("experiment.toml"),
        exp.replacen("seed = 1", "seed = 7", 1),
    )
    .unwrap();
    let kept = ["summary.json", "trials.csv", "journal.jsonl", "best.toml"];
    let before: Vec<Vec<u8>> = kept
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    let output = Command::new(slimdog_tests::bin("slimdog"))
        .args(["run", "--resume"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("refused the run directory") && stderr.contains("belongs to another run"),
        "{stderr}"
    );
    assert!(!stderr.contains("restarting"), "not retried: {stderr}");
    let after: Vec<Vec<u8>> = kept
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    assert!(
        before == after,
        "summary, trials, journal and best untouched"
    );
}

/// Whether `pid` is gone (or a zombie no one has reaped yet: it runs no more).
fn gone(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}

#[test]
fn the_children_die_with_slimdog_even_when_it_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("orphans");
    let mut child = start(&out, true);
    let wait = Instant::now();
    while journaled(&out) < 1 {
        assert!(wait.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(5));
    }
    let pids: Vec<(String, i32)> = ["sim", "bridge", "optimizer", "controller"]
        .iter()
        .map(|name| {
            let text =
                std::fs::read_to_string(out.join("logs").join(format!("{name}.pid"))).unwrap();
            (name.to_string(), text.trim().parse().unwrap())
        })
        .collect();
    child.kill().unwrap();
    child.wait().unwrap();
    // Each child got SIGTERM from the kernel (PR_SET_PDEATHSIG) and stops as on Ctrl-C; the
    // controller's stop ramps to standing first (1.5 s).
    let wait = Instant::now();
    while !pids.iter().all(|(_, pid)| gone(*pid)) {
        assert!(
            wait.elapsed() < Duration::from_secs(60),
            "still running after slimdog was killed: {:?}",
            pids.iter().filter(|(_, p)| !gone(*p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
