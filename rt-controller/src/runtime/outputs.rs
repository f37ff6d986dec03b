//! What the controller asked for, carried out in its order: the frames sent (a waited enabling
//! read back and its refusal an error), the summaries and events handed to the [`Bus`].

use std::time::Duration;

use slimdog_protocol::wire::{ACK_OK, EnableServos, Frame, SetSupport};

use super::{Bus, Event, Runtime, RuntimeError};
use crate::clock::Clock;
use crate::controller::{Output, Request};
use crate::device::Device;

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Carry out every output the controller has queued, in order.
    pub(super) fn flush(&mut self) -> Result<(), RuntimeError> {
        while let Some(out) = self.ctl.next_output() {
            match out {
                Output::Send(r) => self.carry_out(r)?,
                Output::Summary(s) => self.bus.publish_summary(&s),
                Output::Event(e) => self.bus.event(e),
            }
        }
        Ok(())
    }

    /// After a safe stop: the summaries and events queued are published; the frames are not
    /// sent (the servos are off, or the link failed).
    pub(super) fn flush_unsent(&mut self) {
        while let Some(out) = self.ctl.next_output() {
            match out {
                Output::Send(_) => {}
                Output::Summary(s) => self.bus.publish_summary(&s),
                Output::Event(e) => self.bus.event(e),
            }
        }
    }

    /// One frame the controller asked for.
    fn carry_out(&mut self, r: Request) -> Result<(), RuntimeError> {
        match r {
            Request::Command { pulses_us } => self.send_command(pulses_us)?,
            Request::Support { trial, height_mm } => {
                let seq = self.next_seq();
                self.support_seq = seq;
                self.support_ack = None;
                if self
                    .device
                    .send(&Frame::SetSupport(SetSupport { seq, height_mm }))
                    .is_err()
                {
                    self.bus.event(Event::SupportNotSent { trial });
                }
            }
            Request::Enable {
                mask,
                restart_deadline,
            } => {
                self.enable_mask(mask)?;
                if restart_deadline {
                    // The request waited for its answer: the loop's deadline starts again
                    // from now.
                    let now = self.clock.now_us();
                    let p = self.cfg().period_us;
                    self.next_deadline = self.next_deadline.max(now.div_ceil(p) * p);
                }
            }
            Request::EnableNext { mask } => {
                let seq = self.next_seq();
                self.device
                    .send(&Frame::EnableServos(EnableServos { seq, mask }))?;
                self.enable_sent = Some(seq);
            }
            Request::Disable => {
                let seq = self.next_seq();
                self.device
                    .send(&Frame::EnableServos(EnableServos::none(seq)))?;
                self.servos_expected = false;
            }
        }
        Ok(())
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
}
