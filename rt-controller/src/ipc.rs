//! The controller's side of iceoryx2: telemetry out every tick (zero-copy loan, never blocking:
//! a slow or absent subscriber loses the oldest samples), plans in (polled, never waited for),
//! episode summaries out. SIGINT/SIGTERM arrive through iceoryx2's own signal handling.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use slimdog_protocol::shm::{
    EpisodeSummary, ServiceKind, ShmError, Telemetry, TrialPlan, open_service,
};

use crate::runtime::Bus;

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
}

/// The iceoryx2 bus of one run instance.
pub struct IpcBus {
    _node: Node<ipc::Service>,
    telemetry: Publisher<ipc::Service, Telemetry, ()>,
    summaries: Publisher<ipc::Service, EpisodeSummary, ()>,
    plans: Subscriber<ipc::Service, TrialPlan, ()>,
    /// Telemetry samples that could not be published.
    pub telemetry_failures: u64,
    /// Summaries that could not be published.
    pub summary_failures: u64,
}

impl std::fmt::Debug for IpcBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpcBus")
            .field("telemetry_failures", &self.telemetry_failures)
            .finish_non_exhaustive()
    }
}

fn port_err(what: &'static str) -> impl Fn(&dyn std::fmt::Debug) -> BusError {
    move |e| BusError::Port {
        what,
        reason: format!("{e:?}"),
    }
}

impl IpcBus {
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
            telemetry_failures: 0,
            summary_failures: 0,
        })
    }
}

impl Bus for IpcBus {
    fn poll_plan(&mut self) -> Option<TrialPlan> {
        match self.plans.receive() {
            Ok(Some(sample)) => Some(*sample.payload()),
            Ok(None) => None,
            Err(e) => {
                tracing::warn!("rt-controller: receiving a plan failed: {e:?}");
                None
            }
        }
    }

    fn publish_telemetry(&mut self, sample: &Telemetry) {
        let sent = self
            .telemetry
            .loan_uninit()
            .ok()
            .map(|s| s.write_payload(*sample).send().is_ok());
        if sent != Some(true) {
            self.telemetry_failures += 1;
        }
    }

    fn publish_summary(&mut self, summary: &EpisodeSummary) {
        let sent = self
            .summaries
            .loan_uninit()
            .ok()
            .map(|s| s.write_payload(*summary).send().is_ok());
        if sent != Some(true) {
            self.summary_failures += 1;
            tracing::error!(
                "rt-controller: the summary of trial {} could not be published",
                summary.trial
            );
        }
    }

    fn termination_requested(&mut self) -> bool {
        SignalHandler::termination_requested()
    }
}
