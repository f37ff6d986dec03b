//! The payloads of the services: a control tick's [`Telemetry`], the optimizer's [`TrialPlan`],
//! a trial's [`EpisodeSummary`] with its [`ProxyWear`], and the simulator's [`GroundTruth`] with
//! its [`WearCounters`].

use iceoryx2::prelude::*;

use super::LEG_COUNT;
use crate::PARAM_COUNT;
use crate::wire::SERVO_COUNT;

#[cfg(doc)]
use super::{ControlState, PlanKind, StallCause, TrialEnd, TrialPhase};

/// One control tick, published by the controller every tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("slimdog.Telemetry.v2")]
#[repr(C)]
pub struct Telemetry {
    /// Control tick since the controller started.
    pub tick: u64,
    /// Device time of the sensor frame used by this tick, µs (unwrapped to 64 bits).
    pub device_time_us: u64,
    /// Controller clock at the tick's deadline, µs.
    pub deadline_us: u64,
    /// Trial index, or -1 between trials.
    pub trial: i32,
    /// [`TrialPhase`] code.
    pub trial_phase: u32,
    /// Estimated roll, rad.
    pub roll_rad: f32,
    /// Estimated pitch, rad.
    pub pitch_rad: f32,
    /// Roll rate (about body x), rad/s.
    pub roll_rate_rad_s: f32,
    /// Pitch rate (about body y), rad/s.
    pub pitch_rate_rad_s: f32,
    /// Accelerometer, body frame, m/s².
    pub accel_m_s2: [f32; 3],
    /// Gyroscope, body frame, rad/s.
    pub gyro_rad_s: [f32; 3],
    /// Rope tension from the gauge, N.
    pub gauge_force_n: f32,
    /// Position in the trot cycle, 0..1.
    pub gait_phase: f32,
    /// Commanded joint angles, rad, index 3 * leg + joint (legs FL, FR, RL, RR; joints hip
    /// roll, hip pitch, knee).
    pub joint_cmd_rad: [f32; SERVO_COUNT],
    /// Commanded pulse widths per channel, µs.
    pub pulse_us: [u16; SERVO_COUNT],
    /// Bit i set: leg i is in stance.
    pub stance_mask: u8,
    /// 1 when this tick's sensor frame was stale (reused).
    pub stale: u8,
    /// 1 when the gauge sample is new this tick.
    pub gauge_new: u8,
    /// 1 when the servos are enabled.
    pub servos_enabled: u8,
    /// Wake-up lateness of this tick, µs.
    pub lateness_us: u32,
    /// Compute time of the previous tick, µs.
    pub compute_us: u32,
    /// Stale ticks since start.
    pub stale_total: u32,
    /// Overrun ticks since start.
    pub overruns_total: u32,
    /// Rejected (NaN, saturated) sensor samples since start.
    pub rejected_samples_total: u32,
    /// Malformed frames received since start.
    pub link_errors_total: u32,
    /// Round trip of the newest answer (its command's send to its arrival), µs; 0 before the
    /// first.
    pub round_trip_us: u32,
    /// [`ControlState`] code.
    pub control_state: u32,
    /// [`StallCause`] code of the current (or last) run of stale ticks; 0 when none.
    pub stall_cause: u32,
    /// Holds (gait frozen, standing pose, waiting for the link) since start.
    pub holds_total: u32,
    /// The device's own count of malformed frames it received (from its sensor frames).
    pub device_rx_errors: u32,
    /// Sensor frames whose PULSE_CLAMPED flag said the device clamped a pulse, since start.
    pub device_clamps_total: u32,
}

impl Telemetry {
    /// The names of every field, in declaration order: what a consumer that must record or
    /// forward every field (the viewer bridge) checks its own table against. A test below
    /// compares it with the struct itself, so a field added to [`Telemetry`] and not here fails.
    pub const FIELDS: &'static [&'static str] = &[
        "tick",
        "device_time_us",
        "deadline_us",
        "trial",
        "trial_phase",
        "roll_rad",
        "pitch_rad",
        "roll_rate_rad_s",
        "pitch_rate_rad_s",
        "accel_m_s2",
        "gyro_rad_s",
        "gauge_force_n",
        "gait_phase",
        "joint_cmd_rad",
        "pulse_us",
        "stance_mask",
        "stale",
        "gauge_new",
        "servos_enabled",
        "lateness_us",
        "compute_us",
        "stale_total",
        "overruns_total",
        "rejected_samples_total",
        "link_errors_total",
        "round_trip_us",
        "control_state",
        "stall_cause",
        "holds_total",
        "device_rx_errors",
        "device_clamps_total",
    ];
}

/// The next trial, published by the optimizer.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("slimdog.TrialPlan.v1")]
#[repr(C)]
pub struct TrialPlan {
    /// Trial index, 0-based.
    pub trial: u32,
    /// [`PlanKind`] code.
    pub kind: u32,
    /// Identifies the experiment and seed, so a controller never runs another run's plan.
    pub run_id: u64,
    /// x0..x4 of the paper's Table 1: h (mm), kp1, kv1, kp2, kv2.
    pub params: [f64; PARAM_COUNT],
    /// Support height above the ground, m (valid when `has_support` is 1).
    pub support_height_m: f64,
    /// 1 when there is a rope, 0 for no support at all.
    pub has_support: u8,
    /// Reserved, 0.
    pub reserved: [u8; 7],
    /// Standing before the trot, s.
    pub settle_s: f64,
    /// The trot, s.
    pub trot_s: f64,
    /// Standing after the trot, s.
    pub rest_s: f64,
}

/// The outcome of one trial, published by the controller at the end of the trial.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("slimdog.EpisodeSummary.v4")]
#[repr(C)]
pub struct EpisodeSummary {
    /// Trial index, as in the plan.
    pub trial: u32,
    /// [`PlanKind`] code, as in the plan.
    pub kind: u32,
    /// The plan's run id.
    pub run_id: u64,
    /// The parameters that ran.
    pub params: [f64; PARAM_COUNT],
    /// Support height, m (valid when `has_support` is 1).
    pub support_height_m: f64,
    /// 1 with a rope, 0 without.
    pub has_support: u8,
    /// 1 when the trot ran its full time; 0 when it was cut short (`end_reason` says why) and
    /// its fitness must not be scored.
    pub completed: u8,
    /// Reserved, 0.
    pub reserved: [u8; 2],
    /// [`TrialEnd`] code: why the trial ended.
    pub end_reason: u32,
    /// The paper's fitness: percentage of the robot's weight it carried itself over the trot,
    /// 100 * (1 - mean force / (m g)), clipped to 0..=100.
    pub fitness_pct: f64,
    /// The paper's literal form: the sum over gauge samples of 1 / force, 1/N.
    pub inverse_force_sum: f64,
    /// Mean rope force over the trot, N.
    pub mean_force_n: f64,
    /// Peak rope force over the trot, N.
    pub peak_force_n: f64,
    /// New gauge samples in the trot window.
    pub gauge_samples: u32,
    /// Control ticks in the trial.
    pub ticks: u32,
    /// Stale ticks in the trial.
    pub stale_ticks: u32,
    /// Overruns in the trial.
    pub overruns: u32,
    /// Safe stops in the trial.
    pub safe_stops: u32,
    /// Rejected sensor samples in the trial.
    pub rejected_samples: u32,
    /// Wake-up lateness percentiles over the trial, µs: p50, p99, p99.9, max.
    pub lateness_us: [u32; 4],
    /// Compute time percentiles over the trial, µs: p50, p99, p99.9, max.
    pub compute_us: [u32; 4],
    /// Device time at the start and end of the trot, µs.
    pub trot_device_time_us: [u64; 2],
    /// Device time of the trial's first and last tick (settle to rest), µs.
    pub trial_device_time_us: [u64; 2],
    /// The wear a real robot's own sensors show over the whole trial.
    pub proxy_wear: ProxyWear,
    /// When the robot fell, s into the trot (`end_reason` a fall), or -1 (it did not).
    pub fall_trot_s: f64,
}

/// The wear of a trial as a real robot's own sensors show it (IMU and gauge, over the whole
/// trial: settle, trot and rest), computed by the controller from what it reads, so the wear
/// ledger works with `--serial` too. The simulator's ground truth beside it is
/// [`WearCounters`].
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[serde(default)]
#[repr(C)]
pub struct ProxyWear {
    /// Largest magnitude of the accelerometer's reading (specific force, gravity included),
    /// m/s² (a robot at rest reads 9.81).
    pub accel_peak_m_s2: f64,
    /// Root mean square of the accelerometer magnitude minus g, m/s² (0 at rest: the shaking).
    pub accel_rms_m_s2: f64,
    /// IMU samples with any axis at the end of its range (a shock beyond the range, or a spin).
    pub imu_saturated_samples: u32,
    /// IMU samples read.
    pub imu_samples: u32,
    /// Largest gauge reading, N (the whole trial; `peak_force_n` is the trot's).
    pub gauge_peak_n: f64,
    /// Time the gauge read at or above the load cell's rated capacity, s (each sample counts
    /// for one gauge period).
    pub gauge_over_capacity_s: f64,
    /// Gauge samples read.
    pub gauge_samples: u32,
    /// Falls the controller's own attitude estimate shows: the estimated tilt past the wear
    /// ledger's fall angle, with its recovery time (what a real robot can tell of a fall).
    pub attitude_falls: u32,
    /// Time the estimated tilt was past the fall angle, s.
    pub tilted_s: f64,
}

/// The simulator's wear counters, kept at its physics rate (every step, not every control
/// period: an impact lasts a few milliseconds) and carried by each [`GroundTruth`] sample.
/// Sums are cumulative since the simulator started, so the wear between any two samples is
/// their difference and a lost sample loses nothing; the peaks are since the last
/// segment boundary (a `SetSupport` command, a trial's start, or the servos going off; counted
/// in `segments`). What each figure
/// means physically: `docs/ARCHITECTURE.md`, "Wear ledger"; the thresholds: the robot's
/// `[wear]` table.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
pub struct WearCounters {
    /// Impact impulse at the feet, N·s: their share of the ground's impulse on the robot in
    /// excess of the quasi-static load (weight minus the rope's pull), summed over the steps
    /// where the excess force is above `wear.impact_threshold_n`. A drop from height h onto the
    /// feet delivers about m·sqrt(2 g h).
    pub foot_impact_n_s: f64,
    /// Foot impacts (runs of consecutive steps above the threshold) completed.
    pub foot_impacts: u32,
    /// Joint-limit hits: entries of a joint into `wear.joint_limit_band_rad` of a mechanical
    /// stop.
    pub joint_limit_hits: u32,
    /// The impulse of the last completed foot impact, N·s.
    pub foot_impact_last_n_s: f64,
    /// The largest foot impact since the last segment boundary, N·s.
    pub foot_impact_peak_n_s: f64,
    /// Impact impulse on any part but the feet (body, brackets, thighs, shanks), N·s: their share
    /// of the ground's impulse beyond the quasi-static load, in the steps above the threshold (a
    /// part resting on the ground carries weight and adds nothing).
    pub link_impact_n_s: f64,
    /// Impacts of those parts completed.
    pub link_impacts: u32,
    /// Segment boundaries the device marked: each [`crate::wire::SetSupport`] it took (a
    /// trial's start) and each time its servos went off (disabled, or its watchdog), so that a
    /// trial's segment ends with its servos' power.
    pub segments: u32,
    /// The impulse of the last completed impact of the other parts, N·s.
    pub link_impact_last_n_s: f64,
    /// The largest impact of the other parts since the last segment boundary, N·s.
    pub link_impact_peak_n_s: f64,
    /// The servos' mechanical work, J: the sum over servos and steps of |τ_motor · ω| dt.
    pub servo_work_j: f64,
    /// Each servo's thermal load, N²·m²·s: the integral of τ_motor², proportional to its
    /// copper loss ∫ I² R dt (a DC motor's current is proportional to its torque).
    pub servo_thermal_n2m2_s: [f64; SERVO_COUNT],
    /// Time each servo's drive spent at its torque limit (full duty), s.
    pub servo_saturated_s: [f64; SERVO_COUNT],
    /// The rope's impulse on the robot, N·s (the integral of the gauge's force).
    pub rope_impulse_n_s: f64,
    /// The largest rope force since the last segment boundary, N.
    pub rope_force_peak_n: f64,
    /// 1 when any part but the feet touched the ground in the last step.
    pub link_on_ground: u8,
    /// Reserved, 0.
    pub reserved: [u8; 7],
}

/// The simulator's ground truth, published every control period (the analogue of the paper's
/// video analysis). The controller never reads it.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("slimdog.GroundTruth.v4")]
#[repr(C)]
pub struct GroundTruth {
    /// Physics step count.
    pub step: u64,
    /// Device time, µs, on the same clock as the sensor frames (unwrapped).
    pub device_time_us: u64,
    /// Body centre position in the world, m (z up, ground at 0).
    pub body_position_m: [f64; 3],
    /// Body orientation, unit quaternion x, y, z, w.
    pub body_orientation_xyzw: [f64; 4],
    /// Body linear velocity in the world, m/s.
    pub body_velocity_m_s: [f64; 3],
    /// Body angular velocity in the world, rad/s.
    pub body_angular_velocity_rad_s: [f64; 3],
    /// Joint angles, rad, index 3 * leg + joint.
    pub joint_angles_rad: [f32; SERVO_COUNT],
    /// Height of the whole robot's centre of gravity above the ground, m.
    pub cog_height_m: f64,
    /// What the gauge feels, N: the vertical sum of the rope lines' pulls (the force along the
    /// load cell's axis), before the ADC.
    pub rope_force_n: f64,
    /// Tension of each rope line, N, in the order of the rig's ropes and lines (unused: 0).
    pub rope_line_tension_n: [f32; crate::MAX_ROPE_LINES],
    /// Where each line wraps the robot: its contacts from the eyelet towards the hook, world,
    /// m (`rope_line_contact_count` of each are used; none: the line runs straight).
    pub rope_line_contacts_m: [[[f32; 3]; crate::MAX_LINE_CONTACTS]; crate::MAX_ROPE_LINES],
    /// How deep any line's path ran inside a part of the robot it wraps in this step, m (0:
    /// every line clears the robot).
    pub rope_line_penetration_m: f64,
    /// Support height, m (valid when `has_support` is 1).
    pub support_height_m: f64,
    /// 1 per foot in contact with the ground (FL, FR, RL, RR).
    pub foot_contact: [u8; LEG_COUNT],
    /// 1 with a rope.
    pub has_support: u8,
    /// 1 when the servos are enabled.
    pub servos_enabled: u8,
    /// Number of rope lines in `rope_line_tension_n`.
    pub rope_line_count: u8,
    /// Reserved, 0.
    pub reserved: [u8; 1],
    /// How many contacts of `rope_line_contacts_m` each line has.
    pub rope_line_contact_count: [u8; crate::MAX_ROPE_LINES],
    /// The wear counters.
    pub wear: WearCounters,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The field names of a struct, from its pretty `Debug` form (one `name: value` line per
    /// field at the first indentation level).
    fn debug_field_names(pretty: &str) -> Vec<String> {
        pretty
            .lines()
            .filter_map(|l| {
                let rest = l.strip_prefix("    ")?;
                if rest.starts_with(' ') {
                    return None;
                }
                let (name, _) = rest.split_once(':')?;
                Some(name.to_string())
            })
            .collect()
    }

    #[test]
    fn telemetry_fields_name_every_field() {
        // A struct literal without `..`: a new field does not compile here until it is given,
        // and the Debug form then shows it to the comparison below.
        let t = Telemetry {
            tick: 0,
            device_time_us: 0,
            deadline_us: 0,
            trial: 0,
            trial_phase: 0,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            roll_rate_rad_s: 0.0,
            pitch_rate_rad_s: 0.0,
            accel_m_s2: [0.0; 3],
            gyro_rad_s: [0.0; 3],
            gauge_force_n: 0.0,
            gait_phase: 0.0,
            joint_cmd_rad: [0.0; SERVO_COUNT],
            pulse_us: [0; SERVO_COUNT],
            stance_mask: 0,
            stale: 0,
            gauge_new: 0,
            servos_enabled: 0,
            lateness_us: 0,
            compute_us: 0,
            stale_total: 0,
            overruns_total: 0,
            rejected_samples_total: 0,
            link_errors_total: 0,
            round_trip_us: 0,
            control_state: 0,
            stall_cause: 0,
            holds_total: 0,
            device_rx_errors: 0,
            device_clamps_total: 0,
        };
        let names = debug_field_names(&format!("{t:#?}"));
        assert_eq!(names, Telemetry::FIELDS, "Telemetry::FIELDS is out of date");
    }
}
