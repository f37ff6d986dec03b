//! `[controller]`: the 200 Hz controller's loop rate, gait, soft start, filters and safety.

use serde::{Deserialize, Serialize};

use super::defaults::{
    shipped_accel_lowpass_s, shipped_gyro_bias_tau_s, shipped_lockstep_patience_s,
    shipped_rest_height_m, shipped_soft_start_hold_s, shipped_soft_start_leg_interval_s,
    shipped_soft_start_ramp_s,
};

/// The controller: loop rate, gait and safety.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Loop rate, Hz (200).
    pub rate_hz: f64,
    /// Period of one full trot cycle (both diagonal pairs), s.
    pub gait_period_s: f64,
    /// Share of the cycle a leg spends in stance, 0..1.
    pub duty_factor: f64,
    /// Height of the hip-pitch axes above the ground in the standing pose, m.
    pub stance_height_m: f64,
    /// The rest pose of the soft start: a crouch with the hip-pitch axes this high, m (a
    /// description written before the soft start gets the shipped value, as for the next two).
    #[serde(default = "shipped_rest_height_m")]
    pub rest_height_m: f64,
    /// The soft start holds the rest pose this long after enabling the servos, s ...
    #[serde(default = "shipped_soft_start_hold_s")]
    pub soft_start_hold_s: f64,
    /// ... then takes the joints to the standing pose over this long, s.
    #[serde(default = "shipped_soft_start_ramp_s")]
    pub soft_start_ramp_s: f64,
    /// The soft start enables the legs one at a time (FL, RR, FR, RL), this far apart, s; the
    /// hold starts once the last is on.
    #[serde(default = "shipped_soft_start_leg_interval_s")]
    pub soft_start_leg_interval_s: f64,
    /// Largest joint speed the controller commands, rad/s (a rate limit on the setpoints).
    pub max_joint_speed_rad_s: f64,
    /// The attitude filter learns the gyro's residual bias over about this long, s.
    #[serde(default = "shipped_gyro_bias_tau_s")]
    pub gyro_bias_tau_s: f64,
    /// The accelerometer is low-passed with this time constant before the filter uses it, s.
    #[serde(default = "shipped_accel_lowpass_s")]
    pub accel_lowpass_s: f64,
    /// Time constant of the attitude filter's pull towards the accelerometer, s.
    pub attitude_filter_tau_s: f64,
    /// SCHED_FIFO priority of the loop thread, 1..99.
    pub rt_priority: u8,
    /// Consecutive stale ticks after which the controller holds: the gait freezes, the trial is
    /// cut short (unscored) and the standing pose is held through the rate limiter (4 = 20 ms).
    pub stale_limit_ticks: u32,
    /// Fresh answers in a row after which a hold ends and the controller takes plans again.
    pub resume_after_fresh: u32,
    /// Silence after which the link counts as lost and the servos are disabled, s: the device's
    /// own command watchdog (`sim.watchdog_ms`; PROTOCOL.md), past which it is limp anyway.
    pub link_loss_s: f64,
    /// Round trips of the start-up ping probe (0: no probe).
    pub probe_round_trips: u32,
    /// The probe refuses to start when its p99 round trip exceeds this share of the period.
    pub probe_max_share: f64,
    /// Hellos sent before the device counts as absent.
    pub hello_tries: u32,
    /// Wait for each hello's answer, s.
    pub hello_wait_s: f64,
    /// The longest settle, trot or rest a plan may ask for, s.
    pub plan_max_s: f64,
    /// Largest share of the period the command and its answer may take on the wire at the baud
    /// rate (the rest is the device's and the PC's time).
    pub link_share: f64,
    /// The serial write timeout as a share of the period (a write that blocks longer fails).
    pub write_timeout_share: f64,
    /// After an overrun, the next deadline leaves at least this share of a period after the send,
    /// so that its answer can arrive (else the tick after an overrun is stale by construction).
    pub overrun_margin_share: f64,
    /// Longest time step the attitude filter integrates, s (after a gap in the samples).
    pub max_filter_dt_s: f64,
    /// Bound on the stance law's attitude corrections theta_pitch and theta_roll, rad.
    pub max_attitude_correction_rad: f64,
    /// In lockstep, how long to wait for a sensor frame before the link counts as lost when the
    /// simulator's process is not known, and between warnings while a live one is waited for, s.
    pub lockstep_timeout_s: f64,
    /// In lockstep, the longest wait for one answer from a simulator process that is alive
    /// (stopped, starved, waiting for the disk), s.
    #[serde(default = "shipped_lockstep_patience_s")]
    pub lockstep_patience_s: f64,
    /// A stop (Ctrl-C, the end of a run) first brings the robot to its standing pose through the
    /// rate limiter over this long, s, ...
    pub stop_ramp_s: f64,
    /// ... then holds it this long, s, before it disables the servos, so the robot is left
    /// standing (a dead link or the device's watchdog goes limp at once: nothing else can be done).
    pub stop_hold_s: f64,
}

impl ControllerConfig {
    /// The control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}
