//! Each sensor frame into the controller, late ones included (the sequence number decided only
//! what counts as stale): the IMU through the estimator (and the wear proxies), the gauge into
//! the trial's fitness, the sensor checks of the running trial.

use slimdog_protocol::shm::TrialPhase;
use slimdog_protocol::wire::{SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW, Sensor};

use super::Controller;
use crate::clock::Micros;

impl Controller {
    /// One sensor frame, taken at `device_time_us` (the device's clock, unwrapped), `dt_s`
    /// after the one before.
    pub fn on_sensor(&mut self, s: &Sensor, device_time_us: Micros, dt_s: f64) {
        self.device_time_us = device_time_us;
        if s.flags & SENSOR_FLAG_IMU_NEW != 0 {
            let (sample, saturated) = self.imu_scale.convert(s.accel_raw, s.gyro_raw);
            if self.trial.is_some() {
                self.proxy.add_imu(sample.accel_m_s2, saturated);
            }
            if !self
                .estimator
                .update(&sample, saturated, dt_s.min(self.cfg.max_filter_dt_s))
            {
                self.stats.rejected_samples += 1;
            }
        }
        let force = (f64::from(s.gauge_raw) - self.cfg.gauge_offset_counts)
            / self.cfg.gauge_counts_per_newton;
        if let Some(trial) = &self.trial
            && self.sensor_fault.is_none()
        {
            self.sensor_fault = self.sensors.on_frame(
                self.device_time_us,
                trial.phase(),
                s.flags,
                s.gauge_raw,
                force,
            );
        }
        if s.flags & SENSOR_FLAG_GAUGE_NEW != 0 {
            self.gauge_force_n = force;
            if self.trial.is_some() {
                self.proxy.add_gauge(force);
            }
            if let Some(trial) = &self.trial
                && trial.phase() == TrialPhase::Trot
            {
                self.meter.add(force);
            }
        }
        self.last_sensor = Some(*s);
    }
}
