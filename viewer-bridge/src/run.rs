//! The run loop: the subscriptions to one instance's iceoryx2 services ([`Subscriptions`]),
//! drained a bounded number of samples at a time into whatever they [`Feed`] (the bridge), with
//! its batches flushed and its sinks checked on wall-time periods until a signal stops it
//! ([`run`]).
//!
//! The loop knows the bridge only as a [`Feed`], so that this module does not import the crate
//! root that re-exports it.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use slimdog_protocol::shm::{
    EpisodeSummary, GroundTruth, ServiceKind, Telemetry, TrialPlan, open_service,
};

use crate::error::BridgeError;
use crate::stats::BridgeStats;

/// Most samples of one service [`Subscriptions::drain`] takes at a time.
pub const DRAIN_MAX: usize = 1024;

/// How often (wall time) the bridge checks that its sinks still take the recording.
pub const SINK_CHECK: Duration = Duration::from_secs(2);

/// What the subscriptions are drained into and the loop flushes: the bridge (its methods of
/// the same names).
pub trait Feed {
    /// Log one telemetry sample.
    fn on_telemetry(&mut self, t: &Telemetry) -> Result<(), BridgeError>;
    /// Log one ground-truth sample.
    fn on_truth(&mut self, g: &GroundTruth) -> Result<(), BridgeError>;
    /// Log a plan.
    fn on_plan(&mut self, p: &TrialPlan) -> Result<(), BridgeError>;
    /// Log a summary.
    fn on_summary(&mut self, s: &EpisodeSummary) -> Result<(), BridgeError>;
    /// Send the batched series.
    fn flush_batch(&mut self) -> Result<(), BridgeError>;
    /// Check that the sinks still take the recording.
    fn check_sinks(&mut self) -> Result<(), BridgeError>;
    /// Flush everything to the sinks at the end.
    fn finish(&mut self) -> Result<(), BridgeError>;
    /// The counts so far.
    fn stats(&self) -> BridgeStats;
}

/// The subscriptions of one instance.
pub struct Subscriptions {
    _node: Node<ipc::Service>,
    telemetry: Subscriber<ipc::Service, Telemetry, ()>,
    truth: Subscriber<ipc::Service, GroundTruth, ()>,
    plans: Subscriber<ipc::Service, TrialPlan, ()>,
    summaries: Subscriber<ipc::Service, EpisodeSummary, ()>,
}

impl std::fmt::Debug for Subscriptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriptions").finish_non_exhaustive()
    }
}

fn sub<T: ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<ipc::Service>,
    instance: &str,
    kind: ServiceKind,
) -> Result<Subscriber<ipc::Service, T, ()>, BridgeError> {
    open_service::<T>(node, instance, kind)?
        .subscriber_builder()
        .create()
        .map_err(|e| BridgeError::Ipc(format!("{} subscriber: {e:?}", kind.suffix())))
}

impl Subscriptions {
    /// Subscribe to every service of `instance` (creating those not there yet: the bridge may
    /// start before or after the others).
    pub fn open(instance: &str) -> Result<Self, BridgeError> {
        let node = NodeBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| BridgeError::Ipc(format!("node: {e:?}")))?;
        Ok(Self {
            telemetry: sub(&node, instance, ServiceKind::Telemetry)?,
            truth: sub(&node, instance, ServiceKind::GroundTruth)?,
            plans: sub(&node, instance, ServiceKind::TrialPlan)?,
            summaries: sub(&node, instance, ServiceKind::EpisodeSummary)?,
            _node: node,
        })
    }

    /// Take what waits on every subscription into `bridge`, at most [`DRAIN_MAX`] samples of
    /// each (so that a publisher faster than the bridge cannot keep it from its flushes, its
    /// sink checks and its signals); returns the samples handled.
    pub fn drain(&self, bridge: &mut impl Feed) -> Result<usize, BridgeError> {
        fn take<T: ZeroCopySend + std::fmt::Debug + 'static>(
            sub: &Subscriber<ipc::Service, T, ()>,
            mut handle: impl FnMut(&T) -> Result<(), BridgeError>,
        ) -> Result<usize, BridgeError> {
            let mut n = 0;
            while n < DRAIN_MAX {
                let Some(s) = sub
                    .receive()
                    .map_err(|e| BridgeError::Ipc(format!("receive: {e:?}")))?
                else {
                    break;
                };
                handle(s.payload())?;
                n += 1;
            }
            Ok(n)
        }
        Ok(take(&self.plans, |p| bridge.on_plan(p))?
            + take(&self.truth, |g| bridge.on_truth(g))?
            + take(&self.telemetry, |t| bridge.on_telemetry(t))?
            + take(&self.summaries, |s| bridge.on_summary(s))?)
    }
}

/// Run until SIGINT/SIGTERM (or `stop` says so), flushing telemetry batches at least every
/// `flush` of wall time and checking the sinks every [`SINK_CHECK`]; returns the counts, or
/// [`BridgeError::RecordingLost`] as soon as the recording file cannot be written.
pub fn run(
    subs: &Subscriptions,
    bridge: &mut impl Feed,
    flush: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<BridgeStats, BridgeError> {
    let mut last_flush = Instant::now();
    let mut last_check = Instant::now();
    loop {
        let n = subs.drain(bridge)?;
        if last_flush.elapsed() >= flush {
            bridge.flush_batch()?;
            last_flush = Instant::now();
        }
        if last_check.elapsed() >= SINK_CHECK {
            bridge.check_sinks()?;
            last_check = Instant::now();
        }
        if SignalHandler::termination_requested() || stop() {
            // What arrived meanwhile goes in too.
            subs.drain(bridge)?;
            bridge.finish()?;
            return Ok(bridge.stats());
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}
