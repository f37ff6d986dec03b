//! The soft start: the servos stay limp after the handshake, commanded in the rest pose, until
//! the first plan asks the robot to move (with `--serial`, after the operator's first Enter);
//! then they are enabled in that pose, it is held, and the joints are taken to standing
//! ([`crate::law::SoftStart`]) before the plan runs. Without a soft start (`RuntimeConfig::
//! soft_start` = None) the servos are enabled at the handshake in the standing pose.

use std::time::Duration;

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::{PlanKind, TrialPlan};
use slimdog_protocol::wire::{ACK_OK, EnableServos, Frame, SERVO_MASK_ALL};

use super::{Bus, Runtime, RuntimeError};
use crate::clock::Clock;
use crate::device::Device;
use crate::law::RateLimiter;

/// Where the servos are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arming {
    /// Disabled; the commands hold the rest pose, so that enabling moves nothing.
    Limp,
    /// Enabled `tick` ticks ago: holding the rest pose, then rising to standing.
    Rising {
        /// Ticks since enabling.
        tick: u64,
    },
    /// Standing and ready for trials.
    Ready,
}

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Enable every servo (the device answers with an Ack).
    pub(super) fn enable_servos(&mut self) -> Result<(), RuntimeError> {
        self.enable_mask(SERVO_MASK_ALL)
    }

    /// Enable the servos of `mask` and wait for the Ack.
    fn enable_mask(&mut self, mask: u16) -> Result<(), RuntimeError> {
        let seq = self.next_seq();
        match self.request(
            Frame::EnableServos(EnableServos { seq, mask }),
            "enable servos",
            Duration::from_secs(1),
        )? {
            Frame::Ack(a) if a.status == ACK_OK => {}
            _ => {
                return Err(RuntimeError::NoAck {
                    what: "enable servos",
                });
            }
        }
        self.servos_expected = true;
        Ok(())
    }

    /// At the handshake's end: enable now (no soft start) or stay limp in the rest pose.
    pub(super) fn arm_at_start(&mut self) -> Result<(), RuntimeError> {
        let period_s = self.cfg.period_us as f64 / 1e6;
        match self.cfg.soft_start {
            None => {
                self.enable_servos()?;
                self.arming = Arming::Ready;
                self.limiter =
                    RateLimiter::new(self.law.standing(), self.max_speed_rad_s, period_s);
            }
            Some(s) => {
                self.arming = Arming::Limp;
                self.limiter = RateLimiter::new(s.rest, self.max_speed_rad_s, period_s);
            }
        }
        Ok(())
    }

    /// A plan that moves the robot came while the servos are limp: enable them in the rest
    /// pose and keep the plan until the robot stands. Whether the plan was kept.
    pub(super) fn arm_for(&mut self, plan: TrialPlan) -> Result<bool, RuntimeError> {
        if self.arming != Arming::Limp || PlanKind::from_code(plan.kind) == Some(PlanKind::Done) {
            return Ok(false);
        }
        if self.cfg.soft_start.is_none() {
            // No soft start (the timing tests): limp after a fall, the servos come back on at
            // once and the plan runs.
            self.enable_servos()?;
            self.arming = Arming::Ready;
            return Ok(false);
        }
        let first = self.cfg.soft_start.map_or(SERVO_MASK_ALL, |s| s.mask(0));
        self.enable_mask(first)?;
        self.enabled_mask = first;
        // The request waited for its answer: the loop's deadline starts again from now.
        let now = self.clock.now_us();
        let p = self.cfg.period_us;
        self.next_deadline = self.next_deadline.max(now.div_ceil(p) * p);
        self.arming = Arming::Rising { tick: 0 };
        self.armed_plan = Some(plan);
        Ok(true)
    }

    /// The soft start's target this tick, if it is not over; advances it.
    pub(super) fn arming_target(&mut self) -> Option<[f64; SERVO_COUNT]> {
        let soft = self.cfg.soft_start?;
        match self.arming {
            Arming::Ready => None,
            Arming::Limp => Some(soft.rest),
            Arming::Rising { tick } => {
                let (q, done) = soft.target(tick);
                // The next tick's legs: enabled after this tick's command (which holds the
                // rest pose where the legs are), so they are on from that tick; not waited for.
                let mask = soft.mask(tick + 1);
                if mask != self.enabled_mask {
                    self.pending_enable = Some(mask);
                }
                self.arming = if done {
                    Arming::Ready
                } else {
                    Arming::Rising { tick: tick + 1 }
                };
                Some(q)
            }
        }
    }

    /// After this tick's command: enable the next leg (sent, its Ack taken in the loop's
    /// drain); when the soft start is over and the last enabling's Ack has not come, ask again
    /// and wait for it.
    pub(super) fn send_pending_enable(&mut self) -> Result<(), RuntimeError> {
        if let Some(mask) = self.pending_enable.take() {
            let seq = self.next_seq();
            self.device
                .send(&Frame::EnableServos(EnableServos { seq, mask }))?;
            self.enabled_mask = mask;
            self.enable_sent = Some(seq);
        }
        if self.arming == Arming::Ready
            && let Some(seq) = self.enable_sent
            && self.enable_acked != Some(seq)
        {
            self.enable_sent = None;
            let mask = self.enabled_mask;
            self.bus.event(super::Event::EnableResent { mask });
            self.enable_mask(mask)?;
        }
        Ok(())
    }

    /// Where the servos are.
    pub fn arming(&self) -> Arming {
        self.arming
    }
}
