//! The tick's telemetry sample, as far as the controller knows it: the attitude, the sensors,
//! the command, the trial and the loop's state and counts (the runtime adds the deadline, the
//! lateness, the compute time and the link's counts).

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::{Telemetry, TrialPhase};
use slimdog_protocol::wire::{SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_SERVOS_ENABLED};

use super::Controller;

impl Controller {
    /// The tick's telemetry but for the runtime's fields (deadline, lateness, compute time,
    /// the link's error count and round trip), which are left zero.
    pub(super) fn telemetry(
        &self,
        phase: TrialPhase,
        joints: &[f64; SERVO_COUNT],
        pulses: &[u16; SERVO_COUNT],
        stance_mask: u8,
        gait_phase: f64,
    ) -> Telemetry {
        let a = self.estimator.attitude();
        let (accel, gyro, flags, rx_errors) = match &self.last_sensor {
            Some(s) => {
                let (sample, _) = self.imu_scale.convert(s.accel_raw, s.gyro_raw);
                (sample.accel_m_s2, sample.gyro_rad_s, s.flags, s.rx_errors)
            }
            None => ([0.0; 3], [0.0; 3], 0, 0),
        };
        Telemetry {
            tick: self.tick,
            device_time_us: self.device_time_us,
            deadline_us: 0,
            trial: self.trial.as_ref().map_or(-1, |t| t.plan.trial as i32),
            trial_phase: phase as u32,
            roll_rad: a.roll_rad as f32,
            pitch_rad: a.pitch_rad as f32,
            roll_rate_rad_s: a.roll_rate_rad_s as f32,
            pitch_rate_rad_s: a.pitch_rate_rad_s as f32,
            accel_m_s2: to_f32(&accel),
            gyro_rad_s: to_f32(&gyro),
            gauge_force_n: self.gauge_force_n as f32,
            gait_phase: gait_phase as f32,
            joint_cmd_rad: to_f32(joints),
            pulse_us: *pulses,
            stance_mask,
            stale: u8::from(self.stalls.stale_run() > 0),
            gauge_new: u8::from(flags & SENSOR_FLAG_GAUGE_NEW != 0),
            servos_enabled: u8::from(flags & SENSOR_FLAG_SERVOS_ENABLED != 0),
            lateness_us: 0,
            compute_us: 0,
            stale_total: sat_u32(self.stats.stale),
            overruns_total: sat_u32(self.stats.overruns),
            rejected_samples_total: sat_u32(self.stats.rejected_samples),
            link_errors_total: 0,
            round_trip_us: 0,
            control_state: self.control_state() as u32,
            stall_cause: self.stalls.cause() as u32,
            holds_total: sat_u32(self.stats.holds),
            device_rx_errors: u32::from(rx_errors),
            device_clamps_total: sat_u32(self.stats.device_clamps),
        }
    }
}

fn to_f32<const N: usize>(v: &[f64; N]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = *x as f32;
    }
    out
}

/// `v`, saturated to a u32.
pub(crate) fn sat_u32(v: u64) -> u32 {
    v.min(u64::from(u32::MAX)) as u32
}
