//! Where a serve run's records go: the ground truth to the shared-memory service and to a CSV
//! file, the wear ledger's ground truth to its file, each file written on a thread of its own
//! so the physics never waits for the disk.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::{GroundTruth, ServiceKind, open_service};
use slimdog_protocol::wear::{TruthLedger, TruthWear};

use super::{LinkError, ServeOptions, truth_csv_header};
use crate::truth::TruthRow;
use crate::writer::{BackgroundFile, WriterReport};

/// Lines of the ground-truth CSV that may wait for the disk: 65536 rows of about 200 bytes
/// (13 MB) are 5.5 minutes of simulated time, over 8 s of wall time at lockstep's pace.
const TRUTH_QUEUE_LINES: usize = 1 << 16;
/// Segments of the wear ledger that may wait for the disk (one a trial).
const WEAR_QUEUE_LINES: usize = 1024;

/// Where ground truth goes: the shared-memory service (with an instance), a CSV file, or both.
pub(super) struct Truth {
    publisher: Option<iceoryx2::port::publisher::Publisher<ipc::Service, GroundTruth, ()>>,
    csv: Option<BackgroundFile>,
    /// The CSV's path (for its errors).
    csv_path: PathBuf,
    ledger: Option<WearFile>,
    /// Ground-truth samples published.
    pub(super) published: u64,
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

impl Truth {
    /// Open where the options send the ground truth (the service's publisher on `node`, the
    /// CSV with its header, the wear ledger), in that order; None when it goes nowhere.
    pub(super) fn open(
        node: &Node<ipc::Service>,
        robot: &RobotConfig,
        options: &ServeOptions,
    ) -> Result<Option<Self>, LinkError> {
        let publisher = match &options.instance {
            Some(instance) => {
                let service =
                    open_service::<GroundTruth>(node, instance, ServiceKind::GroundTruth)?;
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
        Ok(
            (publisher.is_some() || csv.is_some() || ledger.is_some()).then_some(Self {
                publisher,
                csv,
                csv_path: options.truth_csv.clone().unwrap_or_default(),
                ledger,
                published: 0,
                failures: 0,
            }),
        )
    }

    pub(super) fn publish(&mut self, sample: GroundTruth) -> Result<(), LinkError> {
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
    pub(super) fn finish(&mut self) -> Result<u64, LinkError> {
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

/// Where the ground truth of the periods a device steps goes while it steps (its callbacks
/// cannot return an error): the first failure is kept and the rest of the step is not
/// published.
pub(super) struct TruthSink<'a> {
    truth: Option<&'a mut Truth>,
    failed: Option<LinkError>,
}

impl<'a> TruthSink<'a> {
    pub(super) fn new(truth: Option<&'a mut Truth>) -> Self {
        Self {
            truth,
            failed: None,
        }
    }

    pub(super) fn take(&mut self, sample: GroundTruth) {
        if self.failed.is_none()
            && let Some(t) = self.truth.as_deref_mut()
            && let Err(e) = t.publish(sample)
        {
            self.failed = Some(e);
        }
    }

    pub(super) fn finish(self) -> Result<(), LinkError> {
        self.failed.map_or(Ok(()), Err)
    }
}
