//! `slimdog run` and `slimdog replay`: the paper's experiment (or one parameter set) end to end.
//! It starts `slimdog-sim` (unless a real robot is on `--serial`), `viewer-bridge`, `optimizer`
//! and `rt-controller` (the binaries built beside this one) on one fresh instance name, follows
//! the trials in the optimizer's journal, and when the optimizer is done stops the others and
//! writes `summary.json` and `trials.csv`. What it was asked is kept in `run.json`, so
//! `slimdog run --resume DIR` continues an interrupted run exactly.

use std::fs::File;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rt_controller::report::{ControllerReport, StopKind};
use serde::{Deserialize, Serialize};
use slimdog_config::{ExperimentConfig, RobotConfig};
use slimdog_optimizer::daemon::BestFile;
use slimdog_optimizer::journal::TrialRecord;

use crate::files::{Lateness, Summary, TrialRow};

/// How often a crashed optimizer is restarted before the run gives up.
const MAX_OPTIMIZER_RESTARTS: u32 = 3;

/// Set by SIGINT, SIGTERM and SIGHUP (a closed terminal is a stop, not a crash).
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

pub(crate) fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe; sigaction with
    // a zeroed struct, an empty mask and no SA_RESTART (a blocked read returns EINTR, so a
    // prompt stops at once).
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
        libc::sigemptyset(&mut action.sa_mask);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaction(sig, &action, std::ptr::null_mut());
        }
    }
}

/// Whether SIGINT, SIGTERM or SIGHUP came (after [`install_signal_handlers`]).
pub(crate) fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Write `bytes` to `path` atomically ([`slimdog_protocol::files::write_atomic`]), the error
/// naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    slimdog_protocol::files::write_atomic(path, bytes)
        .with_context(|| format!("writing {}", path.display()))
}

/// A line from stdin, or `None` when a stop was asked (Ctrl-C) or stdin closed: the prompt
/// waits in 100 ms polls so that a signal ends it at once.
fn read_answer() -> Option<String> {
    loop {
        if STOP.load(Ordering::SeqCst) {
            return None;
        }
        let mut pfd = libc::pollfd {
            fd: 0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: poll on one pollfd we own.
        let ready = unsafe { libc::poll(&mut pfd, 1, 100) };
        if ready > 0 {
            let mut line = String::new();
            return match std::io::stdin().read_line(&mut line) {
                Ok(n) if n > 0 => Some(line),
                _ => None,
            };
        }
    }
}

pub use slimdog_config::Mode;

/// One parameter set run once (`slimdog replay`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FixedRun {
    /// h (mm), kp1, kv1, kp2, kv2.
    pub x: [f64; 5],
    /// The support, cm, or "none" (None: the experiment's final support).
    pub support: Option<String>,
}

/// What `slimdog run` was asked; kept in the run directory as `run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunArgs {
    /// The experiment file (a copy inside the run directory).
    pub experiment: PathBuf,
    /// The robot description (None: the shipped one).
    pub robot: Option<PathBuf>,
    /// The run directory.
    pub out: PathBuf,
    /// Seed override.
    pub seed: Option<u64>,
    /// Search trials override.
    pub trials: Option<u32>,
    /// Trot time override, s.
    pub trot_seconds: Option<f64>,
    /// Skip the Rerun recording.
    pub no_viewer: bool,
    /// Lockstep or real time.
    pub mode: Mode,
    /// A real robot's serial port: no simulator; the operator sets each support height.
    pub serial: Option<String>,
    /// One parameter set instead of the search.
    pub fixed: Option<FixedRun>,
    /// Have the simulator write its ground truth to `ground_truth.csv`.
    pub truth_csv: bool,
    /// Pin the simulator and the controller to CPU 0, the optimizer and the bridge to CPU 1.
    #[serde(default)]
    pub pin: bool,
    /// The simulator runs this firmware ELF in an emulated ATmega2560 instead of its Rust
    /// device model (`slimdog-sim --firmware`); kept, so a resume runs it too.
    #[serde(default)]
    pub firmware: Option<PathBuf>,
    /// How the simulator's link behaves (a Mega's own USB link modelled); kept for a resume.
    #[serde(default)]
    pub sim_link: SimLink,
    /// Run a real robot with the shipped placeholder servo table.
    #[serde(default)]
    pub uncalibrated: bool,
}

/// A real robot (`--serial`) with the shipped placeholder servo table is refused unless
/// `uncalibrated`: every servo at 1500 µs and 636.6 µs/rad with guessed directions and limits
/// would drive a real joint into its stop.
pub(crate) fn refuse_placeholder_servos(
    robot: &RobotConfig,
    serial: Option<&str>,
    uncalibrated: bool,
) -> anyhow::Result<()> {
    let Some(port) = serial else { return Ok(()) };
    let shipped = RobotConfig::embedded_default()?;
    if robot.servos == shipped.servos && !uncalibrated {
        bail!(
            "slimdog: --serial {port}: the robot description's servo table ([[servos]]) is the shipped placeholder (every servo at 1500 µs, 636.6 µs/rad, guessed directions and limits), which would drive a real joint into its stop: calibrate your robot first with `slimdog calibrate --serial {port} --out my-slimdog.toml` (docs/HARDWARE.md, \"3. Calibrate\") and give that file with --robot, or pass --uncalibrated to run with the placeholder anyway"
        );
    }
    if robot.gauge == shipped.gauge {
        eprintln!(
            "slimdog: warning: the gauge's tare and scale (gauge.offset_counts, counts_per_newton) are the shipped placeholders: the fitness will be wrong until they are measured (`slimdog calibrate --serial {port} --only gauge`; docs/HARDWARE.md, \"3. Calibrate\")"
        );
    }
    Ok(())
}

/// How the simulator's serial link behaves: as a pseudo-terminal (the default), or like a
/// genuine Mega's own USB port (real time only): `slimdog-sim --usb-cdc-latency-ms`,
/// `--reset-on-open`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimLink {
    /// Answers released on a USB-CDC flush timer of this period, ms.
    pub usb_cdc_latency_ms: Option<f64>,
    /// The board resets when the port is opened (its bootloader holds it 1.5 s).
    pub reset_on_open: bool,
}

impl SimLink {
    /// The simulator's arguments for it.
    fn args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(ms) = self.usb_cdc_latency_ms {
            args.extend(["--usb-cdc-latency-ms".to_string(), ms.to_string()]);
        }
        if self.reset_on_open {
            args.push("--reset-on-open".to_string());
        }
        args
    }
}

impl RunArgs {
    /// Where `run.json` lives.
    pub fn file(dir: &Path) -> PathBuf {
        dir.join("run.json")
    }

    /// Read the arguments a run directory was started with.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let path = Self::file(dir);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "slimdog: {} is not a run directory (no readable {})",
                dir.display(),
                path.display()
            )
        })?;
        serde_json::from_str(&text)
            .with_context(|| format!("slimdog: {} is damaged", path.display()))
    }

    fn save(&self) -> anyhow::Result<()> {
        let path = Self::file(&self.out);
        write_atomic(
            &path,
            (serde_json::to_string_pretty(self)? + "\n").as_bytes(),
        )
    }
}

pub(crate) struct Proc {
    name: &'static str,
    pub(crate) child: Child,
    log: PathBuf,
}

impl Proc {
    pub(crate) fn name(&self) -> &'static str {
        self.name
    }

    pub(crate) fn tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }

    /// Stop the child (SIGTERM, then SIGKILL after 5 s); its exit status when it could be read.
    pub(crate) fn terminate(&mut self) -> Option<std::process::ExitStatus> {
        if let Some(status) = self.child.try_wait().ok().flatten() {
            return Some(status);
        }
        // SAFETY: kill with a pid we spawned and a standard signal.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            if let Some(status) = self.child.try_wait().ok().flatten() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        self.child.wait().ok()
    }
}

/// A child left running when `run` returns early (an error while starting the others) is
/// stopped, not orphaned.
impl Drop for Proc {
    fn drop(&mut self) {
        self.terminate();
    }
}

pub(crate) fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("slimdog: cannot find its own executable")?;
    let dir = exe
        .parent()
        .context("slimdog: its executable has no directory")?;
    let path = dir.join(name);
    if !path.exists() {
        bail!(
            "slimdog: {} is not built beside {} (build the workspace: cargo build --release)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

/// Which CPU a child runs on with `--pin`: the simulator and the controller, which take turns
/// in lockstep, share CPU 0; the optimizer and the bridge get CPU 1.
fn pinned_cpu(name: &str) -> usize {
    match name {
        "sim" | "controller" => 0,
        _ => 1,
    }
}

/// Start the workspace binary `binary` as the child `name`, its stderr (and stdout, unless
/// `piped`) in `logs`. The child gets SIGTERM when `slimdog` dies, however it dies
/// (`PR_SET_PDEATHSIG`), so no simulator or controller outlives the run.
pub(crate) fn spawn(
    name: &'static str,
    binary: &str,
    args: &[String],
    logs: &Path,
    piped: bool,
    pin: bool,
) -> anyhow::Result<Proc> {
    let log = logs.join(format!("{name}.log"));
    let err = File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let mut cmd = Command::new(sibling(binary)?);
    cmd.args(args).stderr(err);
    let cpu = pin.then(|| pinned_cpu(name));
    // SAFETY: getpid before the fork; between fork and exec the closure only makes
    // async-signal-safe system calls (prctl, signal, setpgid, getppid, sched_setaffinity) with data on its own
    // stack.
    let parent = unsafe { libc::getpid() };
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut cmd, move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGTERM as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // A closed terminal's SIGHUP reaches the whole process group: the children ignore it
            // (an ignored signal stays ignored across exec) and `slimdog`, which takes it as a
            // stop, stops them in order.
            libc::signal(libc::SIGHUP, libc::SIG_IGN);
            // Ctrl-C at the terminal goes to its foreground process group: the children are
            // in a group of their own, so that only `slimdog` gets it and stops them in order
            // (the controller's ramp to standing before the simulator goes).
            if libc::setpgid(0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent died before the prctl: do not start an orphan.
            if libc::getppid() != parent {
                // (No allocation after the fork: a plain errno.)
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            if let Some(cpu) = cpu {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    if piped {
        cmd.stdin(Stdio::piped()).stdout(Stdio::piped());
    } else {
        let out = File::create(logs.join(format!("{name}.out")))?;
        cmd.stdin(Stdio::null()).stdout(out);
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("slimdog: cannot start {binary}"))?;
    // For operators (and the fault tests): which process is which.
    let _ = std::fs::write(
        logs.join(format!("{name}.pid")),
        format!("{}\n", child.id()),
    );
    Ok(Proc { name, child, log })
}

/// The journal's trial records (its first line is the header).
pub fn read_journal(dir: &Path) -> Vec<TrialRecord> {
    let Ok(text) = std::fs::read_to_string(dir.join("journal.jsonl")) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn write_trials_csv(dir: &Path, records: &[TrialRecord]) -> anyhow::Result<()> {
    let rows: Vec<TrialRow> = records.iter().map(TrialRow::from_record).collect();
    write_atomic(
        &dir.join(TrialRow::NAME),
        TrialRow::to_csv(&rows).as_bytes(),
    )
}

/// One line of a run's wear for the operator (wear.csv has each trial's).
fn wear_line(w: &crate::wear::WearTotals) -> String {
    let proxies = format!(
        "{} falls by the attitude estimate, accelerometer peak {:.1} m/s², {} IMU samples saturated, {:.2} s over the gauge's capacity, {} safe stops",
        w.attitude_falls,
        w.accel_peak_m_s2,
        w.imu_saturated_samples,
        w.gauge_over_capacity_s,
        w.safe_stops
    );
    match &w.truth {
        Some(t) => format!(
            "falls {} (in {} of {} trials), impacts {:.0} N·s at the feet and {:.0} N·s elsewhere, servos {:.0} s at their torque limit (sum of 12), {:.0} J of work, {} joint-limit hits; {proxies} (wear.csv)",
            t.falls,
            w.trials_fallen,
            w.trials,
            t.foot_impact_sum_n_s,
            t.link_impact_sum_n_s,
            t.servo_saturated_s.iter().sum::<f64>(),
            t.servo_work_j,
            t.joint_limit_hits
        ),
        None => format!("{proxies} (wear.csv; no ground truth on a real robot)"),
    }
}

fn support_text(m: Option<f64>) -> String {
    m.map_or("none".to_string(), |m| format!("{:.1} cm", m * 100.0))
}

/// Trial lines: a progress bar on a terminal, one line a trial otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u32,
    shown: usize,
    best: f64,
}

impl Progress {
    fn new(total: u32) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(u64::from(total));
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} trials  {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self {
            bar,
            total,
            shown: 0,
            best: f64::NEG_INFINITY,
        }
    }

    fn update(&mut self, records: &[TrialRecord]) {
        for r in records.iter().skip(self.shown) {
            if r.kind == "search" {
                self.best = self.best.max(r.y);
            }
            let best = if self.best.is_finite() {
                format!("  best {:6.2}%", self.best)
            } else {
                String::new()
            };
            let line = format!(
                "trial {:>3}/{} ({}) support {:>7}: fitness {:6.2}%{best}",
                r.trial + 1,
                self.total,
                r.kind,
                support_text(r.support_m),
                r.y,
            );
            match &self.bar {
                Some(bar) => {
                    bar.set_position(u64::from(r.trial + 1));
                    bar.set_message(line);
                }
                None => eprintln!("slimdog: {line}"),
            }
        }
        self.shown = records.len();
    }

    /// Run `f` with the bar out of the way (a prompt).
    fn suspend<T>(&self, f: impl FnOnce() -> T) -> T {
        match &self.bar {
            Some(bar) => bar.suspend(f),
            None => f(),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// A support request of the optimizer's `--confirm-support`, passed to the operator.
fn forward_optimizer_output(
    stdout: ChildStdout,
    mut stdin: ChildStdin,
    out_path: PathBuf,
    prompt: std::sync::mpsc::Sender<(u32, Option<f64>, std::sync::mpsc::Sender<bool>)>,
) {
    let Ok(mut out) = File::create(&out_path) else {
        return;
    };
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { return };
        let request = serde_json::from_str::<serde_json::Value>(&line)
            .ok()
            .and_then(|v| v.get("support_request").cloned());
        match request {
            Some(r) => {
                let trial = r["trial"].as_u64().unwrap_or(0) as u32;
                let support = r["support_cm"].as_f64().map(|cm| cm / 100.0);
                let (tx, rx) = std::sync::mpsc::channel();
                let ok = prompt.send((trial, support, tx)).is_ok() && rx.recv().unwrap_or(false);
                let answer = if ok { "ok\n" } else { "stop\n" };
                if stdin
                    .write_all(answer.as_bytes())
                    .and_then(|()| stdin.flush())
                    .is_err()
                {
                    return;
                }
            }
            None => {
                let _ = writeln!(out, "{line}");
            }
        }
    }
}

/// Which invocation on `dir` this is: 1 for a fresh directory, then 2, 3, ... for each
/// resumption (the first N whose logs/N/ and recording-N.rrd are both free).
fn invocation_number(dir: &Path) -> u32 {
    if !dir.join("logs").exists() {
        return 1;
    }
    (2..)
        .find(|n| {
            !dir.join("logs").join(n.to_string()).exists()
                && !dir.join(format!("recording-{n}.rrd")).exists()
        })
        .unwrap_or(2)
}

/// Whether `dir` holds a finished run (its summary says complete).
pub fn finished(dir: &Path) -> bool {
    // Only `complete` is read: a summary of an older slimdog (other fields, nulls) still says
    // whether its run finished.
    #[derive(Deserialize)]
    struct Complete {
        #[serde(default)]
        complete: bool,
    }
    std::fs::read_to_string(dir.join(Summary::NAME))
        .ok()
        .and_then(|t| serde_json::from_str::<Complete>(&t).ok())
        .is_some_and(|c| c.complete)
}

/// Have `cmd`'s process get SIGTERM when this process dies, however it dies
/// (`PR_SET_PDEATHSIG`), and ignore a closed terminal's SIGHUP (this process stops it).
pub(crate) fn die_with_parent(cmd: &mut Command) {
    // SAFETY: between fork and exec the closure only makes async-signal-safe system calls
    // (prctl, signal) with no allocation.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(cmd, || {
            libc::signal(libc::SIGHUP, libc::SIG_IGN);
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGTERM as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// Run the experiment; returns the process exit code.
pub fn run(args: &RunArgs) -> anyhow::Result<i32> {
    install_signal_handlers();
    let robot = RobotConfig::load_or_default(args.robot.as_deref())?;
    refuse_placeholder_servos(&robot, args.serial.as_deref(), args.uncalibrated)?;
    let experiment = ExperimentConfig::load(&args.experiment, &robot)?;
    let dir = &args.out;
    // The first invocation writes logs/ and recording.rrd; each resumption its own logs/N/ and
    // recording-N.rrd (N = 2, 3, ...), so that nothing of an earlier one is overwritten.
    let invocation = invocation_number(dir);
    let logs = if invocation == 1 {
        dir.join("logs")
    } else {
        dir.join("logs").join(invocation.to_string())
    };
    let recording = if invocation == 1 {
        dir.join("recording.rrd")
    } else {
        dir.join(format!("recording-{invocation}.rrd"))
    };
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    if args.serial.is_some() && args.mode == Mode::Lockstep {
        bail!("slimdog: a real robot runs in real time: --serial needs --mode realtime");
    }
    args.save()?;
    // The wear ledger's session: this invocation, and the trials journaled before it (the
    // simulator stamps its segments with the number; wear.csv matches each trial with its own
    // session's segments).
    crate::wear::note_session(dir, invocation, read_journal(dir).len())?;
    // Each invocation's controller writes its own report: the first into the run directory,
    // a resumption N into logs/N/ (nothing of an earlier invocation is removed).
    let report_path = if invocation == 1 {
        dir.join(ControllerReport::NAME)
    } else {
        logs.join(ControllerReport::NAME)
    };
    // One instance name per run directory, kept for a resume.
    let instance_file = dir.join("instance");
    let instance = match std::fs::read_to_string(&instance_file) {
        Ok(s) if !s.trim().is_empty() => s.trim().to_string(),
        _ => {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() % 1_000_000_000);
            let name = format!("run-{}-{nanos}", std::process::id());
            write_atomic(&instance_file, name.as_bytes())?;
            name
        }
    };
    let seed = args.seed.unwrap_or(experiment.seed);
    let exp = args.experiment.display().to_string();
    let link = dir.join("serial.link");
    let _ = std::fs::remove_file(&link);
    let robot_args: Vec<String> = args
        .robot
        .as_ref()
        .map(|p| vec!["--robot".to_string(), p.display().to_string()])
        .unwrap_or_default();
    let start = Instant::now();
    let mode = args.mode.name().to_string();

    let mut procs: Vec<Proc> = Vec::new();
    // Why the recording was lost, if it was (the bridge's exit).
    let mut bridge_lost: Option<String> = None;
    if args.serial.is_none() {
        let mut sim_args = vec![
            "--mode".into(),
            mode.clone(),
            "--instance".into(),
            instance.clone(),
            "--link-file".into(),
            link.display().to_string(),
            "--seed".into(),
            seed.to_string(),
        ];
        if !experiment.timing.re_stand {
            sim_args.push("--carry-over".into());
        }
        sim_args.extend([
            "--wear-file".into(),
            dir.join(slimdog_protocol::wear::TRUTH_FILE)
                .display()
                .to_string(),
            "--wear-session".into(),
            invocation.to_string(),
        ]);
        if args.truth_csv {
            sim_args.extend([
                "--truth-csv".into(),
                dir.join("ground_truth.csv").display().to_string(),
            ]);
        }
        sim_args.extend(robot_args.clone());
        if let Some(elf) = &args.firmware {
            sim_args.extend(["--firmware".into(), elf.display().to_string()]);
        }
        sim_args.extend(args.sim_link.args());
        procs.push(spawn(
            "sim",
            "slimdog-sim",
            &sim_args,
            &logs,
            false,
            args.pin,
        )?);
        let ready = Instant::now();
        while !link.exists() {
            if let Some(status) = procs[0].child.try_wait()? {
                bail!(
                    "slimdog: slimdog-sim exited ({status}) before its link was up:\n{}",
                    procs[0].tail()
                );
            }
            if ready.elapsed() > Duration::from_secs(30) {
                bail!("slimdog: slimdog-sim did not open its link within 30 s");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    if !args.no_viewer {
        let mut a = vec![
            "--instance".into(),
            instance.clone(),
            "--rrd".into(),
            recording.display().to_string(),
            // One Rerun recording id for the run: the viewer merges the recordings of its
            // resumptions into one.
            "--recording-id".into(),
            instance.clone(),
        ];
        let ready = logs.join("bridge.ready");
        let _ = std::fs::remove_file(&ready);
        a.extend(["--ready-file".into(), ready.display().to_string()]);
        a.extend(robot_args.clone());
        procs.push(spawn(
            "bridge",
            "viewer-bridge",
            &a,
            &logs,
            false,
            args.pin,
        )?);
        // The recording should hold the run from its first tick: wait for the subscriptions.
        let since = Instant::now();
        while !ready.exists() {
            if let Some(p) = procs.last_mut()
                && let Some(status) = p.child.try_wait()?
            {
                if status.code() == Some(slimdog_protocol::exit::RECORDING_LOST) {
                    // The recording cannot be written (a full disk, an unwritable path): the
                    // experiment does not need it.
                    eprintln!(
                        "slimdog: viewer-bridge cannot write the recording ({status}); the run goes on without one. Its last lines:\n{}",
                        p.tail()
                    );
                    bridge_lost = Some(format!("the recording could not be written ({status})"));
                    procs.pop();
                    break;
                }
                bail!(
                    "slimdog: viewer-bridge exited ({status}) before it was ready (--no-viewer runs without it):\n{}",
                    p.tail()
                );
            }
            if since.elapsed() > Duration::from_secs(30) {
                bail!("slimdog: viewer-bridge was not ready within 30 s");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let mut opt_args = vec![
        "--experiment".into(),
        exp.clone(),
        "--instance".into(),
        instance.clone(),
        "--run-dir".into(),
        dir.display().to_string(),
        "--seed".into(),
        seed.to_string(),
    ];
    if let Some(t) = args.trials {
        opt_args.extend(["--trials".into(), t.to_string()]);
    }
    if let Some(t) = args.trot_seconds {
        opt_args.extend(["--trot-seconds".into(), t.to_string()]);
    }
    if let Some(f) = &args.fixed {
        let x: Vec<String> = f.x.iter().map(f64::to_string).collect();
        opt_args.push(format!("--fixed={}", x.join(",")));
        if let Some(s) = &f.support {
            opt_args.extend(["--support".into(), s.clone()]);
        }
    }
    let confirm = args.serial.is_some();
    if confirm {
        opt_args.push("--confirm-support".into());
    }
    opt_args.extend(robot_args.clone());
    let (prompt_tx, prompt_rx) = std::sync::mpsc::channel();
    let start_optimizer = || -> anyhow::Result<Proc> {
        let mut optimizer = spawn(
            "optimizer",
            "optimizer",
            &opt_args,
            &logs,
            confirm,
            args.pin,
        )?;
        if let (Some(stdout), Some(stdin)) =
            (optimizer.child.stdout.take(), optimizer.child.stdin.take())
        {
            let out_path = logs.join("optimizer.out");
            let tx = prompt_tx.clone();
            std::thread::spawn(move || forward_optimizer_output(stdout, stdin, out_path, tx));
        }
        Ok(optimizer)
    };
    procs.push(start_optimizer()?);
    let mut ctl_args = vec![
        "--experiment".into(),
        exp,
        "--instance".into(),
        instance.clone(),
        "--mode".into(),
        mode.clone(),
        "--report".into(),
        report_path.display().to_string(),
    ];
    match &args.serial {
        Some(port) => ctl_args.extend(["--port".into(), port.clone()]),
        None => ctl_args.extend(["--link-file".into(), link.display().to_string()]),
    }
    ctl_args.extend(robot_args);
    procs.push(spawn(
        "controller",
        "rt-controller",
        &ctl_args,
        &logs,
        false,
        args.pin,
    )?);

    let total = match &args.fixed {
        Some(_) => 1,
        None => {
            args.trials.map_or(experiment.trial_count(), |t| {
                t.min(experiment.trial_count())
            }) + u32::from(experiment.evaluation.p3)
        }
    };
    let mut progress = Progress::new(total);
    let mut failure: Option<String> = None;
    let mut optimizer_done = false;
    let mut optimizer_restarts = 0u32;
    // The optimizer refused the directory ("do not retry"): nothing of it is rewritten.
    let mut refused = false;
    loop {
        progress.update(&read_journal(dir));
        if let Ok((trial, support, answer)) = prompt_rx.try_recv() {
            let ok = progress.suspend(|| {
                eprint!(
                    "slimdog: {}set the rope for trial {} to {} (support {}), then press Enter (q to stop): ",
                    if experiment.timing.re_stand {
                        "stand the robot up, "
                    } else {
                        ""
                    },
                    trial + 1,
                    support.map_or("none: unhook it".to_string(), |m| format!(
                        "{:.1} cm above the ground",
                        m * 100.0
                    )),
                    support_text(support)
                );
                read_answer().is_some_and(|line| !line.trim().eq_ignore_ascii_case("q"))
            });
            let _ = answer.send(ok);
            if !ok {
                STOP.store(true, Ordering::SeqCst);
            }
        }
        if STOP.load(Ordering::SeqCst) {
            failure = Some(format!(
                "interrupted: the run directory is resumable with `slimdog run --resume {}`",
                dir.display()
            ));
            break;
        }
        let mut ended = Vec::new();
        for p in procs.iter_mut() {
            if let Some(status) = p.child.try_wait()? {
                ended.push((p.name, status));
            }
        }
        if ended
            .iter()
            .any(|(name, status)| *name == "optimizer" && status.success())
        {
            optimizer_done = true;
            break;
        }
        // The controller stops on the optimizer's Done plan: the optimizer follows.
        ended.retain(|(name, status)| !(*name == "controller" && status.success()));
        if let Some(&(name, status)) = ended.first() {
            let tail = procs
                .iter()
                .find(|p| p.name == name)
                .map(Proc::tail)
                .unwrap_or_default();
            let do_not_retry = status.code() == Some(slimdog_protocol::exit::DO_NOT_RETRY);
            if name == "optimizer" && do_not_retry {
                refused = true;
                failure = Some(format!(
                    "the optimizer refused the run directory (not restarted: it would refuse again); its results (journal, summary, trials, best.toml) were not changed. Its last lines:\n{tail}"
                ));
                break;
            }
            if name == "optimizer" && optimizer_restarts < MAX_OPTIMIZER_RESTARTS {
                // Its journal holds every told trial, and the controller answers a re-planned
                // trial with the summary it sent before: a restart loses nothing.
                optimizer_restarts += 1;
                progress.suspend(|| {
                    eprintln!(
                        "slimdog: the optimizer exited ({status}); restarting it from its journal ({optimizer_restarts} of {MAX_OPTIMIZER_RESTARTS}). Its last lines:\n{tail}"
                    )
                });
                let old_log = logs.join(format!("optimizer.{optimizer_restarts}.log"));
                let _ = std::fs::rename(logs.join("optimizer.log"), old_log);
                procs.retain(|p| p.name != "optimizer");
                procs.push(start_optimizer()?);
                continue;
            }
            if name == "bridge" {
                // The recording is for people to watch; the experiment does not need it.
                progress.suspend(|| {
                    eprintln!(
                        "slimdog: viewer-bridge exited ({status}); the run goes on without a recording from here. Its last lines:\n{tail}"
                    )
                });
                bridge_lost = Some(
                    if status.code() == Some(slimdog_protocol::exit::RECORDING_LOST) {
                        format!("the recording could not be written ({status})")
                    } else {
                        status.to_string()
                    },
                );
                procs.retain(|p| p.name != "bridge");
                continue;
            }
            let mut text = format!("{name} exited ({status}); the last lines of its log:\n{tail}");
            if name == "sim" {
                // The controller notices the silent link and makes its safe stop: wait for it.
                let limit = Duration::from_secs_f64(robot.controller.lockstep_timeout_s + 2.0);
                let wait = Instant::now();
                while wait.elapsed() < limit {
                    if let Some(c) = procs.iter_mut().find(|p| p.name == "controller")
                        && c.child.try_wait()?.is_some()
                    {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                if let Ok(r) = ControllerReport::load(&report_path)
                    && r.stop == StopKind::SafeStop
                {
                    text.push_str(&format!(
                        "\nthe controller made a safe stop: {}",
                        r.safe_stop_reason.as_deref().unwrap_or("(no reason given)")
                    ));
                }
            }
            failure = Some(text);
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if optimizer_done {
        // Let the controller take the Done plan and stop on its own.
        let wait = Instant::now();
        while wait.elapsed() < Duration::from_secs(10) {
            if let Some(c) = procs.iter_mut().find(|p| p.name == "controller")
                && c.child.try_wait()?.is_some()
            {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    for p in procs.iter_mut().rev() {
        let status = p.terminate();
        // The bridge's last flush (on SIGTERM) may find the recording unwritable too.
        if p.name == "bridge"
            && let Some(status) = status
            && status.code() == Some(slimdog_protocol::exit::RECORDING_LOST)
        {
            progress.suspend(|| {
                eprintln!(
                    "slimdog: viewer-bridge could not write the recording ({status}). Its last lines:\n{}",
                    p.tail()
                )
            });
            bridge_lost = Some(status.to_string());
        }
    }
    // A child killed hard leaves its iceoryx2 node behind; clear what dead processes left.
    // (After the children, as iceoryx2's node may install its own signal handling; quietly, as
    // iceoryx2's notice that it runs on its default config would end the output.)
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if let Ok(node) =
        iceoryx2::prelude::NodeBuilder::new().create::<iceoryx2::prelude::ipc::Service>()
    {
        let cleaned = slimdog_protocol::shm::cleanup_dead_nodes(&node);
        if cleaned > 0 {
            progress.suspend(|| {
                eprintln!(
                    "slimdog: cleaned the shared-memory resources of {cleaned} dead processes"
                )
            });
        }
    }
    let records = read_journal(dir);
    progress.update(&records);
    progress.finish();
    if refused {
        let f = failure.unwrap_or_default();
        eprintln!("slimdog: {f}");
        return Ok(1);
    }
    let wall_s = start.elapsed().as_secs_f64();
    write_trials_csv(dir, &records)?;
    // The wear ledger: a damaged ground-truth line is said, and the run's other files are
    // still written.
    let wear = match crate::wear::write(dir, &records) {
        Ok(t) => Some(t),
        Err(e) => {
            progress.suspend(|| eprintln!("slimdog: the wear ledger: {e:#}"));
            None
        }
    };
    let report = ControllerReport::load(&report_path);
    if let Err(e) = &report
        && args.serial.is_none()
    {
        progress.suspend(|| eprintln!("slimdog: no controller report: {e}"));
    }
    let report = report.ok();
    let ticks = report.as_ref().map_or(0, |r| r.ticks);
    let simulated_s = ticks as f64 * robot.controller.period_s();
    // The optimizer's result: best.toml (absent until the run is done).
    let best = BestFile::load(&dir.join(BestFile::NAME)).ok();
    let summary = Summary {
        experiment: experiment.name.clone(),
        seed,
        mode: args.mode,
        serial: args.serial.clone(),
        pinned: args.pin,
        fixed: args.fixed.clone(),
        instance: instance.clone(),
        trials: records.len(),
        best_fitness_pct: best.as_ref().map(|b| b.p1.fitness_pct),
        best_params: best.as_ref().map(|b| b.p1.clone()),
        p1: best.as_ref().map(|b| b.p1.clone()),
        p2: best.as_ref().map(|b| b.p2.clone()),
        p3: best.as_ref().and_then(|b| b.p3.clone()),
        wall_s,
        simulated_s,
        realtime_factor: if wall_s > 0.0 {
            simulated_s / wall_s
        } else {
            0.0
        },
        control_ticks: ticks,
        overruns: report.as_ref().map_or(0, |r| r.overruns),
        stale_ticks: report.as_ref().map_or(0, |r| r.stale_ticks),
        safe_stops: report.as_ref().map_or(0, |r| r.safe_stops),
        safe_stop_reason: report.as_ref().and_then(|r| r.safe_stop_reason.clone()),
        lateness_us: report
            .as_ref()
            .map_or_else(Lateness::default, |r| Lateness {
                p50: r.lateness_us[0],
                p99: r.lateness_us[1],
                max: r.lateness_us[3],
            }),
        optimizer_restarts,
        repeated_summaries: report.as_ref().map_or(0, |r| r.repeated_summaries),
        recording_lost: bridge_lost,
        wear,
        complete: failure.is_none() && optimizer_done,
        error: failure.clone(),
    };
    summary.write(dir)?;
    match failure {
        Some(f) => {
            eprintln!("slimdog: {f}");
            Ok(if STOP.load(Ordering::SeqCst) { 130 } else { 1 })
        }
        None => {
            eprintln!(
                "slimdog: done: {} trials, best fitness {:.2}%, {:.0} s simulated in {:.1} s ({:.1}x real time); results in {}",
                records.len(),
                summary.best_fitness_pct.unwrap_or(f64::NAN),
                simulated_s,
                wall_s,
                simulated_s / wall_s.max(1e-9),
                dir.display()
            );
            if let Some(w) = &summary.wear {
                eprintln!("slimdog: wear: {}", wear_line(w));
            }
            Ok(0)
        }
    }
}
