//! The shared-memory payloads of the iceoryx2 services, and their names.
//!
//! Every payload is a fixed-size `#[repr(C)]` type with no heap data inside (a `String` or `Vec`
//! in shared memory is undefined behaviour) and an explicit `#[type_name]`, so that the same
//! struct seen from two binaries opens the same service (without it iceoryx2 derives the name
//! from the Rust type path). Change a payload's layout and you must bump the version in its
//! type name.
//!
//! Booleans are `u8` (0 or 1) and enumerations `u32` codes, so the layout is the same from any
//! language.
//!
//! Here: the payloads (`payloads`), the enumerations they carry as codes (`codes`) and the
//! services they travel by (`service`).

mod codes;
mod payloads;
mod service;

pub use codes::{ControlState, PlanKind, StallCause, TrialEnd, TrialPhase};
pub use payloads::{EpisodeSummary, GroundTruth, ProxyWear, Telemetry, TrialPlan, WearCounters};
pub use service::{
    MAX_INSTANCE_LEN, ServiceKind, ServiceNameError, ServiceSettings, ShmError, cleanup_dead_nodes,
    open_service, service_name, service_name_string, validate_instance,
};

pub use crate::PARAM_COUNT;

/// Number of legs.
pub const LEG_COUNT: usize = 4;
