//! Frames in and out: every command's send time kept by sequence number, every answer stamped on
//! arrival (the round trip), every sensor frame through the estimator and the episode, and the
//! device's health read from its frames (a clock going backwards, servos off by themselves, the
//! watchdog flag, its receive errors, clamped pulses).

use std::time::Duration;

use slimdog_config::SERVO_COUNT;
use slimdog_protocol::shm::TrialEnd;
use slimdog_protocol::wire::{
    Command, Frame, FrameType, SENSOR_FLAG_PULSE_CLAMPED, SENSOR_FLAG_SERVOS_ENABLED,
    SENSOR_FLAG_WATCHDOG, Sensor,
};

use super::{Bus, Event, Runtime};
use crate::clock::{Clock, Micros};
use crate::controller::DeviceFault as Fault;
use crate::device::{Device, LinkError, Peer};

/// How a lockstep wait for an answer ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Awaited {
    /// The answer came.
    Answered,
    /// No answer within the timeout, and nothing is known of the peer: link loss.
    Silent,
    /// The peer process is alive but did not answer within the patience: it is hung.
    Unanswered {
        /// Its pid.
        pid: u32,
        /// How long it was waited for, s.
        waited_s: f64,
    },
    /// The peer process is gone.
    PeerGone {
        /// Its pid.
        pid: u32,
    },
}

/// Slots of the send log: more commands than this in flight are not expected (a second at
/// 200 Hz would be 200; 64 cover 320 ms, past the link-loss limit).
const SEND_SLOTS: usize = 64;

/// Frames one poll may hand over before the rest are dropped and counted (a 256-byte read
/// holds at most 8 sensor frames; 32 covers a burst after a stall).
const BATCH: usize = 32;

/// The send time of each recent command, by sequence number (a fixed ring, no allocation).
#[derive(Debug, Clone)]
pub(super) struct SendLog {
    slots: [Option<(u16, Micros)>; SEND_SLOTS],
}

impl Default for SendLog {
    fn default() -> Self {
        Self {
            slots: [None; SEND_SLOTS],
        }
    }
}

impl SendLog {
    pub(super) fn record(&mut self, seq: u16, at_us: Micros) {
        self.slots[usize::from(seq) % SEND_SLOTS] = Some((seq, at_us));
    }

    /// The send time of `seq`, once (a second answer to it has no round trip).
    pub(super) fn take(&mut self, seq: u16) -> Option<Micros> {
        let slot = &mut self.slots[usize::from(seq) % SEND_SLOTS];
        match *slot {
            Some((s, t)) if s == seq => {
                *slot = None;
                Some(t)
            }
            _ => None,
        }
    }
}

/// Frames of one poll, in arrival order.
pub(super) struct Batch {
    frames: [Option<Frame>; BATCH],
    len: usize,
    dropped: u64,
}

impl Batch {
    pub(super) fn new() -> Self {
        Self {
            frames: [None; BATCH],
            len: 0,
            dropped: 0,
        }
    }

    pub(super) fn push(&mut self, f: Frame) {
        if self.len < BATCH {
            self.frames[self.len] = Some(f);
            self.len += 1;
        } else {
            self.dropped += 1;
        }
    }
}

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Send one command frame with the next sequence number, its send time kept; its answer is
    /// the one the next tick waits for.
    pub(super) fn send_command(&mut self, pulses_us: [u16; SERVO_COUNT]) -> Result<(), LinkError> {
        let seq = self.next_seq();
        self.prev_command_seq = self.last_command_seq;
        self.last_command_seq = seq;
        self.fresh = false;
        let at = self.clock.stopwatch_us();
        self.sent.record(seq, at);
        self.device.send(&Frame::Command(Command {
            seq,
            flags: 0,
            pulses_us,
        }))?;
        self.sent_command = true;
        Ok(())
    }

    /// Real time: wait on the port until the last command's answer has arrived or `limit_us`
    /// (the next deadline) has come.
    pub(super) fn await_answer_until(&mut self, limit_us: Micros) -> Result<(), LinkError> {
        while self.sent_command && !self.fresh {
            let now = self.clock.now_us();
            if now >= limit_us {
                break;
            }
            self.drain(Duration::from_micros(limit_us - now))?;
        }
        Ok(())
    }

    /// Lockstep: wait for the answer to the last command (wall time, the stopwatch). At every
    /// `timeout` without it, the process on the other end is looked at: unknown ends the wait
    /// ([`Awaited::Silent`]), gone ends it ([`Awaited::PeerGone`]), alive is waited for (an event
    /// says so each time) up to `cfg.lockstep_patience_us` ([`Awaited::Unanswered`]).
    pub(super) fn await_answer(&mut self, timeout: Duration) -> Result<Awaited, LinkError> {
        let interval = (timeout.as_micros().min(u128::from(u64::MAX)) as Micros).max(1);
        let start = self.clock.stopwatch_us();
        let mut next_look = interval;
        loop {
            if self.fresh {
                return Ok(Awaited::Answered);
            }
            let waited = self.clock.stopwatch_us().saturating_sub(start);
            if waited < next_look {
                // Short polls, so that a lockstep clock's wall time is read again soon.
                let step = (next_look - waited).min(10_000);
                self.drain(Duration::from_micros(step))?;
                continue;
            }
            // One look at the port first: this thread may itself have been descheduled past the
            // limit while the answer was arriving.
            self.drain(Duration::ZERO)?;
            if self.fresh {
                return Ok(Awaited::Answered);
            }
            match self.device.peer() {
                Peer::Unknown => return Ok(Awaited::Silent),
                Peer::Gone { pid } => return Ok(Awaited::PeerGone { pid }),
                Peer::Alive { pid, state } => {
                    if waited >= self.cfg().lockstep_patience_us {
                        return Ok(Awaited::Unanswered {
                            pid,
                            waited_s: waited as f64 / 1e6,
                        });
                    }
                    self.bus.event(Event::AwaitingPeer {
                        tick: self.ctl.tick(),
                        pid,
                        state,
                        waited_ms: waited / 1000,
                    });
                    next_look = waited + interval;
                }
            }
        }
    }

    /// Take every frame that has arrived, waiting up to `wait` when none has; each is stamped
    /// with the time the poll returned.
    pub(super) fn drain(&mut self, wait: Duration) -> Result<(), LinkError> {
        let mut batch = Batch::new();
        self.device.poll(wait, &mut |frame| batch.push(frame))?;
        self.take_frames(&batch);
        Ok(())
    }

    /// What a poll brought: the sensor frames as answers, the Acks noted; each stamped with
    /// the time now. (Also the frames a request's wait took that were not its answer: a
    /// command's answer that came then is not lost.)
    pub(super) fn take_frames(&mut self, batch: &Batch) {
        if batch.len == 0 {
            return;
        }
        let arrival = self.clock.stopwatch_us();
        self.ctl.stats_mut().dropped_frames += batch.dropped;
        for frame in batch.frames.iter().take(batch.len).flatten() {
            match *frame {
                Frame::Sensor(s) => self.on_answer(&s, arrival),
                Frame::Ack(a) if a.of_type == FrameType::SetSupport as u8 => {
                    self.support_ack = Some((a.seq, a.status));
                }
                Frame::Ack(a)
                    if a.of_type == FrameType::EnableServos as u8
                        && self.enable_sent == Some(a.seq) =>
                {
                    self.ctl.enable_acknowledged();
                }
                _ => {}
            }
        }
    }

    /// One sensor frame: its round trip, the device's health, then the estimate and the gauge.
    fn on_answer(&mut self, s: &Sensor, arrival_us: Micros) {
        let now = self.clock.now_us();
        self.last_answer_us = now;
        if let Some(sent) = self.sent.take(s.seq) {
            let rtt = arrival_us.saturating_sub(sent);
            self.ctl.stats_mut().round_trip.record(rtt);
            self.last_round_trip_us = rtt;
        }
        // Fresh: the answer to the last command, or, on a transport whose answers come a
        // period late by design (a Mega's own USB, `answer_lag`), to the one before it.
        if s.seq == self.last_command_seq
            || (self.cfg().answer_lag > 0 && self.sent_command && s.seq == self.prev_command_seq)
        {
            self.fresh = true;
        } else {
            // The answer to an older command: its tick is past.
            self.ctl.answer_was_late();
        }
        let prev_t = self.device_time_us;
        let had = self.last_sensor.is_some();
        self.check_health(s, now);
        let t = self.device_time_us;
        let dt_s = if had && t > prev_t {
            (t - prev_t) as f64 / 1e6
        } else {
            self.cfg().period_us as f64 / 1e6
        };
        self.clock.observe_device_time_us(t);
        self.ctl.on_sensor(s, t, dt_s);
        self.last_sensor = Some(*s);
    }

    fn check_health(&mut self, s: &Sensor, now: Micros) {
        let first = self.last_sensor.is_none();
        // The device's clock: forward, and not faster than ours by more than a second (a reset
        // to a small stamp after 2^31 µs would otherwise read as a wrap).
        let t = self.unwrap.unwrap(s.device_time_us);
        if !first {
            let host_dt = now.saturating_sub(self.last_sensor_host_us);
            let backwards = t < self.device_time_us;
            let leap = t.saturating_sub(self.device_time_us) > host_dt + 1_000_000;
            if (backwards || leap) && self.fault.is_none() {
                self.fault = Some(Fault {
                    cause: TrialEnd::DeviceReset,
                    what: "the device's clock jumped (it went backwards or leapt ahead of the PC's): the device reset (a brown-out?)",
                });
            }
        }
        self.last_sensor_host_us = now;
        if s.flags & SENSOR_FLAG_WATCHDOG != 0 && self.fault.is_none() {
            self.fault = Some(Fault {
                cause: TrialEnd::DeviceWatchdog,
                what: "the device's watchdog went off (it saw no command for too long) and its servos are limp",
            });
        }
        if self.servos_expected && s.flags & SENSOR_FLAG_SERVOS_ENABLED == 0 && self.fault.is_none()
        {
            self.fault = Some(Fault {
                cause: TrialEnd::DeviceReset,
                what: "the device's servos went off by themselves (SERVOS_ENABLED dropped): the device reset (a brown-out?)",
            });
        }
        if let Some(last) = self.last_sensor
            && s.rx_errors != last.rx_errors
        {
            let new = s.rx_errors.wrapping_sub(last.rx_errors);
            self.ctl.stats_mut().device_rx_errors += u64::from(new);
            self.bus.event(Event::DeviceRxErrors {
                count: s.rx_errors,
                new,
            });
        }
        if s.flags & SENSOR_FLAG_PULSE_CLAMPED != 0 {
            self.ctl.stats_mut().device_clamps += 1;
            if !self.clamped_run {
                self.bus.event(Event::PulseClamped {
                    tick: self.ctl.tick(),
                });
            }
            self.clamped_run = true;
        } else {
            self.clamped_run = false;
        }
        self.device_time_us = t;
    }
}
