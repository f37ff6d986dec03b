//! The shared-memory payloads travel through real iceoryx2 services, each test on its own
//! instance name, and nothing is left behind.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use iceoryx2::prelude::*;
use slimdog_protocol::shm::*;

fn instance(test: &str) -> String {
    format!("test-{}-{test}", std::process::id())
}

fn round_trip<T>(node: &Node<ipc::Service>, name: &ServiceName, value: T) -> T
where
    T: ZeroCopySend + Copy + std::fmt::Debug + 'static,
{
    let service = node
        .service_builder(name)
        .publish_subscribe::<T>()
        .open_or_create()
        .unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let sample = publisher.loan_uninit().unwrap();
    let sample = sample.write_payload(value);
    sample.send().unwrap();
    let received = subscriber.receive().unwrap().expect("a sample");
    *received.payload()
}

#[test]
fn every_payload_crosses_shared_memory() {
    let inst = instance("payloads");
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();

    let mut telemetry = Telemetry {
        tick: 42,
        device_time_us: 210_000,
        trial: 3,
        trial_phase: TrialPhase::Trot as u32,
        roll_rad: 0.01,
        gauge_force_n: 4.5,
        ..Default::default()
    };
    telemetry.joint_cmd_rad[11] = 1.5;
    telemetry.pulse_us[0] = 1500;
    let name = service_name(&inst, ServiceKind::Telemetry).unwrap();
    assert_eq!(round_trip(&node, &name, telemetry), telemetry);

    let plan = TrialPlan {
        trial: 7,
        kind: PlanKind::Search as u32,
        run_id: 0xDEAD_BEEF,
        params: [78.0, -0.08, 0.17, 0.49, -0.05],
        support_height_m: 0.475,
        has_support: 1,
        trot_s: 15.0,
        ..Default::default()
    };
    let name = service_name(&inst, ServiceKind::TrialPlan).unwrap();
    assert_eq!(round_trip(&node, &name, plan), plan);

    let summary = EpisodeSummary {
        trial: 7,
        fitness_pct: 61.5,
        lateness_us: [50, 80, 120, 300],
        ..Default::default()
    };
    let name = service_name(&inst, ServiceKind::EpisodeSummary).unwrap();
    assert_eq!(round_trip(&node, &name, summary), summary);

    let truth = GroundTruth {
        step: 5,
        body_position_m: [0.0, 0.0, 0.44],
        body_orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        foot_contact: [1, 0, 0, 1],
        ..Default::default()
    };
    let name = service_name(&inst, ServiceKind::GroundTruth).unwrap();
    assert_eq!(round_trip(&node, &name, truth), truth);
}

#[test]
fn two_instances_do_not_share_a_service() {
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let a = service_name(&instance("cross-a"), ServiceKind::Telemetry).unwrap();
    let b = service_name(&instance("cross-b"), ServiceKind::Telemetry).unwrap();
    let sa = node
        .service_builder(&a)
        .publish_subscribe::<Telemetry>()
        .open_or_create()
        .unwrap();
    let sb = node
        .service_builder(&b)
        .publish_subscribe::<Telemetry>()
        .open_or_create()
        .unwrap();
    let sub_b = sb.subscriber_builder().create().unwrap();
    let pub_a = sa.publisher_builder().create().unwrap();
    pub_a
        .loan_uninit()
        .unwrap()
        .write_payload(Telemetry::default())
        .send()
        .unwrap();
    assert!(
        sub_b.receive().unwrap().is_none(),
        "b must not see a's sample"
    );
}

#[test]
fn payload_layouts_are_fixed() {
    // The sizes are part of the interface between processes: a change here must come with a new
    // version in the payload's type name.
    assert_eq!(std::mem::size_of::<Telemetry>(), 208);
    assert_eq!(std::mem::size_of::<TrialPlan>(), 96);
    assert_eq!(std::mem::size_of::<EpisodeSummary>(), 256);
    assert_eq!(std::mem::size_of::<ProxyWear>(), 56);
    assert_eq!(std::mem::size_of::<WearCounters>(), 288);
    // v4: each rope line's contacts with the robot (8 x 4 x 3 f32), the deepest penetration
    // (f64) and the contact counts (8 u8).
    assert_eq!(std::mem::size_of::<GroundTruth>(), 920);
}
