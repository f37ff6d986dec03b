//! The serve loop: the pty opened, the records and the link's options set up, then, until a
//! termination signal or the stop flag, the controller's bytes read and answered, the world run
//! on in real time, and bad frames reported; what is left in the pty is answered at the end.

use std::io::{ErrorKind, Read, Write};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use serialport::{SerialPort, TTYPort};
use slimdog_config::RobotConfig;

use super::operator_stdin::{describe, operator_input};
use super::port::{OpenWatch, UsbCdc, write_link_file};
use super::records::Truth;
use super::served::Served;
use super::{LinkError, ServeOptions, ServeReport};
use crate::device::Clocking;
use crate::operator::OperatorAction;

/// Read and answer what is left in the pty until a read times out (at most 64 reads).
fn drain_on_stop(
    master: &mut TTYPort,
    device: &mut dyn Served,
    buf: &mut [u8],
    out: &mut Vec<u8>,
    clocking: Clocking,
    mut truth: Option<&mut Truth>,
) {
    for _ in 0..64 {
        match master.read(buf) {
            Ok(n) if n > 0 => {
                out.clear();
                if device
                    .answer_bytes(&buf[..n], out, clocking, truth.as_deref_mut())
                    .is_err()
                {
                    return;
                }
                // The controller may be gone; an answer it never reads is harmless.
                let _ = master.write_all(out);
            }
            _ => return,
        }
    }
}

/// Serve `device` on a new pty until a termination signal (or the options' stop flag).
pub(super) fn serve_with(
    device: &mut dyn Served,
    robot: &RobotConfig,
    options: &ServeOptions,
) -> Result<ServeReport, LinkError> {
    let (master, slave) = TTYPort::pair().map_err(LinkError::Pty)?;
    let pty = slave.name().unwrap_or_default();
    // The slave end stays open here as well, so the master never reads EIO while no controller
    // holds the port; a controller that goes away is noticed by the watchdog.
    let _keep_slave = slave;

    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| LinkError::Node(format!("{e:?}")))?;
    let truth = Truth::open(&node, robot, options)?;
    let (usb, opens) = link_behaviour(options, &pty)?;
    announce(options, &pty)?;
    let operator = operator(options)?;

    let period_s = robot.controller.period_s();
    let mut serving = ServeLoop {
        master,
        pty,
        device,
        robot,
        options,
        truth,
        usb,
        opens,
        operator,
        start: Instant::now(),
        buf: [0u8; 512],
        out: Vec::with_capacity(512),
        reported_bad: 0u64,
        last_report: Instant::now(),
        period_s,
        next_truth_s: period_s,
    };
    serving.run()?;
    serving.finish()
}

/// The real-time link's behaviours the options ask for: the USB-CDC flush timer, and the watch
/// on the pty's opens (a reset on open). Both model a real-time link: refused in lockstep.
fn link_behaviour(
    options: &ServeOptions,
    pty: &str,
) -> Result<(Option<UsbCdc>, Option<OpenWatch>), LinkError> {
    if options.clocking == Clocking::Lockstep
        && (options.usb_cdc_latency_ms.is_some() || options.reset_on_open_s.is_some())
    {
        return Err(LinkError::Unsupported(
            "--usb-cdc-latency-ms and --reset-on-open model a real-time link: use --mode realtime",
        ));
    }
    let usb = options.usb_cdc_latency_ms.map(UsbCdc::new);
    let opens = match options.reset_on_open_s {
        Some(_) => Some(OpenWatch::new(pty)?),
        None => None,
    };
    Ok((usb, opens))
}

/// Tell where the link is (standard output, the log, the link file).
fn announce(options: &ServeOptions, pty: &str) -> Result<(), LinkError> {
    println!("slimdog-sim: serial link at {pty}");
    tracing::info!(
        "slimdog-sim: {:?} mode, serial link at {pty}, ground truth {}",
        options.clocking,
        options
            .instance
            .as_deref()
            .map_or("off".to_string(), |i| format!(
                "on slimdog/{i}/ground-truth"
            ))
    );
    if let Some(path) = &options.link_file {
        write_link_file(path, pty)?;
    }
    Ok(())
}

/// The operator's actions from standard input, if the options ask for them (in real time only).
fn operator(options: &ServeOptions) -> Result<Option<Receiver<OperatorAction>>, LinkError> {
    if options.operator_stdin {
        if options.clocking == Clocking::Lockstep {
            return Err(LinkError::Unsupported(
                "--operator-stdin acts on the bench in real time: use --mode realtime",
            ));
        }
        Ok(Some(operator_input()))
    } else {
        Ok(None)
    }
}

/// The serve loop's state.
struct ServeLoop<'a> {
    master: TTYPort,
    /// The pty's path (the slave end's).
    pty: String,
    device: &'a mut dyn Served,
    robot: &'a RobotConfig,
    options: &'a ServeOptions,
    truth: Option<Truth>,
    usb: Option<UsbCdc>,
    opens: Option<OpenWatch>,
    operator: Option<Receiver<OperatorAction>>,
    /// When serving began (real time's clock).
    start: Instant,
    buf: [u8; 512],
    out: Vec<u8>,
    /// Bad frames counted at the last report, and when it was.
    reported_bad: u64,
    last_report: Instant,
    period_s: f64,
    next_truth_s: f64,
}

impl ServeLoop<'_> {
    /// Serve until a termination signal or the stop flag; then answer what is left in the pty.
    fn run(&mut self) -> Result<(), LinkError> {
        let io_timeout = match self.options.clocking {
            Clocking::Lockstep => Duration::from_millis(50),
            Clocking::Realtime => Duration::from_micros(500),
        };
        let _ = self.master.set_timeout(io_timeout);
        loop {
            if self.stop_requested() {
                tracing::info!("slimdog-sim: termination requested");
                // Frames the controller wrote before it went (its last command, the servos-off
                // request) are still in the pty's buffer: act on them, so the servos end as told.
                drain_on_stop(
                    &mut self.master,
                    self.device,
                    &mut self.buf,
                    &mut self.out,
                    self.options.clocking,
                    self.truth.as_mut(),
                );
                return Ok(());
            }
            self.reset_if_opened()?;
            self.operator_actions();
            self.read_and_answer()?;
            if self.options.clocking == Clocking::Realtime {
                self.advance_realtime()?;
            }
            self.report_bad_frames();
        }
    }

    /// Whether a termination signal came or the options' stop flag is set.
    fn stop_requested(&self) -> bool {
        let stop_flag = self
            .options
            .stop
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        SignalHandler::termination_requested() || stop_flag
    }

    /// `--reset-on-open`: a program opened the port, so the board resets (what the USB link
    /// held is lost).
    fn reset_if_opened(&mut self) -> Result<(), LinkError> {
        if let (Some(w), Some(bootloader_s)) = (self.opens.as_mut(), self.options.reset_on_open_s)
            && w.opened()
        {
            tracing::info!(
                "slimdog-sim: the port was opened: the board resets (its bootloader holds it {bootloader_s:.1} s)"
            );
            self.device.reboot(bootloader_s)?;
            if let Some(u) = self.usb.as_mut() {
                u.held.clear();
            }
        }
        Ok(())
    }

    /// The operator's actions that came, done on the bench.
    fn operator_actions(&mut self) {
        if let Some(rx) = &self.operator {
            while let Ok(action) = rx.try_recv() {
                self.device.operate(action);
                println!("slimdog-sim: operator: {}", describe(action, self.robot));
            }
        }
    }

    /// Read what the controller sent (until the read times out) and answer it: at once, or held
    /// for the USB-CDC flush.
    fn read_and_answer(&mut self) -> Result<(), LinkError> {
        match self.master.read(&mut self.buf) {
            Ok(0) => {}
            Ok(n) => {
                self.out.clear();
                self.device.answer_bytes(
                    &self.buf[..n],
                    &mut self.out,
                    self.options.clocking,
                    self.truth.as_mut(),
                )?;
                match self.usb.as_mut() {
                    Some(u) => u.held.extend_from_slice(&self.out),
                    None if !self.out.is_empty() => self.write_out()?,
                    None => {}
                }
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => {
                tracing::warn!("slimdog-sim: read from {} failed: {e}", self.pty);
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        Ok(())
    }

    /// Real time: run the device on to the wall clock and send what it answered meanwhile (or
    /// what the USB-CDC flush releases).
    fn advance_realtime(&mut self) -> Result<(), LinkError> {
        let now = self.start.elapsed().as_secs_f64();
        self.out.clear();
        self.device.advance_realtime(
            now,
            &mut self.out,
            &mut self.next_truth_s,
            self.period_s,
            self.truth.as_mut(),
        )?;
        if let Some(u) = self.usb.as_mut() {
            u.held.extend_from_slice(&self.out);
            self.out.clear();
            if u.due(now) {
                std::mem::swap(&mut self.out, &mut u.held);
            }
        }
        if !self.out.is_empty() {
            self.write_out()?;
            self.out.clear();
        }
        Ok(())
    }

    /// Send the answers in `out` to the controller.
    fn write_out(&mut self) -> Result<(), LinkError> {
        self.master
            .write_all(&self.out)
            .map_err(|source| LinkError::Write {
                path: self.pty.clone(),
                source,
            })
    }

    /// Tell of new bad frames, at most once a second.
    fn report_bad_frames(&mut self) {
        let bad = self.device.stats().bad_frames;
        if bad != self.reported_bad && self.last_report.elapsed() >= Duration::from_secs(1) {
            let d = self.device.decoder_stats();
            tracing::warn!(
                "slimdog-sim: {} bad frames dropped so far (overlong {}, cobs {}, too short {}, crc {}, unknown type {}, bad length {})",
                bad,
                d.overlong,
                d.cobs,
                d.too_short,
                d.bad_crc,
                d.unknown_type,
                d.bad_length
            );
            self.reported_bad = bad;
            self.last_report = Instant::now();
        }
    }

    /// The link file removed and the records closed: what the run did.
    fn finish(mut self) -> Result<ServeReport, LinkError> {
        if let Some(path) = &self.options.link_file {
            let _ = std::fs::remove_file(path);
        }
        let file_lines_dropped = match self.truth.as_mut() {
            Some(t) => t.finish()?,
            None => 0,
        };
        if file_lines_dropped > 0 {
            tracing::warn!(
                "slimdog-sim: {file_lines_dropped} lines of the ground-truth files were dropped: the disk did not keep up"
            );
        }
        Ok(ServeReport {
            stats: self.device.stats(),
            simulated_s: self.device.simulated_s(),
            wall_s: self.start.elapsed().as_secs_f64(),
            truth_published: self.truth.map_or(0, |t| t.published),
            file_lines_dropped,
        })
    }
}
