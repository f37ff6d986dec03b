//! The synthetic stream the bridge's tests record: one simulated minute of a robot trotting on
//! its rope, three trials of it, as the simulator, the controller and the optimizer publish it.

#![allow(clippy::unwrap_used, dead_code)] // test helpers panic on failure by design

use slimdog_config::RobotConfig;
use slimdog_protocol::shm::*;
use slimdog_robot::Geometry;
use viewer_bridge::Bridge;

/// One simulated minute of a trotting robot on its rope, as the simulator and the controller
/// publish it (200 Hz telemetry and ground truth, the gauge at 80 Hz), through the bridge.
pub fn one_sim_minute(b: &mut Bridge) {
    let robot = RobotConfig::embedded_default().unwrap();
    // Every joint swings about the standing pose.
    let stance = Geometry::new(&robot).standing_pose(robot.controller.stance_height_m);
    let ticks = 12_000u64;
    for k in 0..ticks {
        three_trials(b, k);
        let t_s = k as f64 * 0.005;
        // A 0.5 s trot cycle: every joint swings.
        let phase = (t_s / 0.5).fract();
        let joints: [f32; 12] = std::array::from_fn(|j| {
            (stance[j] + 0.3 * (std::f64::consts::TAU * phase + j as f64).sin()) as f32
        });
        b.on_truth(&GroundTruth {
            step: k,
            device_time_us: k * 5000,
            body_position_m: [0.001 * t_s.sin(), 0.0, 0.43 + 0.005 * (7.0 * t_s).sin()],
            body_orientation_xyzw: [0.01 * (3.0 * t_s).sin(), 0.0, 0.0, 1.0],
            joint_angles_rad: joints.map(|q| q * 0.98),
            cog_height_m: 0.40 + 0.005 * (7.0 * t_s).sin(),
            rope_force_n: 8.0 + (7.0 * t_s).sin(),
            rope_line_tension_n: [2.0, 2.1, 1.9, 2.0, 0.0, 0.0, 0.0, 0.0]
                .map(|f| f + (5.0 * t_s).sin() as f32 * 0.1),
            rope_line_count: 4,
            support_height_m: 0.45,
            foot_contact: if phase < 0.5 {
                [1, 0, 0, 1]
            } else {
                [0, 1, 1, 0]
            },
            has_support: 1,
            servos_enabled: 1,
            ..Default::default()
        })
        .unwrap();
        b.on_telemetry(&Telemetry {
            tick: k,
            device_time_us: k * 5000,
            deadline_us: k * 5000 + 17,
            trial: (k / 4000) as i32,
            trial_phase: 2,
            roll_rad: (0.01 * (3.0 * t_s).sin()) as f32,
            pitch_rad: (0.02 * (2.0 * t_s).cos()) as f32,
            roll_rate_rad_s: (0.03 * (3.0 * t_s).cos()) as f32,
            pitch_rate_rad_s: (0.04 * (2.0 * t_s).sin()) as f32,
            gauge_force_n: (8.0 + (7.0 * t_s).sin()) as f32,
            gauge_new: u8::from((k * 80) / 200 != (k.max(1) - 1) * 80 / 200),
            gait_phase: phase as f32,
            joint_cmd_rad: joints,
            stance_mask: if phase < 0.5 { 0b1001 } else { 0b0110 },
            servos_enabled: 1,
            lateness_us: 20 + (k % 7) as u32,
            compute_us: 30 + (k % 5) as u32,
            round_trip_us: 900 + (k % 11) as u32,
            ..Default::default()
        })
        .unwrap();
    }
}

/// Three trials of 20 s in the minute, as the main job runs them: a plan at each start, a
/// summary at each end (a 15 s trot from 3 s in).
pub fn three_trials(b: &mut Bridge, k: u64) {
    let trial = (k / 4000) as u32;
    let t_us = k * 5000;
    if k.is_multiple_of(4000) {
        b.on_plan(&TrialPlan {
            trial,
            kind: PlanKind::Search as u32,
            params: [78.0, -0.08, 0.17, 0.49, -0.05],
            support_height_m: 0.45,
            has_support: 1,
            ..Default::default()
        })
        .unwrap();
    }
    if k % 4000 == 3999 {
        let start = t_us - 3999 * 5000;
        b.on_summary(&EpisodeSummary {
            trial,
            kind: PlanKind::Search as u32,
            completed: 1,
            fitness_pct: 60.0 + 5.0 * f64::from(trial),
            trial_device_time_us: [start, t_us],
            trot_device_time_us: [start + 3_000_000, start + 18_000_000],
            // The second trial is called a fall 5 s into its trot.
            end_reason: if trial == 1 {
                TrialEnd::FallTilted as u32
            } else {
                TrialEnd::Completed as u32
            },
            fall_trot_s: if trial == 1 { 5.0 } else { -1.0 },
            ..Default::default()
        })
        .unwrap();
    }
}
