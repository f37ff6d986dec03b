//! The self-test a user can run (`slimdog-sim selftest --json`): physical checks of the model and
//! its rig, each measured on the spot in lockstep through the device's own protocol handling.

use std::time::Instant;

use serde::Serialize;
use slimdog_config::{ExperimentConfig, Joint, RobotConfig, SERVO_COUNT};
use slimdog_protocol::wire::{
    Command, Decoder, EnableServos, Frame, Hello, MAX_WIRE_LEN, NO_SUPPORT_MM, PROTOCOL_VERSION,
    SetSupport, encode,
};
use slimdog_robot::{Geometry, ServoMap, joint_at};

use crate::device::{Clocking, Device, DeviceError};
use crate::model::World;
use crate::physics::{Physics, Probes};

pub mod failures;

/// The sideways push of the knock test, N·s, at the top of the body: 0.48 m/s on the whole
/// robot, a firm shove by hand.
pub const KNOCK_IMPULSE_N_S: f64 = 1.0;

/// The figures of the self-test.
#[derive(Debug, Clone, Serialize)]
pub struct SelfTest {
    /// The physics engine tested (`rapier`, `mujoco`).
    pub physics: &'static str,
    /// Number of rope lines of the rig tested.
    pub rig_lines: usize,
    /// Servos disabled, hung at each schedule height for 10 s from the standing pose: the lowest
    /// world z of the body's up axis (1 upright, 0 on its side).
    pub limp_up_z_min: f64,
    /// Servos disabled, support at 32.5 cm, the last second of the hang: the share of the weight
    /// on the rope.
    pub limp_rope_share: f64,
    /// Servos disabled, support at 39 cm, after 10 s: the body's height, m (where a passive robot
    /// hangs).
    pub limp_body_height_39_m: f64,
    /// Standing pose, support at 32.5 cm: the share of the weight the feet carry.
    pub stand_robot_share: f64,
    /// Standing pose, support at 47.5 cm: the share of the weight on the rope.
    pub high_support_rope_share: f64,
    /// Deepest foot penetration into the ground over the standing checks, mm.
    pub max_foot_penetration_mm: f64,
    /// Deepest penetration of any contact of any collider (every link, the body; the ground
    /// and each other) over all the checks, mm.
    pub max_link_penetration_mm: f64,
    /// How deep any rope line ran inside the body's box over the hangs and the knock, mm (0:
    /// the lines clear the body).
    pub rope_line_penetration_mm: f64,
    /// Body height while standing at 32.5 cm, m.
    pub stand_body_height_m: f64,
    /// The support heights written down once (issue 23). A support height is the height of the
    /// body's bottom at which the lines go taut. Standing, the body's bottom is this high, m: a
    /// support above it loads the rope while the robot stands, one below it is slack until the
    /// robot sinks.
    pub stand_body_bottom_m: f64,
    /// How far below the support height the limp robot's bottom hangs when the rope carries
    /// its whole weight (support 39 cm, after 10 s), m.
    pub full_weight_drop_m: f64,
    /// A standing robot at 39 cm pushed sideways (`KNOCK_IMPULSE_N_S` at the top of the body),
    /// its servos then disabled: the world z of its up axis after 5 s (1: upright on the rope).
    pub knock_recovery_up_z: f64,
    /// A scripted open-loop trot (diagonal pairs lift in turn at 2 Hz, support 39 cm): the
    /// lowest body height after the first second, m.
    pub scripted_trot_min_body_height_m: f64,
    /// The same trot: the mean share of the weight on the feet after the first second.
    pub scripted_trot_robot_share: f64,
    /// The same trot: how far any joint went past its limit, rad.
    pub scripted_trot_max_limit_excess_rad: f64,
    /// The same trot: the median wall time of one control period (physics and device side), µs.
    pub trot_period_us: f64,
    /// The same trot: simulated seconds per wall second, lockstep.
    pub lockstep_realtime_factor: f64,
    /// Median wall time of one control period standing, µs.
    pub period_median_us: f64,
    /// Whether this was an optimised build (the timings of a debug build mean little).
    pub optimized_build: bool,
    /// Where failure happens: a nose-dive, a roll to 90°, a limp robot turned over, at 32.5 cm.
    #[serde(flatten)]
    pub failures: failures::FailureTests,
}

/// Drives a device (on the engine `P`) through its wire protocol, as a controller would, in
/// process.
#[derive(Debug)]
pub struct Driver<P = World> {
    /// The device under test.
    pub device: Device<P>,
    decoder: Decoder,
    seq: u16,
    out: Vec<u8>,
    weight_n: f64,
}

impl Driver<World> {
    /// A driver for a fresh lockstep device on rapier.
    pub fn new(robot: &RobotConfig, seed: u64) -> Result<Self, DeviceError> {
        Self::on(robot, seed)
    }
}

impl<P: Probes> Driver<P> {
    /// A driver for a fresh lockstep device on the engine `P`.
    pub fn on(robot: &RobotConfig, seed: u64) -> Result<Self, DeviceError> {
        Ok(Self {
            device: Device::with_physics(robot, Clocking::Lockstep, seed)?,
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
        self.set_support(support_m)?;
        self.enable(enable)
    }

    /// A new support height (m or None): a trial's start.
    pub fn set_support(&mut self, support_m: Option<f64>) -> Result<(), DeviceError> {
        let height_mm = support_m.map_or(NO_SUPPORT_MM, |h| (h * 1000.0).round() as u16);
        let seq = self.next_seq();
        self.send(Frame::SetSupport(SetSupport { seq, height_mm }))?;
        Ok(())
    }

    /// Servos on or off.
    pub fn enable(&mut self, enable: bool) -> Result<(), DeviceError> {
        let seq = self.next_seq();
        self.send(Frame::EnableServos(if enable {
            EnableServos::all(seq)
        } else {
            EnableServos::none(seq)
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

    /// Hold `pulses` for `seconds` of device time, calling `each` with the world and the period
    /// index after every period.
    pub fn run(
        &mut self,
        pulses: [u16; SERVO_COUNT],
        seconds: f64,
        period_s: f64,
        each: &mut dyn FnMut(&P, u64),
    ) -> Result<(), DeviceError> {
        let periods = (seconds / period_s).round() as u64;
        for k in 0..periods {
            self.command(pulses)?;
            each(self.device.world(), k);
        }
        Ok(())
    }

    /// Hold `pulses` for `seconds` of device time; return the mean rope share, mean foot share
    /// and deepest foot penetration (m) over the last `measure_s` seconds.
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
        self.run(pulses, seconds, period_s, &mut |w, k| {
            if k + measure >= periods {
                rope += w.rope().tension_n;
                feet += w.foot_vertical_force_n();
                n += 1.0;
                pen = w.foot_penetrations_m().iter().fold(pen, |a, b| a.max(*b));
            }
        })?;
        let n = n.max(1.0);
        Ok((rope / n / self.weight_n, feet / n / self.weight_n, pen))
    }

    /// The robot's weight, N.
    pub fn weight_n(&self) -> f64 {
        self.weight_n
    }
}

/// The world z of the body's up axis: 1 upright, 0 on its side, -1 upside down.
pub fn up_z<P: Physics>(world: &P) -> f64 {
    let [x, y, _, _] = world.body_state().orientation_xyzw;
    1.0 - 2.0 * (x * x + y * y)
}

/// The support heights the self-test runs at, m, read from the shipped experiments
/// (config/experiments/): every height of the reducing schedule, highest first (47.5 → 32.5 cm),
/// whose last is the final support of all three schedules, and the minimum schedule's first
/// (39 cm).
#[derive(Debug, Clone, PartialEq)]
pub struct Heights {
    /// The reducing schedule's heights, in its order.
    pub reducing_m: Vec<f64>,
    /// The minimum schedule's first height.
    pub minimum_m: f64,
}

impl Heights {
    /// The heights of the shipped experiments.
    pub fn shipped(robot: &RobotConfig) -> Result<Self, DeviceError> {
        let heights = |name: &str| -> Result<Vec<f64>, DeviceError> {
            let e = ExperimentConfig::embedded(name, robot)
                .ok_or_else(|| DeviceError::Experiment(format!("no shipped experiment {name}")))?
                .map_err(|e| DeviceError::Experiment(e.to_string()))?;
            Ok(e.schedule
                .iter()
                .filter_map(|b| b.support_cm.height_m())
                .collect())
        };
        let reducing_m = heights("reducing-support")?;
        let minimum_m = *heights("minimum-support")?.first().ok_or_else(|| {
            DeviceError::Experiment("the minimum-support schedule has no rope".to_string())
        })?;
        if reducing_m.is_empty() {
            return Err(DeviceError::Experiment(
                "the reducing-support schedule has no rope".to_string(),
            ));
        }
        Ok(Self {
            reducing_m,
            minimum_m,
        })
    }

    /// The final support (the reducing schedule's last height).
    pub fn final_m(&self) -> f64 {
        self.reducing_m[self.reducing_m.len() - 1]
    }

    /// The reducing schedule's first height.
    pub fn first_m(&self) -> f64 {
        self.reducing_m[0]
    }
}

/// The deepest penetrations seen over the tests, m: of any link, and of a rope line into a part
/// it wraps.
#[derive(Debug, Clone, Copy, Default)]
struct Depths {
    link_m: f64,
    line_m: f64,
}

impl Depths {
    fn see<P: Probes>(&mut self, w: &P) {
        self.link_m = self.link_m.max(w.max_penetration_m());
        self.line_m = self.line_m.max(w.rope_line_penetration_m());
    }
}

/// What hanging limp showed: the lowest up-axis z at any height, the rope's share of the weight
/// over the last second at the final support, and the body's height at the minimum schedule's.
struct Limp {
    up_z_min: f64,
    rope_share: f64,
    body_height_minimum_m: f64,
}

/// Limp on the rope at every schedule height, 10 s each.
fn limp_hangs<P: Probes>(
    robot: &RobotConfig,
    seed: u64,
    heights: &Heights,
    stand: [u16; SERVO_COUNT],
    depths: &mut Depths,
) -> Result<Limp, DeviceError> {
    let period = robot.controller.period_s();
    let mut limp = Limp {
        up_z_min: f64::INFINITY,
        rope_share: 0.0,
        body_height_minimum_m: 0.0,
    };
    for &height in &heights.reducing_m {
        let mut d = Driver::<P>::on(robot, seed)?;
        d.setup(Some(height), false)?;
        let periods = (10.0 / period).round() as u64;
        let last_second = (1.0 / period).round() as u64;
        let (mut rope, mut n) = (0.0, 0.0);
        d.run(stand, 10.0, period, &mut |w, k| {
            limp.up_z_min = limp.up_z_min.min(up_z(w));
            depths.see(w);
            if k + last_second >= periods {
                rope += w.rope().tension_n;
                n += 1.0;
            }
        })?;
        if (height - heights.final_m()).abs() < 1e-9 {
            limp.rope_share = rope / f64::max(n, 1.0) / d.weight_n();
        }
        if (height - heights.minimum_m).abs() < 1e-9 {
            limp.body_height_minimum_m = d.device.world().body_state().position[2];
        }
    }
    Ok(limp)
}

/// A knock: standing at the minimum schedule's height, pushed sideways at the top of the body,
/// then limp; the up-axis z 5 s later.
fn knock<P: Probes>(
    robot: &RobotConfig,
    seed: u64,
    heights: &Heights,
    stand: [u16; SERVO_COUNT],
    depths: &mut Depths,
) -> Result<f64, DeviceError> {
    let period = robot.controller.period_s();
    let mut d = Driver::<P>::on(robot, seed)?;
    d.setup(Some(heights.minimum_m), true)?;
    d.hold(stand, 1.0, 0.1, period)?;
    let top = robot.robot.body_thickness_m / 2.0;
    d.device
        .world_mut()
        .push_body([0.0, KNOCK_IMPULSE_N_S, 0.0], [0.0, 0.0, top]);
    d.enable(false)?;
    d.run(stand, 5.0, period, &mut |w, _| depths.see(w))?;
    Ok(up_z(d.device.world()))
}

/// What the scripted trot showed (after its first second) and how fast it ran.
struct ScriptedTrot {
    min_body_height_m: f64,
    robot_share: f64,
    max_limit_excess_rad: f64,
    period_us: f64,
    realtime_factor: f64,
}

/// A scripted trot at the minimum schedule's height: the diagonal pairs lift in turn, no
/// attitude control, 1000 periods, each timed.
fn scripted_trot<P: Probes>(
    robot: &RobotConfig,
    seed: u64,
    heights: &Heights,
    depths: &mut Depths,
) -> Result<ScriptedTrot, DeviceError> {
    let period = robot.controller.period_s();
    let geometry = Geometry::new(robot);
    let map = ServoMap::new(robot)?;
    let mut d = Driver::<P>::on(robot, seed)?;
    d.setup(Some(heights.minimum_m), true)?;
    let (mut min_height, mut excess, mut feet, mut n) = (f64::INFINITY, 0.0f64, 0.0, 0.0);
    let trot_periods = 1000u32;
    let mut samples = Vec::with_capacity(trot_periods as usize);
    let start = Instant::now();
    for k in 0..trot_periods {
        let t = f64::from(k) * period;
        let pulses = map.pulses_for(&scripted_trot_pose(robot, &geometry, t));
        let t0 = Instant::now();
        d.command(pulses)?;
        samples.push(t0.elapsed().as_secs_f64());
        if t > 1.0 {
            let w = d.device.world();
            min_height = min_height.min(w.body_state().position[2]);
            feet += w.foot_vertical_force_n();
            n += 1.0;
            depths.link_m = depths.link_m.max(w.max_penetration_m());
            let (angles, _) = w.joint_states();
            for (j, a) in angles.iter().enumerate() {
                let cal = &map.joints[j];
                excess = excess.max(cal.min_rad - a).max(a - cal.max_rad);
            }
        }
    }
    let wall = start.elapsed().as_secs_f64();
    Ok(ScriptedTrot {
        min_body_height_m: min_height,
        robot_share: feet / f64::max(n, 1.0) / d.weight_n(),
        max_limit_excess_rad: excess,
        period_us: median(&mut samples) * 1e6,
        realtime_factor: f64::from(trot_periods) * period / wall,
    })
}

/// Speed standing at the minimum schedule's height, lockstep, one period per command: the
/// median period, µs.
fn standing_speed<P: Probes>(
    robot: &RobotConfig,
    seed: u64,
    heights: &Heights,
    stand: [u16; SERVO_COUNT],
) -> Result<f64, DeviceError> {
    let mut d = Driver::<P>::on(robot, seed)?;
    d.setup(Some(heights.minimum_m), true)?;
    let periods = 2000;
    let mut samples = Vec::with_capacity(periods);
    for _ in 0..periods {
        let t0 = Instant::now();
        d.command(stand)?;
        samples.push(t0.elapsed().as_secs_f64());
    }
    Ok(median(&mut samples) * 1e6)
}

/// Run the self-test for `robot` with `seed` on rapier, at the shipped schedules' heights.
pub fn run(robot: &RobotConfig, seed: u64) -> Result<SelfTest, DeviceError> {
    run_on::<World>(robot, seed, "rapier")
}

/// Run the self-test for `robot` with `seed` on the engine `P` (named `physics`), at the
/// shipped schedules' heights.
pub fn run_on<P: Probes>(
    robot: &RobotConfig,
    seed: u64,
    physics: &'static str,
) -> Result<SelfTest, DeviceError> {
    let period = robot.controller.period_s();
    let heights = Heights::shipped(robot)?;
    let geometry = Geometry::new(robot);
    let map = ServoMap::new(robot)?;
    let stand = map.pulses_for(&geometry.standing_pose(robot.controller.stance_height_m));
    let mut depths = Depths::default();

    let limp = limp_hangs::<P>(robot, seed, &heights, stand, &mut depths)?;

    // Standing at the final support: the rope slack unless the robot sags.
    let mut d = Driver::<P>::on(robot, seed)?;
    d.setup(Some(heights.final_m()), true)?;
    let (_, stand_robot_share, pen1) = d.hold(stand, 3.0, 1.0, period)?;
    let stand_body_height_m = d.device.world().body_state().position[2];
    depths.link_m = depths.link_m.max(d.device.world().max_penetration_m());

    // Standing at the reducing schedule's first height.
    let mut d = Driver::<P>::on(robot, seed)?;
    d.setup(Some(heights.first_m()), true)?;
    let (high_support_rope_share, _, pen2) = d.hold(stand, 3.0, 1.0, period)?;
    depths.link_m = depths.link_m.max(d.device.world().max_penetration_m());

    let knock_recovery_up_z = knock::<P>(robot, seed, &heights, stand, &mut depths)?;
    let trot = scripted_trot::<P>(robot, seed, &heights, &mut depths)?;
    let period_median_us = standing_speed::<P>(robot, seed, &heights, stand)?;
    let half_body = robot.robot.body_thickness_m / 2.0;

    Ok(SelfTest {
        physics,
        rig_lines: robot.rig.line_count(),
        limp_up_z_min: limp.up_z_min,
        limp_rope_share: limp.rope_share,
        limp_body_height_39_m: limp.body_height_minimum_m,
        stand_robot_share,
        high_support_rope_share,
        max_foot_penetration_mm: pen1.max(pen2) * 1000.0,
        max_link_penetration_mm: depths.link_m * 1000.0,
        rope_line_penetration_mm: depths.line_m * 1000.0,
        stand_body_height_m,
        stand_body_bottom_m: stand_body_height_m - half_body,
        full_weight_drop_m: heights.minimum_m - (limp.body_height_minimum_m - half_body),
        knock_recovery_up_z,
        scripted_trot_min_body_height_m: trot.min_body_height_m,
        scripted_trot_robot_share: trot.robot_share,
        scripted_trot_max_limit_excess_rad: trot.max_limit_excess_rad,
        trot_period_us: trot.period_us,
        lockstep_realtime_factor: trot.realtime_factor,
        period_median_us,
        optimized_build: !cfg!(debug_assertions),
        failures: failures::run::<P>(robot, seed)?,
    })
}

/// Where the time of a trotting period goes.
#[derive(Debug, Clone, Serialize)]
pub struct Profile {
    /// Control periods run.
    pub periods: u32,
    /// Median wall time of one control period (physics and device side), µs.
    pub period_median_us: f64,
    /// rapier's counters were on (the `profiler` feature): the stage figures below are real.
    pub counters_enabled: bool,
    /// Mean per physics step, µs: rapier's whole step.
    pub step_us: f64,
    /// Mean per physics step, µs: collision detection (broad and narrow phase).
    pub collision_detection_us: f64,
    /// Mean per physics step, µs: the solver (constraints, multibody dynamics, integration).
    pub solver_us: f64,
    /// Mean per physics step, µs: island computation.
    pub island_us: f64,
    /// Mean per physics step, µs: user changes (bodies and joints touched by the model).
    pub user_changes_us: f64,
    /// Mean per physics step, µs: the bodies' update after the solve (multibody forward
    /// kinematics, mass properties).
    pub update_us: f64,
    /// Mean per physics step, µs: assembling the solver's constraints (within `solver_us`).
    pub velocity_assembly_us: f64,
    /// Mean per physics step, µs: the constraint iterations (within `solver_us`).
    pub velocity_resolution_us: f64,
    /// Mean solver constraints per step.
    pub contacts: f64,
}

/// Run a scripted trot at 39 cm for `periods` and read rapier's stage counters.
pub fn profile(robot: &RobotConfig, seed: u64, periods: u32) -> Result<Profile, DeviceError> {
    let period = robot.controller.period_s();
    let geometry = Geometry::new(robot);
    let map = ServoMap::new(robot)?;
    let mut d = Driver::new(robot, seed)?;
    d.setup(Some(0.39), true)?;
    d.device.world_mut().enable_counters();
    let (mut step, mut cd, mut solver, mut island, mut user, mut contacts, mut n) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut update, mut assembly, mut resolution) = (0.0, 0.0, 0.0);
    let mut samples = Vec::with_capacity(periods as usize);
    for k in 0..periods {
        let pulses = map.pulses_for(&scripted_trot_pose(robot, &geometry, f64::from(k) * period));
        let t0 = Instant::now();
        d.command(pulses)?;
        samples.push(t0.elapsed().as_secs_f64());
        // The counters hold the last step of the period.
        let c = d.device.world().counters();
        step += c.step_time_ms() * 1e3;
        cd += c.stages.collision_detection_time.time_ms() * 1e3;
        solver += c.stages.solver_time.time_ms() * 1e3;
        island += c.stages.island_construction_time.time_ms() * 1e3;
        user += c.stages.user_changes.time_ms() * 1e3;
        update += c.stages.update_time.time_ms() * 1e3;
        assembly += c.solver.velocity_assembly_time.time_ms() * 1e3;
        resolution += c.solver.velocity_resolution_time.time_ms() * 1e3;
        contacts += c.solver.nconstraints as f64;
        n += 1.0;
    }
    let counters_enabled = d.device.world().counters().enabled() && step > 0.0;
    Ok(Profile {
        periods,
        period_median_us: median(&mut samples) * 1e6,
        counters_enabled,
        step_us: step / n,
        collision_detection_us: cd / n,
        solver_us: solver / n,
        island_us: island / n,
        user_changes_us: user / n,
        update_us: update / n,
        velocity_assembly_us: assembly / n,
        velocity_resolution_us: resolution / n,
        contacts: contacts / n,
    })
}

/// The self-test's open-loop trot at time `t_s` (joint angles, rad): the diagonal pairs lift in
/// turn at 2 Hz, 0.5 rad of hip pitch and twice that of knee.
pub fn scripted_trot_pose(
    robot: &RobotConfig,
    geometry: &Geometry,
    t_s: f64,
) -> [f64; SERVO_COUNT] {
    let lift_rad = 0.5;
    let mut q = geometry.standing_pose(robot.controller.stance_height_m);
    let wave = (t_s * std::f64::consts::TAU * 2.0).sin();
    for (leg, sign) in [(0usize, 1.0), (3, 1.0), (1, -1.0), (2, -1.0)] {
        let lift = (wave * sign).max(0.0) * lift_rad;
        q[joint_at(leg, Joint::HipPitch.index())] -= lift;
        q[joint_at(leg, Joint::Knee.index())] += 2.0 * lift;
    }
    q
}

fn median(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples.get(samples.len() / 2).copied().unwrap_or(f64::NAN)
}
