//! The calibration's link to the device: the same port rules, handshake and firmware check as
//! the controller's, then commands at the control rate (the device's watchdog wants them while a
//! servo is powered, and every sensor frame answers one), one servo or none enabled.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rt_controller::device::{Device, FramedDevice, SerialLink};
use rt_controller::runtime::FirmwareCheck;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::wire::{
    ACK_OK, EnableServos, Frame, Hello, NO_SUPPORT_MM, PROTOCOL_VERSION, SENSOR_FLAG_GAUGE_NEW,
    SENSOR_FLAG_IMU_NEW, Sensor, SetSupport,
};

/// Readings averaged over a window.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Means {
    /// Mean raw gauge reading, counts.
    pub gauge_counts: f64,
    /// Its standard deviation, counts.
    pub gauge_sd_counts: f64,
    /// New gauge samples averaged.
    pub gauge_samples: u64,
    /// Mean raw accelerometer, counts.
    pub accel_counts: [f64; 3],
    /// Mean raw gyro, counts.
    pub gyro_counts: [f64; 3],
    /// Largest deviation of one gyro sample from the mean, counts (is the robot still?).
    pub gyro_spread_counts: f64,
    /// New IMU samples averaged.
    pub imu_samples: u64,
}

/// The open link.
pub struct BenchLink {
    device: FramedDevice<SerialLink>,
    seq: u16,
    period: Duration,
    next: Instant,
    /// The pulses sent every period, µs.
    pub pulses_us: [u16; SERVO_COUNT],
    /// The enabled servos' mask.
    mask: u16,
}

impl BenchLink {
    /// Open `port` for `robot` (read from `robot_file`, or the shipped one): the transport's
    /// settle and flush, the hello, the protocol version and the firmware's robot numbers;
    /// the servos stay limp.
    pub fn open(
        robot: &RobotConfig,
        robot_file: Option<&std::path::Path>,
        port: &str,
    ) -> anyhow::Result<Self> {
        let transport = robot.serial.transport_for(port);
        let mut link = SerialLink::open(port, robot.serial.baud, Duration::from_millis(50))?;
        if transport.settle_ms > 0 {
            println!(
                "slimdog calibrate: {port} is a {} link: waiting {} ms after opening it",
                transport.transport.name(),
                transport.settle_ms
            );
            std::thread::sleep(Duration::from_millis(transport.settle_ms));
        }
        if transport.flush_input {
            link.discard_input()?;
        }
        let period = Duration::from_secs_f64(robot.controller.period_s());
        let mut me = Self {
            device: FramedDevice::new(link),
            seq: 0,
            period,
            next: Instant::now(),
            pulses_us: [0; SERVO_COUNT],
            mask: 0,
        };
        let check = FirmwareCheck::new(robot).board(port, robot_file);
        let mut ack = None;
        for _ in 0..robot.controller.hello_tries {
            let seq = me.next_seq();
            if let Ok(Frame::HelloAck(a)) = me.request(
                Frame::Hello(Hello {
                    seq,
                    protocol_version: PROTOCOL_VERSION,
                }),
                Duration::from_secs_f64(robot.controller.hello_wait_s),
            ) {
                ack = Some(a);
                break;
            }
        }
        let Some(ack) = ack else {
            bail!(
                "slimdog calibrate: no answer to {} hellos on {port}: is the board connected and flashed (docs/HARDWARE.md, \"Flash\")?",
                robot.controller.hello_tries
            );
        };
        if ack.protocol_version != PROTOCOL_VERSION {
            bail!(
                "slimdog calibrate: the device speaks protocol version {}, this tool {PROTOCOL_VERSION}; {}",
                ack.protocol_version,
                check.fix
            );
        }
        let differing = ack
            .robot_fingerprint
            .differing(&check.numbers.fingerprint());
        if !differing.is_empty() {
            let keys: Vec<&str> = differing.iter().flat_map(|g| g.keys()).copied().collect();
            bail!(
                "slimdog calibrate: the device's firmware was built for other robot numbers than {}: {} differ; {}",
                check.robot,
                keys.join(", "),
                check.fix
            );
        }
        println!(
            "slimdog calibrate: {port}: firmware {:#06x}, {} servos, built for this robot description",
            ack.firmware_version, ack.servo_count
        );
        Ok(me)
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// Send a request and wait up to `wait` for its answer.
    fn request(&mut self, frame: Frame, wait: Duration) -> anyhow::Result<Frame> {
        self.device.send(&frame)?;
        let until = Instant::now() + wait;
        loop {
            let mut answer = None;
            self.device
                .poll(Duration::from_millis(2), &mut |f| match (&frame, &f) {
                    (Frame::Hello(h), Frame::HelloAck(a)) if a.seq == h.seq => answer = Some(f),
                    (Frame::EnableServos(e), Frame::Ack(a)) if a.seq == e.seq => answer = Some(f),
                    (Frame::SetSupport(s), Frame::Ack(a)) if a.seq == s.seq => answer = Some(f),
                    _ => {}
                })?;
            if let Some(a) = answer {
                self.next = Instant::now();
                return Ok(a);
            }
            if Instant::now() >= until {
                bail!("slimdog calibrate: the device did not answer a {frame:?}");
            }
        }
    }

    /// Power exactly the servos of `mask` (bit i: channel i; 0: all limp).
    pub fn enable(&mut self, mask: u16) -> anyhow::Result<()> {
        let seq = self.next_seq();
        match self.request(
            Frame::EnableServos(EnableServos { seq, mask }),
            Duration::from_secs(1),
        )? {
            Frame::Ack(a) if a.status == ACK_OK => {
                self.mask = mask;
                Ok(())
            }
            other => bail!("slimdog calibrate: enabling servos {mask:#06x} was refused: {other:?}"),
        }
    }

    /// Take the robot off the rope (on the simulator; on a real rig the operator does, and the
    /// device only acknowledges).
    pub fn no_support(&mut self) -> anyhow::Result<()> {
        let seq = self.next_seq();
        self.request(
            Frame::SetSupport(SetSupport {
                seq,
                height_mm: NO_SUPPORT_MM,
            }),
            Duration::from_secs(2),
        )
        .context("slimdog calibrate: taking the rope off")?;
        Ok(())
    }

    /// One control period: wait for its start, send the pulses, take the answers.
    pub fn tick(&mut self, answers: &mut Vec<Sensor>) -> anyhow::Result<()> {
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        }
        self.next = self.next.max(now) + self.period;
        let seq = self.next_seq();
        self.device
            .send(&Frame::Command(slimdog_protocol::wire::Command {
                seq,
                flags: 0,
                pulses_us: self.pulses_us,
            }))?;
        self.device.poll(self.period / 2, &mut |f| {
            if let Frame::Sensor(s) = f {
                answers.push(s);
            }
        })?;
        Ok(())
    }

    /// Keep the link going for `s` seconds.
    pub fn idle(&mut self, s: f64) -> anyhow::Result<()> {
        let until = Instant::now() + Duration::from_secs_f64(s);
        let mut answers = Vec::new();
        while Instant::now() < until {
            answers.clear();
            self.tick(&mut answers)?;
        }
        Ok(())
    }

    /// Average the new sensor samples over `s` seconds.
    pub fn average(&mut self, s: f64) -> anyhow::Result<Means> {
        let until = Instant::now() + Duration::from_secs_f64(s);
        let mut answers = Vec::new();
        while Instant::now() < until {
            self.tick(&mut answers)?;
        }
        let gauge: Vec<f64> = answers
            .iter()
            .filter(|a| a.flags & SENSOR_FLAG_GAUGE_NEW != 0)
            .map(|a| f64::from(a.gauge_raw))
            .collect();
        let imu: Vec<&Sensor> = answers
            .iter()
            .filter(|a| a.flags & SENSOR_FLAG_IMU_NEW != 0)
            .collect();
        if gauge.is_empty() {
            bail!(
                "slimdog calibrate: no gauge sample in {s} s: is the HX711 connected (docs/HARDWARE.md, pin map)?"
            );
        }
        if imu.is_empty() {
            bail!(
                "slimdog calibrate: no IMU sample in {s} s: is the MPU6050 connected (docs/HARDWARE.md, pin map)?"
            );
        }
        let n = gauge.len() as f64;
        let mean = gauge.iter().sum::<f64>() / n;
        let sd = (gauge.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / n).sqrt();
        let mut m = Means {
            gauge_counts: mean,
            gauge_sd_counts: sd,
            gauge_samples: gauge.len() as u64,
            imu_samples: imu.len() as u64,
            ..Means::default()
        };
        let k = imu.len() as f64;
        for i in 0..3 {
            m.accel_counts[i] = imu.iter().map(|a| f64::from(a.accel_raw[i])).sum::<f64>() / k;
            m.gyro_counts[i] = imu.iter().map(|a| f64::from(a.gyro_raw[i])).sum::<f64>() / k;
        }
        m.gyro_spread_counts = imu
            .iter()
            .flat_map(|a| (0..3).map(move |i| (f64::from(a.gyro_raw[i]) - m.gyro_counts[i]).abs()))
            .fold(0.0, f64::max);
        Ok(m)
    }

    /// Every servo limp (at the end, or on the way out).
    pub fn limp(&mut self) -> anyhow::Result<()> {
        if self.mask != 0 {
            self.enable(0)?;
        }
        Ok(())
    }
}
