//! The services of one run: their names (`slimdog/<instance>/<service>`), the settings every
//! process opens them with, and opening them.

use iceoryx2::prelude::*;

#[cfg(doc)]
use super::{EpisodeSummary, GroundTruth, Telemetry, TrialPlan};

/// The services of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceKind {
    /// [`Telemetry`], every control tick.
    Telemetry,
    /// [`TrialPlan`], before each trial.
    TrialPlan,
    /// [`EpisodeSummary`], after each trial.
    EpisodeSummary,
    /// [`GroundTruth`], every control period of the simulator.
    GroundTruth,
}

impl ServiceKind {
    /// Every service.
    pub const ALL: [ServiceKind; 4] = [
        ServiceKind::Telemetry,
        ServiceKind::TrialPlan,
        ServiceKind::EpisodeSummary,
        ServiceKind::GroundTruth,
    ];

    /// The last part of the service's name.
    pub fn suffix(self) -> &'static str {
        match self {
            ServiceKind::Telemetry => "telemetry",
            ServiceKind::TrialPlan => "trial-plan",
            ServiceKind::EpisodeSummary => "episode-summary",
            ServiceKind::GroundTruth => "ground-truth",
        }
    }
}

/// How every process opens a service's publish-subscribe pattern (the settings of whichever
/// process creates it first must satisfy all the others, so they are defined once, here).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSettings {
    /// Samples a subscriber can hold before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
    /// Publishers the service admits (a restarted process needs a second slot while the dead
    /// one's is reclaimed).
    pub max_publishers: usize,
}

impl ServiceKind {
    /// The settings of this service.
    pub fn settings(self) -> ServiceSettings {
        match self {
            ServiceKind::Telemetry | ServiceKind::GroundTruth => ServiceSettings {
                subscriber_buffer: 4096,
                history: 0,
                max_subscribers: 8,
                max_publishers: 2,
            },
            // A controller that starts after the plan was sent still gets it.
            ServiceKind::TrialPlan => ServiceSettings {
                subscriber_buffer: 16,
                history: 1,
                max_subscribers: 8,
                max_publishers: 2,
            },
            ServiceKind::EpisodeSummary => ServiceSettings {
                subscriber_buffer: 256,
                history: 0,
                max_subscribers: 8,
                max_publishers: 2,
            },
        }
    }
}

/// Why a service could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ShmError {
    /// The name was refused.
    #[error(transparent)]
    Name(#[from] ServiceNameError),
    /// iceoryx2 could not open or create the service.
    #[error("iceoryx2: cannot open or create service {name:?}: {reason}")]
    Open {
        /// The service name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// Open (or create) the publish-subscribe service `kind` of run `instance` for payload `T`,
/// with the settings every process uses.
pub fn open_service<T>(
    node: &Node<ipc::Service>,
    instance: &str,
    kind: ServiceKind,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    ShmError,
>
where
    T: ZeroCopySend + std::fmt::Debug + 'static,
{
    let name = service_name(instance, kind)?;
    let settings = kind.settings();
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(settings.subscriber_buffer)
        .history_size(settings.history)
        .max_subscribers(settings.max_subscribers)
        .max_publishers(settings.max_publishers)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| ShmError::Open {
            name: name.to_string(),
            reason: format!("{e:?}"),
        })
}

/// Remove what dead processes (a SIGKILLed controller or optimizer) left of their iceoryx2 nodes,
/// so their publisher and subscriber slots are free again. Returns how many nodes were cleaned.
pub fn cleanup_dead_nodes(node: &Node<ipc::Service>) -> u64 {
    let state = node.try_cleanup_dead_nodes();
    state.cleanups
}

/// The longest instance name.
pub const MAX_INSTANCE_LEN: usize = 64;

/// Why an instance name is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ServiceNameError {
    /// Empty, too long, or with a character other than ASCII letters, digits, '-', '_', '.'.
    #[error(
        "service name: instance name {instance:?} is not allowed: use 1 to {MAX_INSTANCE_LEN} ASCII letters, digits, '-', '_' or '.'"
    )]
    BadInstance {
        /// The refused instance name.
        instance: String,
    },
    /// iceoryx2 refused the name.
    #[error("service name: iceoryx2 refused {name:?}: {reason}")]
    Refused {
        /// The full name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// Check an instance name: 1 to 64 ASCII letters, digits, '-', '_' or '.'.
pub fn validate_instance(instance: &str) -> Result<(), ServiceNameError> {
    let ok = !instance.is_empty()
        && instance.len() <= MAX_INSTANCE_LEN
        && instance
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(ServiceNameError::BadInstance {
            instance: instance.to_string(),
        })
    }
}

/// The name of `service` for the run `instance`: `slimdog/<instance>/<service>`. Every process
/// takes its service names from here, so two runs on one host never share a service.
pub fn service_name_string(
    instance: &str,
    service: ServiceKind,
) -> Result<String, ServiceNameError> {
    validate_instance(instance)?;
    Ok(format!("slimdog/{instance}/{}", service.suffix()))
}

/// [`service_name_string`] as an iceoryx2 [`ServiceName`].
pub fn service_name(instance: &str, service: ServiceKind) -> Result<ServiceName, ServiceNameError> {
    let name = service_name_string(instance, service)?;
    ServiceName::new(&name).map_err(|e| ServiceNameError::Refused {
        name: name.clone(),
        reason: format!("{e:?}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_carry_the_instance() {
        assert_eq!(
            service_name_string("exp-1", ServiceKind::Telemetry).unwrap(),
            "slimdog/exp-1/telemetry"
        );
        assert_ne!(
            service_name_string("a", ServiceKind::TrialPlan).unwrap(),
            service_name_string("b", ServiceKind::TrialPlan).unwrap()
        );
        for bad in ["", "a/b", "with space", &"x".repeat(65)] {
            assert!(
                service_name_string(bad, ServiceKind::Telemetry).is_err(),
                "{bad:?}"
            );
        }
        for s in ServiceKind::ALL {
            assert!(service_name("exp-1", s).is_ok());
        }
    }
}
