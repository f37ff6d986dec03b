//! Opening the session: hello (retried), the version check, the firmware's robot numbers
//! (`identity`), the round-trip probe, the servos
//! enabled or left limp for the soft start (`arming`); and the USB adapter's latency timer, read from sysfs.

use std::path::Path;
use std::time::Duration;

use slimdog_protocol::wire::{Frame, Hello, PROTOCOL_VERSION};

use super::link::Batch;
use super::{Bus, Event, Runtime, RuntimeError};
use crate::clock::Clock;
use crate::device::Device;
use crate::episode::LatencyHistogram;

/// The latency timer of the USB-serial adapter behind `port`, ms, when it is one (Linux:
/// `/sys/bus/usb-serial/devices/<tty>/latency_timer`; FTDI's default is 16 ms, which delays
/// every answer by up to that).
pub fn latency_timer_ms(port: &str) -> Option<u32> {
    let real = std::fs::canonicalize(port).ok()?;
    let name = real.file_name()?.to_str()?;
    let path = Path::new("/sys/bus/usb-serial/devices")
        .join(name)
        .join("latency_timer");
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// The command that sets an adapter's latency timer to 1 ms.
pub fn latency_timer_fix(port: &str) -> String {
    let name = std::fs::canonicalize(port)
        .ok()
        .and_then(|p| p.file_name().and_then(|n| n.to_str()).map(str::to_string))
        .unwrap_or_else(|| "ttyUSB0".to_string());
    format!("echo 1 | sudo tee /sys/bus/usb-serial/devices/{name}/latency_timer")
}

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Send `frame` and wait up to `wait` for its answer (matched by sequence number).
    pub(super) fn request(
        &mut self,
        frame: Frame,
        what: &'static str,
        wait: Duration,
    ) -> Result<Frame, RuntimeError> {
        self.device.send(&frame)?;
        let limit = wait.as_micros() as u64;
        let start = self.clock.stopwatch_us();
        loop {
            let waited = self.clock.stopwatch_us().saturating_sub(start);
            if waited >= limit {
                return Err(RuntimeError::NoAck { what });
            }
            let mut answer = None;
            let mut others = Batch::new();
            let step = Duration::from_micros((limit - waited).min(10_000));
            self.device.poll(step, &mut |f| {
                let matches = match (&frame, &f) {
                    (Frame::Hello(h), Frame::HelloAck(a)) => a.seq == h.seq,
                    (Frame::EnableServos(e), Frame::Ack(a)) => a.seq == e.seq,
                    (Frame::SetSupport(s), Frame::Ack(a)) => a.seq == s.seq,
                    _ => false,
                };
                if matches {
                    answer = Some(f);
                } else {
                    others.push(f);
                }
            })?;
            // The answer of a command sent before the request (in lockstep, the loop still
            // waits for it) goes where the loop's own polls put it.
            self.take_frames(&others);
            if let Some(a) = answer {
                return Ok(a);
            }
        }
    }

    /// One hello and its answer.
    fn hello(&mut self) -> Result<Frame, RuntimeError> {
        let seq = self.next_seq();
        self.request(
            Frame::Hello(Hello {
                seq,
                protocol_version: PROTOCOL_VERSION,
            }),
            "hello",
            self.cfg().hello_wait,
        )
    }

    /// The round-trip probe: `probe_round_trips` hellos (the device answers them at once and
    /// stays limp), each timed from its send to its answer's arrival. Refuses to start when the
    /// p99 exceeds `probe_max_share` of the period, or when fewer than half are answered,
    /// naming the likely cause.
    fn probe(&mut self) -> Result<(), RuntimeError> {
        let n = self.cfg().probe_round_trips;
        if n == 0 {
            return Ok(());
        }
        let mut hist = LatencyHistogram::new();
        let mut answered = 0;
        for _ in 0..n {
            let t0 = self.clock.stopwatch_us();
            if let Ok(Frame::HelloAck(_)) = self.hello() {
                hist.record(self.clock.stopwatch_us().saturating_sub(t0));
                answered += 1;
            }
        }
        let p99 = hist.percentiles()[1];
        let limit = ((self.cfg().probe_max_share + f64::from(self.cfg().answer_lag))
            * self.cfg().period_us as f64)
            .round() as u64;
        self.ctl.stats_mut().probe = hist;
        // A lost ping or two is a lossy link the decoder copes with; most of them lost is not.
        if answered * 2 < n || u64::from(p99) > limit {
            let hint = match self.cfg().adapter_latency_timer_ms {
                Some(ms) if ms > 1 => format!(
                    "The USB adapter's latency timer is {ms} ms: set it to 1 ms with `{}`.",
                    self.cfg()
                        .port_fix
                        .clone()
                        .unwrap_or_else(|| latency_timer_fix("/dev/ttyUSB0"))
                ),
                _ if answered * 2 < n => format!(
                    "Only {answered} of {n} pings were answered within {} ms: a lossy link or a busy device.",
                    self.cfg().hello_wait.as_millis()
                ),
                _ if self.cfg().answer_lag == 0 => "Likely a USB adapter's latency timer (FTDI: 16 ms by default; docs/PROTOCOL.md), a Mega's own USB port run without serial.transport = \"mega-usb\" (its ATmega16U2 flushes about every 4 ms: that transport takes answers a period late), or a loaded PC.".to_string(),
                _ => "Even a period late the answers do not come: a loaded PC, or a USB link slower than the Mega's own.".to_string(),
            };
            return Err(RuntimeError::SlowRoundTrip {
                p99_us: p99,
                limit_us: limit,
                period_us: self.cfg().period_us,
                count: answered,
                hint,
            });
        }
        Ok(())
    }

    /// Open the session: hello (retried), version check, the round-trip probe (real time
    /// only), servos enabled.
    pub fn start(&mut self) -> Result<(), RuntimeError> {
        let mut hello = None;
        let tries = self.cfg().hello_tries;
        for _ in 0..tries {
            match self.hello() {
                Ok(Frame::HelloAck(a)) => {
                    hello = Some(a);
                    break;
                }
                Ok(_) | Err(RuntimeError::NoAck { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        let Some(hello) = hello else {
            return Err(self
                .other_version()
                .unwrap_or(RuntimeError::NoHello { tries }));
        };
        if hello.protocol_version != PROTOCOL_VERSION {
            return Err(RuntimeError::Version {
                device: hello.protocol_version,
                host: PROTOCOL_VERSION,
                fix: self.cfg().firmware.fix.clone(),
            });
        }
        self.check_identity(&hello)?;
        if self.pacing == super::Pacing::Realtime {
            self.probe()?;
        }
        self.ctl.arm_at_start();
        self.flush()?;
        let now = self.clock.now_us();
        let p = self.cfg().period_us;
        self.next_deadline = now.div_ceil(p) * p;
        self.last_answer_us = now;
        self.ctl.started(now);
        self.bus.event(Event::Started {
            firmware_version: hello.firmware_version,
            servo_count: hello.servo_count,
            reset_cause: hello.reset_cause,
            probe_round_trip_us: self.ctl.stats().probe.percentiles(),
        });
        Ok(())
    }
}
