//! Device-in-the-loop: the real firmware (`firmware/`) in an emulated ATmega2560
//! (`slimdog-sim-avr`, simavr) in place of the Rust device model ([`crate::device`]), against
//! the same rapier world and the same sensor models.
//!
//! - The controller's bytes go to the emulated UART byte for byte, the firmware's bytes come back
//!   from it byte for byte.
//! - The servos are driven by the pulses measured on the emulated pins (cycle-exact widths): a
//!   servo holds the angle of the last pulse it got and goes limp when no pulse came for one and
//!   a half refresh periods.
//! - The sensor models' samples are handed to the emulated MPU6050 and HX711 at their device
//!   times; a physics step is computed when the AVR's clock reaches its start, so its samples are
//!   ready when they fall due.
//! - The rig is not the firmware's: a SetSupport the controller sends moves the rope (and stands
//!   the robot up) as the Rust model does, while the firmware only acknowledges it.
//! - Lockstep: the AVR runs only while a frame is being answered: one control period of cycles
//!   for a Command (counted from its last byte), until the answer (at most 3 ms) otherwise; so
//!   everything is deterministic for a seed. Real time: the AVR's cycles follow the monotonic
//!   clock.

use std::collections::VecDeque;
use std::path::Path;

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::GroundTruth;
use slimdog_protocol::wire::{Decoder, DecoderStats, Frame};
use slimdog_robot::{Geometry, ServoMap};
use slimdog_sim_avr::{Avr, CPU_HZ, Pulse, TimedByte};

use crate::device::set_support::{SupportRig, answer_set_support, stand_again};
use crate::device::{DeviceError, DeviceStats, ground_truth};
use crate::model::World;
use crate::sensors::{Sample, Sensors};

/// The emulated board and its robot.
#[derive(Debug)]
pub struct FirmwareDevice {
    avr: Avr,
    world: World,
    sensors: Sensors,
    servo_map: ServoMap,
    /// The controller's frames as the rig sees them (clocking, the rope); the firmware decodes
    /// its own.
    host: Decoder,
    /// The firmware's frames, counted.
    answers: Decoder,
    stats: DeviceStats,
    out: Vec<TimedByte>,
    pulses: Vec<Pulse>,
    /// Each channel's last pulse: (falling-edge cycle, width µs).
    last_pulse: [Option<(u64, f64)>; SERVO_COUNT],
    imu_queue: VecDeque<(u64, [i16; 3], [i16; 3])>,
    gauge_queue: VecDeque<(u64, i32)>,
    cycles_per_step: u64,
    cycles_per_period: u64,
    limp_after_cycles: u64,
    next_step_cycle: u64,
    steps_per_period: u64,
    platform_height_m: f64,
    robot: RobotConfig,
    standing_q: [f64; SERVO_COUNT],
    stance_height_m: f64,
    re_stand_each_trial: bool,
    frames_answered: u64,
}

fn cycles(t_s: f64) -> u64 {
    (t_s * CPU_HZ as f64).round() as u64
}

impl FirmwareDevice {
    /// The firmware `elf` on an emulated board in the robot's world (standing, no rope);
    /// `seed` fixes the sensor noise.
    pub fn new(robot: &RobotConfig, elf: &Path, seed: u64) -> Result<Self, DeviceError> {
        let avr = Avr::load(elf)?;
        let servo_map = ServoMap::new(robot)?;
        let geometry = Geometry::new(robot);
        let stance = robot.controller.stance_height_m;
        let q0 = geometry.standing_pose(stance);
        let world = World::new(robot, servo_map.clone(), &q0, stance)?;
        let sensors = Sensors::new(&robot.imu, &robot.gauge, seed);
        let steps = (robot.controller.period_s() / robot.sim.physics_dt_s).round() as u64;
        Ok(Self {
            avr,
            world,
            sensors,
            servo_map,
            host: Decoder::new(),
            answers: Decoder::new(),
            stats: DeviceStats::default(),
            out: Vec::new(),
            pulses: Vec::new(),
            last_pulse: [None; SERVO_COUNT],
            imu_queue: VecDeque::new(),
            gauge_queue: VecDeque::new(),
            cycles_per_step: cycles(robot.sim.physics_dt_s),
            cycles_per_period: cycles(robot.controller.period_s()),
            limp_after_cycles: cycles(1.5 / robot.servo_model.refresh_hz),
            next_step_cycle: 0,
            steps_per_period: steps.max(1),
            platform_height_m: robot.rig.platform_height_m,
            robot: robot.clone(),
            standing_q: q0,
            stance_height_m: stance,
            re_stand_each_trial: true,
            frames_answered: 0,
        })
    }

    /// See [`crate::device::Device::set_re_stand_each_trial`].
    pub fn set_re_stand_each_trial(&mut self, on: bool) {
        self.re_stand_each_trial = on;
    }

    /// The world.
    /// The operator acts on the bench ([`World::operate`]).
    pub fn operate(&mut self, action: crate::operator::OperatorAction) {
        self.world.operate(action);
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// What the device has seen (frames in are the rig's view of the controller's frames).
    pub fn stats(&self) -> DeviceStats {
        self.stats
    }

    /// The rig's decoder counts of the controller's bytes.
    pub fn decoder_stats(&self) -> DecoderStats {
        self.host.stats()
    }

    /// The emulated cycle counter.
    pub fn cycle(&self) -> u64 {
        self.avr.cycle()
    }

    /// Whether any servo is being driven now.
    fn servos_driven(&self) -> bool {
        self.last_pulse.iter().any(Option::is_some)
    }

    /// The ground truth now.
    pub fn ground_truth(&self) -> GroundTruth {
        ground_truth(&self.world, self.servos_driven())
    }

    fn servo_targets(&mut self, now: u64) -> [Option<f64>; SERVO_COUNT] {
        let mut targets = [None; SERVO_COUNT];
        for (j, t) in targets.iter_mut().enumerate() {
            let ch = self.servo_map.channel(j);
            match self.last_pulse[ch] {
                Some((fall, width)) if now.saturating_sub(fall) <= self.limp_after_cycles => {
                    *t = Some(self.servo_map.angle_rad(j, width));
                }
                Some(_) => self.last_pulse[ch] = None,
                None => {}
            }
        }
        targets
    }

    /// Run the board to `target` cycles with the world in step; answer bytes go to `out`;
    /// `on_period` after each physics step that ends a control period.
    fn run_to(
        &mut self,
        target: u64,
        out: &mut Vec<u8>,
        on_period: &mut dyn FnMut(GroundTruth),
    ) -> Result<(), DeviceError> {
        while self.avr.cycle() < target {
            let mut next = target.min(self.next_step_cycle);
            if let Some((c, _, _)) = self.imu_queue.front() {
                next = next.min(*c);
            }
            if let Some((c, _)) = self.gauge_queue.front() {
                next = next.min(*c);
            }
            if next > self.avr.cycle() {
                self.avr.run_until(next)?;
            }
            let now = self.avr.cycle();
            self.collect(out);
            while let Some(&(c, a, g)) = self.imu_queue.front() {
                if c > now {
                    break;
                }
                self.avr.imu_sample(a, g);
                self.imu_queue.pop_front();
            }
            while let Some(&(c, v)) = self.gauge_queue.front() {
                if c > now {
                    break;
                }
                self.avr.gauge_sample(v);
                self.gauge_queue.pop_front();
            }
            if now >= self.next_step_cycle {
                self.physics_step(now, on_period);
            }
        }
        self.collect(out);
        Ok(())
    }

    fn physics_step(&mut self, now: u64, on_period: &mut dyn FnMut(GroundTruth)) {
        let targets = self.servo_targets(now);
        self.world.set_servo_targets(&targets);
        self.world.step();
        let (imu, gauge) = (&mut self.imu_queue, &mut self.gauge_queue);
        self.sensors.sample_with(&self.world, &mut |s| match s {
            Sample::Imu {
                t_s,
                accel_raw,
                gyro_raw,
            } => imu.push_back((cycles(t_s), accel_raw, gyro_raw)),
            Sample::Gauge { t_s, gauge_raw } => gauge.push_back((cycles(t_s), gauge_raw)),
        });
        self.next_step_cycle += self.cycles_per_step;
        if self.world.steps().is_multiple_of(self.steps_per_period) {
            on_period(self.ground_truth());
        }
    }

    /// Drain the board's UART and pins.
    fn collect(&mut self, out: &mut Vec<u8>) {
        self.out.clear();
        self.avr.take_uart(&mut self.out);
        for b in &self.out {
            out.push(b.byte);
            if let Some(Ok(_)) = self.answers.push(b.byte) {
                self.stats.frames_out += 1;
                self.frames_answered += 1;
            }
        }
        self.pulses.clear();
        self.avr.take_pulses(&mut self.pulses);
        for p in &self.pulses {
            self.last_pulse[p.channel as usize] =
                Some((p.rise_cycle + p.width_cycles, p.width_us()));
        }
    }

    /// What the rig does with a frame of the controller's: count it; move the rope on a
    /// SetSupport (as the Rust model does).
    fn rig_sees(&mut self, frame: &Frame) -> Result<(), DeviceError> {
        self.stats.frames_in += 1;
        match frame {
            Frame::Command(_) => self.stats.commands += 1,
            Frame::Hello(_) => self.stats.hellos += 1,
            Frame::SetSupport(s) => {
                answer_set_support(self, s)?;
            }
            // The trial's wear ends with its servos' power (the firmware's own watchdog is not
            // seen here: a limp robot after it stays in the trial's segment).
            Frame::EnableServos(e) if !e.any() => self.world.mark_wear_segment(),
            Frame::EnableServos(_) => {}
            Frame::HelloAck(_) | Frame::Sensor(_) | Frame::Ack(_) => {
                self.stats.unexpected_frames += 1
            }
        }
        Ok(())
    }

    /// Lockstep: feed the controller's bytes; each frame's delimiter runs the board (a control
    /// period for a Command, else until its answer, at most 3 ms).
    pub fn on_bytes_with(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        on_period: &mut dyn FnMut(GroundTruth),
    ) -> Result<(), DeviceError> {
        let mut start = 0;
        for (i, &b) in bytes.iter().enumerate() {
            let decoded = self.host.push(b);
            if b != 0 {
                continue;
            }
            let chunk = &bytes[start..=i];
            start = i + 1;
            let from = self.avr.cycle();
            self.avr.uart_write(chunk);
            // The bytes reach the receiver at the baud rate: run until they are all in.
            let mut guard = 0;
            while self.avr.uart_queued() > 0 && guard < 1000 {
                let to = self.avr.cycle() + 1600;
                self.run_to(to, out, on_period)?;
                guard += 1;
            }
            let is_command = matches!(decoded, Some(Ok(Frame::Command(_))));
            match decoded {
                Some(Ok(frame)) => self.rig_sees(&frame)?,
                Some(Err(_)) => self.stats.bad_frames += 1,
                None => {}
            }
            if is_command {
                // One control period from the frame's arrival.
                self.run_to(from + self.cycles_per_period, out, on_period)?;
            } else if matches!(decoded, Some(Ok(_))) {
                let before = self.frames_answered;
                let limit = self.avr.cycle() + 3 * CPU_HZ / 1000;
                while self.frames_answered == before && self.avr.cycle() < limit {
                    let to = (self.avr.cycle() + 1600).min(limit);
                    self.run_to(to, out, on_period)?;
                }
            } else {
                let to = self.avr.cycle() + CPU_HZ / 1000;
                self.run_to(to, out, on_period)?;
            }
        }
        if start < bytes.len() {
            // A partial frame: it goes in now, its delimiter will run the board.
            self.avr.uart_write(&bytes[start..]);
        }
        Ok(())
    }

    /// Real time: feed the controller's bytes as they come.
    pub fn push_bytes(&mut self, bytes: &[u8]) -> Result<(), DeviceError> {
        for &b in bytes {
            if let Some(r) = self.host.push(b) {
                match r {
                    Ok(frame) => self.rig_sees(&frame)?,
                    Err(_) => self.stats.bad_frames += 1,
                }
            }
        }
        self.avr.uart_write(bytes);
        Ok(())
    }

    /// Real time: run the board to device time `t_s`.
    pub fn advance_to(
        &mut self,
        t_s: f64,
        out: &mut Vec<u8>,
        on_period: &mut dyn FnMut(GroundTruth),
    ) -> Result<(), DeviceError> {
        self.run_to(cycles(t_s), out, on_period)
    }
}

impl SupportRig for FirmwareDevice {
    type Error = DeviceError;
    type World = World;

    fn platform_height_m(&self) -> f64 {
        self.platform_height_m
    }

    fn re_stands_each_trial(&self) -> bool {
        self.re_stand_each_trial
    }

    fn stand_up_again(&mut self) -> Result<(), DeviceError> {
        self.world = stand_again(
            &self.robot,
            &self.servo_map,
            &self.standing_q,
            self.stance_height_m,
            &self.world,
        )?;
        self.stats.re_stands += 1;
        Ok(())
    }

    fn rig_world(&mut self) -> &mut World {
        &mut self.world
    }

    fn trial_starts(&mut self) {
        self.sensors.align(self.world.time_s());
    }
}
