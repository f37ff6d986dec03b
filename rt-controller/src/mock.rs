//! Test support (feature `mock`, never in the product): a scripted clock and a scripted device
//! that answers the controller's frames like a firmware would, at scripted latencies on the
//! clock's time, with optional stalls, lost answers, corrupted bytes and device faults, through
//! the same framing and decoder as the serial link; and a bus that records what the loop says.

use std::cell::Cell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::Duration;

use slimdog_protocol::identity::{ResetCause, RobotFingerprint};
use slimdog_protocol::wire::{
    ACK_OK, Ack, Decoder, Frame, FrameType, HelloAck, MAX_WIRE_LEN, PROTOCOL_VERSION,
    SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW, SENSOR_FLAG_SERVOS_ENABLED, Sensor, encode,
};

use crate::clock::{Clock, Micros};
use crate::device::{ByteLink, FramedDevice, LinkError};

/// A scripted clock for tests: time moves only when the handle (or a sleep) moves it. Each
/// sleep wakes late by the next value of a scripted lateness sequence (0 when none).
#[derive(Debug, Clone)]
pub struct MockClock {
    now: Rc<Cell<Micros>>,
    lateness: Rc<std::cell::RefCell<std::collections::VecDeque<Micros>>>,
}

/// The controller of a [`MockClock`].
#[derive(Debug, Clone)]
pub struct MockClockHandle {
    now: Rc<Cell<Micros>>,
    lateness: Rc<std::cell::RefCell<std::collections::VecDeque<Micros>>>,
}

impl MockClock {
    /// A mock clock at 0 and the handle that moves it.
    pub fn new() -> (Self, MockClockHandle) {
        let now = Rc::new(Cell::new(0));
        let lateness = Rc::new(std::cell::RefCell::new(std::collections::VecDeque::new()));
        (
            Self {
                now: now.clone(),
                lateness: lateness.clone(),
            },
            MockClockHandle { now, lateness },
        )
    }
}

impl MockClockHandle {
    /// Now, µs.
    pub fn now_us(&self) -> Micros {
        self.now.get()
    }

    /// Move time forward by `us`.
    pub fn advance_us(&self, us: Micros) {
        self.now.set(self.now.get() + us);
    }

    /// Set time (never backwards).
    pub fn set_us(&self, t: Micros) {
        if t > self.now.get() {
            self.now.set(t);
        }
    }

    /// The next sleeps wake this late, µs, one value each.
    pub fn script_lateness(&self, values: &[Micros]) {
        self.lateness.borrow_mut().extend(values.iter().copied());
    }
}

impl Clock for MockClock {
    fn now_us(&mut self) -> Micros {
        self.now.get()
    }

    fn sleep_until_us(&mut self, deadline_us: Micros) {
        let late = self.lateness.borrow_mut().pop_front().unwrap_or(0);
        if deadline_us > self.now.get() {
            self.now.set(deadline_us + late);
        }
    }
}

/// Decides, per command (0-based index), when its answer arrives: `Some(latency_us)` or `None`
/// (never).
pub type LatencyScript = Box<dyn FnMut(u64) -> Option<Micros>>;

/// Changes the answer to command `index` (0-based) before it is sent: a device reset (clock
/// back, servos off), a clamped pulse, receive errors, the watchdog flag.
pub type AnswerHook = Box<dyn FnMut(u64, &mut Sensor)>;

/// A deterministic generator for the scripts (SplitMix64).
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform number in 0..1.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The last frames the controller sent, newest last (a fixed ring, no allocation).
#[derive(Debug, Clone, Default)]
pub struct SentLog {
    ring: [Option<Frame>; 8],
    next: usize,
    /// Frames sent in all.
    pub count: u64,
}

impl SentLog {
    fn push(&mut self, f: Frame) {
        self.ring[self.next % 8] = Some(f);
        self.next += 1;
        self.count += 1;
    }

    /// The `n` newest frames, oldest first.
    pub fn newest(&self, n: usize) -> Vec<Frame> {
        let n = n.min(8).min(self.next);
        (self.next - n..self.next)
            .filter_map(|i| self.ring[i % 8])
            .collect()
    }
}

/// A HelloAck of protocol version 1 on the wire (seq 7, firmware 0x0100, 12 servos, device time
/// 10000 µs; 11 body bytes: no reset cause, no robot fingerprint).
const HELLO_ACK_V1: [u8; 16] = [
    0x03, 0x81, 0x07, 0x02, 0x01, 0x01, 0x05, 0x01, 0x0c, 0x10, 0x27, 0x01, 0x03, 0xc9, 0x39, 0x00,
];

/// The scripted device's byte link.
pub struct MockLink {
    clock: MockClockHandle,
    latency: LatencyScript,
    corrupt_per_byte: f64,
    rng: SplitMix,
    stall: Option<(u64, Micros)>,
    write_time: Option<Box<dyn FnMut(u64) -> Micros>>,
    /// Record every command's pulses in `pulses` (off by default: it allocates).
    pub record_pulses: bool,
    /// The pulses of every command, when `record_pulses` is on.
    pub pulses: Vec<[u16; 12]>,
    /// Every EnableServos received: the commands received before it, and its mask.
    pub enables: Vec<(u64, u16)>,
    pending: VecDeque<(Micros, [u8; MAX_WIRE_LEN], usize)>,
    rx: Decoder,
    commands: u64,
    hook: Option<AnswerHook>,
    /// Latency of the answers to Hello, EnableServos and SetSupport, µs (a slow adapter delays
    /// them as it delays the sensor frames).
    pub reply_latency_us: Micros,
    /// The status the device answers SetSupport with.
    pub support_status: u8,
    /// The robot numbers its HelloAck says the firmware was built with (by default the
    /// shipped robot description's).
    pub robot_fingerprint: RobotFingerprint,
    /// The reset cause its HelloAck gives (power-on by default).
    pub reset_cause: ResetCause,
    /// Answer hellos as a firmware of protocol version 1 does (an 11-byte HelloAck).
    pub hello_ack_v1: bool,
    /// Raw gauge reading the device reports, counts.
    pub gauge_raw: i32,
    /// Raw accelerometer the device reports.
    pub accel_raw: [i16; 3],
    /// Raw gyro the device reports.
    pub gyro_raw: [i16; 3],
    /// Every how many answers the gauge sample is new (HX711 at 80 Hz vs a 200 Hz loop: 2.5).
    pub gauge_every: u64,
    /// What the controller sent.
    pub sent: SentLog,
    /// Answers whose bytes were corrupted.
    pub corrupted_answers: u64,
    /// Commands that got no answer.
    pub unanswered: u64,
    /// The EnableServos (by their order, from 0) whose Ack is lost.
    pub lost_enable_acks: Vec<usize>,
}

impl std::fmt::Debug for MockLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MockLink")
            .field("commands", &self.commands)
            .field("pending", &self.pending.len())
            .finish_non_exhaustive()
    }
}

impl MockLink {
    /// A device on `clock` whose answers take the latencies of `latency`.
    pub fn new(clock: MockClockHandle, latency: LatencyScript) -> Self {
        Self {
            clock,
            latency,
            corrupt_per_byte: 0.0,
            rng: SplitMix(1),
            stall: None,
            write_time: None,
            record_pulses: false,
            enables: Vec::new(),
            pulses: Vec::new(),
            pending: VecDeque::with_capacity(64),
            rx: Decoder::new(),
            commands: 0,
            hook: None,
            reply_latency_us: 0,
            support_status: ACK_OK,
            robot_fingerprint: slimdog_config::RobotConfig::embedded_default()
                .map(|r| r.firmware_numbers().fingerprint())
                .unwrap_or_default(),
            reset_cause: ResetCause(ResetCause::POWER_ON),
            hello_ack_v1: false,
            gauge_raw: 0,
            // 1 g on z at ±4 g: 8192 counts.
            accel_raw: [0, 0, 8192],
            gyro_raw: [0; 3],
            gauge_every: 1,
            sent: SentLog::default(),
            corrupted_answers: 0,
            unanswered: 0,
            lost_enable_acks: Vec::new(),
        }
    }

    /// Corrupt each answer byte with probability `p` (seeded).
    pub fn with_corruption(mut self, p: f64, seed: u64) -> Self {
        self.corrupt_per_byte = p;
        self.rng = SplitMix(seed);
        self
    }

    /// Writing command `index` (0-based) takes `script(index)` µs of clock time (the tick's
    /// compute time and the write, as the clock sees them).
    pub fn with_write_time(mut self, script: Box<dyn FnMut(u64) -> Micros>) -> Self {
        self.write_time = Some(script);
        self
    }

    /// Writing command `index` (0-based) takes `us` of clock time (a stalled tick).
    pub fn with_stall(mut self, index: u64, us: Micros) -> Self {
        self.stall = Some((index, us));
        self
    }

    /// Change each answer with `hook` (by command index).
    pub fn with_hook(mut self, hook: AnswerHook) -> Self {
        self.hook = Some(hook);
        self
    }

    /// The framed device over this link.
    pub fn into_device(self) -> FramedDevice<MockLink> {
        FramedDevice::new(self)
    }

    /// Commands received.
    pub fn commands(&self) -> u64 {
        self.commands
    }

    fn queue(&mut self, at: Micros, frame: &Frame) {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let Ok(n) = encode(frame, &mut buf) else {
            return;
        };
        if self.corrupt_per_byte > 0.0 {
            let mut hit = false;
            for b in &mut buf[..n] {
                if self.rng.next_f64() < self.corrupt_per_byte {
                    *b ^= (self.rng.next_u64() % 255 + 1) as u8;
                    hit = true;
                }
            }
            if hit {
                self.corrupted_answers += 1;
            }
        }
        self.pending.push_back((at, buf, n));
    }

    /// The scripted device's answer to `frame`: one `match` over the frame types, each arm the
    /// reply a test scripted (kept whole so a test's device reads in one place).
    fn answer(&mut self, frame: Frame) {
        let now = self.clock.now_us() + self.reply_latency_us;
        match frame {
            Frame::Hello(_) if self.hello_ack_v1 => {
                let mut buf = [0u8; MAX_WIRE_LEN];
                buf[..HELLO_ACK_V1.len()].copy_from_slice(&HELLO_ACK_V1);
                self.pending.push_back((now, buf, HELLO_ACK_V1.len()));
            }
            Frame::Hello(h) => self.queue(
                now,
                &Frame::HelloAck(HelloAck {
                    seq: h.seq,
                    protocol_version: PROTOCOL_VERSION,
                    firmware_version: 0x4d00,
                    servo_count: 12,
                    device_time_us: now as u32,
                    reset_cause: self.reset_cause,
                    robot_fingerprint: self.robot_fingerprint,
                }),
            ),
            Frame::EnableServos(e) => {
                self.enables.push((self.commands, e.mask));
                if self.lost_enable_acks.contains(&(self.enables.len() - 1)) {
                    return;
                }
                self.queue(
                    now,
                    &Frame::Ack(Ack {
                        seq: e.seq,
                        of_type: FrameType::EnableServos as u8,
                        status: ACK_OK,
                    }),
                )
            }
            Frame::SetSupport(s) => self.queue(
                now,
                &Frame::Ack(Ack {
                    seq: s.seq,
                    of_type: FrameType::SetSupport as u8,
                    status: self.support_status,
                }),
            ),
            Frame::Command(c) => {
                let index = self.commands;
                self.commands += 1;
                if let Some((at, us)) = self.stall
                    && at == index
                {
                    self.clock.advance_us(us);
                }
                if let Some(script) = &mut self.write_time {
                    let us = script(index);
                    self.clock.advance_us(us);
                }
                if self.record_pulses {
                    self.pulses.push(c.pulses_us);
                }
                match (self.latency)(index) {
                    Some(latency) => {
                        // The wire is FIFO: an answer cannot overtake an earlier one, and the
                        // device stamps it when it goes out.
                        let last = self.pending.back().map_or(0, |(t, _, _)| *t);
                        let at = (self.clock.now_us() + latency).max(last);
                        let mut flags = SENSOR_FLAG_IMU_NEW | SENSOR_FLAG_SERVOS_ENABLED;
                        if self.gauge_every > 0 && index.is_multiple_of(self.gauge_every) {
                            flags |= SENSOR_FLAG_GAUGE_NEW;
                        }
                        let mut sensor = Sensor {
                            seq: c.seq,
                            device_time_us: at as u32,
                            accel_raw: self.accel_raw,
                            gyro_raw: self.gyro_raw,
                            // A load cell's noise, one count either way and zero-mean over
                            // every two samples: a gauge that never moves is a stuck one.
                            gauge_raw: self.gauge_raw
                                + if (index / self.gauge_every.max(1)).is_multiple_of(2) {
                                    1
                                } else {
                                    -1
                                },
                            flags,
                            rx_errors: 0,
                        };
                        if let Some(hook) = &mut self.hook {
                            hook(index, &mut sensor);
                        }
                        self.queue(at, &Frame::Sensor(sensor));
                    }
                    None => self.unanswered += 1,
                }
            }
            Frame::HelloAck(_) | Frame::Sensor(_) | Frame::Ack(_) => {}
        }
    }
}

impl ByteLink for MockLink {
    fn write_bytes(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        for &b in bytes {
            if let Some(Ok(frame)) = self.rx.push(b) {
                self.sent.push(frame);
                self.answer(frame);
            }
        }
        Ok(())
    }

    fn read_bytes(&mut self, buf: &mut [u8], wait: Duration) -> Result<usize, LinkError> {
        let mut now = self.clock.now_us();
        let ready = self.pending.front().is_some_and(|(at, _, _)| *at <= now);
        if !ready && !wait.is_zero() {
            // Waiting moves mock time: to the next answer if it comes within the wait.
            let limit = now + wait.as_micros() as Micros;
            match self.pending.front() {
                Some((at, _, _)) if *at <= limit => self.clock.set_us(*at),
                _ => self.clock.set_us(limit),
            }
            now = self.clock.now_us();
        }
        let mut n = 0;
        while let Some((at, bytes, len)) = self.pending.front() {
            if *at > now || n + len > buf.len() {
                break;
            }
            buf[n..n + len].copy_from_slice(&bytes[..*len]);
            n += len;
            self.pending.pop_front();
        }
        Ok(n)
    }
}

/// A bus for tests: plans from a queue, counts of what was published, the last summary.
#[derive(Debug, Default)]
pub struct TestBus {
    /// Plans to hand out, in order.
    pub plans: VecDeque<slimdog_protocol::shm::TrialPlan>,
    /// Telemetry samples published.
    pub telemetry: u64,
    /// The last telemetry sample.
    pub last_telemetry: slimdog_protocol::shm::Telemetry,
    /// Summaries published.
    pub summaries: Vec<slimdog_protocol::shm::EpisodeSummary>,
    /// Events reported.
    pub events: Vec<crate::runtime::Event>,
    /// Answer termination requests after this many polls (None: never).
    pub terminate_after: Option<u64>,
    /// Termination polls so far.
    pub polls: u64,
}

impl crate::runtime::Bus for TestBus {
    fn poll_plan(&mut self) -> Option<slimdog_protocol::shm::TrialPlan> {
        self.plans.pop_front()
    }

    fn publish_telemetry(&mut self, sample: &slimdog_protocol::shm::Telemetry) {
        self.telemetry += 1;
        self.last_telemetry = *sample;
    }

    fn publish_summary(&mut self, summary: &slimdog_protocol::shm::EpisodeSummary) {
        self.summaries.push(*summary);
    }

    fn event(&mut self, event: crate::runtime::Event) {
        self.events.push(event);
    }

    fn termination_requested(&mut self) -> bool {
        self.polls += 1;
        self.terminate_after.is_some_and(|n| self.polls > n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mock_sleep_moves_time_to_the_deadline() {
        let (mut clock, handle) = MockClock::new();
        clock.sleep_until_us(5000);
        assert_eq!(handle.now_us(), 5000);
        handle.advance_us(7000);
        clock.sleep_until_us(10_000);
        assert_eq!(
            clock.now_us(),
            12_000,
            "a past deadline does not move time back"
        );
    }
}
