//! Watching a run's children until the optimizer is done: the trial lines, the operator's
//! prompt for the support heights (a real robot), restarting a crashed optimizer, going on
//! without a lost viewer bridge, and saying why a run failed.

use std::process::ExitStatus;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use slimdog_rundir::controller_report::{ControllerReport, StopKind};

use super::launch::{Optimizer, Proc};
use super::operator::{Prompt, read_answer};
use super::progress::{Progress, support_text};
use super::signal::{request_stop, stop_requested};
use super::{Invocation, read_journal};

/// How often a crashed optimizer is restarted before the run gives up.
const MAX_OPTIMIZER_RESTARTS: u32 = 3;

/// How the watch ended.
pub(super) struct Outcome {
    /// Why the run did not complete.
    pub(super) failure: Option<String>,
    /// The optimizer exited successfully: it is done.
    pub(super) optimizer_done: bool,
    pub(super) optimizer_restarts: u32,
    /// The optimizer refused the directory ("do not retry"): nothing of it is rewritten.
    pub(super) refused: bool,
    /// Why the recording was lost, if it was (the bridge's exit).
    pub(super) bridge_lost: Option<String>,
}

/// What the watch does after looking at the children.
enum Flow {
    /// Look again after a pause.
    Wait,
    /// Look again at once (a child was restarted or let go).
    Again,
    /// Stop watching.
    Stop,
}

/// The children that exited since the last look, with their exit status.
fn ended(procs: &mut [Proc]) -> anyhow::Result<Vec<(&'static str, ExitStatus)>> {
    let mut ended = Vec::new();
    for p in procs.iter_mut() {
        if let Some(status) = p.child.try_wait()? {
            ended.push((p.name(), status));
        }
    }
    Ok(ended)
}

/// Wait up to `limit` for the controller to exit (on the optimizer's Done plan, or with its
/// safe stop on a silent link).
pub(super) fn wait_for_controller(procs: &mut [Proc], limit: Duration) -> anyhow::Result<()> {
    let wait = Instant::now();
    while wait.elapsed() < limit {
        if let Some(c) = procs.iter_mut().find(|p| p.name() == "controller")
            && c.child.try_wait()?.is_some()
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// The watch over one invocation's children.
pub(super) struct Supervisor<'a> {
    pub(super) inv: &'a Invocation<'a>,
    pub(super) prompts: Receiver<Prompt>,
    pub(super) optimizer: Optimizer,
}

impl Supervisor<'_> {
    /// Follow the journal and the children until the optimizer is done, a child fails, or a
    /// stop is asked.
    pub(super) fn watch(
        &self,
        procs: &mut Vec<Proc>,
        progress: &mut Progress,
        bridge_lost: Option<String>,
    ) -> anyhow::Result<Outcome> {
        let mut out = Outcome {
            failure: None,
            optimizer_done: false,
            optimizer_restarts: 0,
            refused: false,
            bridge_lost,
        };
        loop {
            if let Ok(records) = read_journal(self.inv.dir) {
                progress.update(&records);
            }
            if let Ok(request) = self.prompts.try_recv() {
                self.ask_operator(progress, request);
            }
            if stop_requested() {
                out.failure = Some(format!(
                    "interrupted: the run directory is resumable with `slimdog run --resume {}`",
                    self.inv.dir.display()
                ));
                break;
            }
            let ended = ended(procs)?;
            match self.on_ended(procs, progress, &mut out, ended)? {
                Flow::Stop => break,
                Flow::Again => continue,
                Flow::Wait => {}
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        Ok(out)
    }

    /// Ask the operator to set the rope for a trial; `q` (or a stop) stops the run.
    fn ask_operator(&self, progress: &Progress, (trial, support, answer): Prompt) {
        let re_stand = self.inv.experiment.timing.re_stand;
        let ok = progress.suspend(|| {
            eprint!(
                "slimdog: {}set the rope for trial {} to {} (support {}), then press Enter (q to stop): ",
                if re_stand { "stand the robot up, " } else { "" },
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
            request_stop();
        }
    }

    /// What the children that exited mean for the run.
    fn on_ended(
        &self,
        procs: &mut Vec<Proc>,
        progress: &Progress,
        out: &mut Outcome,
        mut ended: Vec<(&'static str, ExitStatus)>,
    ) -> anyhow::Result<Flow> {
        if ended
            .iter()
            .any(|(name, status)| *name == "optimizer" && status.success())
        {
            out.optimizer_done = true;
            return Ok(Flow::Stop);
        }
        // The controller stops on the optimizer's Done plan: the optimizer follows.
        ended.retain(|(name, status)| !(*name == "controller" && status.success()));
        let Some(&(name, status)) = ended.first() else {
            return Ok(Flow::Wait);
        };
        let tail = procs
            .iter()
            .find(|p| p.name() == name)
            .map(Proc::tail)
            .unwrap_or_default();
        let do_not_retry = status.code() == Some(slimdog_protocol::exit::DO_NOT_RETRY);
        if name == "optimizer" && do_not_retry {
            out.refused = true;
            out.failure = Some(format!(
                "the optimizer refused the run directory (not restarted: it would refuse again); its results (journal, summary, trials, best.toml) were not changed. Its last lines:\n{tail}"
            ));
            return Ok(Flow::Stop);
        }
        if name == "optimizer" && out.optimizer_restarts < MAX_OPTIMIZER_RESTARTS {
            self.restart_optimizer(procs, progress, out, status, &tail)?;
            return Ok(Flow::Again);
        }
        if name == "bridge" {
            // The recording is for people to watch; the experiment does not need it.
            progress.suspend(|| {
                eprintln!(
                    "slimdog: viewer-bridge exited ({status}); the run goes on without a recording from here. Its last lines:\n{tail}"
                )
            });
            out.bridge_lost = Some(
                if status.code() == Some(slimdog_protocol::exit::RECORDING_LOST) {
                    format!("the recording could not be written ({status})")
                } else {
                    status.to_string()
                },
            );
            procs.retain(|p| p.name() != "bridge");
            return Ok(Flow::Again);
        }
        out.failure = Some(self.failure_text(procs, name, status, &tail)?);
        Ok(Flow::Stop)
    }

    /// Restart a crashed optimizer. Its journal holds every told trial, and the controller
    /// answers a re-planned trial with the summary it sent before: a restart loses nothing.
    fn restart_optimizer(
        &self,
        procs: &mut Vec<Proc>,
        progress: &Progress,
        out: &mut Outcome,
        status: ExitStatus,
        tail: &str,
    ) -> anyhow::Result<()> {
        out.optimizer_restarts += 1;
        let optimizer_restarts = out.optimizer_restarts;
        progress.suspend(|| {
            eprintln!(
                "slimdog: the optimizer exited ({status}); restarting it from its journal ({optimizer_restarts} of {MAX_OPTIMIZER_RESTARTS}). Its last lines:\n{tail}"
            )
        });
        let logs = &self.inv.logs;
        let old_log = logs.join(format!("optimizer.{optimizer_restarts}.log"));
        let _ = std::fs::rename(logs.join("optimizer.log"), old_log);
        procs.retain(|p| p.name() != "optimizer");
        procs.push(self.optimizer.start()?);
        Ok(())
    }

    /// Why the run failed when the child `name` exited; after the simulator, the
    /// controller's safe stop too.
    fn failure_text(
        &self,
        procs: &mut [Proc],
        name: &str,
        status: ExitStatus,
        tail: &str,
    ) -> anyhow::Result<String> {
        let mut text = format!("{name} exited ({status}); the last lines of its log:\n{tail}");
        if name == "sim" {
            // The controller notices the silent link and makes its safe stop: wait for it.
            let timeout_s = self.inv.robot.controller.lockstep_timeout_s;
            wait_for_controller(procs, Duration::from_secs_f64(timeout_s + 2.0))?;
            if let Ok(r) = ControllerReport::load(&self.inv.report_path)
                && r.stop == StopKind::SafeStop
            {
                text.push_str(&format!(
                    "\nthe controller made a safe stop: {}",
                    r.safe_stop_reason.as_deref().unwrap_or("(no reason given)")
                ));
            }
        }
        Ok(text)
    }
}
