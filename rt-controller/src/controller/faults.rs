//! The device's faults and the silence, as the controller answers them: a safe stop naming the
//! cause (the PC's stall or the device's), or the sensor stop of a failed check.

use slimdog_protocol::shm::TrialEnd;

use super::{Controller, LONG_WAKE_TICKS, StopOrder, TickInput};
use crate::clock::Micros;

impl Controller {
    /// Device health first: a device fault is a safe stop (the device's watchdog going off
    /// just after the loop woke far too late is the PC's stall, and is told as such); then the
    /// sensors: a failed one ends the trial unscored and the run with a stop that leaves the
    /// robot standing; then a device silent for the link-loss time (real time).
    pub(super) fn check_faults(&mut self, input: &TickInput) -> Option<StopOrder> {
        let p = self.cfg.period_us;
        let lateness = input.lateness_us;
        if lateness >= self.cfg.link_loss_us / 2 {
            self.long_wake = Some((self.tick, lateness));
        }
        if let Some(fault) = input.device_fault {
            return Some(match self.long_wake {
                Some((at, late))
                    if fault.cause == TrialEnd::DeviceWatchdog
                        && self.tick.saturating_sub(at) <= LONG_WAKE_TICKS =>
                {
                    StopOrder::Safe {
                        cause: TrialEnd::HostStall,
                        reason: self.pc_stall_reason(late),
                    }
                }
                _ => StopOrder::Safe {
                    cause: fault.cause,
                    reason: fault.what.to_string(),
                },
            });
        }
        if self.sensor_fault.is_none()
            && self.trial.is_some()
            && let Some(f) = self.sensors.check_time(self.device_time_us)
        {
            self.sensor_fault = Some(f);
        }
        if let Some(f) = self.sensor_fault.take() {
            return Some(self.sensor_stop(f));
        }
        let silent = input.silent_us;
        if self.realtime && input.sent_command && silent >= self.cfg.link_loss_us {
            // Whose silence: when this tick itself woke late by (nearly) all of it, the PC did
            // not run and sent no commands; otherwise the device stopped answering a loop that
            // was on time.
            if lateness + 2 * p >= silent {
                return Some(StopOrder::Safe {
                    cause: TrialEnd::HostStall,
                    reason: self.pc_stall_reason(lateness),
                });
            }
            return Some(StopOrder::Safe {
                cause: TrialEnd::LinkLoss,
                reason: format!(
                    "the device has been silent for {} ms (controller.link_loss_s, its own watchdog time): the link is lost",
                    silent / 1000
                ),
            });
        }
        None
    }

    /// The words for a PC stall of `lateness_us` past the device's watchdog.
    fn pc_stall_reason(&self, lateness_us: Micros) -> String {
        format!(
            "the PC stalled: the loop woke {} ms late, past the device's watchdog time ({} ms, controller.link_loss_s), so the device has disabled its servos; give the controller real-time priority (docs/HARDWARE.md) or find what stalls the PC",
            lateness_us / 1000,
            self.cfg.link_loss_us / 1000
        )
    }
}
