//! The Slurm job array of `slimdog sweep --emit slurm` on a real single-node Slurm: the test
//! writes its own slurm.conf for this host (its own ports, state and spool directories), its own
//! munge key, and starts munged, slurmctld and slurmd in the foreground as its children (stopped
//! at the end, whatever happens). It submits the emitted array of three short entries and the
//! emitted report job after it, waits, and checks the three run directories and the report.
//! Needs Debian's slurm-wlm and munge (`.ci/run` installs them) and root (slurmd runs the jobs);
//! skips with a message where they are missing.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SWEEP: &str = r#"
[sweep]
name = "slurm-test"
experiments = ["reducing-support", "minimum-support", "no-support"]
seeds = [1]

[run]
trials = 2
trot_seconds = 2.0
replays = 1

[[variants]]
name = "weak"
scale = { "servo_model.stall_torque_nm" = 0.8 }

[scheduler]
cpus_per_task = 1
memory_mb = 512
wall_s_per_simulated_s = 1.0
time_margin = 3.0
overhead_s = 120.0
"#;

/// A daemon of the test cluster; stopped (SIGTERM, then SIGKILL) when dropped.
struct Daemon {
    name: &'static str,
    child: Child,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        // SAFETY: a signal to a child this test started.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(10) {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        eprintln!(
            "slurm test: {} did not stop on SIGTERM; killing it",
            self.name
        );
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn which(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin"), PathBuf::from("/sbin")])
        .map(|d| d.join(name))
        .find(|p| p.exists())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start(name: &'static str, exe: &Path, args: &[&str], conf: &Path, log: &Path) -> Daemon {
    let out = std::fs::File::create(log).unwrap();
    let child = Command::new(exe)
        .args(args)
        .env("SLURM_CONF", conf)
        .stdin(Stdio::null())
        .stdout(out.try_clone().unwrap())
        .stderr(out)
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()));
    Daemon { name, child }
}

fn slurm(exe: &Path, conf: &Path, args: &[&str]) -> String {
    let o = Command::new(exe)
        .args(args)
        .env("SLURM_CONF", conf)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} {args:?}: {}",
        exe.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).trim().to_string()
}

#[test]
fn the_emitted_job_array_runs_on_a_real_single_node_slurm() {
    let tools = [
        "munged",
        "slurmctld",
        "slurmd",
        "sbatch",
        "sinfo",
        "squeue",
        "scancel",
    ];
    let found: Vec<Option<PathBuf>> = tools.iter().map(|t| which(t)).collect();
    if let Some(i) = found.iter().position(Option::is_none) {
        eprintln!(
            "SKIPPED: {} is not installed (Debian's slurm-wlm and munge; .ci/run installs them)",
            tools[i]
        );
        return;
    }
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("SKIPPED: slurmd must run as root to start the jobs");
        return;
    }
    let [munged, slurmctld, slurmd, sbatch, sinfo, squeue, scancel] =
        <[PathBuf; 7]>::try_from(found.into_iter().map(Option::unwrap).collect::<Vec<_>>())
            .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let host = String::from_utf8(Command::new("hostname").arg("-s").output().unwrap().stdout)
        .unwrap()
        .trim()
        .to_string();
    assert!(!host.is_empty());
    for d in ["munge", "state", "spool", "log"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    // munge: the test's own key and socket.
    let key = root.join("munge/munge.key");
    let mut bytes = vec![0u8; 1024];
    std::io::Read::read_exact(
        &mut std::fs::File::open("/dev/urandom").unwrap(),
        &mut bytes,
    )
    .unwrap();
    std::fs::write(&key, &bytes).unwrap();
    std::fs::set_permissions(&key, std::os::unix::fs::PermissionsExt::from_mode(0o400)).unwrap();
    let socket = root.join("munge/munge.socket");
    let p = |s: &str| root.join(s).display().to_string();
    let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let conf = root.join("slurm.conf");
    std::fs::write(
        &conf,
        format!(
            "ClusterName=slimdogtest\n\
             SlurmctldHost={host}(127.0.0.1)\n\
             SlurmUser=root\n\
             SlurmdUser=root\n\
             SlurmctldPort={ctld_port}\n\
             SlurmdPort={d_port}\n\
             AuthType=auth/munge\n\
             CredType=cred/munge\n\
             AuthInfo=socket={socket}\n\
             StateSaveLocation={state}\n\
             SlurmdSpoolDir={spool}\n\
             SlurmctldPidFile={ctld_pid}\n\
             SlurmdPidFile={d_pid}\n\
             SlurmctldLogFile={ctld_log}\n\
             SlurmdLogFile={d_log}\n\
             ProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\n\
             SelectType=select/cons_tres\n\
             SelectTypeParameters=CR_Core\n\
             SchedulerType=sched/backfill\n\
             JobCompType=jobcomp/none\n\
             AccountingStorageType=accounting_storage/none\n\
             JobAcctGatherType=jobacct_gather/none\n\
             MpiDefault=none\n\
             ReturnToService=2\n\
             NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=2048 State=UNKNOWN\n\
             PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
            ctld_port = free_port(),
            d_port = free_port(),
            socket = socket.display(),
            state = p("state"),
            spool = p("spool"),
            ctld_pid = p("slurmctld.pid"),
            d_pid = p("slurmd.pid"),
            ctld_log = p("log/slurmctld.log"),
            d_log = p("log/slurmd.log"),
        ),
    )
    .unwrap();

    // Started in this order, dropped (stopped) in the reverse one.
    let munge = start(
        "munged",
        &munged,
        &[
            "-F",
            "-f",
            "-S",
            &socket.display().to_string(),
            &format!("--key-file={}", key.display()),
            &format!("--pid-file={}", p("munge/munged.pid")),
            &format!("--log-file={}", p("log/munged.log")),
            &format!("--seed-file={}", p("munge/seed")),
        ],
        &conf,
        &root.join("log/munged.out"),
    );
    let since = Instant::now();
    while !socket.exists() {
        assert!(
            since.elapsed() < Duration::from_secs(30),
            "munged never made its socket"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let conf_s = conf.display().to_string();
    let ctld = start(
        "slurmctld",
        &slurmctld,
        &["-D", "-f", &conf_s],
        &conf,
        &root.join("log/slurmctld.out"),
    );
    let d = start(
        "slurmd",
        &slurmd,
        &["-D", "-f", &conf_s],
        &conf,
        &root.join("log/slurmd.out"),
    );
    let logs = || {
        ["slurmctld.log", "slurmd.log", "munged.log"]
            .iter()
            .map(|f| {
                let t = std::fs::read_to_string(root.join("log").join(f)).unwrap_or_default();
                let lines: Vec<&str> = t.lines().collect();
                format!(
                    "--- {f}\n{}",
                    lines[lines.len().saturating_sub(20)..].join("\n")
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    // The node is up when sinfo says idle.
    let since = Instant::now();
    loop {
        let o = Command::new(&sinfo)
            .args(["-h", "-o", "%T"])
            .env("SLURM_CONF", &conf)
            .output()
            .unwrap();
        if String::from_utf8_lossy(&o.stdout).trim() == "idle" {
            break;
        }
        assert!(
            since.elapsed() < Duration::from_secs(120),
            "the test cluster's node never came up:\n{}",
            logs()
        );
        std::thread::sleep(Duration::from_millis(250));
    }

    // The sweep, emitted for Slurm.
    let file = root.join("sweep.toml");
    std::fs::write(&file, SWEEP).unwrap();
    let out = root.join("out");
    let o = Command::new(slimdog_tests::bin("slimdog"))
        .arg("sweep")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args(["--emit", "slurm"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let script = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-2\n"), "{script}");
    assert!(script.contains("#SBATCH --cpus-per-task=1\n"), "{script}");
    assert!(
        script.contains("--entry \"$SLURM_ARRAY_TASK_ID\""),
        "{script}"
    );
    // 3 trials of 5 s and one 18 s replay of each of P1 and P3: 51 s x 1 x 3 + 120 s = 273 s
    // -> 5 minutes.
    assert!(script.contains("#SBATCH --time=0-00:05:00\n"), "{script}");

    let array = slurm(
        &sbatch,
        &conf,
        &[
            "--parsable",
            &out.join("sweep.sbatch").display().to_string(),
        ],
    );
    let array_id = array.split(';').next().unwrap().to_string();
    let mut report = Command::new(&sbatch)
        .args([
            "--parsable",
            "--wait",
            &format!("--dependency=afterany:{array_id}"),
            &out.join("sweep-report.sbatch").display().to_string(),
        ])
        .env("SLURM_CONF", &conf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let since = Instant::now();
    let status = loop {
        if let Some(s) = report.try_wait().unwrap() {
            break s;
        }
        if since.elapsed() > Duration::from_secs(1200) {
            let queue = slurm(&squeue, &conf, &[]);
            let _ = slurm(&scancel, &conf, &[&array_id]);
            let _ = report.kill();
            panic!(
                "the array and its report did not end (a hang guard):\n{queue}\n{}",
                logs()
            );
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    let task_out = |i: usize| {
        std::fs::read_to_string(out.join("slurm").join(format!("{array_id}_{i}.out")))
            .unwrap_or_else(|e| format!("(no output of task {i}: {e})"))
    };
    assert!(
        status.success(),
        "the report job failed ({status}):\n{}\n{}\n{}",
        (0..3).map(task_out).collect::<Vec<_>>().join("\n"),
        std::fs::read_dir(out.join("slurm"))
            .unwrap()
            .filter_map(Result::ok)
            .filter(|e| e.file_name().to_string_lossy().contains("report"))
            .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
            .collect::<String>(),
        logs()
    );
    // (run directory, trials: two search trials, and P3 where the experiment has it)
    let names = [
        ("000-reducing-support-weak-seed1", 3),
        ("001-minimum-support-weak-seed1", 3),
        ("002-no-support-weak-seed1", 2),
    ];
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    for (i, &(name, trials)) in names.iter().enumerate() {
        let run = out.join("runs").join(name);
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(s["complete"], true, "{name}: {s}\n{}", task_out(i));
        assert_eq!(s["trials"], trials, "{name}: {s}");
        let csv = std::fs::read_to_string(run.join("trials.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + trials, "{name}: {csv}");
        let record: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("sweep-entry.json")).unwrap())
                .unwrap();
        assert_eq!(record["index"], i);
        // The task's own output names its entry.
        assert!(
            task_out(i).contains(&format!("entry {i} ({name})")),
            "{}",
            task_out(i)
        );
        let best: toml::Table = std::fs::read_to_string(run.join("best.toml"))
            .unwrap()
            .parse()
            .unwrap();
        let p1 = best["p1"]["fitness_pct"].as_float().unwrap();
        assert!(
            md.contains(&format!("{p1:.2}%")),
            "{name}'s P1 in the report: {md}"
        );
    }
    // The runs ran the weak variant of the robot.
    for (name, _) in names {
        let weak = std::fs::read_to_string(out.join("runs").join(name).join("robot.toml")).unwrap();
        let weak: toml::Table = weak.parse().unwrap();
        let torque = weak["servo_model"]["stall_torque_nm"].as_float().unwrap();
        assert!((torque - 3.43 * 0.8).abs() < 1e-12, "{name}: {torque}");
    }
    // Nothing left in the queue.
    assert_eq!(slurm(&squeue, &conf, &["-h"]), "");
    drop((d, ctld, munge));
}
