//! Where the recording goes: the recording stream opened on its sinks (an .rrd file, a live
//! viewer over gRPC, or both), the chunk batching of a file written alone ([`FILE_BATCHING`]),
//! the source timelines set before each `log` call ([`at`]), and the check that the sinks
//! still take what is written ([`SinkCheck`]).

use std::path::PathBuf;
use std::time::Duration;

use rerun::{RecordingStream, TimeCell};

use crate::error::{BridgeError, rr};

/// Where the recording goes.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// Write an .rrd file here.
    pub rrd: Option<PathBuf>,
    /// Stream to a viewer at this gRPC URL (e.g. `rerun+http://127.0.0.1:9876/proxy`).
    pub connect: Option<String>,
}

/// What identifies the recording.
#[derive(Debug, Clone, Default)]
pub struct RecordingIdentity {
    /// The recording's name in the viewer.
    pub name: String,
    /// Rerun's recording id: recordings with the same id (the files of a run and of its
    /// resumptions) are merged by the viewer into one. `None`: a fresh random id.
    pub id: Option<String>,
}

/// The chunk batching of a recording written only to a file: at most 5 s of wall time or 8 MiB
/// in a chunk (Rerun's default is 200 ms and 2 MiB).
const FILE_BATCHING: rerun::log::ChunkBatcherConfig = rerun::log::ChunkBatcherConfig {
    flush_tick: Duration::from_secs(5),
    flush_num_bytes: 8 * 1024 * 1024,
    ..rerun::log::ChunkBatcherConfig::DEFAULT
};

/// How a failed flush is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SinkKind {
    File,
    Grpc,
    FileAndGrpc,
}

/// The recording stream of `identity` on `sinks`, on the source timelines only, and the check
/// of its sinks.
pub(crate) fn open(
    sinks: &Sinks,
    identity: &RecordingIdentity,
) -> Result<(RecordingStream, SinkCheck), BridgeError> {
    let mut builder =
        rerun::RecordingStreamBuilder::new("slimdog").recording_name(identity.name.clone());
    if let Some(id) = &identity.id {
        builder = builder.recording_id(id.clone());
    }
    let lost = |path: &PathBuf, e: &dyn std::fmt::Display| BridgeError::RecordingLost {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let (rec, sink) = match (&sinks.rrd, &sinks.connect) {
        // A file alone is read after the run: its rows go in bigger chunks (each chunk
        // carries its own schema and index, so this makes the file smaller and faster to
        // load); a viewer that watches live keeps Rerun's 200 ms.
        (Some(path), None) => (
            builder
                .batcher_config(FILE_BATCHING)
                .save(path)
                .map_err(|e| lost(path, &e))?,
            SinkKind::File,
        ),
        (None, Some(url)) => (
            builder.connect_grpc_opts(url.clone()).map_err(rr)?,
            SinkKind::Grpc,
        ),
        (Some(path), Some(url)) => {
            let rec = builder.connect_grpc_opts(url.clone()).map_err(rr)?;
            // Tee: a file sink beside the viewer.
            let file = rerun::sink::FileSink::new(path).map_err(|e| lost(path, &e))?;
            let uri = url
                .parse::<rerun::external::re_uri::ProxyUri>()
                .map_err(rr)?;
            rec.set_sinks((file, rerun::sink::GrpcSink::new(uri)));
            (rec, SinkKind::FileAndGrpc)
        }
        (None, None) => return Err(BridgeError::NoSink),
    };
    // Source timelines only: no time of receipt on every log call.
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);
    let check = SinkCheck {
        sink,
        rrd: sinks.rrd.clone(),
        grpc_warned: false,
    };
    Ok((rec, check))
}

/// Set the time of the next `log` calls on `rec` to exactly these timelines.
pub(crate) fn at(
    rec: &RecordingStream,
    tick: Option<u64>,
    device_time_us: Option<u64>,
    trial: Option<i64>,
) {
    rec.reset_time();
    if let Some(t) = tick {
        rec.set_time("tick", TimeCell::from_sequence(t as i64));
    }
    if let Some(us) = device_time_us {
        rec.set_time(
            "device_time",
            TimeCell::from_duration_nanos(us as i64 * 1000),
        );
    }
    if let Some(k) = trial {
        rec.set_time("trial", TimeCell::from_sequence(k));
    }
}

/// Whether the sinks of a recording still take it.
#[derive(Debug)]
pub(crate) struct SinkCheck {
    sink: SinkKind,
    rrd: Option<PathBuf>,
    grpc_warned: bool,
}

impl SinkCheck {
    /// Flush everything written so far on `rec` down to the sinks and check they took it: a
    /// file sink whose writer stopped (a full disk, an I/O error) is
    /// [`BridgeError::RecordingLost`]. A viewer that went away is only warned about, once.
    pub(crate) fn check(&mut self, rec: &RecordingStream) -> Result<(), BridgeError> {
        // A short wait: a stopped writer fails the flush at once, and a long blocking flush would
        // leave the subscriptions undrained (their buffers hold about 1 s of a lockstep run).
        let err = match rec.flush_with_timeout(Duration::from_millis(100)) {
            Ok(()) => return Ok(()),
            // A slow disk is not a lost recording (the next check looks again).
            Err(rerun::sink::SinkFlushError::Timeout) => return Ok(()),
            Err(e) => e.to_string(),
        };
        // Rerun's file sink says "File-writer thread shut down prematurely" once its writer
        // stopped, "Failed to flush log stream to <path>" when the flush itself failed.
        let file_failed = match self.sink {
            SinkKind::File => true,
            SinkKind::FileAndGrpc => err.contains("File-writer") || err.contains("log stream to"),
            SinkKind::Grpc => false,
        };
        if file_failed {
            return Err(BridgeError::RecordingLost {
                path: self
                    .rrd
                    .as_ref()
                    .map_or_else(String::new, |p| p.display().to_string()),
                reason: err,
            });
        }
        if !self.grpc_warned {
            self.grpc_warned = true;
            tracing::warn!("viewer-bridge: the viewer does not take the stream: {err}");
        }
        Ok(())
    }
}
