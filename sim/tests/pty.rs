//! The real thing: `slimdog-sim` as a process, its pseudo-terminal opened with the serialport
//! crate as a controller opens a robot's port, and its ground truth on iceoryx2.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::{GroundTruth, ServiceKind, open_service};
use slimdog_protocol::wire::*;
use slimdog_robot::{Geometry, ServoMap};

struct Sim {
    child: Child,
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The port of the simulator's link file, once it is written (and its pid is the child's).
fn wait_for_file(path: &Path, child: u32) -> String {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        if let Ok(Some(link)) = slimdog_protocol::files::LinkFile::read(path) {
            assert_eq!(
                link.pid,
                Some(child),
                "the link file names the simulator's pid"
            );
            return link.port;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("the simulator wrote no link file at {}", path.display());
}

fn exchange(
    port: &mut Box<dyn serialport::SerialPort>,
    decoder: &mut Decoder,
    frame: Frame,
) -> Frame {
    let mut buf = [0u8; MAX_WIRE_LEN];
    let n = encode(&frame, &mut buf).unwrap();
    port.write_all(&buf[..n]).unwrap();
    let mut rx = [0u8; 64];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        match port.read(&mut rx) {
            Ok(k) => {
                if let Some(Ok(f)) = decoder.feed(&rx[..k]).next() {
                    return f;
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("read: {e}"),
        }
    }
    panic!("no answer to {frame:?}");
}

#[test]
fn a_controller_drives_the_simulator_over_its_pseudo_terminal() {
    let robot = RobotConfig::embedded_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("link");
    let instance = format!("test-{}-pty", std::process::id());
    let child = Process::new(env!("CARGO_BIN_EXE_slimdog-sim"))
        .args(["--mode", "lockstep", "--instance", &instance, "--link-file"])
        .arg(&link)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut sim = Sim { child };
    let path = wait_for_file(&link, pid);
    assert!(path.starts_with("/dev/pts/"), "{path}");

    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let service = open_service::<GroundTruth>(&node, &instance, ServiceKind::GroundTruth).unwrap();
    let truth = service.subscriber_builder().create().unwrap();

    let mut port = serialport::new(&path, robot.serial.baud)
        .timeout(Duration::from_millis(200))
        .open()
        .unwrap();
    let mut decoder = Decoder::new();
    let ack = exchange(
        &mut port,
        &mut decoder,
        Frame::Hello(Hello {
            seq: 1,
            protocol_version: 1,
        }),
    );
    assert!(
        matches!(
            ack,
            Frame::HelloAck(HelloAck {
                seq: 1,
                protocol_version: PROTOCOL_VERSION,
                ..
            })
        ),
        "{ack:?}"
    );
    let ack = exchange(
        &mut port,
        &mut decoder,
        Frame::SetSupport(SetSupport {
            seq: 2,
            height_mm: 390,
        }),
    );
    assert!(
        matches!(
            ack,
            Frame::Ack(Ack {
                seq: 2,
                status: ACK_OK,
                ..
            })
        ),
        "{ack:?}"
    );
    let ack = exchange(
        &mut port,
        &mut decoder,
        Frame::EnableServos(EnableServos::all(3)),
    );
    assert!(
        matches!(
            ack,
            Frame::Ack(Ack {
                seq: 3,
                status: ACK_OK,
                ..
            })
        ),
        "{ack:?}"
    );

    let q = Geometry::new(&robot).standing_pose(robot.controller.stance_height_m);
    let pulses = ServoMap::new(&robot).unwrap().pulses_for(&q);
    let mut last_time = None;
    for seq in 10..110u16 {
        let f = exchange(
            &mut port,
            &mut decoder,
            Frame::Command(Command {
                seq,
                flags: 0,
                pulses_us: pulses,
            }),
        );
        let Frame::Sensor(s) = f else { panic!("{f:?}") };
        assert_eq!(s.seq, seq);
        assert_ne!(s.flags & SENSOR_FLAG_SERVOS_ENABLED, 0);
        if let Some(t) = last_time {
            assert_eq!(
                s.device_time_us,
                t + 5000,
                "lockstep: one period per command"
            );
        }
        last_time = Some(s.device_time_us);
    }
    let mut samples = 0;
    let mut last = GroundTruth::default();
    while let Some(s) = truth.receive().unwrap() {
        samples += 1;
        last = *s.payload();
    }
    assert_eq!(samples, 100, "one ground-truth sample per control period");
    assert_eq!(last.device_time_us, u64::from(last_time.unwrap()));
    assert!(last.body_position_m[2] > 0.35, "standing: {last:?}");
    assert_eq!(last.has_support, 1);

    // A second controller cannot take the port while the first holds it.
    assert!(serialport::new(&path, robot.serial.baud).open().is_err());
    drop(port);

    // SIGTERM: a clean stop, and the link file is gone.
    let status = Process::new("kill")
        .args(["-TERM", &sim.child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let start = Instant::now();
    let exit = loop {
        if let Some(exit) = sim.child.try_wait().unwrap() {
            break exit;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the simulator did not stop on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(exit.success(), "{exit:?}");
    assert!(!link.exists());
}
