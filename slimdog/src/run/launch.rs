//! Starting the child processes of a run: the simulator, the viewer bridge, the optimizer and
//! the controller ([`Proc`], [`spawn`]; also used by `drive` and `sweep`), each with the
//! arguments of its invocation, their command lines built by [`crate::child::ChildCommand`].

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use slimdog_rundir::RunDir;
use slimdog_rundir::run_args::SimLink;

use super::Invocation;
use super::operator::{Prompt, forward_optimizer_output};
use crate::child::ChildCommand;

/// The simulator's arguments for its link.
fn sim_link_args(link: &SimLink) -> Vec<String> {
    let mut args = Vec::new();
    if let Some(ms) = link.usb_cdc_latency_ms {
        args.extend(["--usb-cdc-latency-ms".to_string(), ms.to_string()]);
    }
    if link.reset_on_open {
        args.push("--reset-on-open".to_string());
    }
    args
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
    // Its own process group (Ctrl-C reaches only `slimdog`, which stops the children in
    // order), SIGHUP ignored, no orphan started: see `ChildCommand`.
    let mut child = ChildCommand::of(binary)?
        .stderr_to(&log)?
        .dies_with_parent()
        .own_group()
        .pin(pin.then(|| pinned_cpu(name)));
    if !piped {
        child = child.stdout_to(&logs.join(format!("{name}.out")))?;
    }
    let mut cmd = child.command();
    cmd.args(args);
    if piped {
        cmd.stdin(Stdio::piped()).stdout(Stdio::piped());
    } else {
        cmd.stdin(Stdio::null());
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

/// Where the controller finds the robot.
#[derive(Debug, Clone, Copy)]
pub(crate) enum RobotLink<'a> {
    /// A real robot's serial port.
    Port(&'a str),
    /// The simulator's link file (the pty it serves).
    Sim(&'a Path),
}

/// The controller's command line (`rt-controller`), the one `slimdog run` and `slimdog drive`
/// start: the experiment file, the iceoryx2 instance, the pacing (`lockstep` or `realtime`),
/// where its report goes, the robot's link, and the robot description's arguments.
pub(crate) fn controller_args(
    experiment: &str,
    instance: &str,
    mode: &str,
    report: &Path,
    link: RobotLink<'_>,
    robot_args: &[String],
) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "--experiment".into(),
        experiment.into(),
        "--instance".into(),
        instance.into(),
        "--mode".into(),
        mode.into(),
        "--report".into(),
        report.display().to_string(),
    ];
    match link {
        RobotLink::Port(port) => a.extend(["--port".into(), port.into()]),
        RobotLink::Sim(file) => a.extend(["--link-file".into(), file.display().to_string()]),
    }
    a.extend(robot_args.iter().cloned());
    a
}

/// The simulator's command line that every start shares: its pacing, the link file it writes,
/// and the robot description's arguments (`slimdog drive` starts it with these alone).
pub(crate) fn sim_base_args(mode: &str, link: &Path, robot_args: &[String]) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "--mode".into(),
        mode.into(),
        "--link-file".into(),
        link.display().to_string(),
    ];
    a.extend(robot_args.iter().cloned());
    a
}

/// The simulator's arguments for this invocation.
fn sim_args(inv: &Invocation) -> Vec<String> {
    let args = inv.args;
    let mut sim_args = sim_base_args(&inv.mode, &inv.link, &inv.robot_args);
    sim_args.extend([
        "--instance".into(),
        inv.instance.clone(),
        "--seed".into(),
        inv.seed.to_string(),
    ]);
    if !inv.experiment.timing.re_stand {
        sim_args.push("--carry-over".into());
    }
    sim_args.extend([
        "--wear-file".into(),
        RunDir::new(inv.dir).wear_truth().display().to_string(),
        "--wear-session".into(),
        inv.invocation.to_string(),
    ]);
    if args.truth_csv {
        sim_args.extend([
            "--truth-csv".into(),
            RunDir::new(inv.dir).ground_truth().display().to_string(),
        ]);
    }
    if let Some(elf) = &args.firmware {
        sim_args.extend(["--firmware".into(), elf.display().to_string()]);
    }
    if args.physics != slimdog_config::Physics::Rapier {
        sim_args.extend(["--physics".into(), args.physics.name().into()]);
    }
    sim_args.extend(sim_link_args(&args.sim_link));
    sim_args
}

/// Start the simulator (into `procs`) and wait until its link is up.
pub(super) fn start_sim(procs: &mut Vec<Proc>, inv: &Invocation) -> anyhow::Result<()> {
    procs.push(spawn(
        "sim",
        "slimdog-sim",
        &sim_args(inv),
        &inv.logs,
        false,
        inv.args.pin,
    )?);
    let ready = Instant::now();
    while !inv.link.exists() {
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
    Ok(())
}

/// Start the viewer bridge (into `procs`) and wait until it is subscribed, so that the
/// recording holds the run from its first tick. Why the recording was lost, when the bridge
/// cannot write it (then the run goes on without the bridge).
pub(super) fn start_bridge(
    procs: &mut Vec<Proc>,
    inv: &Invocation,
) -> anyhow::Result<Option<String>> {
    let mut a = vec![
        "--instance".into(),
        inv.instance.clone(),
        "--rrd".into(),
        inv.recording.display().to_string(),
        // One Rerun recording id for the run: the viewer merges the recordings of its
        // resumptions into one.
        "--recording-id".into(),
        inv.instance.clone(),
    ];
    let ready = inv.logs.join("bridge.ready");
    let _ = std::fs::remove_file(&ready);
    a.extend(["--ready-file".into(), ready.display().to_string()]);
    a.extend(inv.robot_args.clone());
    procs.push(spawn(
        "bridge",
        "viewer-bridge",
        &a,
        &inv.logs,
        false,
        inv.args.pin,
    )?);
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
                let lost = Some(format!("the recording could not be written ({status})"));
                procs.pop();
                return Ok(lost);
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
    Ok(None)
}

/// How the optimizer is started, first and after a crash: its arguments, and where its
/// support requests go (with `--confirm-support`, for a real robot).
pub(super) struct Optimizer {
    args: Vec<String>,
    logs: PathBuf,
    confirm: bool,
    pin: bool,
    prompts: Sender<Prompt>,
}

impl Optimizer {
    pub(super) fn new(inv: &Invocation, prompts: Sender<Prompt>) -> Self {
        let args = inv.args;
        let mut opt_args = vec![
            "--experiment".into(),
            inv.exp.clone(),
            "--instance".into(),
            inv.instance.clone(),
            "--run-dir".into(),
            inv.dir.display().to_string(),
            "--seed".into(),
            inv.seed.to_string(),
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
        opt_args.extend(inv.robot_args.clone());
        Self {
            args: opt_args,
            logs: inv.logs.clone(),
            confirm,
            pin: args.pin,
            prompts,
        }
    }

    /// Start the optimizer; its support requests (if it is piped) go to the prompt channel.
    pub(super) fn start(&self) -> anyhow::Result<Proc> {
        let mut optimizer = spawn(
            "optimizer",
            "optimizer",
            &self.args,
            &self.logs,
            self.confirm,
            self.pin,
        )?;
        if let (Some(stdout), Some(stdin)) =
            (optimizer.child.stdout.take(), optimizer.child.stdin.take())
        {
            let out_path = self.logs.join("optimizer.out");
            let tx = self.prompts.clone();
            std::thread::spawn(move || forward_optimizer_output(stdout, stdin, out_path, tx));
        }
        Ok(optimizer)
    }
}

/// Start the controller, on the simulator's link or the real robot's port.
pub(super) fn start_controller(inv: &Invocation) -> anyhow::Result<Proc> {
    let args = inv.args;
    let link = match &args.serial {
        Some(port) => RobotLink::Port(port),
        None => RobotLink::Sim(&inv.link),
    };
    let ctl_args = controller_args(
        &inv.exp,
        &inv.instance,
        &inv.mode,
        &inv.report_path,
        link,
        &inv.robot_args,
    );
    spawn(
        "controller",
        "rt-controller",
        &ctl_args,
        &inv.logs,
        false,
        args.pin,
    )
}
