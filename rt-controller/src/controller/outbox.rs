//! What the controller asks of the world, in order: the frames to send, the summaries and the
//! events. A fixed array, so that the loop's thread allocates nothing; the runtime empties it
//! after each call into the controller, sending and publishing in the order it was filled (the
//! order matters: on a real link each send takes time, and the tests model that).

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::EpisodeSummary;

use super::Event;

/// A frame the controller wants sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// The tick's command: the servo pulses, µs (its answer is the one the next tick waits for).
    Command {
        /// Pulses, µs, joint index order.
        pulses_us: [u16; SERVO_COUNT],
    },
    /// The rope's support height for the trial (not waited for: its Ack comes in the loop's
    /// polls, and a refusal ends the trial). A send that fails is told, not fatal.
    Support {
        /// The trial it is for.
        trial: u32,
        /// Height, mm (`NO_SUPPORT_MM`: no rope).
        height_mm: u16,
    },
    /// Enable the servos of `mask` and wait for the Ack (a refusal stops the run).
    Enable {
        /// Bit i: channel i.
        mask: u16,
        /// Whether the loop's deadline starts again from now after the wait (the soft start's
        /// first enabling, made between ticks).
        restart_deadline: bool,
    },
    /// Enable the servos of `mask`, not waited for (the soft start's next leg; its Ack is
    /// reported back with [`super::Controller::enable_acknowledged`]).
    EnableNext {
        /// Bit i: channel i.
        mask: u16,
    },
    /// Disable every servo.
    Disable,
}

/// One thing the controller has to say or send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// A frame to send.
    Send(Request),
    /// A trial's summary to publish.
    Summary(EpisodeSummary),
    /// An event to report.
    Event(Event),
}

/// Outputs one call may queue: a tick queues at most a handful (a summary, its event, a
/// hold's event, a command, an enabling); 16 leaves room, and more is counted, not kept.
const SLOTS: usize = 16;

/// The queue of outputs, emptied by the runtime after each call.
#[derive(Debug, Clone)]
pub struct Outbox {
    slots: [Option<Output>; SLOTS],
    len: usize,
    /// The next output to hand over.
    read: usize,
    overflowed: u64,
}

impl Default for Outbox {
    fn default() -> Self {
        Self {
            slots: [None; SLOTS],
            len: 0,
            read: 0,
            overflowed: 0,
        }
    }
}

impl Outbox {
    /// Queue `out` (dropped and counted when the queue is full: never expected).
    pub fn push(&mut self, out: Output) {
        if self.len < SLOTS {
            self.slots[self.len] = Some(out);
            self.len += 1;
        } else {
            self.overflowed += 1;
        }
    }

    /// Queue an event.
    pub fn event(&mut self, e: Event) {
        self.push(Output::Event(e));
    }

    /// Queue a frame.
    pub fn send(&mut self, r: Request) {
        self.push(Output::Send(r));
    }

    /// The oldest output not yet handed over; `None` (and the queue empty again) once all were.
    pub fn pop(&mut self) -> Option<Output> {
        while self.read < self.len {
            let out = self.slots[self.read].take();
            self.read += 1;
            if out.is_some() {
                return out;
            }
        }
        self.read = 0;
        self.len = 0;
        None
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.read >= self.len
    }

    /// Outputs dropped because the queue was full.
    pub fn overflowed(&self) -> u64 {
        self.overflowed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_come_out_in_the_order_they_went_in_and_a_full_queue_counts_what_it_drops() {
        let mut out = Outbox::default();
        out.send(Request::Disable);
        out.event(Event::Stopping { tick: 3 });
        let got: Vec<Output> = std::iter::from_fn(|| out.pop()).collect();
        assert_eq!(
            got,
            vec![
                Output::Send(Request::Disable),
                Output::Event(Event::Stopping { tick: 3 })
            ]
        );
        assert!(out.is_empty());
        for tick in 0..SLOTS as u64 + 2 {
            out.event(Event::Stopping { tick });
        }
        assert_eq!(out.overflowed(), 2);
        assert_eq!(std::iter::from_fn(|| out.pop()).count(), SLOTS);
    }
}
