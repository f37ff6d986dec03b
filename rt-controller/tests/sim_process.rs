//! The controller in real time against the simulator as a separate process on its
//! pseudo-terminal, with the process stopped (SIGSTOP) or killed mid-trot: a short stall holds
//! and resumes, a long one goes limp at the link-loss time, a killed simulator (the port gone)
//! at once.
//!
//! Needs the `slimdog-sim` binary: `cargo test --workspace` builds it (slimdog-sim has
//! integration tests of its own).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{configs, plan};
use rt_controller::clock::MonotonicClock;
use rt_controller::device::{FramedDevice, SerialLink};
use rt_controller::mock::TestBus;
use rt_controller::runtime::{Pacing, Runtime, RuntimeConfig, RuntimeError};
use slimdog_config::RobotConfig;
use slimdog_protocol::shm::TrialEnd;

type RealRuntime = Runtime<MonotonicClock, FramedDevice<SerialLink>, TestBus>;

/// The simulator process, killed when the test ends, however it ends (a failed assertion too).
struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sim_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let path = exe.parent().unwrap().parent().unwrap().join("slimdog-sim");
    assert!(
        path.exists(),
        "{} is not built: run `cargo test --workspace` (or `cargo build -p slimdog-sim`)",
        path.display()
    );
    path
}

/// One test at a time: each runs a real-time simulator and a real-time loop, and two of them
/// on two cores would be the test of a loaded PC.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The real-time simulator as a process, and the controller on its pty, started and 1 s into
/// a long trot. `patch` may change the robot description both use. The start-up probe accepts
/// round trips up to 10 periods here (shipped: half a period): these tests are about stalls
/// made on purpose, not this shared machine's own.
fn start(dir: &Path, patch: impl Fn(String) -> String) -> (Sim, RealRuntime, RobotConfig) {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/slimdog.toml"),
    )
    .unwrap();
    let patched = patch(text.replace("probe_max_share = 0.5\n", "probe_max_share = 10.0\n"));
    assert!(patched.contains("probe_max_share = 10.0\n"));
    let robot_path = dir.join("robot.toml");
    std::fs::write(&robot_path, &patched).unwrap();
    let robot = RobotConfig::load(&robot_path).unwrap();
    let link_file = dir.join("link");
    let sim = Sim(Command::new(sim_binary())
        .args(["--mode", "realtime", "--link-file"])
        .arg(&link_file)
        .arg("--robot")
        .arg(&robot_path)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap());
    let t0 = Instant::now();
    let port = loop {
        if let Ok(Some(link)) = slimdog_protocol::files::LinkFile::read(&link_file) {
            break link.port;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no pty from the simulator"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let serial = SerialLink::open(&port, robot.serial.baud, Duration::from_millis(1)).unwrap();
    let (_, exp) = configs();
    let bus = TestBus {
        plans: vec![plan(0, 60.0)].into(),
        ..Default::default()
    };
    let mut rt = Runtime::new(
        &robot,
        RuntimeConfig::new(&robot, &exp),
        MonotonicClock::new(),
        FramedDevice::new(serial),
        bus,
        Pacing::Realtime,
    )
    .unwrap();
    rt.start().unwrap();
    // Through the soft start (the servos woken in the rest pose, then standing) into the trial.
    let soft = rt_controller::law::SoftStart::new(&robot);
    for _ in 0..200 + soft.hold_ticks + soft.ramp_ticks {
        rt.tick().unwrap();
    }
    (sim, rt, robot)
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: kill with the pid of a child we spawned and a standard signal.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, sig) }, 0);
}

/// Stop `child` after `after`, continue it `for_` later, from another thread.
fn stop_for(child: &Child, after: Duration, for_: Duration) -> std::thread::JoinHandle<()> {
    let pid = child.id() as libc::pid_t;
    std::thread::spawn(move || {
        std::thread::sleep(after);
        // SAFETY: as in `signal`.
        unsafe {
            libc::kill(pid, libc::SIGSTOP);
        }
        std::thread::sleep(for_);
        // SAFETY: as in `signal`.
        unsafe {
            libc::kill(pid, libc::SIGCONT);
        }
    })
}

fn finish(sim: Sim) {
    drop(sim);
}

#[test]
fn a_60ms_stop_of_the_simulator_holds_and_resumes() {
    let _one = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    // The limp limits are raised (1 s of silence, the simulated device's watchdog 2 s) so that
    // this shared machine's own stalls cannot turn the test into a safe stop; the hold after
    // 20 ms (controller.stale_limit_ticks) is the shipped one.
    let dir = tempfile::tempdir().unwrap();
    let (sim, mut rt, robot) = start(dir.path(), |t| {
        t.replace("link_loss_s = 0.1\n", "link_loss_s = 1.0\n")
            .replace("watchdog_ms = 100.0", "watchdog_ms = 2000.0")
    });
    let stopper = stop_for(
        &sim.0,
        Duration::from_millis(200),
        Duration::from_millis(60),
    );
    let mut held = false;
    let mut resumed_after_hold = false;
    for _ in 0..2000 {
        rt.tick().unwrap();
        held |= rt.holding();
        if held && !rt.holding() {
            resumed_after_hold = true;
            break;
        }
    }
    stopper.join().unwrap();
    finish(sim);
    assert!(held, "the stop made the loop hold: {:?}", rt.stats().holds);
    let st = rt.stats();
    assert!(
        resumed_after_hold,
        "and it came back: holds {}, hold ticks {}, stale {}, late answers {}, overruns {}, lateness {:?}, round trip {:?}",
        st.holds,
        st.hold_ticks,
        st.stale,
        st.late_answers,
        st.overruns,
        st.lateness.percentiles(),
        st.round_trip.percentiles()
    );
    let s = rt.bus().summaries[0];
    assert_eq!(s.completed, 0);
    let end = TrialEnd::from_code(s.end_reason).unwrap();
    assert!(end.retryable(), "{end:?}");
    let st = rt.stats();
    assert_eq!((st.safe_stops, st.servos_disabled), (0, false));
    assert!(st.hold_ticks >= u64::from(robot.controller.resume_after_fresh));
}

#[test]
fn a_long_stop_of_the_simulator_goes_limp_at_the_link_loss_time() {
    let _one = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let dir = tempfile::tempdir().unwrap();
    let (sim, mut rt, robot) = start(dir.path(), |t| t);
    let stopped = Instant::now();
    signal(&sim.0, libc::SIGSTOP);
    let mut err = None;
    for _ in 0..400 {
        if let Err(e) = rt.tick() {
            err = Some(e);
            break;
        }
    }
    let waited = stopped.elapsed();
    signal(&sim.0, libc::SIGCONT);
    finish(sim);
    let err = err.unwrap();
    let RuntimeError::SafeStop { cause, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*cause, TrialEnd::LinkLoss, "{err}");
    assert!(rt.stats().holds >= 1, "it held first");
    // The controller counts the silence from the last answer's arrival, up to a period
    // before the SIGSTOP.
    assert!(
        waited + Duration::from_millis(10) >= Duration::from_secs_f64(robot.controller.link_loss_s),
        "limp only after {waited:?} of silence"
    );
    assert!(rt.stats().servos_disabled);
}

#[test]
fn a_killed_simulator_is_a_failed_port_and_the_controller_stops_at_once() {
    let _one = SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    // A killed simulator closes its pty: the port itself fails (EIO), nothing to wait for.
    let dir = tempfile::tempdir().unwrap();
    let (mut sim, mut rt, _robot) = start(dir.path(), |t| t);
    sim.0.kill().unwrap();
    sim.0.wait().unwrap();
    let mut err = None;
    for _ in 0..400 {
        if let Err(e) = rt.tick() {
            err = Some(e);
            break;
        }
    }
    let err = err.unwrap();
    let RuntimeError::SafeStop { cause, .. } = &err else {
        panic!("{err}")
    };
    // Not LinkLoss: the controller did not wait out the silence limit.
    assert_eq!(*cause, TrialEnd::LinkFailed, "{err}");
    assert!(rt.stats().servos_disabled);
}
