//! The soft start: the servos stay limp after the handshake, commanded in the rest pose, until
//! the first plan asks the robot to move (with `--serial`, after the operator's first Enter);
//! then they are enabled in that pose, it is held, and the joints are taken to standing
//! ([`crate::law::SoftStart`]) before the plan runs. Without a soft start (`RuntimeConfig::
//! soft_start` = None) the servos are enabled at the handshake in the standing pose.

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::{PlanKind, TrialPlan};
use slimdog_protocol::wire::SERVO_MASK_ALL;

use super::{Controller, Request};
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

impl Controller {
    /// At the handshake's end: enable every servo now (no soft start; the request is queued)
    /// or stay limp in the rest pose.
    pub fn arm_at_start(&mut self) {
        let period_s = self.cfg.period_us as f64 / 1e6;
        match self.cfg.soft_start {
            None => {
                self.out.send(Request::Enable {
                    mask: SERVO_MASK_ALL,
                    restart_deadline: false,
                });
                self.arming = Arming::Ready;
                self.limiter =
                    RateLimiter::new(self.law.standing(), self.max_speed_rad_s, period_s);
            }
            Some(s) => {
                self.arming = Arming::Limp;
                self.limiter = RateLimiter::new(s.rest, self.max_speed_rad_s, period_s);
            }
        }
    }

    /// A plan that moves the robot came while the servos are limp: enable them in the rest
    /// pose and keep the plan until the robot stands. Whether the plan was kept.
    pub(super) fn arm_for(&mut self, plan: TrialPlan) -> bool {
        if self.arming != Arming::Limp || PlanKind::from_code(plan.kind) == Some(PlanKind::Done) {
            return false;
        }
        let Some(soft) = self.cfg.soft_start else {
            // No soft start (the timing tests): limp after a fall, the servos come back on at
            // once and the plan runs.
            self.out.send(Request::Enable {
                mask: SERVO_MASK_ALL,
                restart_deadline: false,
            });
            self.arming = Arming::Ready;
            return false;
        };
        let first = soft.mask(0);
        // The request waits for its answer: the loop's deadline starts again from then.
        self.out.send(Request::Enable {
            mask: first,
            restart_deadline: true,
        });
        self.enabled_mask = first;
        self.arming = Arming::Rising { tick: 0 };
        self.armed_plan = Some(plan);
        true
    }

    /// The soft start's target this tick, if it is not over; advances it.
    pub(super) fn arming_target(&mut self) -> Option<[f64; SERVO_COUNT]> {
        let soft = self.cfg.soft_start?;
        match self.arming {
            Arming::Ready => None,
            Arming::Limp => Some(soft.rest),
            Arming::Rising { tick } => {
                let (q, done) = soft.target(tick);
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
}
