//! The self-test a user can run (`slimdog-sim selftest --json`): physical checks of the model,
//! each measured on the spot in lockstep through the device's own protocol handling.

use std::time::Instant;

use serde::Serialize;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::wire::{
    Command, Decoder, EnableServos, Frame, Hello, MAX_WIRE_LEN, NO_SUPPORT_MM, PROTOCOL_VERSION,
    SetSupport, encode,
};
use slimdog_robot::{Geometry, ServoMap};

use crate::device::{Clocking, Device, DeviceError};

/// The figures of the self-test.
#[derive(Debug, Clone, Serialize)]
pub struct SelfTest {
    /// Servos disabled, support at 32.5 cm, after settling: the share of the weight on the rope.
    pub limp_rope_share: f64,
    /// Standing pose, rope slack: the share of the weight the feet carry (ground contact force).
    pub stand_robot_share: f64,
    /// Standing pose, support at 47.5 cm: the share of the weight on the rope.
    pub high_support_rope_share: f64,
    /// Deepest foot penetration into the ground over the standing checks, mm.
    pub max_foot_penetration_mm: f64,
    /// Body height while standing with the rope slack, m.
    pub stand_body_height_m: f64,
    /// A scripted open-loop trot (diagonal pairs lift in turn at 2 Hz, support 39 cm): the
    /// lowest body height after the first second, m.
    pub scripted_trot_min_body_height_m: f64,
    /// The same trot: how far any joint went past its limit, rad (0 when the solver keeps the
    /// limits; a large value means the physics step is too coarse).
    pub scripted_trot_max_limit_excess_rad: f64,
    /// Simulated seconds per wall second of physics plus the device side, lockstep.
    pub lockstep_realtime_factor: f64,
    /// Median wall time of one control period (physics and device side), µs.
    pub period_median_us: f64,
    /// Whether this was an optimised build (the factor of a debug build means little).
    pub optimized_build: bool,
}

/// Drives a device through its wire protocol, as a controller would, in process.
#[derive(Debug)]
pub struct Driver {
    /// The device under test.
    pub device: Device,
    decoder: Decoder,
    seq: u16,
    out: Vec<u8>,
    weight_n: f64,
}

impl Driver {
    /// A driver for a fresh lockstep device.
    pub fn new(robot: &RobotConfig, seed: u64) -> Result<Self, DeviceError> {
        Ok(Self {
            device: Device::new(robot, Clocking::Lockstep, seed)?,
            decoder: Decoder::new(),
            seq: 0,
            out: Vec::with_capacity(256),
            weight_n: robot.weight_n(),
        })
    }

    /// Send one frame and return the device's answer.
    pub fn send(&mut self, frame: Frame) -> Result<Option<Frame>, DeviceError> {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode(&frame, &mut buf)?;
        self.out.clear();
        self.device.on_bytes(&buf[..n], &mut self.out)?;
        let mut answer = None;
        for r in self.decoder.feed(&self.out) {
            answer = r.ok();
        }
        Ok(answer)
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// Hello, support height (m or None), and servos on or off.
    pub fn setup(&mut self, support_m: Option<f64>, enable: bool) -> Result<(), DeviceError> {
        let seq = self.next_seq();
        self.send(Frame::Hello(Hello {
            seq,
            protocol_version: PROTOCOL_VERSION,
        }))?;
        let height_mm = support_m.map_or(NO_SUPPORT_MM, |h| (h * 1000.0).round() as u16);
        let seq = self.next_seq();
        self.send(Frame::SetSupport(SetSupport { seq, height_mm }))?;
        let seq = self.next_seq();
        self.send(Frame::EnableServos(EnableServos {
            seq,
            enable: u8::from(enable),
        }))?;
        Ok(())
    }

    /// One command (one control period in lockstep).
    pub fn command(&mut self, pulses_us: [u16; SERVO_COUNT]) -> Result<Option<Frame>, DeviceError> {
        let seq = self.next_seq();
        self.send(Frame::Command(Command {
            seq,
            flags: 0,
            pulses_us,
        }))
    }

    /// Hold `pulses` for `seconds` of device time; return the mean rope share, mean foot share
    /// and deepest penetration (m) over the last `measure_s` seconds.
    pub fn hold(
        &mut self,
        pulses: [u16; SERVO_COUNT],
        seconds: f64,
        measure_s: f64,
        period_s: f64,
    ) -> Result<(f64, f64, f64), DeviceError> {
        let periods = (seconds / period_s).round() as u64;
        let measure = (measure_s / period_s).round() as u64;
        let (mut rope, mut feet, mut n, mut pen) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for k in 0..periods {
            self.command(pulses)?;
            if k + measure >= periods {
                let w = self.device.world();
                rope += w.rope().tension_n;
                feet += w.foot_vertical_force_n();
                n += 1.0;
                pen = w.foot_penetrations_m().iter().fold(pen, |a, b| a.max(*b));
            }
        }
        let n = n.max(1.0);
        Ok((rope / n / self.weight_n, feet / n / self.weight_n, pen))
    }
}

/// Run the self-test for `robot`.
pub fn run(robot: &RobotConfig, seed: u64) -> Result<SelfTest, DeviceError> {
    let period = robot.controller.period_s();
    let geometry = Geometry::new(robot);
    let map = ServoMap::new(robot)?;
    let stand = map.pulses_for(&geometry.standing_pose(robot.controller.stance_height_m));

    // Limp on the rope at 32.5 cm.
    let mut d = Driver::new(robot, seed)?;
    d.setup(Some(0.325), false)?;
    let (limp_rope_share, _, _) = d.hold(stand, 4.0, 1.0, period)?;

    // Standing, rope slack (support far below the body).
    let mut d = Driver::new(robot, seed)?;
    d.setup(Some(0.05), true)?;
    let (_, stand_robot_share, pen1) = d.hold(stand, 3.0, 1.0, period)?;
    let stand_body_height_m = d.device.world().body_state().position[2];

    // Standing at the reducing schedule's first height.
    let mut d = Driver::new(robot, seed)?;
    d.setup(Some(0.475), true)?;
    let (high_support_rope_share, _, pen2) = d.hold(stand, 3.0, 1.0, period)?;

    // A scripted trot: the diagonal pairs lift in turn, no attitude control.
    let mut d = Driver::new(robot, seed)?;
    d.setup(Some(0.39), true)?;
    let (mut min_height, mut excess) = (f64::INFINITY, 0.0f64);
    let lift_rad = 0.5;
    for k in 0..1000u32 {
        let t = f64::from(k) * period;
        let mut q = geometry.standing_pose(robot.controller.stance_height_m);
        let wave = (t * std::f64::consts::TAU * 2.0).sin();
        for (leg, sign) in [(0usize, 1.0), (3, 1.0), (1, -1.0), (2, -1.0)] {
            let lift = (wave * sign).max(0.0) * lift_rad;
            q[3 * leg + 1] -= lift;
            q[3 * leg + 2] += 2.0 * lift;
        }
        d.command(map.pulses_for(&q))?;
        if t > 1.0 {
            let w = d.device.world();
            min_height = min_height.min(w.body_state().position[2]);
            let (angles, _) = w.joint_states();
            for (j, a) in angles.iter().enumerate() {
                let cal = &map.joints[j];
                excess = excess.max(cal.min_rad - a).max(a - cal.max_rad);
            }
        }
    }

    // Speed: standing, lockstep, one period per command.
    let mut d = Driver::new(robot, seed)?;
    d.setup(Some(0.39), true)?;
    let periods = 2000;
    let mut samples = Vec::with_capacity(periods);
    let start = Instant::now();
    for _ in 0..periods {
        let t0 = Instant::now();
        d.command(stand)?;
        samples.push(t0.elapsed().as_secs_f64());
    }
    let wall = start.elapsed().as_secs_f64();
    samples.sort_by(f64::total_cmp);
    let median = samples[samples.len() / 2];

    Ok(SelfTest {
        limp_rope_share,
        stand_robot_share,
        high_support_rope_share,
        max_foot_penetration_mm: pen1.max(pen2) * 1000.0,
        stand_body_height_m,
        scripted_trot_min_body_height_m: min_height,
        scripted_trot_max_limit_excess_rad: excess,
        lockstep_realtime_factor: periods as f64 * period / wall,
        period_median_us: median * 1e6,
        optimized_build: !cfg!(debug_assertions),
    })
}
