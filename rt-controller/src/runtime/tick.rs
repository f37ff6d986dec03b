//! One tick of the loop in its steps: wait for its time (and the answer), hand the tick's
//! facts to the controller, carry out its command, publish the tick, let the controller
//! advance the trial, and the next deadline on the grid.

use std::time::Duration;

use slimdog_protocol::wire::ACK_OK;

use super::link::Awaited;
use super::{Bus, Pacing, Runtime, RuntimeError, Stop};
use crate::clock::{Clock, Micros};
use crate::controller::{Decision, TickInput};
use crate::device::Device;
use slimdog_protocol::shm::TrialEnd;

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// One tick, in its steps: wait for its time (and the answer), the controller's decision
    /// carried out, the tick published, the trial advanced, the next deadline.
    pub(super) fn tick_inner(&mut self) -> Result<Option<Stop>, RuntimeError> {
        // Lockstep idles in wall time while nothing moves (device time stands still).
        if let Pacing::Lockstep { .. } = self.pacing
            && self.ctl.idle()
            && let Some(idle) = self.idle_for_plan()?
        {
            return Ok(idle);
        }

        let deadline = self.next_deadline;
        let lateness = self.pace(deadline)?;
        let start = self.clock.stopwatch_us();
        let now = self.clock.now_us();
        let input = self.tick_input(now, lateness);
        let bus = &mut self.bus;
        let decision = self.ctl.update(&input, &mut || bus.poll_plan());
        let telemetry = match decision {
            Decision::Stop(order) => return self.make_stop(order),
            Decision::Command(t) => t,
        };
        self.flush()?;
        let compute = self.clock.stopwatch_us().saturating_sub(start);
        self.publish_telemetry(telemetry, deadline, lateness);
        self.last_compute_us = compute;
        self.ctl.advance(lateness, compute);
        self.flush()?;

        let p = self.cfg().period_us;
        self.next_deadline = match self.pacing {
            Pacing::Realtime => self.deadline_after(deadline),
            Pacing::Lockstep { .. } => deadline + p,
        };
        if let Some(order) = self.ctl.start_armed_plan() {
            return self.make_stop(order);
        }
        self.flush()?;
        Ok(None)
    }

    /// What the runtime read for this tick: the clock, the answer's arrival, the device's
    /// faults and its Ack of the support height.
    fn tick_input(&mut self, now: Micros, lateness: Micros) -> TickInput {
        let support_refused = matches!(
            self.support_ack.take(),
            Some((seq, status)) if seq == self.support_seq && status != ACK_OK
        );
        TickInput {
            now_us: now,
            lateness_us: lateness,
            fresh: std::mem::take(&mut self.fresh),
            sent_command: self.sent_command,
            silent_us: now.saturating_sub(self.last_answer_us),
            device_fault: self.fault.take(),
            support_refused,
        }
    }

    /// Lockstep with nothing moving: take a plan if one came. `Some(result)` ends the tick
    /// there (a stop, nothing to run yet, or no plan after a 1 ms idle); `None` goes on with
    /// the tick (the plan started a trial or the soft start).
    fn idle_for_plan(&mut self) -> Result<Option<Option<Stop>>, RuntimeError> {
        match self.bus.poll_plan() {
            Some(plan) => {
                if let Some(order) = self.ctl.take_plan(plan) {
                    return self.make_stop(order).map(Some);
                }
                self.flush()?;
                if self.ctl.idle() {
                    return Ok(Some(None));
                }
                Ok(None)
            }
            None => {
                self.clock.idle_us(1000);
                Ok(Some(None))
            }
        }
    }

    /// Wait for the tick of `deadline`: in real time on the port for the last command's answer
    /// (stamping its arrival), then to the deadline; in lockstep for the answer, however late
    /// in wall time, up to the lockstep timeout. The tick's lateness, µs.
    fn pace(&mut self, deadline: Micros) -> Result<Micros, RuntimeError> {
        match self.pacing {
            Pacing::Realtime => {
                self.await_answer_until(deadline)?;
                self.clock.sleep_until_us(deadline);
                let now = self.clock.now_us();
                let lateness = now.saturating_sub(deadline);
                self.drain(Duration::ZERO)?;
                Ok(lateness)
            }
            Pacing::Lockstep { timeout } => {
                if self.sent_command {
                    self.await_lockstep_answer(timeout)?;
                }
                Ok(0)
            }
        }
    }

    /// Lockstep: the answer to the last command, or a safe stop naming why none came.
    fn await_lockstep_answer(&mut self, timeout: Duration) -> Result<(), RuntimeError> {
        match self.await_answer(timeout)? {
            Awaited::Answered => Ok(()),
            Awaited::Silent => Err(self.safe_stop(
                TrialEnd::LinkLoss,
                format!(
                    "no sensor frame within the lockstep timeout of {:.1} s (link lost)",
                    timeout.as_secs_f64()
                ),
            )),
            Awaited::Unanswered { pid, waited_s } => Err(self.safe_stop(
                TrialEnd::LinkLoss,
                format!(
                    "the simulator (pid {pid}) is alive but has not answered for {waited_s:.0} s (controller.lockstep_patience_s): it is hung"
                ),
            )),
            Awaited::PeerGone { pid } => Err(self.safe_stop(
                TrialEnd::LinkFailed,
                format!("the simulator (pid {pid}) is gone: the serial link failed"),
            )),
        }
    }

    /// The next deadline after the tick of `deadline`: one period on, unless the tick ran (or
    /// woke) so late that its answer could not arrive before it; then the first deadline on the
    /// grid at least `overrun_margin_us` after now, the skipped ones counted as overruns.
    fn deadline_after(&mut self, deadline: Micros) -> Micros {
        let p = self.cfg().period_us;
        let now = self.clock.now_us();
        let earliest = now + self.cfg().overrun_margin_us;
        let next = deadline + p;
        if earliest <= next {
            return next;
        }
        let k = (earliest - deadline).div_ceil(p);
        self.ctl.woke_late(k - 1);
        deadline + k * p
    }
}
