//! The device side of the serial protocol, as the robot's firmware runs it: answer each command
//! with a sensor frame, handle hello, enable/disable and set-support, latch servo pulses at the
//! servo refresh rate, go limp when the commands stop (watchdog), count and drop bad frames.

pub(crate) mod set_support;

use slimdog_config::MAX_ROPE_LINES;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::identity::{ResetCause, RobotFingerprint};
use slimdog_protocol::shm::GroundTruth;
use slimdog_protocol::wire::{
    ACK_OK, ACK_REFUSED, Ack, COMMAND_FLAG_LIMP, Command, Decoder, EncodeError, Frame, FrameType,
    HelloAck, MAX_WIRE_LEN, PROTOCOL_VERSION, SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_NEW,
    SENSOR_FLAG_PULSE_CLAMPED, SENSOR_FLAG_SERVOS_ENABLED, SENSOR_FLAG_WATCHDOG, SERVO_MASK_ALL,
    Sensor, encode,
};
use slimdog_robot::{Geometry, ServoMap, ServoMapError};

use crate::model::World;
use crate::physics::Physics;
use crate::sensors::Sensors;
use set_support::{answer_set_support, stand_again};

/// The firmware version the simulator reports in its hello answer.
pub const SIM_FIRMWARE_VERSION: u16 = 0x5100;

/// How the device's time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clocking {
    /// Each command advances the world by exactly one control period; the answer carries the
    /// new device time. The world stands still between commands.
    Lockstep,
    /// The caller advances the world with the wall clock; commands are answered at once.
    Realtime,
}

/// Why the simulator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The servo calibration is incomplete.
    #[error("slimdog-sim: {0}")]
    ServoMap(#[from] ServoMapError),
    /// A reply could not be encoded (a bug: every reply fits `MAX_WIRE_LEN`).
    #[error("slimdog-sim: {0}")]
    Encode(#[from] EncodeError),
    /// The physics world could not be built.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// A shipped experiment the self-test reads its heights from could not be read.
    #[error("slimdog-sim: the self-test's heights: {0}")]
    Experiment(String),
    /// The emulated board (device-in-the-loop) failed.
    #[cfg(feature = "firmware")]
    #[error("slimdog-sim: {0}")]
    Avr(#[from] slimdog_sim_avr::AvrError),
    /// The engine's world could not be built (`Physics::build`).
    #[error(transparent)]
    Physics(Box<dyn std::error::Error + Send + Sync>),
}

/// Counts of what the device has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DeviceStats {
    /// Good frames received.
    pub frames_in: u64,
    /// Frames sent.
    pub frames_out: u64,
    /// Bad frames received (all kinds), since start.
    pub bad_frames: u64,
    /// Good frames of a type the device does not accept (device-to-host types).
    pub unexpected_frames: u64,
    /// Commands received.
    pub commands: u64,
    /// Pulses clamped to the servo range.
    pub clamped_pulses: u64,
    /// Times the watchdog went off.
    pub watchdog_trips: u64,
    /// Times the board reset (`--reset-on-open`).
    pub reboots: u64,
    /// Hello frames received.
    pub hellos: u64,
    /// Times the robot was stood up again (`re_stand`).
    pub re_stands: u64,
}

/// The simulated microcontroller with its robot.
#[derive(Debug)]
pub struct Device<P = World> {
    world: P,
    sensors: Sensors,
    servo_map: ServoMap,
    clocking: Clocking,
    decoder: Decoder,
    stats: DeviceStats,
    /// Which servo channels are powered (EnableServos's mask; 0: limp).
    enabled: u16,
    pulses: Option<[u16; SERVO_COUNT]>,
    limp_command: bool,
    clamped: bool,
    watchdog_tripped: bool,
    rx_errors: u8,
    last_command_s: f64,
    watchdog_s: f64,
    refresh_period_s: f64,
    next_refresh_s: f64,
    steps_per_period: u64,
    platform_height_m: f64,
    pulse_range: (f64, f64),
    control_periods: u64,
    /// What a re-stand builds the robot from.
    robot: RobotConfig,
    standing_q: [f64; SERVO_COUNT],
    stance_height_m: f64,
    re_stand_each_trial: bool,
    /// World time of the last boot's end, s (the device's clock counts from it).
    boot_s: f64,
    /// The robot numbers it answers a hello with: those of the robot it runs, so the
    /// controller always finds the simulator built for its robot description.
    robot_fingerprint: RobotFingerprint,
    /// Why the board last reset, as its hello answer says: power-on with the simulator, the
    /// reset pin after a [`Device::reboot`] (the chip's MCUSR; a Mega's stock bootloader would
    /// clear it before the firmware reads it).
    reset_cause: ResetCause,
}

impl Device {
    /// The device for `robot` on rapier's world, standing in its configured pose with the
    /// servos disabled and no rope; `seed` fixes the sensor noise.
    pub fn new(robot: &RobotConfig, clocking: Clocking, seed: u64) -> Result<Self, DeviceError> {
        Self::with_physics(robot, clocking, seed)
    }
}

impl<P: Physics> Device<P> {
    /// The device for `robot` on the engine `P`, standing in its configured pose with the
    /// servos disabled and no rope; `seed` fixes the sensor noise.
    pub fn with_physics(
        robot: &RobotConfig,
        clocking: Clocking,
        seed: u64,
    ) -> Result<Self, DeviceError> {
        let servo_map = ServoMap::new(robot)?;
        let geometry = Geometry::new(robot);
        let stance = robot.controller.stance_height_m;
        let q0 = geometry.standing_pose(stance);
        let world = P::build(robot, servo_map.clone(), &q0, stance)
            .map_err(|e| DeviceError::Physics(Box::new(e)))?;
        let sensors = Sensors::new(&robot.imu, &robot.gauge, seed);
        let steps = robot.physics_steps_per_period();
        Ok(Self {
            world,
            sensors,
            servo_map,
            clocking,
            decoder: Decoder::new(),
            stats: DeviceStats::default(),
            enabled: 0,
            pulses: None,
            limp_command: false,
            clamped: false,
            watchdog_tripped: false,
            rx_errors: 0,
            last_command_s: 0.0,
            watchdog_s: robot.sim.watchdog_ms / 1000.0,
            boot_s: 0.0,
            refresh_period_s: 1.0 / robot.servo_model.refresh_hz,
            next_refresh_s: 0.0,
            steps_per_period: steps.max(1),
            platform_height_m: robot.rig.platform_height_m,
            pulse_range: (
                robot.servo_model.pulse_min_us,
                robot.servo_model.pulse_max_us,
            ),
            control_periods: 0,
            robot: robot.clone(),
            standing_q: q0,
            stance_height_m: stance,
            re_stand_each_trial: true,
            robot_fingerprint: robot.firmware_numbers().fingerprint(),
            reset_cause: ResetCause(ResetCause::POWER_ON),
        })
    }

    /// Whether to stand the robot up again (standing pose, at the rig's centre, at rest) at each
    /// trial's start, as the paper's operator did: on by default; off, each trial starts from
    /// whatever the last one left.
    pub fn set_re_stand_each_trial(&mut self, on: bool) {
        self.re_stand_each_trial = on;
    }

    /// The robot as built, standing, at rest, with the standing pose latched on its servos (if
    /// they are enabled), not the last trot command; the clock, the sensors, the rope and the
    /// command stream go on.
    pub fn re_stand(&mut self) -> Result<(), DeviceError> {
        let mut world = stand_again(
            &self.robot,
            &self.servo_map,
            &self.standing_q,
            self.stance_height_m,
            &self.world,
        )?;
        world.set_support(self.world.rope().support_height_m);
        self.world = world;
        self.stats.re_stands += 1;
        if self.pulses.is_some() {
            self.pulses = Some(self.servo_map.pulses_for(&self.standing_q));
        }
        self.latch();
        Ok(())
    }

    /// A trial starts (a support height arrives): the servo refresh and the sensors' sampling
    /// restart at this instant, so their phase is the same at every trial's start.
    fn align_to_trial_start(&mut self) {
        let t = self.world.time_s();
        self.next_refresh_s = t;
        self.sensors.align(t);
    }

    /// The world.
    pub fn world(&self) -> &P {
        &self.world
    }

    /// The world, to act on it from outside the protocol (a push in the self-test).
    pub fn world_mut(&mut self) -> &mut P {
        &mut self.world
    }

    /// What the device has seen.
    pub fn stats(&self) -> DeviceStats {
        self.stats
    }

    /// The decoder's counts.
    pub fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats {
        self.decoder.stats()
    }

    /// Whether the servos are enabled.
    pub fn servos_enabled(&self) -> bool {
        self.enabled != 0
    }

    /// Which servo channels are powered (bit i: channel i).
    pub fn servo_mask(&self) -> u16 {
        self.enabled
    }

    /// Device time, µs (64-bit; the wire carries its low 32 bits): since the last boot.
    pub fn device_time_us(&self) -> u64 {
        ((self.world.time_s() - self.boot_s) * 1e6).round() as u64
    }

    /// The board resets (a USB-serial board whose DTR line resets the microcontroller when the
    /// port opens): the servos go off, the receive state and counts are cleared, the device's
    /// clock starts again from 0 (the robot and its world go on), and for `bootloader_s` every
    /// received byte goes to the bootloader (dropped).
    pub fn reboot(&mut self, bootloader_s: f64) {
        self.enabled = 0;
        self.pulses = None;
        self.limp_command = false;
        self.clamped = false;
        self.watchdog_tripped = false;
        self.rx_errors = 0;
        self.decoder = Decoder::new();
        self.boot_s = self.world.time_s() + bootloader_s;
        self.stats.reboots += 1;
        self.reset_cause = ResetCause(ResetCause::EXTERNAL);
    }

    /// Whether the bootloader still holds the board (bytes received now are not the firmware's).
    pub fn in_bootloader(&self) -> bool {
        self.world.time_s() < self.boot_s
    }

    /// Control periods the world has advanced in lockstep (or, in real time, physics steps over
    /// steps per period).
    pub fn control_periods(&self) -> u64 {
        self.control_periods
    }

    /// The servo targets from the latched pulses, or limp.
    fn latch(&mut self) {
        let mut targets = [None; SERVO_COUNT];
        if let (false, Some(pulses)) = (self.limp_command, self.pulses) {
            for (j, t) in targets.iter_mut().enumerate() {
                let channel = self.servo_map.channel(j);
                if self.enabled & (1 << channel) != 0 {
                    *t = Some(self.servo_map.angle_rad(j, f64::from(pulses[channel])));
                }
            }
        }
        self.world.set_servo_targets(&targets);
    }

    fn go_limp(&mut self) {
        if self.enabled != 0 {
            // The trial's wear ends with its servos' power (what a limp robot does after it
            // is the next segment's).
            self.world.mark_wear_segment();
        }
        self.enabled = 0;
        self.world.set_servo_targets(&[None; SERVO_COUNT]);
    }

    /// One physics step with the servo refresh, the watchdog and the sensors.
    pub fn physics_step(&mut self) {
        let t = self.world.time_s();
        if self.enabled != 0 && t - self.last_command_s > self.watchdog_s {
            self.go_limp();
            self.watchdog_tripped = true;
            self.stats.watchdog_trips += 1;
        }
        if t + 1e-12 >= self.next_refresh_s {
            self.latch();
            while self.next_refresh_s <= t + 1e-12 {
                self.next_refresh_s += self.refresh_period_s;
            }
        }
        self.world.step();
        self.sensors.sample(&self.world);
        if self.world.steps().is_multiple_of(self.steps_per_period) {
            self.control_periods += 1;
        }
    }

    /// Advance by one control period of physics steps.
    pub fn advance_period(&mut self) {
        for _ in 0..self.steps_per_period {
            self.physics_step();
        }
    }

    /// In real time: advance the world until its time reaches `t_s`.
    pub fn advance_to(&mut self, t_s: f64) {
        while self.world.time_s() + self.world.dt() <= t_s + 1e-12 {
            self.physics_step();
        }
    }

    fn sensor_frame(&mut self, seq: u16) -> Sensor {
        let r = self.sensors.take();
        let mut flags = 0;
        if r.imu_new {
            flags |= SENSOR_FLAG_IMU_NEW;
        }
        if r.gauge_new {
            flags |= SENSOR_FLAG_GAUGE_NEW;
        }
        if self.enabled != 0 {
            flags |= SENSOR_FLAG_SERVOS_ENABLED;
        }
        if self.watchdog_tripped {
            flags |= SENSOR_FLAG_WATCHDOG;
        }
        if self.clamped {
            flags |= SENSOR_FLAG_PULSE_CLAMPED;
        }
        Sensor {
            seq,
            device_time_us: self.device_time_us() as u32,
            accel_raw: r.accel_raw,
            gyro_raw: r.gyro_raw,
            gauge_raw: r.gauge_raw,
            flags,
            rx_errors: self.rx_errors,
        }
    }

    fn on_command(&mut self, c: &Command) {
        self.stats.commands += 1;
        let (lo, hi) = self.pulse_range;
        let mut pulses = c.pulses_us;
        self.clamped = false;
        for p in &mut pulses {
            let v = f64::from(*p);
            if v < lo || v > hi {
                *p = v.clamp(lo, hi).round() as u16;
                self.clamped = true;
                self.stats.clamped_pulses += 1;
            }
        }
        let first = self.pulses.is_none();
        self.pulses = Some(pulses);
        self.limp_command = c.flags & COMMAND_FLAG_LIMP != 0;
        self.last_command_s = self.world.time_s();
        if self.limp_command || (first && self.enabled != 0) {
            // Going limp, or the first pulse after enabling, take effect at once.
            self.latch();
        }
    }

    /// Act on one good frame and return the answer, if any.
    pub fn handle(&mut self, frame: &Frame) -> Option<Frame> {
        self.stats.frames_in += 1;
        match frame {
            Frame::Hello(h) => {
                self.stats.hellos += 1;
                self.go_limp();
                self.pulses = None;
                self.watchdog_tripped = false;
                self.rx_errors = 0;
                self.clamped = false;
                Some(Frame::HelloAck(HelloAck {
                    seq: h.seq,
                    protocol_version: PROTOCOL_VERSION,
                    firmware_version: SIM_FIRMWARE_VERSION,
                    servo_count: SERVO_COUNT as u8,
                    device_time_us: self.device_time_us() as u32,
                    reset_cause: self.reset_cause,
                    robot_fingerprint: self.robot_fingerprint,
                }))
            }
            Frame::Command(c) => {
                self.on_command(c);
                if self.clocking == Clocking::Lockstep {
                    self.advance_period();
                }
                Some(Frame::Sensor(self.sensor_frame(c.seq)))
            }
            Frame::SetSupport(s) => {
                let Ok(ok) = answer_set_support(self, s);
                Some(Frame::Ack(Ack {
                    seq: s.seq,
                    of_type: FrameType::SetSupport as u8,
                    status: if ok { ACK_OK } else { ACK_REFUSED },
                }))
            }
            Frame::EnableServos(e) => {
                if e.any() {
                    self.enabled = e.mask & SERVO_MASK_ALL;
                    self.last_command_s = self.world.time_s();
                    self.latch();
                } else {
                    self.go_limp();
                }
                Some(Frame::Ack(Ack {
                    seq: e.seq,
                    of_type: FrameType::EnableServos as u8,
                    status: ACK_OK,
                }))
            }
            Frame::HelloAck(_) | Frame::Sensor(_) | Frame::Ack(_) => {
                self.stats.unexpected_frames += 1;
                None
            }
        }
    }

    /// Feed received bytes: decode, act, and append the encoded answers to `out`. Bad frames are
    /// counted (and reported in the sensor frame's `rx_errors`) and dropped. Returns the number
    /// of control periods the world advanced.
    pub fn on_bytes(&mut self, bytes: &[u8], out: &mut Vec<u8>) -> Result<u64, DeviceError> {
        self.on_bytes_with(bytes, out, &mut |_| {})
    }

    /// [`Device::on_bytes`], calling `on_period` after each frame that advanced the world by a
    /// control period (lockstep), so every stepped period can be recorded.
    pub fn on_bytes_with(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        on_period: &mut dyn FnMut(&Self),
    ) -> Result<u64, DeviceError> {
        let before = self.control_periods;
        if self.in_bootloader() {
            return Ok(0);
        }
        let mut pos = 0;
        while pos < bytes.len() {
            let byte = bytes[pos];
            pos += 1;
            let Some(result) = self.decoder.push(byte) else {
                continue;
            };
            match result {
                Ok(frame) => {
                    let periods = self.control_periods;
                    if let Some(answer) = self.handle(&frame) {
                        let mut buf = [0u8; MAX_WIRE_LEN];
                        let n = encode(&answer, &mut buf)?;
                        out.extend_from_slice(&buf[..n]);
                        self.stats.frames_out += 1;
                    }
                    if self.control_periods != periods {
                        on_period(self);
                    }
                }
                Err(_) => {
                    self.stats.bad_frames += 1;
                    self.rx_errors = self.rx_errors.saturating_add(1);
                }
            }
        }
        Ok(self.control_periods - before)
    }

    /// The ground truth now.
    pub fn ground_truth(&self) -> GroundTruth {
        ground_truth(&self.world, self.enabled != 0)
    }
}

/// The ground truth of `world`, whose servos are `enabled` or not.
pub(crate) fn ground_truth(w: &impl Physics, enabled: bool) -> GroundTruth {
    {
        let b = w.body_state();
        let (angles, _) = w.joint_states();
        let mut joint_angles_rad = [0.0f32; SERVO_COUNT];
        for (o, a) in joint_angles_rad.iter_mut().zip(angles) {
            *o = a as f32;
        }
        let contacts = w.foot_contacts();
        let rope = w.rope();
        let mut rope_line_tension_n = [0.0f32; MAX_ROPE_LINES];
        for (o, t) in rope_line_tension_n.iter_mut().zip(rope.line_tension_n) {
            *o = t as f32;
        }
        GroundTruth {
            step: w.steps(),
            device_time_us: (w.time_s() * 1e6).round() as u64,
            body_position_m: b.position,
            body_orientation_xyzw: b.orientation_xyzw,
            body_velocity_m_s: b.velocity,
            body_angular_velocity_rad_s: b.angular_velocity,
            joint_angles_rad,
            cog_height_m: w.cog_height_m(),
            rope_force_n: rope.tension_n,
            rope_line_tension_n,
            rope_line_contacts_m: rope.line_contacts_m.map(|l| l.map(|p| p.map(|c| c as f32))),
            rope_line_penetration_m: rope.line_penetration_m,
            support_height_m: rope.support_height_m.unwrap_or(0.0),
            foot_contact: contacts.map(u8::from),
            has_support: u8::from(rope.support_height_m.is_some()),
            servos_enabled: u8::from(enabled),
            rope_line_count: rope.line_count as u8,
            reserved: [0; 1],
            rope_line_contact_count: rope.line_contact_count,
            wear: w.wear(),
        }
    }
}
