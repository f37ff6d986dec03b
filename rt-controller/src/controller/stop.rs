//! Holds and stops, as the controller decides them. A hold freezes the gait and stands the
//! robot through the rate limiter while the loop waits for the link; a stop ramps to standing
//! (`stop_ramp_ticks` commands through the rate limiter), holds it (`stop_hold_ticks`), then
//! disables the servos — the runtime paces those commands as it paces ticks; a safe stop (the
//! link dead, the device's watchdog, a device reset) disables them at once; a sensor stop (a
//! failed IMU or gauge) ends the trial unscored and stops as at the end of a run.

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::{StallCause, TrialEnd};

use super::{Arming, Controller, Event, StopOrder};
use crate::sensors::SensorFault;

impl Controller {
    /// The stall watch began a hold (`gap_us` since the last good tick, put down to `cause`):
    /// counted, told, and the trial cut short with that cause.
    pub(super) fn on_hold_started(&mut self, cause: StallCause, gap_us: u64) {
        self.stats.holds += 1;
        self.stats.stalls_by_cause[cause as usize] += 1;
        self.out.event(Event::HoldStarted {
            tick: self.tick,
            cause,
            gap_us,
        });
        if self.trial.is_some() {
            self.finish_trial(cause.trial_end());
        }
    }

    /// SIGINT/SIGTERM: the trial (if any) ends as terminated; a stop follows.
    pub fn terminate(&mut self) {
        if self.trial.is_some() {
            self.finish_trial(TrialEnd::Terminated);
        }
    }

    /// A stop that leaves the robot standing begins. Whether there is a ramp to make (a robot
    /// whose servos were never enabled has nothing to bring down: the servos are only
    /// disabled).
    pub fn begin_stop(&mut self) -> bool {
        self.stopping = true;
        if self.arming == Arming::Limp {
            return false;
        }
        self.out.event(Event::Stopping { tick: self.tick });
        self.stop_left = self.cfg.stop_ramp_ticks + self.cfg.stop_hold_ticks;
        true
    }

    /// Commands of the stop's ramp and hold still to send.
    pub fn stop_commands_left(&self) -> u32 {
        self.stop_left
    }

    /// The stop's next command, µs: the standing pose through the rate limiter.
    pub fn stop_step(&mut self) -> [u16; SERVO_COUNT] {
        self.stop_left = self.stop_left.saturating_sub(1);
        let stand = self.law.standing();
        let joints = self.limiter.apply(&stand);
        self.servo_map.pulses_for(&joints)
    }

    /// The last command before the servos are disabled, µs: the standing pose.
    pub fn shutdown_pulses(&mut self) -> [u16; SERVO_COUNT] {
        self.stats.servos_disabled = true;
        self.servo_map.pulses_for(&self.law.standing())
    }

    /// A sensor failed in the running trial: the trial ends unscored with the check's reason,
    /// counted; the stop (ramp, hold, servos off) says which sensor and what to check.
    pub(super) fn sensor_stop(&mut self, f: SensorFault) -> StopOrder {
        let trial = self.trial.as_ref().map_or(0, |t| t.plan.trial);
        self.finish_trial(f.end);
        self.stats.sensor_faults += 1;
        let what = f.explain();
        self.safe_stop_reason = Some(what.clone());
        StopOrder::Sensor {
            trial,
            cause: f.end,
            what,
        }
    }

    /// A safe stop begins (counted before the trial's summary, which counts it).
    pub fn count_safe_stop(&mut self) {
        self.stats.safe_stops += 1;
    }

    /// A safe stop was made (the servos disabled): the trial cut short with `cause`, the
    /// reason kept.
    pub fn safe_stopped(&mut self, cause: TrialEnd, reason: &str) {
        if self.trial.is_some() {
            self.finish_trial(cause);
        }
        self.safe_stop_reason = Some(reason.to_string());
    }
}
