//! A scripted stream of telemetry, ground truth, plans and summaries on a test-unique instance,
//! bridged into an .rrd file, read back with Rerun's own decoder: the entities and the values
//! are there, on the source's timelines.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;

use iceoryx2::prelude::*;
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::*;
use viewer_bridge::{Bridge, Sinks, Subscriptions};

/// Publish `items`; the publisher is returned because its samples live in its own segment and
/// are gone for the subscriber once it is dropped.
fn publish<T: ZeroCopySend + Copy + std::fmt::Debug + 'static>(
    node: &Node<ipc::Service>,
    instance: &str,
    kind: ServiceKind,
    items: &[T],
) -> iceoryx2::port::publisher::Publisher<ipc::Service, T, ()> {
    let p = open_service::<T>(node, instance, kind)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    for item in items {
        p.loan_uninit()
            .unwrap()
            .write_payload(*item)
            .send()
            .unwrap();
    }
    p
}

/// Entity path -> (timelines seen, scalar values in order).
fn read_rrd(path: &std::path::Path) -> BTreeMap<String, (BTreeSet<String>, Vec<f64>)> {
    let file = std::fs::File::open(path).unwrap();
    let mut out: BTreeMap<String, (BTreeSet<String>, Vec<f64>)> = BTreeMap::new();
    let decoder =
        re_log_encoding::Decoder::<re_log_types::LogMsg>::decode_eager(BufReader::new(file))
            .unwrap();
    for msg in decoder {
        let msg = msg.unwrap();
        let re_log_types::LogMsg::ArrowMsg(_, arrow) = msg else {
            continue;
        };
        let chunk = re_chunk::Chunk::from_arrow_msg(&arrow).unwrap();
        let entry = out.entry(chunk.entity_path().to_string()).or_default();
        for name in chunk.timelines().keys() {
            entry.0.insert(name.to_string());
        }
        for d in chunk.component_descriptors() {
            if d.component.as_str().ends_with("scalars") {
                for slice in chunk.iter_slices::<f64>(d.component) {
                    entry.1.extend_from_slice(slice);
                }
            }
        }
    }
    out
}

#[test]
fn the_recording_holds_the_entities_and_the_values() {
    let robot = RobotConfig::embedded_default().unwrap();
    let instance = format!("test-{}-bridge", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("recording.rrd");
    let subs = Subscriptions::open(&instance).unwrap();
    let mut bridge = Bridge::new(
        &robot,
        &Sinks {
            rrd: Some(rrd.clone()),
            connect: None,
        },
        &instance,
        50.0,
    )
    .unwrap();

    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let plans = [
        TrialPlan {
            trial: 0,
            kind: PlanKind::Search as u32,
            params: [78.0, -0.08, 0.17, 0.49, -0.05],
            support_height_m: 0.475,
            has_support: 1,
            ..Default::default()
        },
        TrialPlan {
            trial: 1,
            kind: PlanKind::Search as u32,
            params: [90.0, 0.1, 0.2, 0.3, 0.4],
            support_height_m: 0.45,
            has_support: 1,
            ..Default::default()
        },
    ];
    let _p1 = publish(&node, &instance, ServiceKind::TrialPlan, &plans);
    // 1000 ticks of telemetry; ticks 500..=509 are never published (a gap the bridge counts).
    let telemetry: Vec<Telemetry> = (0..1000u64)
        .filter(|k| !(500..510).contains(k))
        .map(|k| Telemetry {
            tick: k,
            device_time_us: 1_000_000 + k * 5000,
            trial: 0,
            roll_rad: (k as f32 * 0.01).sin(),
            gauge_force_n: k as f32 * 0.25,
            ..Default::default()
        })
        .collect();
    let _p2 = publish(&node, &instance, ServiceKind::Telemetry, &telemetry);
    let truth: Vec<GroundTruth> = (0..200u64)
        .map(|k| GroundTruth {
            step: 2 * k,
            device_time_us: 1_000_000 + k * 5000,
            body_position_m: [0.0, 0.0, 0.43],
            body_orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            cog_height_m: 0.40 + k as f64 * 1e-4,
            rope_force_n: 3.0,
            // The shipped rig's four lines, 0.75 N each.
            rope_line_tension_n: [0.75, 0.75, 0.75, 0.75, 0.0, 0.0, 0.0, 0.0],
            rope_line_count: 4,
            support_height_m: 0.475,
            foot_contact: [1, 0, 0, 1],
            has_support: 1,
            ..Default::default()
        })
        .collect();
    let _p3 = publish(&node, &instance, ServiceKind::GroundTruth, &truth);
    let summaries = [
        EpisodeSummary {
            trial: 0,
            kind: PlanKind::Search as u32,
            completed: 1,
            fitness_pct: 41.5,
            mean_force_n: 12.0,
            ..Default::default()
        },
        EpisodeSummary {
            trial: 1,
            kind: PlanKind::Search as u32,
            completed: 1,
            fitness_pct: 37.25,
            mean_force_n: 13.0,
            ..Default::default()
        },
    ];
    let _p4 = publish(&node, &instance, ServiceKind::EpisodeSummary, &summaries);

    while subs.drain(&mut bridge).unwrap() > 0 {}
    bridge.finish().unwrap();
    let stats = bridge.stats();
    assert_eq!(stats.telemetry, 990);
    assert_eq!(
        stats.telemetry_dropped, 10,
        "the gap in the tick sequence is counted"
    );
    assert_eq!((stats.truth, stats.plans, stats.summaries), (200, 2, 2));
    drop(bridge);

    let rec = read_rrd(&rrd);
    for entity in [
        "/robot/body",
        "/robot/legs/true",
        "/robot/legs/commanded",
        "/robot/feet",
        "/rig/rope",
        "/rig/platform",
        "/rig/support_height",
        "/telemetry/attitude/roll_rad",
        "/telemetry/gauge_force_n",
        "/telemetry/joints_cmd_rad/11",
        "/telemetry/timing/lateness_us",
        "/truth/cog_height_m",
        "/truth/rope_line_tension_n",
        "/trial/fitness_pct",
        "/trial/best_fitness_pct",
        "/trial/params/h_mm",
        "/log/trials",
    ] {
        assert!(
            rec.contains_key(entity),
            "{entity} missing; the recording has {:?}",
            rec.keys().collect::<Vec<_>>()
        );
    }
    let (timelines, gauge) = &rec["/telemetry/gauge_force_n"];
    assert!(
        timelines.contains("tick") && timelines.contains("device_time"),
        "{timelines:?}"
    );
    let expected: Vec<f64> = telemetry
        .iter()
        .map(|t| f64::from(t.gauge_force_n))
        .collect();
    assert_eq!(gauge, &expected, "every gauge sample, in order");
    assert_eq!(rec["/trial/fitness_pct"].1, vec![41.5, 37.25]);
    assert_eq!(rec["/trial/best_fitness_pct"].1, vec![41.5, 41.5]);
    assert!(rec["/trial/fitness_pct"].0.contains("trial"));
    assert_eq!(rec["/trial/params/h_mm"].1, vec![78.0, 90.0]);
    assert_eq!(rec["/truth/cog_height_m"].1.len(), 200);
    assert!(rec["/robot/body"].0.contains("device_time"));
}
