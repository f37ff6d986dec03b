//! One tick of the loop in its steps: wait for its time (and the answer), check the device and
//! the sensors, watch for stalls, take plans, command, publish, advance the trial, and the next
//! deadline on the grid.

use std::time::Duration;

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::{TrialEnd, TrialPhase};

use super::link::Awaited;
use super::{Arming, Bus, Event, LONG_WAKE_TICKS, Pacing, Runtime, RuntimeError, Stop};
use crate::clock::{Clock, Micros};
use crate::device::Device;
use crate::stalls::StallChange;

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// One tick, in its steps: wait for its time (and the answer), check the device and the
    /// sensors, watch for stalls, take plans, command, publish, advance the trial.
    pub(super) fn tick_inner(&mut self) -> Result<Option<Stop>, RuntimeError> {
        // Lockstep idles in wall time while no trial runs (device time stands still), except
        // while the soft start stands the robot up.
        let rising = matches!(self.arming, Arming::Rising { .. });
        if let Pacing::Lockstep { .. } = self.pacing
            && self.trial.is_none()
            && !rising
            && let Some(idle) = self.idle_for_plan()?
        {
            return Ok(idle);
        }

        let deadline = self.next_deadline;
        let lateness = self.pace(deadline)?;
        let start = self.clock.stopwatch_us();
        let now = self.clock.now_us();
        self.check_faults(lateness, now)?;
        self.watch_stalls(lateness, now);

        // A refused support height ends the trial: it would not run at the planned support.
        if let Some((seq, status)) = self.support_ack.take()
            && seq == self.support_seq
            && status != slimdog_protocol::wire::ACK_OK
            && self.trial.is_some()
        {
            self.finish_trial(TrialEnd::SupportRefused);
        }
        if let Some(stop) = self.poll_plan_realtime(rising)? {
            return Ok(Some(stop));
        }

        self.command_and_publish(deadline, lateness, start)?;
        self.advance_trial()?;

        let p = self.cfg.period_us;
        self.next_deadline = match self.pacing {
            Pacing::Realtime => self.deadline_after(deadline),
            Pacing::Lockstep { .. } => deadline + p,
        };
        // The soft start is over: the plan that woke the servos runs.
        if self.arming == Arming::Ready
            && let Some(plan) = self.armed_plan.take()
            && let Some(stop) = self.take_plan(plan)?
        {
            return Ok(Some(stop));
        }
        Ok(None)
    }

    /// Lockstep with no trial: take a plan if one came. `Some(result)` ends the tick there (a
    /// stop, nothing to run yet, or no plan after a 1 ms idle); `None` goes on with the tick
    /// (the plan started a trial or the soft start).
    fn idle_for_plan(&mut self) -> Result<Option<Option<Stop>>, RuntimeError> {
        match self.bus.poll_plan() {
            Some(plan) => {
                if let Some(stop) = self.take_plan(plan)? {
                    return Ok(Some(Some(stop)));
                }
                if self.trial.is_none() && !matches!(self.arming, Arming::Rising { .. }) {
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

    /// Device health first: a device fault goes limp at once (the device's watchdog going off
    /// just after the loop woke far too late is the PC's stall, and is told as such); then the
    /// sensors: a failed one ends the trial unscored and the run with a stop that leaves the
    /// robot standing; then a device silent for the link-loss time.
    fn check_faults(&mut self, lateness: Micros, now: Micros) -> Result<(), RuntimeError> {
        let p = self.cfg.period_us;
        if lateness >= self.cfg.link_loss_us / 2 {
            self.long_wake = Some((self.tick, lateness));
        }
        if let Some(fault) = self.fault.take() {
            return Err(match self.long_wake {
                Some((at, late))
                    if fault.cause == TrialEnd::DeviceWatchdog
                        && self.tick.saturating_sub(at) <= LONG_WAKE_TICKS =>
                {
                    let what = self.pc_stall_reason(late);
                    self.safe_stop(TrialEnd::HostStall, what)
                }
                _ => self.safe_stop(fault.cause, fault.what.to_string()),
            });
        }
        if self.sensor_fault.is_none()
            && self.trial.is_some()
            && let Some(f) = self.sensors.check_time(self.device_time_us)
        {
            self.sensor_fault = Some(f);
        }
        if let Some(f) = self.sensor_fault.take() {
            return Err(self.sensor_stop(f)?);
        }
        let silent = now.saturating_sub(self.last_answer_us);
        if self.pacing == Pacing::Realtime && self.sent_command && silent >= self.cfg.link_loss_us {
            // Whose silence: when this tick itself woke late by (nearly) all of it, the PC did
            // not run and sent no commands; otherwise the device stopped answering a loop that
            // was on time.
            if lateness + 2 * p >= silent {
                let what = self.pc_stall_reason(lateness);
                return Err(self.safe_stop(TrialEnd::HostStall, what));
            }
            return Err(self.safe_stop(
                TrialEnd::LinkLoss,
                format!(
                    "the device has been silent for {} ms (controller.link_loss_s, its own watchdog time): the link is lost",
                    silent / 1000
                ),
            ));
        }
        Ok(())
    }

    /// The reading of this tick through the stall watch: a stale tick counted, a hold begun
    /// (the trial cut short with its cause) or ended.
    fn watch_stalls(&mut self, lateness: Micros, now: Micros) {
        let fresh = std::mem::take(&mut self.fresh);
        let seen = self
            .stalls
            .observe(self.tick, now, lateness, fresh, self.sent_command);
        if seen.stale {
            self.stats.stale += 1;
        }
        if seen.held {
            self.stats.hold_ticks += 1;
        }
        match seen.change {
            StallChange::HoldStarted { cause, gap_us } => self.on_hold_started(cause, gap_us),
            StallChange::HoldEnded { held_ticks } => self.bus.event(Event::HoldEnded {
                tick: self.tick,
                held_ticks,
            }),
            StallChange::None => {}
        }
    }

    /// Plans in real time, polled every tick (lockstep took its plan before the tick); none
    /// while holding. A plan that comes during a trial waits for its end, unless it is the
    /// operator's change to the running drive trial.
    fn poll_plan_realtime(&mut self, rising: bool) -> Result<Option<Stop>, RuntimeError> {
        if self.stalls.holding() || self.pacing != Pacing::Realtime || rising {
            return Ok(None);
        }
        if self.pending_plan.is_none() {
            self.pending_plan = self.bus.poll_plan();
        }
        if let Some(plan) = self.pending_plan {
            if self.trial.is_none() {
                self.pending_plan = None;
                if let Some(stop) = self.take_plan(plan)? {
                    return Ok(Some(stop));
                }
            } else if self.live_change(plan)? {
                self.pending_plan = None;
            }
        }
        Ok(None)
    }

    /// The command of this tick (the trial's target, rate-limited, as pulses), the soft start's
    /// next enabling, and the tick's bookkeeping and telemetry.
    fn command_and_publish(
        &mut self,
        deadline: Micros,
        lateness: Micros,
        start: Micros,
    ) -> Result<(), RuntimeError> {
        let (phase, target, stance_mask, gait_phase) = self.target();
        let joints = self.limiter.apply(&target);
        let pulses = self.servo_map.pulses_for(&joints);
        self.send_command(pulses)?;
        self.send_pending_enable()?;

        let end = self.clock.stopwatch_us();
        let compute = end.saturating_sub(start);
        self.stats.lateness.record(lateness);
        self.stats.compute.record(compute);
        self.trial_lateness.record(lateness);
        self.trial_compute.record(compute);
        self.publish_telemetry(
            deadline,
            lateness,
            phase,
            &joints,
            &pulses,
            stance_mask,
            gait_phase,
        );
        self.last_compute_us = compute;
        self.stats.ticks += 1;
        self.tick += 1;
        Ok(())
    }

    /// The trial after this tick: the attitude into the wear proxies, the fall watch, and the
    /// end of a trial whose time is up (a sensor that failed over the trot ends it unscored).
    fn advance_trial(&mut self) -> Result<(), RuntimeError> {
        if self.trial.is_some() {
            let a = self.estimator.attitude();
            self.proxy
                .add_attitude(a.roll_rad, a.pitch_rad, self.device_time_us);
        }
        self.watch_falls()?;
        if let Some(t) = &mut self.trial {
            t.ticks += 1;
            if t.done() {
                let trot_s = t.plan.trot_s;
                match self.sensors.trot_ended(trot_s) {
                    Some(f) => self.sensor_fault = Some(f),
                    None => self.finish_trial(TrialEnd::Completed),
                }
            }
        }
        Ok(())
    }

    /// The words for a PC stall of `lateness_us` past the device's watchdog.
    fn pc_stall_reason(&self, lateness_us: Micros) -> String {
        format!(
            "the PC stalled: the loop woke {} ms late, past the device's watchdog time ({} ms, controller.link_loss_s), so the device has disabled its servos; give the controller real-time priority (docs/HARDWARE.md) or find what stalls the PC",
            lateness_us / 1000,
            self.cfg.link_loss_us / 1000
        )
    }

    /// The next deadline after the tick of `deadline`: one period on, unless the tick ran (or
    /// woke) so late that its answer could not arrive before it; then the first deadline on the
    /// grid at least `overrun_margin_us` after now, the skipped ones counted as overruns.
    fn deadline_after(&mut self, deadline: Micros) -> Micros {
        let p = self.cfg.period_us;
        let now = self.clock.now_us();
        let earliest = now + self.cfg.overrun_margin_us;
        let next = deadline + p;
        if earliest <= next {
            return next;
        }
        let k = (earliest - deadline).div_ceil(p);
        self.stats.overruns += k - 1;
        self.stalls.woke_late();
        deadline + k * p
    }

    /// The joint targets of this tick: the trial's phase, or standing (idle, holding).
    fn target(&mut self) -> (TrialPhase, [f64; SERVO_COUNT], u8, f64) {
        let attitude = self.estimator.attitude();
        match &mut self.trial {
            Some(t) => {
                let phase = t.phase();
                if phase == TrialPhase::Trot {
                    let k = t.ticks - t.settle_ticks;
                    if k == 0 {
                        t.trot_start_us = self.device_time_us;
                    }
                    t.trot_end_us = self.device_time_us;
                    let time_s = (k * self.cfg.period_us) as f64 / 1e6;
                    let out = self.law.step(time_s, &t.params, &attitude);
                    self.law_saturated = out.corrections_saturated;
                    (phase, out.joints_rad, out.stance_mask, out.gait_phase)
                } else {
                    (phase, self.law.standing(), 0x0f, 0.0)
                }
            }
            None => {
                let q = self.arming_target().unwrap_or(self.law.standing());
                (TrialPhase::Idle, q, 0x0f, 0.0)
            }
        }
    }
}
