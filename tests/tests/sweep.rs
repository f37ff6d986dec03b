//! `slimdog sweep` end to end: the entries of a sweep file on a local pool, one entry alone, runs
//! side by side against the same runs one after the other, resumption, a stop, and the Slurm
//! array on a real single-node Slurm. Needs the workspace's binaries (`cargo test --workspace`
//! builds them). Entries are short (2 trials of 2 s, no recording).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Two entries: reducing support, seeds 1 and 2, 2 trials of 2 s.
const SMALL: &str = r#"
[sweep]
name = "small"
experiments = ["reducing-support"]
seeds = [1, 2]

[run]
trials = 2
trot_seconds = 2.0
replays = 1

[[variants]]
name = "shipped"
"#;

fn write_sweep(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("sweep.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn sweep(args: &[&str], file: &Path, out: &Path) -> Output {
    Command::new(slimdog_tests::bin("slimdog"))
        .arg("sweep")
        .arg(file)
        .arg("--out")
        .arg(out)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

#[track_caller]
fn ok(o: &Output) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "slimdog sweep failed ({}): {stderr}",
        o.status
    );
    stderr
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&read(p)).unwrap()
}

const E0: &str = "000-reducing-support-shipped-seed1";
const E1: &str = "001-reducing-support-shipped-seed2";

#[test]
fn two_entries_side_by_side_give_the_trials_of_the_same_two_one_after_the_other() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_sweep(dir.path(), SMALL);
    let par = dir.path().join("parallel");
    let seq = dir.path().join("sequential");
    let stderr = ok(&sweep(&["--jobs", "2", "--no-report"], &file, &par));
    // Both were started before either finished: they ran side by side.
    let second_start = stderr.match_indices(") started").nth(1).unwrap().0;
    let first_end = stderr.find(") finished in").unwrap();
    assert!(second_start < first_end, "{stderr}");
    let stderr = ok(&sweep(&["--jobs", "1", "--no-report"], &file, &seq));
    let first_end = stderr.find(") finished in").unwrap();
    let second_start = stderr.match_indices(") started").nth(1).unwrap().0;
    assert!(first_end < second_start, "one after the other: {stderr}");
    let mut instances = Vec::new();
    for e in [E0, E1] {
        let a = par.join("runs").join(e);
        let b = seq.join("runs").join(e);
        let s = json(&a.join("summary.json"));
        assert_eq!(s["complete"], true, "{s}");
        assert_eq!(s["trials"], 3, "two search trials and P3: {s}");
        assert_eq!(s["stale_ticks"], 0, "{s}");
        let csv = read(&a.join("trials.csv"));
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert_eq!(
            csv,
            read(&b.join("trials.csv")),
            "{e}: parallel = sequential"
        );
        instances.push(read(&a.join("instance")));
        // The replays of P1 and P3 the report compares on are part of the entry (its own
        // report made them).
        assert!(a.join("entry-report/report.md").exists());
        assert!(a.join("replays").read_dir().unwrap().count() >= 1);
        let record = json(&a.join("sweep-entry.json"));
        assert_eq!(record["sweep"], "small");
        assert_eq!(record["experiment"], "reducing-support");
        assert_eq!(record["variant"], "shipped");
    }
    assert_ne!(instances[0], instances[1], "each entry on its own instance");
    let s0 = read(&par.join("runs").join(E0).join("trials.csv"));
    let s1 = read(&par.join("runs").join(E1).join("trials.csv"));
    assert_ne!(s0, s1, "two seeds, two different runs");
}

#[test]
fn one_entry_alone_equals_that_entry_of_a_local_sweep_and_the_report_covers_the_lot() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_sweep(dir.path(), SMALL);
    let local = dir.path().join("local");
    let stderr = ok(&sweep(&["--jobs", "2"], &file, &local));
    assert!(stderr.contains("the report over 2 runs"), "{stderr}");
    let md = read(&local.join("report/report.md"));
    assert!(md.contains("## Table 2"), "{md}");
    for e in [E0, E1] {
        let best: toml::Table = read(&local.join("runs").join(e).join("best.toml"))
            .parse()
            .unwrap();
        let p1 = best["p1"]["fitness_pct"].as_float().unwrap();
        assert!(
            md.contains(&format!("{p1:.2}%")),
            "{e}'s P1 in the report: {md}"
        );
    }
    let alone = dir.path().join("alone");
    ok(&sweep(&["--entry", "1"], &file, &alone));
    let runs: Vec<String> = std::fs::read_dir(alone.join("runs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(runs, [E1], "--entry 1 runs entry 1 and nothing else");
    assert_eq!(
        read(&alone.join("runs").join(E1).join("trials.csv")),
        read(&local.join("runs").join(E1).join("trials.csv"))
    );
    assert_eq!(
        read(&alone.join("runs").join(E1).join("robot.toml")),
        read(&local.join("runs").join(E1).join("robot.toml"))
    );
    // An index past the end is refused by name.
    let o = sweep(&["--entry", "2"], &file, &alone);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("--entry 2") && stderr.contains("entries 0..=1"),
        "{stderr}"
    );
}

#[test]
fn a_second_invocation_skips_finished_entries_and_resumes_a_broken_one() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_sweep(dir.path(), SMALL);
    let out = dir.path().join("out");
    ok(&sweep(&["--jobs", "1", "--no-report"], &file, &out));
    let e0 = out.join("runs").join(E0);
    let e1 = out.join("runs").join(E1);
    let summary0 = read(&e0.join("summary.json"));
    let csv1 = read(&e1.join("trials.csv"));
    // Entry 1 as a crash after its first trial leaves it: the journal's header and first trial,
    // no summary, no results, no replay.
    let journal = read(&e1.join("journal.jsonl"));
    let kept: Vec<&str> = journal.lines().take(2).collect();
    std::fs::write(e1.join("journal.jsonl"), kept.join("\n") + "\n").unwrap();
    for f in ["summary.json", "trials.csv", "best.toml"] {
        std::fs::remove_file(e1.join(f)).unwrap();
    }
    std::fs::remove_dir_all(e1.join("entry-report")).unwrap();
    let _ = std::fs::remove_dir_all(e1.join("replays"));

    let stderr = ok(&sweep(&["--jobs", "2", "--no-report"], &file, &out));
    assert!(
        stderr.contains("2 entries, 1 finished before, 1 to run"),
        "{stderr}"
    );
    assert!(!stderr.contains(&format!("{E0}) started")), "{stderr}");
    assert_eq!(
        read(&e0.join("summary.json")),
        summary0,
        "entry 0 untouched"
    );
    assert!(!e0.join("logs/2").exists(), "entry 0 not run again");
    assert!(
        read(&out.join("work").join(E1).join("entry.log")).contains("resuming"),
        "entry 1 resumed"
    );
    assert!(e1.join("logs/2").exists(), "the resumption's own logs");
    let s = json(&e1.join("summary.json"));
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["trials"], 3, "{s}");
    let resumed = read(&e1.join("trials.csv"));
    assert_eq!(
        resumed.lines().take(2).collect::<Vec<_>>(),
        csv1.lines().take(2).collect::<Vec<_>>(),
        "the journaled trial is kept, not run again"
    );
    assert_eq!(resumed.lines().count(), 4, "{resumed}");
    assert!(e1.join("entry-report/report.md").exists());

    // A third invocation has nothing to do, and reports.
    let stderr = ok(&sweep(&[], &file, &out));
    assert!(stderr.contains("2 finished before, 0 to run"), "{stderr}");
    assert!(out.join("report/report.md").exists());
}

/// Whether `pid` is a live (not zombie) process.
fn alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

fn pids_under(dir: &Path, out: &mut Vec<i32>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            pids_under(&p, out);
        } else if p.extension().is_some_and(|x| x == "pid")
            && let Ok(pid) = read(&p).trim().parse()
        {
            out.push(pid);
        }
    }
}

#[test]
fn a_stop_reaches_every_child_and_leaves_the_entries_resumable() {
    let dir = tempfile::tempdir().unwrap();
    // Longer entries, so that they are surely mid-run when the stop comes.
    let file = write_sweep(dir.path(), &SMALL.replace("trials = 2", "trials = 40"));
    let out = dir.path().join("out");
    let mut child = Command::new(slimdog_tests::bin("slimdog"))
        .arg("sweep")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "2", "--no-report"])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until both runs have journaled a trial (a hang guard, not a timing assertion).
    let start = Instant::now();
    while [E0, E1].iter().any(|e| {
        read_or_empty(&out.join("runs").join(e).join("journal.jsonl"))
            .lines()
            .count()
            < 2
    }) {
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "the entries never got going"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut pids = Vec::new();
    pids_under(&out, &mut pids);
    // The pool's entries, their runs, and each run's simulator, optimizer and controller.
    assert!(pids.len() >= 2 * 5, "{pids:?}");
    // SAFETY: a signal to the child this test started.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let left: Vec<i32> = pids.iter().copied().filter(|p| alive(*p)).collect();
    assert!(left.is_empty(), "still running after the stop: {left:?}");
    for e in [E0, E1] {
        let s = json(&out.join("runs").join(e).join("summary.json"));
        assert_eq!(s["complete"], false, "{s}");
        assert!(
            s["error"].as_str().unwrap().contains("interrupted"),
            "a stop, not a crash: {s}"
        );
    }
}

fn read_or_empty(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// `kubernetes-validate` (PyPI), which ships the Kubernetes API's JSON schemas and checks
/// manifests offline.
fn kubernetes_validate() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("kubernetes-validate"))
        .find(|p| p.exists())
}

/// The Kubernetes API version the manifests are checked against (Indexed Jobs with a backoff
/// limit per index are GA from 1.33).
const K8S_VERSION: &str = "1.33.0";

fn validate_k8s(tool: &Path, file: &Path) -> Output {
    Command::new(tool)
        .args(["--strict", "-k", K8S_VERSION])
        .arg(file)
        .output()
        .unwrap()
}

#[test]
fn the_kubernetes_indexed_job_passes_the_job_schema() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_sweep(
        dir.path(),
        &format!(
            "{SMALL}\n[scheduler]\ncpus_per_task = 2\nmemory_mb = 1024\nwall_s_per_simulated_s = 1.0\ntime_margin = 3.0\noverhead_s = 120.0\nimage = \"registry.example/slimdog:1\"\nresults_claim = \"slimdog-results\"\n"
        ),
    );
    let out = dir.path().join("out");
    ok(&sweep(&["--emit", "k8s"], &file, &out));
    let yaml = read(&out.join("sweep-k8s.yaml"));
    let docs: Vec<serde_json::Value> = yaml
        .split("---\n")
        .filter(|d| !d.trim().is_empty())
        .map(|d| serde_json::from_str(d).unwrap())
        .collect();
    assert_eq!(docs.len(), 2, "{yaml}");
    assert_eq!(docs[0]["kind"], "ConfigMap");
    assert_eq!(
        docs[0]["data"]["sweep.toml"],
        read(&file),
        "the pods' sweep file"
    );
    let job = &docs[1];
    assert_eq!(job["kind"], "Job");
    assert_eq!(job["spec"]["completionMode"], "Indexed");
    assert_eq!(job["spec"]["completions"], 2);
    let c = &job["spec"]["template"]["spec"]["containers"][0];
    let args: Vec<&str> = c["args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert_eq!(
        args,
        [
            "sweep",
            "/sweep/sweep.toml",
            "--entry",
            "$(JOB_COMPLETION_INDEX)",
            "--out",
            "/results/small"
        ]
    );
    assert_eq!(c["env"][0]["name"], "JOB_COMPLETION_INDEX");
    assert_eq!(c["resources"]["requests"]["cpu"], "2");
    assert_eq!(c["image"], "registry.example/slimdog:1");
    // 3 trials of 5 s and one 18 s replay each of P1 and P3 (run.replays = 1): 51 s x 1 x 3
    // + 120 s.
    assert_eq!(
        job["spec"]["template"]["spec"]["activeDeadlineSeconds"],
        273
    );

    let Some(tool) = kubernetes_validate() else {
        eprintln!(
            "SKIPPED the schema check: kubernetes-validate is not installed (pip install kubernetes-validate; .ci/run installs it)"
        );
        return;
    };
    for f in ["sweep-k8s.yaml", "sweep-k8s-report.yaml"] {
        let o = validate_k8s(&tool, &out.join(f));
        let text =
            String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{f}: {text}");
        assert!(text.contains("passed"), "{f}: {text}");
    }
    // The check can fail: a misspelt field and a wrong type are refused.
    for (from, to) in [
        ("\"completionMode\"", "\"completionMod\""),
        ("\"completions\": 2", "\"completions\": \"two\""),
    ] {
        assert_eq!(yaml.matches(from).count(), 1, "{from}");
        let bad = out.join("bad.yaml");
        std::fs::write(&bad, yaml.replace(from, to)).unwrap();
        let o = validate_k8s(&tool, &bad);
        assert!(!o.status.success(), "{to} must be refused");
    }
}

#[test]
fn an_entry_being_run_by_another_process_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_sweep(dir.path(), SMALL);
    let out = dir.path().join("out");
    let work = out.join("work").join(E0);
    std::fs::create_dir_all(&work).unwrap();
    let lock = std::fs::File::create(work.join("entry.lock")).unwrap();
    // SAFETY: flock on a descriptor this test owns.
    let held = unsafe {
        libc::flock(
            std::os::fd::AsRawFd::as_raw_fd(&lock),
            libc::LOCK_EX | libc::LOCK_NB,
        )
    };
    assert_eq!(held, 0);
    let o = sweep(&["--entry", "0"], &file, &out);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("is being run by another process"),
        "{stderr}"
    );
    assert!(!out.join("runs").join(E0).exists(), "nothing was started");
    drop(lock);
}
