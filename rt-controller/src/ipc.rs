//! The controller's side of iceoryx2, kept off the loop's thread.
//!
//! [`WorkerBus`] is what the loop sees: bounded lock-free queues (crossbeam's `ArrayQueue`)
//! that never block the producer; what does not fit is dropped and counted. A worker thread
//! owns the iceoryx2 ports ([`IpcPorts`]) and the logging: it publishes telemetry (zero-copy
//! loans; a slow or absent subscriber loses the oldest samples) and summaries, receives plans
//! into the plan queue, formats the loop's [`Event`]s into log lines, and turns iceoryx2's
//! SIGINT/SIGTERM flag into an atomic the loop polls. iceoryx2 may set up connections when a
//! subscriber joins, and logging allocates; none of that happens on the loop's thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam::queue::ArrayQueue;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use slimdog_protocol::identity::ResetCause;
use slimdog_protocol::shm::{
    EpisodeSummary, ServiceKind, ShmError, Telemetry, TrialEnd, TrialPlan, open_service,
};

use crate::runtime::{Bus, Event};

/// Why the bus could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The node could not be created.
    #[error("rt-controller: cannot create the iceoryx2 node: {0}")]
    Node(String),
    /// A service could not be opened.
    #[error("rt-controller: {0}")]
    Service(#[from] ShmError),
    /// A port could not be created.
    #[error("rt-controller: cannot create the {what} port: {reason}")]
    Port {
        /// Which port.
        what: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The worker thread could not be started or died before it opened the ports.
    #[error("rt-controller: the bus worker thread: {0}")]
    Worker(String),
}

/// The iceoryx2 ports of one run instance.
pub struct IpcPorts {
    _node: Node<ipc::Service>,
    telemetry: Publisher<ipc::Service, Telemetry, ()>,
    summaries: Publisher<ipc::Service, EpisodeSummary, ()>,
    plans: Subscriber<ipc::Service, TrialPlan, ()>,
}

impl std::fmt::Debug for IpcPorts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpcPorts").finish_non_exhaustive()
    }
}

fn port_err(what: &'static str) -> impl Fn(&dyn std::fmt::Debug) -> BusError {
    move |e| BusError::Port {
        what,
        reason: format!("{e:?}"),
    }
}

impl IpcPorts {
    /// Open the services of `instance`.
    pub fn open(instance: &str) -> Result<Self, BusError> {
        let node = NodeBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| BusError::Node(format!("{e:?}")))?;
        let telemetry = open_service::<Telemetry>(&node, instance, ServiceKind::Telemetry)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err("telemetry publisher")(&e))?;
        let summaries =
            open_service::<EpisodeSummary>(&node, instance, ServiceKind::EpisodeSummary)?
                .publisher_builder()
                .create()
                .map_err(|e| port_err("episode-summary publisher")(&e))?;
        let plans = open_service::<TrialPlan>(&node, instance, ServiceKind::TrialPlan)?
            .subscriber_builder()
            .create()
            .map_err(|e| port_err("trial-plan subscriber")(&e))?;
        Ok(Self {
            _node: node,
            telemetry,
            summaries,
            plans,
        })
    }

    /// Publish one telemetry sample. Whether it went out.
    pub fn publish_telemetry(&mut self, sample: &Telemetry) -> bool {
        self.telemetry
            .loan_uninit()
            .ok()
            .map(|s| s.write_payload(*sample).send().is_ok())
            == Some(true)
    }

    /// Publish one summary. Whether it went out.
    pub fn publish_summary(&mut self, summary: &EpisodeSummary) -> bool {
        self.summaries
            .loan_uninit()
            .ok()
            .map(|s| s.write_payload(*summary).send().is_ok())
            == Some(true)
    }

    /// The next plan, if one has arrived.
    pub fn receive_plan(&mut self) -> Result<Option<TrialPlan>, String> {
        match self.plans.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(format!("{e:?}")),
        }
    }
}

/// Capacities of the queues: telemetry 1.28 s at 200 Hz, the rest far beyond what a trial
/// produces between two passes of the worker (1 ms).
const TELEMETRY_QUEUE: usize = 256;
const SUMMARY_QUEUE: usize = 64;
const PLAN_QUEUE: usize = 16;
const EVENT_QUEUE: usize = 256;

/// How often the worker passes over its queues and ports.
const WORKER_PERIOD: Duration = Duration::from_millis(1);

pub use slimdog_rundir::controller_report::BusCounts;

#[derive(Default)]
struct Counters {
    telemetry_dropped: AtomicU64,
    telemetry_failures: AtomicU64,
    summaries_dropped: AtomicU64,
    summary_failures: AtomicU64,
    events_dropped: AtomicU64,
    plans_dropped: AtomicU64,
    plan_receive_failures: AtomicU64,
}

struct Shared {
    telemetry: ArrayQueue<Telemetry>,
    summaries: ArrayQueue<EpisodeSummary>,
    plans: ArrayQueue<TrialPlan>,
    events: ArrayQueue<Event>,
    stop: AtomicBool,
    terminate: AtomicBool,
    counts: Counters,
}

/// The loop's bus: queues to a worker thread that owns the iceoryx2 ports and the logging.
pub struct WorkerBus {
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for WorkerBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerBus")
            .field("counts", &self.counts())
            .finish_non_exhaustive()
    }
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

impl WorkerBus {
    /// Start the worker on the services of `instance`; returns once its ports are open. Start
    /// it before the loop's thread turns real-time: the worker keeps the normal policy.
    pub fn open(instance: &str) -> Result<Self, BusError> {
        let shared = Arc::new(Shared {
            telemetry: ArrayQueue::new(TELEMETRY_QUEUE),
            summaries: ArrayQueue::new(SUMMARY_QUEUE),
            plans: ArrayQueue::new(PLAN_QUEUE),
            events: ArrayQueue::new(EVENT_QUEUE),
            stop: AtomicBool::new(false),
            terminate: AtomicBool::new(false),
            counts: Counters::default(),
        });
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let instance = instance.to_string();
        let worker_shared = shared.clone();
        let worker = std::thread::Builder::new()
            .name("rt-bus".to_string())
            .spawn(move || match IpcPorts::open(&instance) {
                Ok(ports) => {
                    let _ = ready_tx.send(Ok(()));
                    work(&worker_shared, ports);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .map_err(|e| BusError::Worker(e.to_string()))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                worker: Some(worker),
            }),
            Ok(Err(e)) => {
                let _ = worker.join();
                Err(e)
            }
            Err(_) => Err(BusError::Worker(
                "it ended before opening the ports".to_string(),
            )),
        }
    }

    /// What was counted so far.
    pub fn counts(&self) -> BusCounts {
        let c = &self.shared.counts;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        BusCounts {
            telemetry_dropped: get(&c.telemetry_dropped),
            telemetry_failures: get(&c.telemetry_failures),
            summaries_dropped: get(&c.summaries_dropped),
            summary_failures: get(&c.summary_failures),
            events_dropped: get(&c.events_dropped),
            plans_dropped: get(&c.plans_dropped),
            plan_receive_failures: get(&c.plan_receive_failures),
        }
    }

    /// Stop the worker after it has published and logged everything queued.
    pub fn close(&mut self) -> BusCounts {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
        self.counts()
    }
}

impl Drop for WorkerBus {
    fn drop(&mut self) {
        self.close();
    }
}

impl Bus for WorkerBus {
    fn poll_plan(&mut self) -> Option<TrialPlan> {
        self.shared.plans.pop()
    }

    fn publish_telemetry(&mut self, sample: &Telemetry) {
        if self.shared.telemetry.push(*sample).is_err() {
            bump(&self.shared.counts.telemetry_dropped);
        }
    }

    fn publish_summary(&mut self, summary: &EpisodeSummary) {
        if self.shared.summaries.push(*summary).is_err() {
            bump(&self.shared.counts.summaries_dropped);
        }
    }

    fn event(&mut self, event: Event) {
        if self.shared.events.push(event).is_err() {
            bump(&self.shared.counts.events_dropped);
        }
    }

    fn termination_requested(&mut self) -> bool {
        self.shared.terminate.load(Ordering::Acquire)
    }
}

/// The worker: pass over the queues and the ports every [`WORKER_PERIOD`] until told to stop,
/// then once more so that nothing queued is lost.
fn work(shared: &Shared, mut ports: IpcPorts) {
    let mut plan_errors_logged = 0u64;
    loop {
        let stopping = shared.stop.load(Ordering::Acquire);
        if SignalHandler::termination_requested() {
            shared.terminate.store(true, Ordering::Release);
        }
        while let Some(s) = shared.telemetry.pop() {
            if !ports.publish_telemetry(&s) {
                bump(&shared.counts.telemetry_failures);
            }
        }
        while let Some(s) = shared.summaries.pop() {
            if !ports.publish_summary(&s) {
                bump(&shared.counts.summary_failures);
                tracing::error!(
                    "rt-controller: the summary of trial {} could not be published",
                    s.trial
                );
            }
        }
        while let Some(e) = shared.events.pop() {
            log_event(&e);
        }
        loop {
            match ports.receive_plan() {
                Ok(Some(plan)) => {
                    if shared.plans.push(plan).is_err() {
                        bump(&shared.counts.plans_dropped);
                        tracing::error!(
                            "rt-controller: the plan of trial {} was dropped (the plan queue is full)",
                            plan.trial
                        );
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    bump(&shared.counts.plan_receive_failures);
                    // Once, then every thousandth: a failing receive is not worth a line a
                    // millisecond.
                    if plan_errors_logged.is_multiple_of(1000) {
                        tracing::warn!("rt-controller: receiving a plan failed: {e}");
                    }
                    plan_errors_logged += 1;
                    break;
                }
            }
        }
        if stopping {
            return;
        }
        std::thread::sleep(WORKER_PERIOD);
    }
}

// One `match` that only maps each event to its log line (the two with more to say have their
// own functions below): kept whole so that every line the loop can log reads in one place.
/// One event as a log line.
pub fn log_event(e: &Event) {
    match *e {
        Event::Started {
            firmware_version,
            servo_count,
            reset_cause,
            probe_round_trip_us,
        } => log_started(
            firmware_version,
            servo_count,
            reset_cause,
            probe_round_trip_us,
        ),
        Event::TrialStarted {
            trial,
            params,
            support_m,
        } => tracing::info!(
            "rt-controller: trial {trial} starts: h {:.1} mm, kp1 {:.3}, kv1 {:.3}, kp2 {:.3}, kv2 {:.3}, support {}",
            params[0],
            params[1],
            params[2],
            params[3],
            params[4],
            support_m.map_or("none".to_string(), |m| format!("{m:.3} m"))
        ),
        Event::TrialEnded {
            trial,
            end,
            fitness_pct,
            mean_force_n,
            samples,
        } => log_trial_ended(trial, end, fitness_pct, mean_force_n, samples),
        Event::ParamsChanged { trial, params } => tracing::info!(
            "rt-controller: trial {trial} now trots h {:.1} mm, kp1 {:.3}, kv1 {:.3}, kp2 {:.3}, kv2 {:.3}",
            params[0],
            params[1],
            params[2],
            params[3],
            params[4]
        ),
        Event::SummaryRepeated { trial } => tracing::warn!(
            "rt-controller: trial {trial} was planned again (the optimizer restarted?): its summary is sent again"
        ),
        Event::PlanRefused { trial, why } => {
            tracing::error!("rt-controller: the plan of trial {trial} is refused: {why}")
        }
        Event::SupportNotSent { trial } => {
            tracing::warn!("rt-controller: the support height of trial {trial} could not be sent")
        }
        Event::HoldStarted {
            tick,
            cause,
            gap_us,
        } => tracing::warn!(
            "rt-controller: hold at tick {tick}: no on-time answer for {} ms ({}); the gait is frozen and the robot brought to standing",
            gap_us / 1000,
            cause.name()
        ),
        Event::HoldEnded { tick, held_ticks } => tracing::info!(
            "rt-controller: hold ended at tick {tick} after {held_ticks} ticks: fresh answers again"
        ),
        Event::DeviceRxErrors { count, new } => tracing::warn!(
            "rt-controller: the device counted {new} more bad frames from the PC ({count} in all, mod 256)"
        ),
        Event::Fell {
            trial,
            end,
            trot_s,
            acted,
        } => tracing::warn!(
            "rt-controller: trial {trial}: the robot fell ({}) {trot_s:.2} s into the trot{}",
            end.name(),
            if acted {
                ": the trot ends, the rest of it scored as the rope carrying the whole weight"
            } else {
                " (fall policy paper-literal: the trot goes on)"
            }
        ),
        Event::EnableResent { mask } => tracing::warn!(
            "rt-controller: the device did not acknowledge the soft start's enabling of servos {mask:#06x}: asked again"
        ),
        Event::PulseClamped { tick } => tracing::warn!(
            "rt-controller: the device clamped a pulse to its calibrated range at tick {tick} (servo calibration differs between PC and device?)"
        ),
        Event::Stopping { tick } => tracing::info!(
            "rt-controller: stopping at tick {tick}: ramp to standing, hold, then servos off"
        ),
        Event::AwaitingPeer {
            tick,
            pid,
            state,
            waited_ms,
        } => tracing::warn!(
            "rt-controller: tick {tick}: waiting {:.1} s for the simulator's answer; the simulator (pid {pid}) is alive, {} ({state}): lockstep waits for it (the machine is busy, or it was paused)",
            waited_ms as f64 / 1000.0,
            crate::device::Peer::state_name(state)
        ),
    }
}

/// The session started: the device's firmware, servos, reset cause and probed round trips
/// (p50, p99, max of `p`), and a warning where the reset cause is alarming.
fn log_started(firmware_version: u16, servo_count: u8, reset_cause: ResetCause, p: [u32; 4]) {
    tracing::info!(
        "rt-controller: device firmware {firmware_version:#06x} built for this robot description, {servo_count} servos, reset cause: {reset_cause}; round trip p50 {} µs, p99 {} µs, max {} µs; servos enabled",
        p[0],
        p[1],
        p[3]
    );
    if reset_cause.is_alarming() {
        tracing::warn!(
            "rt-controller: the device last reset by {}: {}",
            reset_cause.name(),
            reset_cause.meaning()
        );
    }
}

/// A trial ended: its score when completed or scored by the fall policy, else why it was
/// cut short and whether it may be run again.
fn log_trial_ended(trial: u32, end: TrialEnd, fitness_pct: f64, mean_force_n: f64, samples: u32) {
    if end == TrialEnd::Completed {
        tracing::info!(
            "rt-controller: trial {trial} done: fitness {fitness_pct:.2}% (mean rope force {mean_force_n:.2} N over {samples} gauge samples)"
        );
    } else if end.fall() {
        tracing::info!(
            "rt-controller: trial {trial} done ({}): fitness {fitness_pct:.2}% (the fall policy's; mean rope force {mean_force_n:.2} N over {samples} gauge samples)",
            end.name()
        );
    } else {
        tracing::warn!(
            "rt-controller: trial {trial} cut short ({}): not scored{}",
            end.name(),
            if end.retryable() {
                "; it may be run again"
            } else {
                ""
            }
        );
    }
}
