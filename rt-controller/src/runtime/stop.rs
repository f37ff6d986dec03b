//! Holds and stops. A hold freezes the gait and stands the robot through the rate limiter while
//! the loop waits for the link; a stop ramps to standing, holds it, then disables the servos; a
//! safe stop (the link dead, the device's watchdog, a device reset) disables them at once; a
//! sensor stop (a failed IMU or gauge) ends the trial unscored and stops as at the end of a run.

use slimdog_protocol::shm::{StallCause, TrialEnd};
use slimdog_protocol::wire::{EnableServos, Frame};

use super::{Bus, Event, Pacing, Runtime, RuntimeError};
use crate::clock::Clock;
use crate::device::{Device, LinkError};
use crate::sensors::SensorFault;

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// The stall watch began a hold (`gap_us` since the last good tick, put down to `cause`):
    /// counted, told, and the trial cut short with that cause.
    pub(super) fn on_hold_started(&mut self, cause: StallCause, gap_us: u64) {
        self.stats.holds += 1;
        self.stats.stalls_by_cause[cause as usize] += 1;
        self.bus.event(Event::HoldStarted {
            tick: self.tick,
            cause,
            gap_us,
        });
        if self.trial.is_some() {
            self.finish_trial(cause.trial_end());
        }
    }

    /// The cause of the current hold, if holding.
    pub fn hold_cause(&self) -> Option<StallCause> {
        self.stalls.hold_cause()
    }

    /// A stop that leaves the robot standing: `stop_ramp_ticks` commands that take the joints to
    /// the standing pose through the rate limiter, `stop_hold_ticks` more that hold it, paced as
    /// the loop is (real time: on the period grid; lockstep: each command waits for its answer),
    /// then the servos disabled. A link that stops answering ends the ramp early (lockstep).
    pub(super) fn stand_then_disable(&mut self) -> Result<(), LinkError> {
        self.stopping = true;
        if self.arming == super::Arming::Limp {
            // Never enabled: nothing to bring down.
            return self.shutdown_servos();
        }
        self.bus.event(Event::Stopping { tick: self.tick });
        let stand = self.law.standing();
        let p = self.cfg.period_us;
        for _ in 0..self.cfg.stop_ramp_ticks + self.cfg.stop_hold_ticks {
            match self.pacing {
                Pacing::Realtime => {
                    self.await_answer_until(self.next_deadline)?;
                    self.clock.sleep_until_us(self.next_deadline);
                    let now = self.clock.now_us();
                    self.next_deadline = (self.next_deadline + p).max(now.div_ceil(p) * p);
                    self.drain(std::time::Duration::ZERO)?;
                }
                Pacing::Lockstep { timeout } => {
                    if self.sent_command
                        && self.await_answer(timeout)? != super::link::Awaited::Answered
                    {
                        break;
                    }
                }
            }
            let joints = self.limiter.apply(&stand);
            let pulses = self.servo_map.pulses_for(&joints);
            self.send_command(pulses)?;
        }
        self.shutdown_servos()
    }

    /// The standing pose once more, then the servos disabled.
    fn shutdown_servos(&mut self) -> Result<(), LinkError> {
        let stand = self.law.standing();
        let pulses = self.servo_map.pulses_for(&stand);
        self.servos_expected = false;
        self.stats.servos_disabled = true;
        self.send_command(pulses)?;
        let seq = self.next_seq();
        self.device
            .send(&Frame::EnableServos(EnableServos::none(seq)))
    }

    /// A sensor failed in the running trial: the trial ends unscored with the check's reason,
    /// the robot is ramped to standing, held, its servos disabled; the error says which sensor
    /// and what to check.
    pub(super) fn sensor_stop(&mut self, f: SensorFault) -> Result<RuntimeError, LinkError> {
        let trial = self.trial.as_ref().map_or(0, |t| t.plan.trial);
        self.finish_trial(f.end);
        self.stats.sensor_faults += 1;
        let what = f.explain();
        self.safe_stop_reason = Some(what.clone());
        self.stand_then_disable()?;
        Ok(RuntimeError::SensorFault {
            tick: self.tick,
            trial,
            cause: f.end,
            what,
        })
    }

    /// A safe stop: standing pose, servos disabled at once, the trial cut short and reported.
    pub(super) fn safe_stop(&mut self, cause: TrialEnd, reason: String) -> RuntimeError {
        self.stats.safe_stops += 1;
        let _ = self.shutdown_servos();
        if self.trial.is_some() {
            self.finish_trial(cause);
        }
        self.safe_stop_reason = Some(reason.clone());
        RuntimeError::SafeStop {
            tick: self.tick,
            cause,
            reason,
        }
    }
}
