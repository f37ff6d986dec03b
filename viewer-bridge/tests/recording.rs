//! A scripted stream of telemetry, ground truth, plans and summaries on a test-unique instance,
//! bridged into an .rrd file, read back with Rerun's own decoder: the entities and the values
//! are there, on the source's timelines.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;

use iceoryx2::prelude::*;
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::*;
use viewer_bridge::{Bridge, Rates, RecordingIdentity, Sinks, Subscriptions};

mod support;
use support::one_sim_minute;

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

/// What the recording holds of one entity.
#[derive(Debug, Default)]
struct Entity {
    /// Timelines of its temporal chunks.
    timelines: BTreeSet<String>,
    /// Rows logged statically.
    static_rows: usize,
    /// Rows on timelines.
    temporal_rows: usize,
    /// Scalar values of its temporal rows, in order, every instance.
    scalars: Vec<f64>,
    /// Components it has (`Archetype:field`).
    components: BTreeSet<String>,
}

/// What a recording file holds.
#[derive(Debug, Default)]
struct Recording {
    entities: BTreeMap<String, Entity>,
    /// Every timeline of the recording store.
    timelines: BTreeSet<String>,
    /// Recording ids of the recording store's messages.
    recording_ids: BTreeSet<String>,
    /// Whether a blueprint came with it.
    blueprint: bool,
}

fn read_rrd(path: &std::path::Path) -> Recording {
    let file = std::fs::File::open(path).unwrap();
    let mut out = Recording::default();
    let decoder =
        re_log_encoding::Decoder::<re_log_types::LogMsg>::decode_eager(BufReader::new(file))
            .unwrap();
    for msg in decoder {
        let msg = msg.unwrap();
        let re_log_types::LogMsg::ArrowMsg(store, arrow) = msg else {
            continue;
        };
        if store.is_blueprint() {
            out.blueprint = true;
            continue;
        }
        out.recording_ids
            .insert(store.recording_id().as_str().to_string());
        let chunk = re_chunk::Chunk::from_arrow_msg(&arrow).unwrap();
        let entry = out
            .entities
            .entry(chunk.entity_path().to_string())
            .or_default();
        if chunk.is_static() {
            entry.static_rows += chunk.num_rows();
        } else {
            entry.temporal_rows += chunk.num_rows();
        }
        for name in chunk.timelines().keys() {
            entry.timelines.insert(name.to_string());
            out.timelines.insert(name.to_string());
        }
        for d in chunk.component_descriptors() {
            entry.components.insert(d.component.as_str().to_string());
            if d.component.as_str().ends_with("scalars") && !chunk.is_static() {
                for slice in chunk.iter_slices::<f64>(d.component) {
                    entry.scalars.extend_from_slice(slice);
                }
            }
        }
    }
    out
}

/// A bridge recording every series sample and the scene at 50 Hz (`rates: None`), or at `rates`.
fn bridge_at(
    robot: &RobotConfig,
    rrd: &std::path::Path,
    instance: &str,
    id: &str,
    rates: Option<Rates>,
) -> Bridge {
    Bridge::new(
        robot,
        &Sinks {
            rrd: Some(rrd.to_path_buf()),
            connect: None,
        },
        &RecordingIdentity {
            name: instance.to_string(),
            id: Some(id.to_string()),
        },
        rates.unwrap_or(Rates::full(50.0)),
    )
    .unwrap()
}

fn bridge(robot: &RobotConfig, rrd: &std::path::Path, instance: &str, id: &str) -> Bridge {
    bridge_at(robot, rrd, instance, id, None)
}

#[test]
fn the_recording_holds_the_entities_and_the_values() {
    let robot = RobotConfig::embedded_default().unwrap();
    let per = robot.physics_steps_per_period();
    let instance = format!("test-{}-bridge", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("recording.rrd");
    let subs = Subscriptions::open(&instance).unwrap();
    let mut bridge = bridge(&robot, &rrd, &instance, "run-under-test");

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
    // 1000 ticks of telemetry; ticks 500..=509 are never published (a gap the bridge counts);
    // the gauge is new on two ticks of five (80 Hz on the 200 Hz loop).
    let telemetry: Vec<Telemetry> = (0..1000u64)
        .filter(|k| !(500..510).contains(k))
        .map(|k| Telemetry {
            tick: k,
            device_time_us: 1_000_000 + k * 5000,
            trial: 0,
            roll_rad: (k as f32 * 0.01).sin(),
            pitch_rad: 0.5,
            gauge_force_n: k as f32 * 0.25,
            gauge_new: u8::from(k % 5 == 0 || k % 5 == 2),
            ..Default::default()
        })
        .collect();
    let _p2 = publish(&node, &instance, ServiceKind::Telemetry, &telemetry);
    // 200 control periods of ground truth (1 s); one sample a period, on its own clock.
    let truth: Vec<GroundTruth> = (0..200u64)
        .map(|k| GroundTruth {
            step: k * per,
            device_time_us: 1_000_000 + k * 5000,
            body_position_m: [0.0, 0.0, 0.43],
            body_orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            // Every joint turns 0.01 rad a period, past the scene's dead band at every frame.
            joint_angles_rad: [k as f32 * 0.01; 12],
            cog_height_m: 0.40 + k as f64 * 1e-4,
            rope_force_n: 3.0,
            // The shipped rig's four lines, 0.75 N each.
            rope_line_tension_n: [0.75, 0.75, 0.75, 0.75, 0.0, 0.0, 0.0, 0.0],
            rope_line_count: 4,
            support_height_m: 0.475,
            foot_contact: [1, 0, 0, 1],
            has_support: 1,
            // Wear: a foot impact completes at periods 50 and 120, a link touches the ground
            // from 150 to 159 (a fall) and leaves it at 160.
            wear: WearCounters {
                foot_impacts: u32::from(k >= 50) + u32::from(k >= 120),
                foot_impact_last_n_s: if k >= 120 { 0.75 } else { 0.5 },
                foot_impact_n_s: 1.25,
                link_impacts: u32::from(k >= 160),
                link_impact_last_n_s: 0.2,
                link_on_ground: u8::from((150..160).contains(&k)),
                servo_work_j: k as f64 * 0.01,
                ..Default::default()
            },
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
            trot_device_time_us: [1_100_000, 1_900_000],
            trial_device_time_us: [1_000_000, 2_000_000],
            proxy_wear: ProxyWear {
                accel_peak_m_s2: 14.0,
                ..Default::default()
            },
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
    assert_eq!(stats.truth_dropped, 0, "no ground truth was lost");
    assert_eq!((stats.truth, stats.plans, stats.summaries), (200, 2, 2));
    drop(bridge);

    let rec = read_rrd(&rrd);
    let e = &rec.entities;
    for entity in [
        "/",
        "/robot/body",
        "/robot/body/box",
        "/robot/body/FL",
        "/robot/body/FL/bracket",
        "/robot/body/FL/thigh",
        "/robot/body/FL/thigh/link",
        "/robot/body/RR/thigh/shank",
        "/robot/body/RR/thigh/shank/link",
        "/robot/body/RR/thigh/shank/foot",
        "/rig/rope",
        "/rig/platform",
        "/rig/support_height",
        "/ground",
        "/telemetry/attitude",
        "/telemetry/gauge_force_n",
        "/telemetry/joints_cmd_rad",
        "/telemetry/health",
        "/telemetry/state",
        "/truth/cog_height_m",
        "/truth/rope_force_n",
        "/truth/joints_rad",
        "/trial/fitness_pct",
        "/trial/best_fitness_pct",
        "/trial/params/h_mm",
        "/log/trials",
        "/log/falls",
        "/log/bridge",
        "/trial/info",
        "/trials/000/hip_knee_rad",
        "/trials/000/cog_height_m",
        "/events/fall/truth",
    ] {
        assert!(
            e.contains_key(entity),
            "{entity} missing; the recording has {:?}",
            e.keys().collect::<Vec<_>>()
        );
    }

    // Source timelines only: no log_time, no log_tick.
    let expected: BTreeSet<String> = ["tick", "device_time", "trial", "trial_time"]
        .map(String::from)
        .into();
    assert_eq!(rec.timelines, expected);
    assert_eq!(
        rec.recording_ids,
        BTreeSet::from(["run-under-test".to_string()]),
        "one recording id, the one given"
    );
    assert!(rec.blueprint, "the layout comes with the recording");

    // The gauge only when its sample is new, every such sample, in order, on tick and time.
    let gauge = &e["/telemetry/gauge_force_n"];
    assert_eq!(
        gauge.timelines,
        ["device_time", "tick"].map(String::from).into()
    );
    let new_gauge: Vec<f64> = telemetry
        .iter()
        .filter(|t| t.gauge_new == 1)
        .map(|t| f64::from(t.gauge_force_n))
        .collect();
    assert_eq!(gauge.scalars, new_gauge);
    // Attitude: one row per tick, four instances (roll, pitch and their rates).
    let att = &e["/telemetry/attitude"];
    assert_eq!(att.temporal_rows, 990);
    assert_eq!(att.scalars.len(), 4 * 990);
    let roll: Vec<f64> = att.scalars.chunks(4).map(|r| r[0]).collect();
    let sent: Vec<f64> = telemetry.iter().map(|t| f64::from(t.roll_rad)).collect();
    assert_eq!(roll, sent);
    assert!(att.scalars.chunks(4).all(|r| r[1] == 0.5));
    assert_eq!(e["/telemetry/joints_cmd_rad"].scalars.len(), 12 * 990);
    assert_eq!(e["/truth/joints_rad"].scalars.len(), 12 * 200);
    // The gauge's axis, then the four lines.
    let rope = &e["/truth/rope_force_n"].scalars;
    assert_eq!(rope.len(), 5 * 200);
    assert_eq!(rope[..5], [3.0, 0.75, 0.75, 0.75, 0.75]);
    // The names of the series, once, statically.
    for entity in [
        "/telemetry/attitude",
        "/truth/joints_rad",
        "/telemetry/joints_cmd_rad",
    ] {
        assert!(e[entity].static_rows >= 1, "{entity}: no static names");
        assert!(
            e[entity].components.iter().any(|c| c.ends_with("names")),
            "{entity}: {:?}",
            e[entity].components
        );
    }

    // Ground truth on its own time only, never a (stale) controller tick.
    for entity in [
        "/truth/cog_height_m",
        "/truth/joints_rad",
        "/robot/body/FL/thigh",
        "/rig/rope",
        "/events/fall/truth",
    ] {
        assert_eq!(
            e[entity].timelines,
            BTreeSet::from(["device_time".to_string()]),
            "{entity}"
        );
    }
    assert_eq!(e["/truth/cog_height_m"].scalars.len(), 200);
    // Per-trial data on `trial` and on `device_time` (at the trial's end; the plans at the
    // latest device time seen), so that the views opened on `device_time` show it.
    for entity in [
        "/trial/fitness_pct",
        "/trial/params/h_mm",
        "/log/trials",
        "/trial/info",
    ] {
        assert_eq!(
            e[entity].timelines,
            ["device_time", "trial"].map(String::from).into(),
            "{entity}"
        );
    }
    // The trial's text: at each plan, and again at the summary's trial start with its fitness.
    assert_eq!(e["/trial/info"].temporal_rows, 3);
    // Trial 0's trace: every truth sample of its trial window (1.0 s to 1.995 s), on its own
    // trot's time and on device time; trial 1's summary has no window, so no trace.
    let trace = &e["/trials/000/hip_knee_rad"];
    assert_eq!(
        trace.timelines,
        ["device_time", "trial_time"].map(String::from).into()
    );
    assert_eq!(trace.temporal_rows, 200);
    assert_eq!(trace.scalars.len(), 2 * 200);
    let cog = &e["/trials/000/cog_height_m"].scalars;
    assert_eq!(cog.len(), 200);
    assert!((cog[0] - 0.40).abs() < 1e-12 && (cog[199] - (0.40 + 199e-4)).abs() < 1e-12);
    assert!(!e.contains_key("/trials/001/hip_knee_rad"));
    assert_eq!(e["/trial/fitness_pct"].scalars, vec![41.5, 37.25]);
    // The wear: each foot impact a point at its time, the link's touch and the fall as warnings;
    // per trial the proxies, and the ground truth of the trial whose trot the segment holds (the
    // second summary has no trot window).
    assert_eq!(e["/wear/foot_impact_n_s"].scalars, vec![0.5, 0.75]);
    assert_eq!(e["/log/wear"].temporal_rows, 1, "the link's touch at 160");
    assert_eq!(e["/log/falls"].temporal_rows, 1, "the fall at 150");
    // The fall a marker on the CoG plot, at the CoG height it happened at.
    assert_eq!(e["/events/fall/truth"].scalars, vec![0.40 + 150.0 * 1e-4]);
    assert_eq!(
        e["/trial/wear/proxy/accel_peak_m_s2"].scalars,
        vec![14.0, 0.0]
    );
    assert_eq!(e["/trial/wear/truth/falls"].scalars, vec![1.0]);
    assert!((e["/trial/wear/truth/servo_work_j"].scalars[0] - 1.99).abs() < 1e-9);
    assert_eq!(e["/trial/best_fitness_pct"].scalars, vec![41.5, 41.5]);
    assert_eq!(e["/trial/params/h_mm"].scalars, vec![78.0, 90.0]);

    // The scene at 50 Hz of device time: 1 s of truth is 50 frames of every (moving) joint and
    // of the rope; the telemetry draws nothing while ground truth comes.
    for j in 0..12 {
        let entity = format!("/{}", viewer_bridge::scene::joint_entity(j / 3, j % 3));
        assert_eq!(e[&entity].temporal_rows, 50, "{entity}");
        assert!(
            e[&entity]
                .components
                .iter()
                .any(|c| c.starts_with("Transform3D:rotation_axis_angle")),
            "{entity}: {:?}",
            e[&entity].components
        );
    }
    assert_eq!(e["/rig/rope"].temporal_rows, 50);
    // Each part's shape once, statically, in its joint's frame; each foot's colour only when
    // its contact changes (it did not here).
    for part in [
        "/robot/body/FR/bracket",
        "/robot/body/FR/thigh/link",
        "/robot/body/FR/thigh/shank/link",
    ] {
        assert_eq!(
            (e[part].static_rows, e[part].temporal_rows),
            (1, 0),
            "{part}"
        );
        assert!(
            e[part]
                .components
                .iter()
                .any(|c| c.starts_with("Capsules3D:")),
            "{part}: {:?}",
            e[part].components
        );
    }
    assert_eq!(e["/robot/body/FR/thigh/shank/foot"].temporal_rows, 1);
    // The body: a Transform3D per truth frame, its box once, statically, in its own frame.
    assert_eq!(e["/robot/body"].temporal_rows, 50);
    assert!(
        e["/robot/body"]
            .components
            .iter()
            .any(|c| c.starts_with("Transform3D:")),
        "{:?}",
        e["/robot/body"].components
    );
    assert_eq!(
        (
            e["/robot/body/box"].static_rows,
            e["/robot/body/box"].temporal_rows
        ),
        (1, 0)
    );
    assert_eq!(e["/"].static_rows, 1, "ViewCoordinates, statically");
    assert_eq!(e["/rig/platform"].temporal_rows, 0);
    // The support height only when it changes (it did not here), its colour statically.
    assert_eq!(e["/rig/support_height"].temporal_rows, 1);
    assert_eq!(e["/rig/support_height"].static_rows, 1);
}

/// Ground-truth samples from a config whose steps per period is `per`, with the samples of
/// `lost` periods missing.
fn truth_with_gaps(per: u64, count: u64, lost: &[u64]) -> Vec<GroundTruth> {
    (0..count)
        .filter(|k| !lost.contains(k))
        .map(|k| GroundTruth {
            step: k * per,
            device_time_us: k * 5000,
            body_orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            ..Default::default()
        })
        .collect()
}

#[test]
fn lost_ground_truth_is_counted_in_control_periods() {
    let dir = tempfile::tempdir().unwrap();
    // One physics step per period (the shipped config) and four (a finer physics step).
    let mut robot = RobotConfig::embedded_default().unwrap();
    for dt in [robot.sim.physics_dt_s, robot.sim.physics_dt_s / 4.0] {
        robot.sim.physics_dt_s = dt;
        let per = robot.physics_steps_per_period();
        let rrd = dir.path().join(format!("truth-{per}.rrd"));
        let mut b = bridge(&robot, &rrd, "truth-gaps", "truth-gaps");
        // Periods 10, 11, 12 and 50 never arrive: 4 lost.
        for g in truth_with_gaps(per, 100, &[10, 11, 12, 50]) {
            b.on_truth(&g).unwrap();
        }
        assert_eq!(b.stats().truth, 96);
        assert_eq!(b.stats().truth_dropped, 4, "{per} steps per period");
        // A new simulator (a resumed run) starts its steps again: nothing is lost there.
        for g in truth_with_gaps(per, 20, &[]) {
            b.on_truth(&g).unwrap();
        }
        assert_eq!(b.stats().truth_dropped, 4);
        b.finish().unwrap();
    }
}

#[test]
fn without_ground_truth_the_body_follows_the_estimated_attitude() {
    let robot = RobotConfig::embedded_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("robot.rrd");
    let mut b = bridge(&robot, &rrd, "real-robot", "real-robot");
    // 2 s of a real robot's telemetry, no simulator.
    for k in 0..400u64 {
        b.on_telemetry(&Telemetry {
            tick: k,
            device_time_us: k * 5000,
            roll_rad: 0.1,
            ..Default::default()
        })
        .unwrap();
    }
    b.finish().unwrap();
    drop(b);
    let rec = read_rrd(&rrd);
    let body = &rec.entities["/robot/body"];
    // The scene at 50 Hz, in the second second only (the first waits for a simulator's ground
    // truth that may be late): the body, and the commanded joints, which hold still here, so
    // once (a joint is logged again only past the scene's dead band); no foot contacts.
    assert_eq!(body.temporal_rows, 50);
    assert_eq!(rec.entities["/robot/body/FL/thigh/shank"].temporal_rows, 1);
    assert_eq!(
        rec.entities["/robot/body/FL/thigh/shank/foot"].temporal_rows,
        0
    );
    assert_eq!(
        body.timelines,
        ["device_time", "tick"].map(String::from).into()
    );
}

/// The recording of [`one_sim_minute`] at `rates` (`None`: every sample): its bytes, and the
/// bytes of each entity, largest first.
fn minute_at(rates: Option<Rates>) -> (u64, Vec<(String, u64)>) {
    let robot = RobotConfig::embedded_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("minute.rrd");
    let mut b = bridge_at(&robot, &rrd, "minute", "minute", rates);
    one_sim_minute(&mut b);
    b.finish().unwrap();
    drop(b);
    let bytes = std::fs::metadata(&rrd).unwrap().len();
    (bytes, viewer_bridge::sizes::entity_sizes(&rrd).unwrap())
}

#[test]
fn the_recording_of_a_simulated_minute_stays_small() {
    let (bytes, sizes) = minute_at(Some(Rates::default()));
    eprintln!("one simulated minute at the default rates: {bytes} bytes");
    for (entity, b) in sizes.iter().take(15) {
        eprintln!("{b:>10}  {entity}");
    }
    let (full, _) = minute_at(None);
    eprintln!("one simulated minute with every series sample: {full} bytes");
    // The target: 2 MB per simulated minute with the default entities.
    assert!(bytes <= 2_000_000, "{bytes} bytes for one simulated minute");
    // The messages account for most of the file; the rest is the stream's header and the
    // footer's index of the chunks (measured 216 kB of 1.88 MB here).
    let total: u64 = sizes.iter().map(|(_, b)| b).sum();
    eprintln!("the messages: {total} bytes");
    assert!(
        total <= bytes && total * 10 >= bytes * 8,
        "{total} of {bytes}"
    );
    // Full rate is what it says: more.
    assert!(full > bytes);
}
