//! The serial link: the simulator opens a pseudo-terminal, keeps its master end, and publishes
//! the path of the other end, which a controller opens with the serialport crate exactly as it
//! would open `/dev/ttyACM0`. Two clocks drive the world: lockstep (one control period per
//! command) and real time (physics paced by the monotonic clock).

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use serialport::{SerialPort, TTYPort};
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::{GroundTruth, ServiceKind, ShmError, open_service};
use slimdog_protocol::wear::{TruthLedger, TruthWear};

use crate::device::{Clocking, Device, DeviceError, DeviceStats};
use crate::operator::OperatorAction;
use crate::truth::TruthRow;
use crate::writer::{BackgroundFile, WriterReport};

/// Lines of the ground-truth CSV that may wait for the disk: 65536 rows of about 200 bytes
/// (13 MB) are 5.5 minutes of simulated time, over 8 s of wall time at lockstep's pace.
const TRUTH_QUEUE_LINES: usize = 1 << 16;
/// Segments of the wear ledger that may wait for the disk (one a trial).
const WEAR_QUEUE_LINES: usize = 1024;

/// Why serving the link failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The device could not be built.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The pseudo-terminal could not be opened.
    #[error("slimdog-sim: cannot open a pseudo-terminal: {0}")]
    Pty(#[source] serialport::Error),
    /// The link file could not be written.
    #[error("slimdog-sim: cannot write the link file {path}: {source}")]
    LinkFile {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Writing to the pseudo-terminal failed.
    #[error("slimdog-sim: cannot write to the pseudo-terminal {path}: {source}")]
    Write {
        /// The pty's path.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The iceoryx2 node could not be created.
    #[error("slimdog-sim: cannot create the iceoryx2 node: {0}")]
    Node(String),
    /// The ground-truth service could not be opened.
    #[error("slimdog-sim: {0}")]
    Shm(#[from] ShmError),
    /// The ground-truth CSV could not be written.
    #[error("slimdog-sim: cannot write the ground-truth file {path}: {source}")]
    TruthCsv {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The wear ledger's file could not be written.
    #[error("slimdog-sim: cannot write the wear ledger {path}: {source}")]
    WearFile {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The ground-truth publisher could not be created.
    #[error("slimdog-sim: cannot create the ground-truth publisher: {0}")]
    Publisher(String),
    /// The options ask for something this device or mode cannot do.
    #[error("slimdog-sim: {0}")]
    Unsupported(&'static str),
    /// The pseudo-terminal's opens cannot be watched (`--reset-on-open`).
    #[error("slimdog-sim: cannot watch {path} for opens (inotify): {source}")]
    Watch {
        /// The pty's path.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Opens of the pseudo-terminal's serial end by other programs, seen through inotify (a
/// genuine Mega resets when its port is opened: DTR).
struct OpenWatch {
    fd: libc::c_int,
}

impl OpenWatch {
    fn new(path: &str) -> Result<Self, LinkError> {
        let err = |source| LinkError::Watch {
            path: path.to_string(),
            source,
        };
        let c_path = std::ffi::CString::new(path)
            .map_err(|_| err(std::io::Error::from(ErrorKind::InvalidInput)))?;
        // SAFETY: inotify_init1 takes flags only; inotify_add_watch a valid fd and a
        // NUL-terminated path that outlives the call.
        unsafe {
            let fd = libc::inotify_init1(libc::IN_NONBLOCK | libc::IN_CLOEXEC);
            if fd < 0 {
                return Err(err(std::io::Error::last_os_error()));
            }
            if libc::inotify_add_watch(fd, c_path.as_ptr(), libc::IN_OPEN) < 0 {
                let e = std::io::Error::last_os_error();
                libc::close(fd);
                return Err(err(e));
            }
            Ok(Self { fd })
        }
    }

    /// Whether the port was opened since the last call.
    fn opened(&mut self) -> bool {
        let mut buf = [0u8; 1024];
        let mut any = false;
        loop {
            // SAFETY: read into a buffer we own, of its length, from our inotify fd.
            let n = unsafe { libc::read(self.fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n <= 0 {
                return any;
            }
            // Every event in it is an IN_OPEN of the one watched path.
            any = true;
        }
    }
}

impl Drop for OpenWatch {
    fn drop(&mut self) {
        // SAFETY: our own fd, closed once.
        unsafe {
            libc::close(self.fd);
        }
    }
}

/// The device's answers held and released on a USB-CDC flush timer (`--usb-cdc-latency-ms`).
struct UsbCdc {
    period_s: f64,
    held: Vec<u8>,
    next_flush_s: f64,
}

impl UsbCdc {
    /// Whether the flush has come at `now_s` (the serve loop's clock); the timer runs free, so
    /// the next one is the first tick of its grid after now.
    fn due(&mut self, now_s: f64) -> bool {
        if now_s < self.next_flush_s {
            return false;
        }
        self.next_flush_s = ((now_s / self.period_s).floor() + 1.0) * self.period_s;
        !self.held.is_empty()
    }
}

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Lockstep or real time.
    pub clocking: Clocking,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Write the pty path here (atomically) once the link is up.
    pub link_file: Option<PathBuf>,
    /// Publish ground truth on `slimdog/<instance>/ground-truth`.
    pub instance: Option<String>,
    /// Also write every ground-truth sample (one a control period) to this CSV file.
    pub truth_csv: Option<PathBuf>,
    /// Append the wear ledger's ground truth (one JSON line a segment,
    /// [`slimdog_protocol::wear::TruthWear`]) to this file, each line stamped with this
    /// session number.
    pub wear_file: Option<(PathBuf, u32)>,
    /// Stand the robot up again at every new support height (before each trial).
    pub re_stand_each_trial: bool,
    /// Stop when this flag is set (for running the simulator on a thread, e.g. in tests);
    /// SIGINT/SIGTERM stop it in any case.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Real time: hold the device's answers and release them on a free-running timer of this
    /// period, ms (a genuine Mega's USB link: its ATmega16U2's USB-CDC firmware sends what the
    /// 2560's UART gave it when its buffer fills or its ~4 ms flush timer fires).
    pub usb_cdc_latency_ms: Option<f64>,
    /// Real time: each time a program opens the port, the board resets (DTR, as a genuine
    /// Mega's does) and its bootloader holds it for this long, s (answering nothing, its clock
    /// starting again after).
    pub reset_on_open_s: Option<f64>,
    /// Real time: read the operator's actions on the bench (`hold`, `release`, `hang KG`;
    /// [`crate::operator`]) from standard input, one a line, as `slimdog calibrate` asks for
    /// them.
    pub operator_stdin: bool,
}

/// What a serve run did.
#[derive(Debug, Clone, Copy)]
pub struct ServeReport {
    /// The device's counts.
    pub stats: DeviceStats,
    /// Simulated seconds.
    pub simulated_s: f64,
    /// Wall seconds.
    pub wall_s: f64,
    /// Ground-truth samples published.
    pub truth_published: u64,
    /// Lines of the ground-truth CSV and the wear ledger dropped because the disk did not keep
    /// up (the physics never waits for it).
    pub file_lines_dropped: u64,
}

fn write_link_file(path: &Path, pty: &str) -> Result<(), LinkError> {
    slimdog_protocol::files::LinkFile {
        port: pty.to_string(),
        pid: Some(std::process::id()),
    }
    .write(path)
    .map_err(|source| LinkError::LinkFile {
        path: path.to_path_buf(),
        source,
    })
}

/// Where ground truth goes: the shared-memory service (with an instance), a CSV file, or both.
struct Truth {
    publisher: Option<iceoryx2::port::publisher::Publisher<ipc::Service, GroundTruth, ()>>,
    csv: Option<BackgroundFile>,
    /// The CSV's path (for its errors).
    csv_path: PathBuf,
    ledger: Option<WearFile>,
    published: u64,
    failures: u64,
}

/// The wear ledger's ground truth: each trial's segment appended as one JSON line, made durable
/// when it closes (a killed simulator loses only the open trial), on the writer's thread.
struct WearFile {
    path: PathBuf,
    file: BackgroundFile,
    ledger: TruthLedger,
    session: u32,
    /// A write failed: said once, and the ledger is off (it is a side record: the run goes on).
    failed: bool,
}

impl WearFile {
    fn open(path: &Path, session: u32, fall_up_z: f64, recovery_s: f64) -> Result<Self, LinkError> {
        let err = |source| LinkError::WearFile {
            path: path.to_path_buf(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        // A torn last line (a killed simulator) is ended, so this session's lines stay whole.
        let len = file.metadata().map_err(err)?.len();
        if len > 0 {
            use std::io::{Seek, SeekFrom};
            let mut last = [0u8; 1];
            file.seek(SeekFrom::Start(len - 1)).map_err(err)?;
            file.read_exact(&mut last).map_err(err)?;
            if last[0] != b'\n' {
                file.write_all(b"\n").map_err(err)?;
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            file: BackgroundFile::spawn(path, file, WEAR_QUEUE_LINES).map_err(err)?,
            ledger: TruthLedger::new(fall_up_z, recovery_s),
            session,
            failed: false,
        })
    }

    fn write(&mut self, w: TruthWear) {
        if self.failed {
            return;
        }
        let w = TruthWear {
            session: self.session,
            ..w
        };
        let result = serde_json::to_string(&w)
            .map_err(|e| e.to_string())
            .and_then(|mut line| {
                line.push('\n');
                self.file
                    .send(line.into_bytes(), true)
                    .map_err(|e| e.message)
            });
        if let Err(e) = result {
            self.failed = true;
            tracing::error!(
                "slimdog-sim: cannot write the wear ledger {}: {e}; it is off from here (the run goes on)",
                self.path.display()
            );
        }
    }

    fn push(&mut self, g: &GroundTruth) {
        if let Some(w) = self.ledger.push(g) {
            self.write(w);
        }
    }

    /// The last segment, then the file closed: what it wrote and dropped.
    fn finish(mut self) -> WriterReport {
        if let Some(w) = self.ledger.finish() {
            self.write(w);
        }
        match self.file.close() {
            Ok(r) => r,
            Err(e) => {
                if !self.failed {
                    tracing::error!("slimdog-sim: cannot write the wear ledger {e}");
                }
                WriterReport::default()
            }
        }
    }
}

/// The world z component of the body's up axis: 1 upright, 0 on its side, -1 upside down.
/// The columns of the ground-truth CSV: [`crate::truth`] (its one definition).
pub use crate::truth::header as truth_csv_header;

impl Truth {
    fn publish(&mut self, sample: GroundTruth) -> Result<(), LinkError> {
        if let Some(publisher) = &self.publisher {
            match publisher.loan_uninit() {
                Ok(s) => match s.write_payload(sample).send() {
                    Ok(_) => self.published += 1,
                    Err(_) => self.failures += 1,
                },
                Err(_) => self.failures += 1,
            }
            if self.failures == 1 {
                tracing::warn!("slimdog-sim: a ground-truth sample could not be published");
                self.failures += 1;
            }
        }
        if let Some(w) = &mut self.csv {
            let mut line = Vec::with_capacity(256);
            TruthRow::from_ground_truth(&sample)
                .write_csv(&mut line)
                .and_then(|()| w.send(line, false).map_err(std::io::Error::other))
                .map_err(|source| LinkError::TruthCsv {
                    path: self.csv_path.clone(),
                    source,
                })?;
        }
        if let Some(l) = &mut self.ledger {
            l.push(&sample);
        }
        Ok(())
    }

    /// Close the files (what is queued is written first); the lines dropped.
    fn finish(&mut self) -> Result<u64, LinkError> {
        let mut dropped = 0;
        if let Some(l) = self.ledger.take() {
            dropped += l.finish().dropped;
        }
        if let Some(w) = self.csv.take() {
            let r = w.close().map_err(|e| LinkError::TruthCsv {
                path: self.csv_path.clone(),
                source: std::io::Error::other(e.message),
            })?;
            dropped += r.dropped;
        }
        Ok(dropped)
    }
}

/// What the serve loop serves: the Rust device model or the emulated firmware.
trait Served {
    /// Act on received bytes; in lockstep, record the ground truth of every period they stepped.
    fn answer_bytes(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        clocking: Clocking,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError>;
    /// Real time: advance to `now_s`, recording the ground truth once a period; answers the
    /// device sends meanwhile go to `out`.
    fn advance_realtime(
        &mut self,
        now_s: f64,
        out: &mut Vec<u8>,
        next_truth_s: &mut f64,
        period_s: f64,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError>;
    fn stats(&self) -> DeviceStats;
    fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats;
    fn simulated_s(&self) -> f64;
    /// The board resets, its bootloader holding it for `bootloader_s` (`--reset-on-open`).
    fn reboot(&mut self, bootloader_s: f64) -> Result<(), LinkError>;
    /// The operator acts on the bench (`--operator-stdin`).
    fn operate(&mut self, action: OperatorAction);
}

/// Where the ground truth of the periods a device steps goes while it steps (its callbacks
/// cannot return an error): the first failure is kept and the rest of the step is not
/// published.
struct TruthSink<'a> {
    truth: Option<&'a mut Truth>,
    failed: Option<LinkError>,
}

impl<'a> TruthSink<'a> {
    fn new(truth: Option<&'a mut Truth>) -> Self {
        Self {
            truth,
            failed: None,
        }
    }

    fn take(&mut self, sample: GroundTruth) {
        if self.failed.is_none()
            && let Some(t) = self.truth.as_deref_mut()
            && let Err(e) = t.publish(sample)
        {
            self.failed = Some(e);
        }
    }

    fn finish(self) -> Result<(), LinkError> {
        self.failed.map_or(Ok(()), Err)
    }
}

impl Served for Device {
    fn answer_bytes(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        clocking: Clocking,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        match (clocking, truth) {
            (Clocking::Lockstep, Some(t)) => {
                let mut sink = TruthSink::new(Some(t));
                self.on_bytes_with(bytes, out, &mut |d| sink.take(d.ground_truth()))?;
                sink.finish()
            }
            _ => self.on_bytes(bytes, out).map(|_| ()).map_err(Into::into),
        }
    }

    fn advance_realtime(
        &mut self,
        now_s: f64,
        _out: &mut Vec<u8>,
        next_truth_s: &mut f64,
        period_s: f64,
        mut truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        while self.world().time_s() + self.world().dt() <= now_s {
            self.physics_step();
            if self.world().time_s() + 1e-9 >= *next_truth_s {
                *next_truth_s += period_s;
                if let Some(t) = truth.as_deref_mut() {
                    t.publish(self.ground_truth())?;
                }
            }
        }
        Ok(())
    }

    fn stats(&self) -> DeviceStats {
        Device::stats(self)
    }

    fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats {
        Device::decoder_stats(self)
    }

    fn simulated_s(&self) -> f64 {
        self.world().time_s()
    }

    fn reboot(&mut self, bootloader_s: f64) -> Result<(), LinkError> {
        Device::reboot(self, bootloader_s);
        Ok(())
    }

    fn operate(&mut self, action: OperatorAction) {
        self.world_mut().operate(action);
    }
}

#[cfg(feature = "firmware")]
impl Served for crate::firmware::FirmwareDevice {
    fn answer_bytes(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        clocking: Clocking,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        match clocking {
            Clocking::Realtime => self.push_bytes(bytes).map_err(Into::into),
            Clocking::Lockstep => {
                let mut sink = TruthSink::new(truth);
                self.on_bytes_with(bytes, out, &mut |g| sink.take(g))?;
                sink.finish()
            }
        }
    }

    fn advance_realtime(
        &mut self,
        now_s: f64,
        out: &mut Vec<u8>,
        _next_truth_s: &mut f64,
        _period_s: f64,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        let mut sink = TruthSink::new(truth);
        self.advance_to(now_s, out, &mut |g| sink.take(g))?;
        sink.finish()
    }

    fn stats(&self) -> DeviceStats {
        crate::firmware::FirmwareDevice::stats(self)
    }

    fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats {
        crate::firmware::FirmwareDevice::decoder_stats(self)
    }

    fn simulated_s(&self) -> f64 {
        self.world().time_s()
    }

    fn reboot(&mut self, _bootloader_s: f64) -> Result<(), LinkError> {
        Err(LinkError::Unsupported(
            "--reset-on-open runs with the Rust device model only (not --firmware)",
        ))
    }

    fn operate(&mut self, action: OperatorAction) {
        crate::firmware::FirmwareDevice::operate(self, action);
    }
}

/// The operator's actions, read from standard input on a thread of their own, one a line; a
/// line that is not one is told on standard error and skipped.
fn operator_input() -> std::sync::mpsc::Receiver<OperatorAction> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        println!("slimdog-sim: the operator's hands: type hold, release or hang KG (and Enter)");
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            if line.trim().is_empty() {
                continue;
            }
            match OperatorAction::parse(&line) {
                Ok(a) => {
                    if tx.send(a).is_err() {
                        break;
                    }
                }
                Err(e) => eprintln!("slimdog-sim: operator: {e}"),
            }
        }
    });
    rx
}

/// What the operator did, in words.
fn describe(action: OperatorAction, robot: &RobotConfig) -> String {
    match action {
        OperatorAction::Hold => format!(
            "holding the robot level, its centre lifted to {:.2} m, the legs free",
            robot.bench.hold_height_m
        ),
        OperatorAction::Release => "let go of the robot".to_string(),
        OperatorAction::Hang(kg) if kg > 0.0 => {
            format!("a {kg:.3} kg mass hangs on the gauge's hook")
        }
        OperatorAction::Hang(_) => "nothing hangs on the gauge's hook".to_string(),
    }
}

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

/// Open the pty, publish its path, and serve the device until a termination signal
/// (SIGINT/SIGTERM, through iceoryx2's handler).
pub fn serve(robot: &RobotConfig, options: &ServeOptions) -> Result<ServeReport, LinkError> {
    let mut device = Device::new(robot, options.clocking, options.seed)?;
    device.set_re_stand_each_trial(options.re_stand_each_trial);
    serve_with(&mut device, robot, options)
}

/// [`serve`] with the firmware `elf` in the emulated ATmega2560 instead of the Rust device
/// model (device-in-the-loop, [`crate::firmware`]).
#[cfg(feature = "firmware")]
pub fn serve_firmware(
    robot: &RobotConfig,
    options: &ServeOptions,
    elf: &std::path::Path,
) -> Result<ServeReport, LinkError> {
    let mut device = crate::firmware::FirmwareDevice::new(robot, elf, options.seed)?;
    device.set_re_stand_each_trial(options.re_stand_each_trial);
    serve_with(&mut device, robot, options)
}

fn serve_with(
    device: &mut dyn Served,
    robot: &RobotConfig,
    options: &ServeOptions,
) -> Result<ServeReport, LinkError> {
    let (mut master, slave) = TTYPort::pair().map_err(LinkError::Pty)?;
    let pty = slave.name().unwrap_or_default();
    // The slave end stays open here as well, so the master never reads EIO while no controller
    // holds the port; a controller that goes away is noticed by the watchdog.
    let _keep_slave = slave;

    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| LinkError::Node(format!("{e:?}")))?;
    let publisher = match &options.instance {
        Some(instance) => {
            let service = open_service::<GroundTruth>(&node, instance, ServiceKind::GroundTruth)?;
            Some(
                service
                    .publisher_builder()
                    .create()
                    .map_err(|e| LinkError::Publisher(format!("{e:?}")))?,
            )
        }
        None => None,
    };
    let csv = match &options.truth_csv {
        Some(path) => {
            let err = |source| LinkError::TruthCsv {
                path: path.clone(),
                source,
            };
            let mut file = File::create(path).map_err(err)?;
            writeln!(file, "{}", truth_csv_header()).map_err(err)?;
            Some(BackgroundFile::spawn(path, file, TRUTH_QUEUE_LINES).map_err(err)?)
        }
        None => None,
    };
    let ledger = match &options.wear_file {
        Some((path, session)) => Some(WearFile::open(
            path,
            *session,
            robot.wear.fall_up_z(),
            robot.wear.fall_recovery_s,
        )?),
        None => None,
    };
    let mut truth = (publisher.is_some() || csv.is_some() || ledger.is_some()).then_some(Truth {
        publisher,
        csv,
        csv_path: options.truth_csv.clone().unwrap_or_default(),
        ledger,
        published: 0,
        failures: 0,
    });

    if options.clocking == Clocking::Lockstep
        && (options.usb_cdc_latency_ms.is_some() || options.reset_on_open_s.is_some())
    {
        return Err(LinkError::Unsupported(
            "--usb-cdc-latency-ms and --reset-on-open model a real-time link: use --mode realtime",
        ));
    }
    let mut usb = options.usb_cdc_latency_ms.map(|ms| UsbCdc {
        period_s: ms / 1000.0,
        held: Vec::with_capacity(512),
        next_flush_s: 0.0,
    });
    let mut opens = match options.reset_on_open_s {
        Some(_) => Some(OpenWatch::new(&pty)?),
        None => None,
    };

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
        write_link_file(path, &pty)?;
    }

    let operator = if options.operator_stdin {
        if options.clocking == Clocking::Lockstep {
            return Err(LinkError::Unsupported(
                "--operator-stdin acts on the bench in real time: use --mode realtime",
            ));
        }
        Some(operator_input())
    } else {
        None
    };

    let start = Instant::now();
    let mut buf = [0u8; 512];
    let mut out = Vec::with_capacity(512);
    let mut reported_bad = 0u64;
    let mut last_report = Instant::now();
    let period_s = robot.controller.period_s();
    let mut next_truth_s = period_s;
    let io_timeout = match options.clocking {
        Clocking::Lockstep => Duration::from_millis(50),
        Clocking::Realtime => Duration::from_micros(500),
    };
    let _ = master.set_timeout(io_timeout);
    loop {
        let stop_flag = options
            .stop
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        if SignalHandler::termination_requested() || stop_flag {
            tracing::info!("slimdog-sim: termination requested");
            // Frames the controller wrote before it went (its last command, the servos-off
            // request) are still in the pty's buffer: act on them, so the servos end as told.
            drain_on_stop(
                &mut master,
                device,
                &mut buf,
                &mut out,
                options.clocking,
                truth.as_mut(),
            );
            break;
        }
        if let (Some(w), Some(bootloader_s)) = (opens.as_mut(), options.reset_on_open_s)
            && w.opened()
        {
            tracing::info!(
                "slimdog-sim: the port was opened: the board resets (its bootloader holds it {bootloader_s:.1} s)"
            );
            device.reboot(bootloader_s)?;
            if let Some(u) = usb.as_mut() {
                u.held.clear();
            }
        }
        if let Some(rx) = &operator {
            while let Ok(action) = rx.try_recv() {
                device.operate(action);
                println!("slimdog-sim: operator: {}", describe(action, robot));
            }
        }
        match master.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => {
                out.clear();
                device.answer_bytes(&buf[..n], &mut out, options.clocking, truth.as_mut())?;
                match usb.as_mut() {
                    Some(u) => u.held.extend_from_slice(&out),
                    None if !out.is_empty() => {
                        master.write_all(&out).map_err(|source| LinkError::Write {
                            path: pty.clone(),
                            source,
                        })?;
                    }
                    None => {}
                }
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => {
                tracing::warn!("slimdog-sim: read from {pty} failed: {e}");
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        if options.clocking == Clocking::Realtime {
            let now = start.elapsed().as_secs_f64();
            out.clear();
            device.advance_realtime(now, &mut out, &mut next_truth_s, period_s, truth.as_mut())?;
            if let Some(u) = usb.as_mut() {
                u.held.extend_from_slice(&out);
                out.clear();
                if u.due(now) {
                    std::mem::swap(&mut out, &mut u.held);
                }
            }
            if !out.is_empty() {
                master.write_all(&out).map_err(|source| LinkError::Write {
                    path: pty.clone(),
                    source,
                })?;
                out.clear();
            }
        }
        let bad = device.stats().bad_frames;
        if bad != reported_bad && last_report.elapsed() >= Duration::from_secs(1) {
            let d = device.decoder_stats();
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
            reported_bad = bad;
            last_report = Instant::now();
        }
    }
    if let Some(path) = &options.link_file {
        let _ = std::fs::remove_file(path);
    }
    let file_lines_dropped = match truth.as_mut() {
        Some(t) => t.finish()?,
        None => 0,
    };
    if file_lines_dropped > 0 {
        tracing::warn!(
            "slimdog-sim: {file_lines_dropped} lines of the ground-truth files were dropped: the disk did not keep up"
        );
    }
    Ok(ServeReport {
        stats: device.stats(),
        simulated_s: device.simulated_s(),
        wall_s: start.elapsed().as_secs_f64(),
        truth_published: truth.map_or(0, |t| t.published),
        file_lines_dropped,
    })
}
