//! One tick's telemetry sample.

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::{Telemetry, TrialPhase};
use slimdog_protocol::wire::{SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_SERVOS_ENABLED};

use super::{Bus, Runtime};
use crate::clock::{Clock, Micros};
use crate::device::Device;

fn to_f32<const N: usize>(v: &[f64; N]) -> [f32; N] {
    let mut out = [0.0f32; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = *x as f32;
    }
    out
}

fn sat_u32(v: u64) -> u32 {
    v.min(u64::from(u32::MAX)) as u32
}

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn publish_telemetry(
        &mut self,
        deadline: Micros,
        lateness: Micros,
        phase: TrialPhase,
        joints: &[f64; SERVO_COUNT],
        pulses: &[u16; SERVO_COUNT],
        stance_mask: u8,
        gait_phase: f64,
    ) {
        let a = self.estimator.attitude();
        let (accel, gyro, flags, rx_errors) = match &self.last_sensor {
            Some(s) => {
                let (sample, _) = self.imu_scale.convert(s.accel_raw, s.gyro_raw);
                (sample.accel_m_s2, sample.gyro_rad_s, s.flags, s.rx_errors)
            }
            None => ([0.0; 3], [0.0; 3], 0, 0),
        };
        let decoder = self.device.decoder_stats();
        let sample = Telemetry {
            tick: self.tick,
            device_time_us: self.device_time_us,
            deadline_us: deadline,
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
            lateness_us: sat_u32(lateness),
            compute_us: sat_u32(self.last_compute_us),
            stale_total: sat_u32(self.stats.stale),
            overruns_total: sat_u32(self.stats.overruns),
            rejected_samples_total: sat_u32(self.stats.rejected_samples),
            link_errors_total: sat_u32(decoder.errors()),
            round_trip_us: sat_u32(self.last_round_trip_us),
            control_state: self.control_state() as u32,
            stall_cause: self.stalls.cause() as u32,
            holds_total: sat_u32(self.stats.holds),
            device_rx_errors: u32::from(rx_errors),
            device_clamps_total: sat_u32(self.stats.device_clamps),
        };
        self.bus.publish_telemetry(&sample);
    }
}
