//! `slimdog calibrate`: the operator's tool that measures a robot's own numbers against the real
//! device (or the simulator: `slimdog-sim --operator-stdin` stands in for the operator's hands)
//! and writes them into a robot description the other tools take with `--robot`.
//!
//! In order, each step told on the terminal and confirmed with Enter:
//! 1. the servos, one at a time (only its channel powered): jog it to its neutral angle, then to
//!    the lowest and the highest angle the joint may reach, watching the leg; the neutral pulse,
//!    the direction (which end the longer pulses reach) and the limits follow (the servo's
//!    µs/rad is its data sheet's, kept);
//! 2. the gauge: its reading with nothing on the hook (tare), then with a known mass (scale);
//! 3. the IMU, the robot held still and level: the gyro's reading at rest (its bias) and the
//!    roll and pitch it reads (its mounting).
//!
//! Nothing is written until every asked step is done; the file is the input description with
//! the measured keys changed and a `[calibration]` record, and it is validated before it is
//! written.

mod link;
mod procedure;
mod write;

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use slimdog_config::{GRAVITY_M_S2, Joint, RobotConfig, ServoCalibration};

use crate::term::{RawTerminal, read_keys};
use link::BenchLink;
use procedure::procedure;

/// What `slimdog calibrate` was asked.
#[derive(Debug, Clone)]
pub struct CalibrateArgs {
    /// The device's serial port (a robot's /dev/ttyACM0, or the simulator's pty).
    pub serial: String,
    /// The description to start from (default: the shipped config/slimdog.toml).
    pub robot: Option<PathBuf>,
    /// Where the calibrated description goes.
    pub out: PathBuf,
    /// Which steps: servos, gauge, imu (default: all three).
    pub only: Vec<Step>,
}

/// A step of the calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Step {
    /// The twelve servos: neutral, direction, limits.
    Servos,
    /// The gauge: tare and scale.
    Gauge,
    /// The IMU: gyro bias and level.
    Imu,
}

/// Why the operator stopped.
#[derive(Debug)]
struct Quit;

impl std::fmt::Display for Quit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "slimdog calibrate: stopped by the operator (q); nothing written"
        )
    }
}

impl std::error::Error for Quit {}

/// A joint's positive sense, its neutral angle and its ends, in words.
fn joint_words(s: &ServoCalibration) -> (&'static str, String) {
    let deg = s.neutral_rad.to_degrees();
    match s.joint {
        Joint::HipRoll => (
            "a positive angle swings the foot to the robot's left",
            format!(
                "{:.3} rad ({deg:.0} deg): 0 is the leg in the upright plane through its hip",
                s.neutral_rad
            ),
        ),
        Joint::HipPitch => (
            "a positive angle swings the foot backward, towards the tail",
            format!(
                "{:.3} rad ({deg:.0} deg): 0 is the thigh straight down",
                s.neutral_rad
            ),
        ),
        Joint::Knee => (
            "a positive angle bends the knee (the foot goes backward of the thigh's line)",
            format!(
                "{:.3} rad ({deg:.0} deg between the thigh's line and the shank): 0 is the leg straight",
                s.neutral_rad
            ),
        ),
    }
}

/// What the operator answered at a prompt.
enum Answer {
    /// Enter.
    Done,
    /// `s`: leave this servo as it is.
    Skip,
}

/// The console: keys, prompts and the one status line.
struct Console {
    keys: [u8; 64],
}

impl Console {
    fn say(&self, text: &str) {
        println!("\r{text}");
    }

    /// Wait for Enter, keeping the link going. `q` quits.
    fn confirm(&mut self, link: &mut BenchLink, prompt: &str) -> anyhow::Result<()> {
        self.say(&format!(
            "{prompt}\n  (Enter when done; q quits without writing)"
        ));
        loop {
            link.idle(0.02)?;
            for k in read_keys(&mut self.keys).to_vec() {
                match k {
                    b'\n' | b'\r' => return Ok(()),
                    b'q' => return Err(Quit.into()),
                    _ => {}
                }
            }
        }
    }

    /// A number typed on the line (Enter alone: `default`).
    fn number(&mut self, link: &mut BenchLink, prompt: &str, default: f64) -> anyhow::Result<f64> {
        self.say(&format!("{prompt} [{default}]: "));
        let mut text = String::new();
        loop {
            link.idle(0.02)?;
            for k in read_keys(&mut self.keys).to_vec() {
                match k {
                    b'\n' | b'\r' => {
                        println!();
                        if text.is_empty() {
                            return Ok(default);
                        }
                        match text.parse::<f64>() {
                            Ok(v) if v.is_finite() && v > 0.0 => return Ok(v),
                            _ => {
                                self.say(&format!(
                                    "  {text:?} is not a positive number; type it again"
                                ));
                                text.clear();
                            }
                        }
                    }
                    b'q' => return Err(Quit.into()),
                    0x7f | 0x08 => {
                        text.pop();
                        print!("\x08 \x08");
                    }
                    b'0'..=b'9' | b'.' => {
                        text.push(char::from(k));
                        print!("{}", char::from(k));
                    }
                    _ => {}
                }
            }
            let _ = std::io::stdout().flush();
        }
    }

    /// Jog channel `channel`'s pulse with the keys until Enter; the pulse stays within
    /// `range_us`.
    fn jog(
        &mut self,
        link: &mut BenchLink,
        channel: usize,
        steps_us: (f64, f64),
        range_us: (f64, f64),
    ) -> anyhow::Result<Answer> {
        let mut pulse = f64::from(link.pulses_us[channel]);
        let show = |p: f64| {
            print!("\r  pulse {p:.0} us   ");
            let _ = std::io::stdout().flush();
        };
        show(pulse);
        loop {
            link.idle(0.02)?;
            for k in read_keys(&mut self.keys).to_vec() {
                let d = match k {
                    b'a' => -steps_us.0,
                    b'd' => steps_us.0,
                    b'A' => -steps_us.1,
                    b'D' => steps_us.1,
                    b'\n' | b'\r' => {
                        println!();
                        return Ok(Answer::Done);
                    }
                    b's' => {
                        println!();
                        return Ok(Answer::Skip);
                    }
                    b'q' => return Err(Quit.into()),
                    _ => continue,
                };
                pulse = (pulse + d).clamp(range_us.0, range_us.1);
                link.pulses_us[channel] = pulse.round() as u16;
                show(pulse);
            }
        }
    }
}

/// One servo's measurement: the neutral pulse, and the pulses at its two ends.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Jogged {
    neutral_us: f64,
    low_us: f64,
    high_us: f64,
}

/// The servo's calibration from where the operator put it: the direction is the sign of the
/// pulses from the low end to the high one; the ends' angles follow from the neutral through
/// the servo's µs/rad. An error when the ends are not on either side of the neutral.
fn servo_from(old: &ServoCalibration, j: Jogged) -> Result<ServoCalibration, String> {
    let (lo, hi) = (j.low_us - j.neutral_us, j.high_us - j.neutral_us);
    if lo == 0.0 || hi == 0.0 || lo.signum() == hi.signum() {
        return Err(format!(
            "the ends ({:.0} and {:.0} us) are not on either side of the neutral ({:.0} us): jog to the lowest angle, then to the highest",
            j.low_us, j.high_us, j.neutral_us
        ));
    }
    let direction: i8 = if hi > 0.0 { 1 } else { -1 };
    let angle = |pulse: f64| {
        old.neutral_rad + f64::from(direction) * (pulse - j.neutral_us) / old.us_per_rad
    };
    Ok(ServoCalibration {
        neutral_us: j.neutral_us,
        direction,
        min_rad: angle(j.low_us),
        max_rad: angle(j.high_us),
        ..old.clone()
    })
}

/// What the gauge read: tare and scale.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GaugeFit {
    offset_counts: f64,
    counts_per_newton: f64,
}

fn gauge_from(tare: f64, loaded: f64, mass_kg: f64, noise: f64) -> Result<GaugeFit, String> {
    let d = loaded - tare;
    if d.abs() < 10.0 * noise.max(1.0) {
        return Err(format!(
            "the reading hardly changed with the mass on the hook ({tare:.0} -> {loaded:.0} counts): is the mass on the hook, and the HX711's input (A+/A-) wired to the cell?"
        ));
    }
    if d < 0.0 {
        return Err(format!(
            "the reading fell with the mass on the hook ({tare:.0} -> {loaded:.0} counts): the load cell's signal wires (A+/A-) are swapped; swap them and calibrate the gauge again"
        ));
    }
    Ok(GaugeFit {
        offset_counts: tare,
        counts_per_newton: d / (mass_kg * GRAVITY_M_S2),
    })
}

/// The IMU's gyro bias (rad/s) and level (roll, pitch, rad) from its means at rest.
fn imu_from(robot: &RobotConfig, m: &link::Means) -> Result<([f64; 3], [f64; 2]), String> {
    let g_per = 1.0 / robot.imu.gyro_counts_per_rad_s();
    let a_per = 1.0 / robot.imu.accel_counts_per_m_s2();
    let gyro = m.gyro_counts.map(|c| c * g_per);
    let [ax, ay, az] = m.accel_counts.map(|c| c * a_per);
    let norm = (ax * ax + ay * ay + az * az).sqrt();
    // Still: no gyro sample 0.05 rad/s (3 deg/s) from the mean; gravity alone on the
    // accelerometer (within 10 %).
    if m.gyro_spread_counts * g_per > 0.05 || (norm / GRAVITY_M_S2 - 1.0).abs() > 0.1 {
        return Err(format!(
            "the robot was not still (gyro within {:.3} rad/s of its mean, acceleration {norm:.2} m/s^2): hold it still and do the IMU again",
            m.gyro_spread_counts * g_per
        ));
    }
    let roll = ay.atan2(az);
    let pitch = (-ax).atan2(ay.hypot(az));
    if roll.abs() > 0.3 || pitch.abs() > 0.3 {
        return Err(format!(
            "the IMU reads {:.1} deg of roll and {:.1} deg of pitch: the body is not level, or the IMU is mounted askew (docs/HARDWARE.md): level it and do the IMU again",
            roll.to_degrees(),
            pitch.to_degrees()
        ));
    }
    Ok((gyro, [roll, pitch]))
}

/// `slimdog calibrate`.
pub fn calibrate(args: &CalibrateArgs) -> anyhow::Result<i32> {
    let (mut robot, text) = match &args.robot {
        Some(p) => (
            RobotConfig::load(p)?,
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        ),
        None => (
            RobotConfig::embedded_default()?,
            slimdog_config::DEFAULT_ROBOT_TOML.to_string(),
        ),
    };
    let steps = if args.only.is_empty() {
        vec![Step::Servos, Step::Gauge, Step::Imu]
    } else {
        args.only.clone()
    };
    if args.out.exists() && args.robot.as_deref() != Some(args.out.as_path()) {
        println!(
            "slimdog calibrate: {} exists: it will be replaced when the calibration is done",
            args.out.display()
        );
    }
    let mut link = BenchLink::open(&robot, args.robot.as_deref(), &args.serial)?;
    let _raw = RawTerminal::enter();
    let mut console = Console { keys: [0; 64] };
    let result = procedure(&mut link, &mut console, &mut robot, &steps);
    // Whatever happened, the servos go limp.
    let limp = link.limp();
    let measured = match result {
        Ok(m) => m,
        Err(e) if e.is::<Quit>() => {
            println!("\r{e}");
            return Ok(1);
        }
        Err(e) => return Err(e),
    };
    limp?;
    let out = write::calibrated(&text, &robot, &measured, &args.serial, &args.out)?;
    println!(
        "\rslimdog calibrate: wrote {} ({} measured); use it with --robot {}",
        out.display(),
        measured.len(),
        out.display()
    );
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo(joint: Joint) -> ServoCalibration {
        RobotConfig::embedded_default()
            .expect("the shipped robot")
            .servos
            .into_iter()
            .find(|s| s.joint == joint)
            .expect("a servo")
    }

    #[test]
    fn a_servo_is_fitted_from_its_neutral_and_its_ends() {
        let old = servo(Joint::Knee);
        // A reversed knee 37 us off: the lowest angle at longer pulses.
        let j = Jogged {
            neutral_us: 1537.0,
            low_us: 1537.0 + 1.35 * old.us_per_rad,
            high_us: 1537.0 - 1.3 * old.us_per_rad,
        };
        let new = servo_from(&old, j).expect("fits");
        assert_eq!(new.direction, -1);
        assert_eq!(new.neutral_us, 1537.0);
        assert!((new.min_rad - 0.0).abs() < 1e-9, "{}", new.min_rad);
        assert!((new.max_rad - 2.65).abs() < 1e-9, "{}", new.max_rad);
        let bad = Jogged {
            neutral_us: 1500.0,
            low_us: 1600.0,
            high_us: 1700.0,
        };
        assert!(servo_from(&old, bad).unwrap_err().contains("either side"));
    }

    #[test]
    fn the_gauge_is_fitted_and_a_dead_or_reversed_one_is_named() {
        let fit =
            gauge_from(50_000.0, 50_000.0 + 2.0 * GRAVITY_M_S2 * 9000.0, 2.0, 100.0).expect("fits");
        assert!((fit.counts_per_newton - 9000.0).abs() < 1e-9);
        assert_eq!(fit.offset_counts, 50_000.0);
        assert!(
            gauge_from(50_000.0, 50_100.0, 2.0, 100.0)
                .unwrap_err()
                .contains("hardly")
        );
        assert!(
            gauge_from(50_000.0, 0.0, 2.0, 100.0)
                .unwrap_err()
                .contains("swapped")
        );
    }

    #[test]
    fn the_imu_level_and_bias_come_from_its_means_and_a_moving_robot_is_refused() {
        let robot = RobotConfig::embedded_default().expect("the shipped robot");
        let a = robot.imu.accel_counts_per_m_s2();
        let g = robot.imu.gyro_counts_per_rad_s();
        let (roll, pitch) = (0.02f64, -0.01f64);
        let m = link::Means {
            accel_counts: [
                -GRAVITY_M_S2 * pitch.sin() * a,
                GRAVITY_M_S2 * pitch.cos() * roll.sin() * a,
                GRAVITY_M_S2 * pitch.cos() * roll.cos() * a,
            ],
            gyro_counts: [0.01 * g, -0.004 * g, 0.0],
            gyro_spread_counts: 0.005 * g,
            imu_samples: 3000,
            ..link::Means::default()
        };
        let (bias, level) = imu_from(&robot, &m).expect("still");
        assert!((bias[0] - 0.01).abs() < 1e-9 && (bias[1] + 0.004).abs() < 1e-9);
        assert!((level[0] - roll).abs() < 1e-9 && (level[1] - pitch).abs() < 1e-9);
        let moving = link::Means {
            gyro_spread_counts: 0.2 * g,
            ..m
        };
        assert!(imu_from(&robot, &moving).unwrap_err().contains("not still"));
    }
}
