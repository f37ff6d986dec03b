//! The daemon's iceoryx2 link to the controller: the plan publisher, the summary subscriber,
//! and the plans it publishes.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use slimdog_protocol::shm::{
    EpisodeSummary, PlanKind, ServiceKind, TrialPlan, cleanup_dead_nodes, open_service,
};

use super::{DaemonError, RunSpec};

/// The ports of one run (dropped subscriber first, then publisher, then node).
pub(super) struct Link {
    pub(super) summaries: Subscriber<ipc::Service, EpisodeSummary, ()>,
    pub(super) plans: Publisher<ipc::Service, TrialPlan, ()>,
    _node: Node<ipc::Service>,
    /// The run's id as the plans and summaries carry it.
    pub(super) run_id: u64,
}

impl Link {
    /// Open the node (clearing what dead processes left) and the run's two services.
    pub(super) fn open(spec: &RunSpec) -> Result<Self, DaemonError> {
        let node = NodeBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| DaemonError::Ipc(format!("node: {e:?}")))?;
        let cleaned = cleanup_dead_nodes(&node);
        if cleaned > 0 {
            tracing::info!("optimizer: cleaned the iceoryx2 resources of {cleaned} dead processes");
        }
        let plans = open_service::<TrialPlan>(&node, &spec.instance, ServiceKind::TrialPlan)?
            .publisher_builder()
            .create()
            .map_err(|e| DaemonError::Ipc(format!("plan publisher: {e:?}")))?;
        let summaries =
            open_service::<EpisodeSummary>(&node, &spec.instance, ServiceKind::EpisodeSummary)?
                .subscriber_builder()
                .create()
                .map_err(|e| DaemonError::Ipc(format!("summary subscriber: {e:?}")))?;
        Ok(Self {
            summaries,
            plans,
            _node: node,
            run_id: spec.run_id_u64(),
        })
    }

    /// Send `plan` to the controller.
    pub(super) fn publish(&self, plan: TrialPlan) -> Result<(), DaemonError> {
        let sample = self
            .plans
            .loan_uninit()
            .map_err(|e| DaemonError::Ipc(format!("loan: {e:?}")))?;
        sample
            .write_payload(plan)
            .send()
            .map_err(|e| DaemonError::Ipc(format!("send: {e:?}")))?;
        Ok(())
    }

    /// The plan of `trial`: parameters `x` at `support`, with the experiment's timing.
    pub(super) fn plan(
        &self,
        spec: &RunSpec,
        trial: u32,
        kind: PlanKind,
        x: &[f64],
        support: Option<f64>,
    ) -> TrialPlan {
        let timing = &spec.experiment.timing;
        let mut params = [0.0; slimdog_protocol::PARAM_COUNT];
        params.copy_from_slice(&x[..slimdog_protocol::PARAM_COUNT]);
        TrialPlan {
            trial,
            kind: kind as u32,
            run_id: self.run_id,
            params,
            support_height_m: support.unwrap_or(0.0),
            has_support: u8::from(support.is_some()),
            reserved: [0; 7],
            settle_s: timing.settle_s,
            trot_s: spec.trot_s(),
            rest_s: timing.rest_s,
        }
    }
}
