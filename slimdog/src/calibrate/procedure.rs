//! The calibration's procedure: the asked steps in order (servos, gauge, IMU), each told on
//! the terminal and confirmed by the operator.

use slimdog_config::{RobotConfig, ServoCalibration};

use super::link::BenchLink;
use super::{Answer, Console, Jogged, Step, gauge_from, imu_from, joint_words, servo_from};

/// The asked steps, in order; the robot's numbers are updated as they are measured. Returns
/// what was measured.
pub(super) fn procedure(
    link: &mut BenchLink,
    console: &mut Console,
    robot: &mut RobotConfig,
    steps: &[Step],
) -> anyhow::Result<Vec<String>> {
    let mut measured = Vec::new();
    link.no_support()?;
    // Every pulse starts at its servo's neutral: a servo is enabled where the file says its
    // neutral is, and only then is it jogged.
    for s in &robot.servos {
        link.pulses_us[usize::from(s.channel)] = s.neutral_us.round() as u16;
    }
    console.confirm(
        link,
        "Take the robot off the rope and hold it level in the air with its legs hanging free (or set its body on a stand): every servo is limp.",
    )?;
    if steps.contains(&Step::Servos) {
        servos_step(link, console, robot, &mut measured)?;
    }
    if steps.contains(&Step::Gauge) {
        gauge_step(link, console, robot, &mut measured)?;
    }
    if steps.contains(&Step::Imu) {
        imu_step(link, console, robot, &mut measured)?;
    }
    Ok(measured)
}

/// The servos step: every servo in turn, its new numbers into `robot` and its name into
/// `measured` (a skipped one keeps its numbers).
fn servos_step(
    link: &mut BenchLink,
    console: &mut Console,
    robot: &mut RobotConfig,
    measured: &mut Vec<String>,
) -> anyhow::Result<()> {
    let b = &robot.bench;
    let steps_us = (b.jog_step_us, b.jog_coarse_us);
    let range = (
        robot.servo_model.pulse_min_us,
        robot.servo_model.pulse_max_us,
    );
    console.say(&format!(
        "SERVOS, one at a time. Keys: a / d jog {} us down / up, A / D {} us; Enter records; s skips the servo (keeps its numbers); q quits.",
        steps_us.0, steps_us.1
    ));
    let total = robot.servos.len();
    for i in 0..total {
        let old = robot.servos[i].clone();
        let name = format!("{:?}.{}", old.leg, old.joint.name());
        let position = format!("[{}/{total}] {name}", i + 1);
        if let Some(new) = one_servo(link, console, &old, &position, steps_us, range)? {
            // Every other pulse is computed from the table: keep this one at its
            // neutral.
            robot.servos[i] = new;
            measured.push(format!("servo {name}"));
        }
        link.enable(0)?;
    }
    Ok(())
}

/// One servo, only it powered: jogged to its neutral and its two ends until they fit (asked
/// again when they do not). `position` is its "[i/total] name" header; `None` when the
/// operator skipped it.
fn one_servo(
    link: &mut BenchLink,
    console: &mut Console,
    old: &ServoCalibration,
    position: &str,
    steps_us: (f64, f64),
    range: (f64, f64),
) -> anyhow::Result<Option<ServoCalibration>> {
    let name = format!("{:?}.{}", old.leg, old.joint.name());
    let (sense, neutral) = joint_words(old);
    let channel = usize::from(old.channel);
    loop {
        console.say(&format!(
            "{position} (channel {channel}): {sense}. Only this servo is powered now."
        ));
        link.pulses_us[channel] = old.neutral_us.round() as u16;
        link.enable(1 << channel)?;
        console.say(&format!("  NEUTRAL {name}: jog it to {neutral}; Enter."));
        if let Answer::Skip = console.jog(link, channel, steps_us, range)? {
            console.say(&format!("  {name}: skipped, kept as it was"));
            return Ok(None);
        }
        let neutral_us = f64::from(link.pulses_us[channel]);
        console.say(&format!(
            "  LOW END {name}: jog it to the lowest angle the joint may reach (the file had {:.3} rad); Enter.",
            old.min_rad
        ));
        if let Answer::Skip = console.jog(link, channel, steps_us, range)? {
            return Ok(None);
        }
        let low_us = f64::from(link.pulses_us[channel]);
        console.say(&format!(
            "  HIGH END {name}: jog it to the highest angle the joint may reach (the file had {:.3} rad); Enter.",
            old.max_rad
        ));
        if let Answer::Skip = console.jog(link, channel, steps_us, range)? {
            return Ok(None);
        }
        let high_us = f64::from(link.pulses_us[channel]);
        // Back to the neutral before the power goes off.
        link.pulses_us[channel] = neutral_us.round() as u16;
        link.idle(0.5)?;
        link.enable(0)?;
        let jogged = Jogged {
            neutral_us,
            low_us,
            high_us,
        };
        match servo_from(old, jogged) {
            Ok(new) => {
                console.say(&format!(
                    "  {name}: neutral {:.0} us (was {:.0}), direction {:+} (was {:+}), limits {:.3} .. {:.3} rad (were {:.3} .. {:.3})",
                    new.neutral_us,
                    old.neutral_us,
                    new.direction,
                    old.direction,
                    new.min_rad,
                    new.max_rad,
                    old.min_rad,
                    old.max_rad
                ));
                return Ok(Some(new));
            }
            Err(e) => console.say(&format!("  {name}: {e}; again.")),
        }
    }
}

/// The gauge step: tare with nothing on the hook, scale with a known mass; the fit into
/// `robot` and `measured`.
fn gauge_step(
    link: &mut BenchLink,
    console: &mut Console,
    robot: &mut RobotConfig,
    measured: &mut Vec<String>,
) -> anyhow::Result<()> {
    let b = robot.bench.clone();
    console.confirm(
        link,
        "GAUGE TARE: nothing on the gauge's hook (the robot off the rope, no mass).",
    )?;
    link.idle(b.settle_s)?;
    let tare = link.average(b.average_s)?;
    console.say(&format!(
        "  tare: {:.0} counts (sd {:.0}, {} samples)",
        tare.gauge_counts, tare.gauge_sd_counts, tare.gauge_samples
    ));
    let mass = console.number(
        link,
        "GAUGE SCALE: hang a known mass on the gauge's hook, and type its mass in kg",
        b.test_mass_kg,
    )?;
    link.idle(b.settle_s)?;
    let loaded = link.average(b.average_s)?;
    let fit = gauge_from(
        tare.gauge_counts,
        loaded.gauge_counts,
        mass,
        robot.gauge.noise_counts,
    )
    .map_err(|e| anyhow::anyhow!("slimdog calibrate: gauge: {e}"))?;
    console.say(&format!(
        "  scale: {:.0} counts with {mass} kg: {:.1} counts/N (was {:.1}), tare {:.0} counts (was {:.0})",
        loaded.gauge_counts,
        fit.counts_per_newton,
        robot.gauge.counts_per_newton,
        fit.offset_counts,
        robot.gauge.offset_counts
    ));
    robot.gauge.offset_counts = fit.offset_counts;
    robot.gauge.counts_per_newton = fit.counts_per_newton;
    measured.push("gauge.offset_counts".to_string());
    measured.push(format!("gauge.counts_per_newton ({mass} kg)"));
    console.confirm(link, "Take the mass off the hook.")?;
    Ok(())
}

/// The IMU step, the robot still and level: the gyro's bias and the level into `robot` and
/// `measured`.
fn imu_step(
    link: &mut BenchLink,
    console: &mut Console,
    robot: &mut RobotConfig,
    measured: &mut Vec<String>,
) -> anyhow::Result<()> {
    let b = robot.bench.clone();
    console.confirm(
        link,
        "IMU: hold the robot still with its body level (or leave it on its stand).",
    )?;
    link.idle(b.settle_s)?;
    let m = link.average(b.average_s)?;
    let (gyro, level) =
        imu_from(robot, &m).map_err(|e| anyhow::anyhow!("slimdog calibrate: IMU: {e}"))?;
    console.say(&format!(
        "  gyro at rest [{:.4}, {:.4}, {:.4}] rad/s, level roll {:.4} rad, pitch {:.4} rad ({} samples)",
        gyro[0], gyro[1], gyro[2], level[0], level[1], m.imu_samples
    ));
    robot.imu.gyro_offset_rad_s = gyro;
    robot.imu.level_rad = level;
    measured.push("imu.gyro_offset_rad_s".to_string());
    measured.push("imu.level_rad".to_string());
    Ok(())
}
