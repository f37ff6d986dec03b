//! The stops the controller orders, made: a stop paces the controller's ramp to standing and
//! its hold as the loop paces ticks, then disables the servos; a safe stop disables them at
//! once; a sensor stop or a refused plan stops as at the end of a run, then says why.

use slimdog_protocol::shm::TrialEnd;
use slimdog_protocol::wire::{EnableServos, Frame};

use super::link::Awaited;
use super::{Bus, Pacing, Runtime, RuntimeError, Stop};
use crate::clock::Clock;
use crate::controller::StopOrder;
use crate::device::{Device, LinkError};

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Make the stop the controller ordered (what it queued before it is carried out first).
    pub(super) fn make_stop(&mut self, order: StopOrder) -> Result<Option<Stop>, RuntimeError> {
        let after = match order {
            StopOrder::Safe { cause, reason } => return Err(self.safe_stop(cause, reason)),
            StopOrder::Done => Ok(Some(Stop::Done)),
            StopOrder::Refused { trial, why } => Err(RuntimeError::PlanRefused { trial, why }),
            StopOrder::Sensor { trial, cause, what } => Err(RuntimeError::SensorFault {
                tick: self.ctl.tick(),
                trial,
                cause,
                what,
            }),
        };
        self.flush()?;
        self.stand_then_disable()?;
        after
    }

    /// A stop that leaves the robot standing: the controller's ramp and hold commands, paced as
    /// the loop is (real time: on the period grid; lockstep: each command waits for its
    /// answer), then the servos disabled. A link that stops answering ends the ramp early
    /// (lockstep).
    pub(super) fn stand_then_disable(&mut self) -> Result<(), RuntimeError> {
        if self.ctl.begin_stop() {
            self.flush()?;
            let p = self.cfg().period_us;
            while self.ctl.stop_commands_left() > 0 {
                match self.pacing {
                    Pacing::Realtime => {
                        self.await_answer_until(self.next_deadline)?;
                        self.clock.sleep_until_us(self.next_deadline);
                        let now = self.clock.now_us();
                        self.next_deadline = (self.next_deadline + p).max(now.div_ceil(p) * p);
                        self.drain(std::time::Duration::ZERO)?;
                    }
                    Pacing::Lockstep { timeout } => {
                        if self.sent_command && self.await_answer(timeout)? != Awaited::Answered {
                            break;
                        }
                    }
                }
                let pulses = self.ctl.stop_step();
                self.send_command(pulses)?;
            }
        }
        Ok(self.shutdown_servos()?)
    }

    /// The standing pose once more, then the servos disabled.
    fn shutdown_servos(&mut self) -> Result<(), LinkError> {
        let pulses = self.ctl.shutdown_pulses();
        self.servos_expected = false;
        self.send_command(pulses)?;
        let seq = self.next_seq();
        self.device
            .send(&Frame::EnableServos(EnableServos::none(seq)))
    }

    /// A safe stop: standing pose, servos disabled at once, the trial cut short and reported.
    pub(super) fn safe_stop(&mut self, cause: TrialEnd, reason: String) -> RuntimeError {
        self.ctl.count_safe_stop();
        let _ = self.shutdown_servos();
        self.ctl.safe_stopped(cause, &reason);
        self.flush_unsent();
        RuntimeError::SafeStop {
            tick: self.ctl.tick(),
            cause,
            reason,
        }
    }
}
