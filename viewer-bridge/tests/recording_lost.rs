//! A recording that cannot be written is noticed: the real `viewer-bridge` binary, started with
//! a file-size limit (RLIMIT_FSIZE, so the writes past it fail with EFBIG as on a full disk),
//! is fed telemetry until Rerun's file writer fails; the bridge must say so on stderr and exit
//! with `exit::RECORDING_LOST`, which `slimdog run` records as `recording_lost`.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

use iceoryx2::prelude::*;
use slimdog_protocol::exit::RECORDING_LOST;
use slimdog_protocol::shm::{ServiceKind, Telemetry, open_service};

/// The largest file the bridge may write, bytes.
const FILE_LIMIT: u64 = 256 * 1024;

#[test]
fn a_recording_that_cannot_be_written_stops_the_bridge_with_its_exit_code() {
    let instance = format!("test-{}-lost", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("recording.rrd");
    let ready = dir.path().join("bridge.ready");
    let stderr = std::fs::File::create(dir.path().join("bridge.log")).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_viewer-bridge"));
    cmd.arg("--instance")
        .arg(&instance)
        .arg("--rrd")
        .arg(&rrd)
        .arg("--ready-file")
        .arg(&ready)
        .stdout(Stdio::null())
        .stderr(stderr);
    // SAFETY: between fork and exec only async-signal-safe calls (setrlimit, signal).
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit {
                rlim_cur: FILE_LIMIT as libc::rlim_t,
                rlim_max: FILE_LIMIT as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // Past the limit a write fails with EFBIG instead of killing the process.
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let mut child = cmd.spawn().unwrap();
    let log = || std::fs::read_to_string(dir.path().join("bridge.log")).unwrap_or_default();
    for _ in 0..3000 {
        if ready.exists() {
            break;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!(
                "the bridge exited ({status}) before it was ready:\n{}",
                log()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(ready.exists(), "the bridge never got ready:\n{}", log());

    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let publisher = open_service::<Telemetry>(&node, &instance, ServiceKind::Telemetry)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let mut status = None;
    let mut tick = 0u64;
    // At most 500 rounds of 1000 ticks (about 2 MB of recording): far past the limit.
    for _ in 0..500 {
        for _ in 0..1000 {
            let t = Telemetry {
                tick,
                device_time_us: tick * 5000,
                roll_rad: (tick as f32 * 0.01).sin(),
                joint_cmd_rad: std::array::from_fn(|j| (tick as f32 * 0.003 + j as f32).sin()),
                gauge_new: 1,
                gauge_force_n: (tick as f32 * 0.07).cos(),
                ..Default::default()
            };
            publisher
                .loan_uninit()
                .unwrap()
                .write_payload(t)
                .send()
                .unwrap();
            tick += 1;
        }
        status = child.try_wait().unwrap();
        if status.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let Some(status) = status else {
        let _ = child.kill();
        let _ = child.wait();
        panic!(
            "the bridge went on after {tick} ticks although its file stopped at {} bytes:\n{}",
            std::fs::metadata(&rrd).map_or(0, |m| m.len()),
            log()
        );
    };
    let text = log();
    assert_eq!(status.code(), Some(RECORDING_LOST), "{status}:\n{text}");
    assert!(
        text.contains("is lost"),
        "the bridge says why on stderr:\n{text}"
    );
    assert!(std::fs::metadata(&rrd).unwrap().len() <= FILE_LIMIT);
}
