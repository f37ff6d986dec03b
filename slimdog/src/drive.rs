//! `slimdog drive`: the operator's console. One parameter set trots in real time on the
//! simulator (or a robot on `--serial`), with a live terminal view of what the controller
//! publishes and keys to stand, trot again, stop, and move the five parameters within the
//! experiment's bounds (Table 1). The console is the controller's plan source: it sends
//! `PlanKind::Drive` plans (a change of parameters goes to the running trial in place) and
//! `PlanKind::Stand`, and `Done` for the stop (ramp to standing, hold, servos off).

use slimdog_rundir::RunDir;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use slimdog_config::{ExperimentConfig, RobotConfig};
use slimdog_protocol::PARAMS;
use slimdog_protocol::shm::{
    ControlState, EpisodeSummary, PARAM_COUNT, PlanKind, ServiceKind, StallCause, Telemetry,
    TrialEnd, TrialPhase, TrialPlan, open_service,
};
use slimdog_rundir::controller_report::ControllerReport;

use crate::run::{Proc, RobotLink, controller_args, sim_base_args, spawn};
use crate::term::{RawTerminal, read_keys};

/// What `slimdog drive` was asked.
#[derive(Debug, Clone)]
pub struct DriveArgs {
    /// A robot's serial port (no simulator).
    pub serial: Option<String>,
    /// A best.toml to take the parameters from.
    pub best: Option<PathBuf>,
    /// Which of its sets (p1, p2, p3).
    pub which: String,
    /// Or the parameters themselves.
    pub params: Option<Vec<f64>>,
    /// Support height, m (`None`: no rope).
    pub support_m: Option<f64>,
    /// The robot description.
    pub robot: Option<PathBuf>,
    /// Drive a real robot with the shipped placeholder servo table.
    pub uncalibrated: bool,
}

/// One key press moves the selected parameter by this share of its range.
const STEP_SHARE: f64 = 0.05;

/// The view is redrawn this often.
const FRAME: Duration = Duration::from_millis(100);

fn initial_params(
    args: &DriveArgs,
    exp: &ExperimentConfig,
) -> anyhow::Result<([f64; PARAM_COUNT], String)> {
    if let Some(p) = &args.params {
        let x: [f64; PARAM_COUNT] = p.as_slice().try_into().map_err(|_| {
            anyhow::anyhow!(
                "slimdog drive: --params takes five numbers (h mm, kp1, kv1, kp2, kv2), got {}",
                p.len()
            )
        })?;
        return Ok((x, "--params".to_string()));
    }
    if let Some(best) = &args.best {
        let file = slimdog_rundir::BestFile::load(best)?;
        let m = file.get(&args.which).with_context(|| {
            format!("slimdog drive: {} has no [{}]", best.display(), args.which)
        })?;
        return Ok((
            m.x(),
            format!("{} [{}] (trial {})", best.display(), args.which, m.trial),
        ));
    }
    let b = exp.bounds.as_array();
    let mut x = [0.0; PARAM_COUNT];
    for (xi, [lo, hi]) in x.iter_mut().zip(b) {
        *xi = 0.5 * (lo + hi);
    }
    Ok((x, "the centre of the bounds".to_string()))
}

struct Console {
    x: [f64; PARAM_COUNT],
    bounds: [[f64; 2]; PARAM_COUNT],
    selected: usize,
    trial: u32,
    run_id: u64,
    support_m: Option<f64>,
    plan_max_s: f64,
    settle_s: f64,
    message: String,
}

impl Console {
    fn plan(&self, kind: PlanKind) -> TrialPlan {
        TrialPlan {
            trial: self.trial,
            kind: kind as u32,
            run_id: self.run_id,
            params: self.x,
            support_height_m: self.support_m.unwrap_or(0.0),
            has_support: u8::from(self.support_m.is_some()),
            reserved: [0; 7],
            settle_s: self.settle_s,
            trot_s: self.plan_max_s,
            rest_s: 0.0,
        }
    }

    fn nudge(&mut self, up: bool) {
        let [lo, hi] = self.bounds[self.selected];
        let step = STEP_SHARE * (hi - lo);
        let v = self.x[self.selected] + if up { step } else { -step };
        self.x[self.selected] = v.clamp(lo, hi);
    }
}

fn view(c: &Console, t: Option<&Telemetry>, last: Option<&EpisodeSummary>, source: &str) -> String {
    let mut s = String::with_capacity(2048);
    s.push_str("\x1b[H\x1b[2J\x1b[?25l");
    s.push_str("slimdog drive: live console\r\n\r\n");
    match t {
        Some(t) => {
            let state = match ControlState::from_code(t.control_state) {
                Some(ControlState::Running) => "running",
                Some(ControlState::Holding) => "holding",
                Some(ControlState::Stopping) => "stopping",
                Some(ControlState::Limp) => "limp",
                None => "?",
            };
            let phase = match TrialPhase::from_code(t.trial_phase) {
                Some(TrialPhase::Idle) => "standing",
                Some(TrialPhase::Settle) => "settle",
                Some(TrialPhase::Trot) => "trot",
                Some(TrialPhase::Rest) => "rest",
                Some(TrialPhase::SafeStop) => "safe stop",
                None => "?",
            };
            let cause = StallCause::from_code(t.stall_cause).map_or("?", StallCause::name);
            s.push_str(&format!(
                "state  {state}   phase {phase}   trial {}   tick {}\r\n",
                t.trial, t.tick
            ));
            s.push_str(&format!(
                "attitude  roll {:+6.2} deg   pitch {:+6.2} deg\r\n",
                f64::from(t.roll_rad).to_degrees(),
                f64::from(t.pitch_rad).to_degrees()
            ));
            s.push_str(&format!(
                "rope force  {:6.2} N   servos {}\r\n",
                t.gauge_force_n,
                if t.servos_enabled == 1 { "on" } else { "off" }
            ));
            s.push_str(&format!(
                "round trip  {:5} us   lateness {:5} us   stale ticks {}   holds {} (last cause: {cause})\r\n",
                t.round_trip_us, t.lateness_us, t.stale_total, t.holds_total
            ));
        }
        None => s.push_str("state  waiting for the controller's telemetry ...\r\n\r\n\r\n\r\n"),
    }
    s.push_str(&format!(
        "\r\nparameters (from {source}), support {}\r\n",
        c.support_m
            .map_or("none".to_string(), |m| format!("{:.1} cm", m * 100.0))
    ));
    for (i, (spec, [lo, hi])) in PARAMS.iter().zip(c.bounds).enumerate() {
        let (name, unit) = (spec.symbol, spec.unit);
        s.push_str(&format!(
            "{} {}  {name:<4} {:9.4} {unit:<10} [{lo}, {hi}]\r\n",
            if i == c.selected { ">" } else { " " },
            i + 1,
            c.x[i]
        ));
    }
    if let Some(l) = last {
        let end = TrialEnd::from_code(l.end_reason).map_or("?", TrialEnd::name);
        s.push_str(&format!(
            "\r\nlast trial {}: {end}, fitness {:.2}% over {} gauge samples\r\n",
            l.trial, l.fitness_pct, l.gauge_samples
        ));
    }
    s.push_str(&format!(
        "\r\nkeys: 1-5 select, +/- change, s stand, t trot, x stop (stand, servos off), q quit\r\n{}\r\n",
        c.message
    ));
    s
}

/// Run the console; the exit status.
pub fn drive(args: &DriveArgs) -> anyhow::Result<i32> {
    let robot = match &args.robot {
        Some(p) => RobotConfig::load(p)?,
        None => RobotConfig::embedded_default()?,
    };
    crate::run::refuse_placeholder_servos(&robot, args.serial.as_deref(), args.uncalibrated)?;
    let text = slimdog_config::embedded_experiment_text("reducing-support")
        .context("slimdog drive: the shipped reducing-support experiment is missing")?;
    let exp = ExperimentConfig::embedded("reducing-support", &robot)
        .context("slimdog drive: the shipped reducing-support experiment is missing")??;
    let (x, source) = initial_params(args, &exp)?;
    refuse_out_of_bounds(args, &robot, &exp, &x)?;
    let dir = std::env::temp_dir().join(format!("slimdog-drive-{}", std::process::id()));
    std::fs::create_dir_all(RunDir::new(&dir).logs())
        .with_context(|| format!("creating {}", dir.display()))?;
    let instance = format!("drive-{}", std::process::id());
    let experiment = RunDir::new(&dir).experiment();
    std::fs::write(&experiment, text)?;
    let mut procs = start_chain(args, &dir, &instance, &experiment)?;
    let status = console(
        &instance,
        Console {
            x,
            bounds: exp.bounds.as_array(),
            selected: 0,
            trial: 0,
            run_id: std::process::id().into(),
            support_m: args.support_m,
            plan_max_s: robot.controller.plan_max_s,
            settle_s: exp.timing.settle_s,
            message: String::new(),
        },
        &source,
        &mut procs,
    );
    let report = ControllerReport::load(&RunDir::new(&dir).controller_report());
    let tail = procs
        .iter()
        .find(|p| p.name() == "controller")
        .map(Proc::tail)
        .unwrap_or_default();
    for p in procs.iter_mut().rev() {
        p.terminate();
    }
    let code = status?;
    tell_how_it_stopped(&report, &tail);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(code)
}

/// An error when the parameters are outside the bounds (Table 1) or the support is not
/// between 0 and the robot's extended height.
fn refuse_out_of_bounds(
    args: &DriveArgs,
    robot: &RobotConfig,
    exp: &ExperimentConfig,
    x: &[f64; PARAM_COUNT],
) -> anyhow::Result<()> {
    if !exp.bounds.contains(x) {
        bail!(
            "slimdog drive: the parameters {x:?} are outside the bounds {:?} (Table 1)",
            exp.bounds.as_array()
        );
    }
    if let Some(m) = args.support_m
        && !(m.is_finite() && (0.0..=robot.robot.extended_height_m).contains(&m))
    {
        bail!(
            "slimdog drive: --support {} cm is not between 0 and the robot's extended height ({} cm)",
            m * 100.0,
            robot.robot.extended_height_m * 100.0
        );
    }
    Ok(())
}

/// Start the chain in the scratch directory `dir`: the real-time simulator (unless a robot's
/// port was given) and the controller on `experiment`; the processes, in start order.
fn start_chain(
    args: &DriveArgs,
    dir: &std::path::Path,
    instance: &str,
    experiment: &std::path::Path,
) -> anyhow::Result<Vec<Proc>> {
    let robot_args: Vec<String> = args
        .robot
        .as_ref()
        .map(|p| vec!["--robot".to_string(), p.display().to_string()])
        .unwrap_or_default();
    let link = RunDir::new(dir).serial_link();
    let mut procs: Vec<Proc> = Vec::new();
    let robot_link = match &args.serial {
        Some(port) => RobotLink::Port(port),
        None => {
            procs.push(spawn(
                "sim",
                "slimdog-sim",
                &sim_base_args("realtime", &link, &robot_args),
                &RunDir::new(dir).logs(),
                false,
                false,
            )?);
            RobotLink::Sim(&link)
        }
    };
    let ctl_args = controller_args(
        &experiment.display().to_string(),
        instance,
        "realtime",
        &RunDir::new(dir).controller_report(),
        robot_link,
        &robot_args,
    );
    procs.push(spawn(
        "controller",
        "rt-controller",
        &ctl_args,
        &RunDir::new(dir).logs(),
        false,
        false,
    )?);
    Ok(procs)
}

/// Print how the controller stopped, from its report (and the controller's log tail when it
/// left none).
fn tell_how_it_stopped<E: std::fmt::Display>(report: &Result<ControllerReport, E>, tail: &str) {
    match report {
        Ok(r) => println!(
            "slimdog drive: the controller stopped ({}){}; servos {}",
            serde_json::to_value(r.stop)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            r.safe_stop_reason
                .as_deref()
                .map_or(String::new(), |s| format!(": {s}")),
            if r.servos_disabled { "off" } else { "on" }
        ),
        Err(e) => {
            println!(
                "slimdog drive: the controller stopped without a report ({e}); servos unknown"
            );
            eprintln!("{tail}");
        }
    }
}

fn ipc_err<E: std::fmt::Debug>(what: &'static str) -> impl Fn(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("slimdog drive: {what}: {e:?}")
}

/// The console's iceoryx2 ports (the node last, so that it is dropped after them).
struct Ports {
    summaries: Subscriber<ipc::Service, EpisodeSummary, ()>,
    telemetry: Subscriber<ipc::Service, Telemetry, ()>,
    plans: Publisher<ipc::Service, TrialPlan, ()>,
    _node: Node<ipc::Service>,
}

impl Ports {
    /// Open the instance's plan publisher and its telemetry and summary subscribers.
    fn open(instance: &str) -> anyhow::Result<Self> {
        let node = NodeBuilder::new()
            .create::<ipc::Service>()
            .map_err(ipc_err("iceoryx2 node"))?;
        let plans = open_service::<TrialPlan>(&node, instance, ServiceKind::TrialPlan)?
            .publisher_builder()
            .create()
            .map_err(ipc_err("plan publisher"))?;
        let telemetry = open_service::<Telemetry>(&node, instance, ServiceKind::Telemetry)?
            .subscriber_builder()
            .create()
            .map_err(ipc_err("telemetry subscriber"))?;
        let summaries =
            open_service::<EpisodeSummary>(&node, instance, ServiceKind::EpisodeSummary)?
                .subscriber_builder()
                .create()
                .map_err(ipc_err("summary subscriber"))?;
        Ok(Self {
            summaries,
            telemetry,
            plans,
            _node: node,
        })
    }

    /// Publish one plan.
    fn send(&self, p: TrialPlan) -> anyhow::Result<()> {
        self.plans
            .loan_uninit()
            .map_err(ipc_err("plan loan"))?
            .write_payload(p)
            .send()
            .map_err(ipc_err("plan send"))?;
        Ok(())
    }
}

/// Where the operator's session stands: what the controller last published, and whether a
/// trot was asked, has started, or the stop is under way.
struct Session {
    last_t: Option<Telemetry>,
    last_s: Option<EpisodeSummary>,
    asked: bool,
    started: bool,
    stopping: bool,
    last_send: Instant,
}

impl Session {
    /// Take in the telemetry and this run's trial summaries (a trial cut short by a hold
    /// says so in the message).
    fn receive(&mut self, ports: &Ports, c: &mut Console) {
        while let Ok(Some(s)) = ports.telemetry.receive() {
            self.last_t = Some(*s.payload());
        }
        while let Ok(Some(s)) = ports.summaries.receive() {
            let s = *s.payload();
            if s.run_id == c.run_id {
                let end = TrialEnd::from_code(s.end_reason);
                if s.trial == c.trial && end.is_some_and(TrialEnd::retryable) && !self.stopping {
                    c.message = format!(
                        "trial {} was cut short by a hold ({}): the robot stands; press t to trot again",
                        s.trial,
                        end.map_or("?", TrialEnd::name)
                    );
                }
                self.last_s = Some(s);
            }
        }
    }

    /// Until the controller has taken the first plan, send it again now and then (it may
    /// subscribe after the first one went out).
    fn resend_first_plan(&mut self, ports: &Ports, c: &mut Console) -> anyhow::Result<()> {
        if self.asked && !self.started && !self.stopping {
            if self.last_t.is_some_and(|t| t.trial == c.trial as i32) {
                self.started = true;
                c.message = format!("trial {} trotting", c.trial);
            } else if self.last_t.is_some() && self.last_send.elapsed() > Duration::from_millis(200)
            {
                ports.send(c.plan(PlanKind::Drive))?;
                self.last_send = Instant::now();
            }
        }
        Ok(())
    }

    /// One key of the operator's.
    fn key(&mut self, k: u8, ports: &Ports, c: &mut Console) -> anyhow::Result<()> {
        match k {
            b'1'..=b'5' => c.selected = usize::from(k - b'1'),
            b'+' | b'=' | b'-' | b'_' => {
                c.nudge(matches!(k, b'+' | b'='));
                if self.started && !self.stopping {
                    ports.send(c.plan(PlanKind::Drive))?;
                    c.message = format!(
                        "{} = {:.4} sent to trial {}",
                        PARAMS[c.selected].symbol, c.x[c.selected], c.trial
                    );
                }
            }
            b's' if !self.stopping => {
                ports.send(c.plan(PlanKind::Stand))?;
                c.message = "standing (press t to trot)".to_string();
            }
            b't' if !self.stopping => {
                if self.asked {
                    c.trial += 1;
                }
                self.asked = true;
                self.started = false;
                ports.send(c.plan(PlanKind::Drive))?;
                self.last_send = Instant::now();
                c.message = format!("trial {} asked", c.trial);
            }
            // Ctrl-C (and SIGTERM, a closed terminal) stops as `x` does.
            b'x' | b'q' | 0x03 if !self.stopping => {
                self.stop(
                    ports,
                    c,
                    "stopping: ramp to standing, hold, then servos off",
                )?;
            }
            _ => {}
        }
        Ok(())
    }

    /// The stop: stand, then `Done` (ramp to standing, hold, servos off); `message` says so.
    fn stop(&mut self, ports: &Ports, c: &mut Console, message: &str) -> anyhow::Result<()> {
        self.stopping = true;
        ports.send(c.plan(PlanKind::Stand))?;
        ports.send(TrialPlan {
            trial: c.trial + 1,
            ..c.plan(PlanKind::Done)
        })?;
        c.message = message.to_string();
        Ok(())
    }
}

/// A chain process that has exited: the controller's exit ends the console with its status
/// (0 after the operator's stop), after a last view; any other's is an error.
fn controller_gone(
    procs: &mut [Proc],
    c: &Console,
    s: &Session,
    source: &str,
) -> anyhow::Result<Option<i32>> {
    for p in procs.iter_mut() {
        if let Ok(Some(status)) = p.child.try_wait() {
            if p.name() == "controller" {
                print!("{}", view(c, s.last_t.as_ref(), s.last_s.as_ref(), source));
                return Ok(Some(if s.stopping {
                    0
                } else {
                    status.code().unwrap_or(1)
                }));
            }
            bail!(
                "slimdog drive: the {} stopped ({status}):\n{}",
                p.name(),
                p.tail()
            );
        }
    }
    Ok(None)
}

/// The console's loop: the view redrawn, the keys and the controller's news handled, until
/// the controller exits; its exit status.
fn console(
    instance: &str,
    mut c: Console,
    source: &str,
    procs: &mut [Proc],
) -> anyhow::Result<i32> {
    let ports = Ports::open(instance)?;
    let _raw = RawTerminal::enter();
    // Nothing moves until the operator asks: the servos are limp until the first plan (the
    // controller's soft start), and the first plan is the operator's `s` or `t`.
    let mut s = Session {
        last_t: None,
        last_s: None,
        asked: false,
        started: false,
        stopping: false,
        last_send: Instant::now() - Duration::from_secs(1),
    };
    crate::run::install_signal_handlers();
    c.message = "servos limp: put the robot in its rest pose (crouched on its feet), then press s to stand it up or t to trot".to_string();
    let mut keys = [0u8; 64];
    let mut frame = Instant::now() - FRAME;
    loop {
        // The controller gone: the console's work is done.
        if let Some(code) = controller_gone(procs, &c, &s, source)? {
            return Ok(code);
        }
        s.receive(&ports, &mut c);
        let _ = ports.plans.update_connections();
        s.resend_first_plan(&ports, &mut c)?;
        for &k in read_keys(&mut keys) {
            s.key(k, &ports, &mut c)?;
        }
        if crate::run::stop_requested() && !s.stopping {
            s.stop(
                &ports,
                &mut c,
                "Ctrl-C: stopping: ramp to standing, hold, then servos off",
            )?;
        }
        if frame.elapsed() >= FRAME {
            print!("{}", view(&c, s.last_t.as_ref(), s.last_s.as_ref(), source));
            let _ = std::io::stdout().flush();
            frame = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The support argument (centimetres, or "none"), m.
pub fn parse_support(text: &str) -> anyhow::Result<Option<f64>> {
    let support: slimdog_config::Support = text
        .parse()
        .map_err(|e| anyhow::anyhow!("slimdog drive: --support {e}"))?;
    Ok(support.height_m())
}

/// The parameters argument: five comma-separated numbers.
pub fn parse_params(text: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("slimdog drive: --params: {v:?} is not a number"))
        })
        .collect()
}
