//! The calibrated robot description: the input file's text with the measured keys changed (its
//! comments and layout kept) and a `[calibration]` record, validated, written atomically.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use slimdog_config::{CalibrationRecord, RobotConfig};
use toml_edit::{Array, DocumentMut, Item, Table, value};

/// Round to `digits` decimals (the file says what was measured, not the float's noise).
fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

fn array(values: &[f64], digits: i32) -> Item {
    let mut a = Array::new();
    for v in values {
        a.push(round(*v, digits));
    }
    value(a)
}

/// The UTC time now, RFC 3339 (seconds).
fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The description `text` with `robot`'s measured numbers and the record of `measured` (on
/// `port`): validated, then written to `out`. Returns the path written.
pub fn calibrated(
    text: &str,
    robot: &RobotConfig,
    measured: &[String],
    port: &str,
    out: &Path,
) -> anyhow::Result<PathBuf> {
    let mut doc: DocumentMut = text
        .parse()
        .context("slimdog calibrate: the robot description does not parse as TOML")?;
    let servos = doc
        .get_mut("servos")
        .and_then(Item::as_array_of_tables_mut)
        .context("slimdog calibrate: the robot description has no [[servos]] table")?;
    for t in servos.iter_mut() {
        let leg = t.get("leg").and_then(Item::as_str).unwrap_or_default();
        let joint = t.get("joint").and_then(Item::as_str).unwrap_or_default();
        let Some(s) = robot
            .servos
            .iter()
            .find(|s| format!("{:?}", s.leg) == leg && s.joint.name() == joint)
        else {
            bail!("slimdog calibrate: [[servos]] {leg}.{joint} is not in the robot's table");
        };
        t["neutral_us"] = value(round(s.neutral_us, 1));
        t["direction"] = value(i64::from(s.direction));
        t["min_rad"] = value(round(s.min_rad, 4));
        t["max_rad"] = value(round(s.max_rad, 4));
    }
    doc["gauge"]["offset_counts"] = value(round(robot.gauge.offset_counts, 1));
    doc["gauge"]["counts_per_newton"] = value(round(robot.gauge.counts_per_newton, 2));
    doc["imu"]["gyro_offset_rad_s"] = array(&robot.imu.gyro_offset_rad_s, 6);
    doc["imu"]["level_rad"] = array(&robot.imu.level_rad, 5);
    let record = CalibrationRecord {
        date: utc_now(),
        tool: format!("slimdog calibrate {}", env!("CARGO_PKG_VERSION")),
        port: port.to_string(),
        measured: measured.to_vec(),
    };
    let mut table = Table::new();
    table.decor_mut().set_prefix(
        "\n# Written by `slimdog calibrate`: what was measured on the robot, and when.\n",
    );
    table["date"] = value(record.date.clone());
    table["tool"] = value(record.tool.clone());
    table["port"] = value(record.port.clone());
    let mut m = Array::new();
    for s in &record.measured {
        m.push(s.as_str());
    }
    table["measured"] = value(m);
    doc["calibration"] = Item::Table(table);
    let new_text = doc.to_string();
    // What is written must load as the robot it describes.
    let back = RobotConfig::from_toml_str(out, &new_text)
        .context("slimdog calibrate: the calibrated description does not validate")?;
    if back.calibration.as_ref() != Some(&record) {
        bail!("slimdog calibrate: the calibrated description lost its [calibration] record");
    }
    let tmp = out.with_extension("toml.tmp");
    std::fs::write(&tmp, new_text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, out).with_context(|| format!("writing {}", out.display()))?;
    Ok(out.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_written_file_keeps_its_comments_and_loads_as_the_measured_robot() {
        let text = slimdog_config::DEFAULT_ROBOT_TOML;
        let mut robot = RobotConfig::embedded_default().expect("the shipped robot");
        robot.servos[2].neutral_us = 1537.0;
        robot.servos[2].direction = -1;
        robot.servos[2].min_rad = 0.0123;
        robot.gauge.counts_per_newton = 9123.45;
        robot.gauge.offset_counts = 48_000.5;
        robot.imu.gyro_offset_rad_s = [0.001, -0.002, 0.0003];
        robot.imu.level_rad = [0.01, -0.02];
        let dir = std::env::temp_dir().join(format!("slimdog-cal-write-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let out = dir.join("robot.toml");
        let measured = vec!["servo FL.knee".to_string()];
        calibrated(text, &robot, &measured, "/dev/ttyACM0", &out).expect("written");
        let written = std::fs::read_to_string(&out).expect("read");
        assert!(written.contains("# The rig: two ropes"), "comments kept");
        let back = RobotConfig::load(&out).expect("loads");
        assert_eq!(back.servos[2].neutral_us, 1537.0);
        assert_eq!(back.servos[2].direction, -1);
        assert_eq!(back.servos[2].min_rad, 0.0123);
        assert_eq!(back.gauge.counts_per_newton, 9123.45);
        assert_eq!(back.imu.level_rad, [0.01, -0.02]);
        let record = back.calibration.clone().expect("the record");
        assert_eq!(record.measured, measured);
        assert_eq!(record.port, "/dev/ttyACM0");
        assert!(record.date.starts_with("20") && record.date.ends_with('Z'));
        // Everything else is the shipped robot.
        let mut expected = robot.clone();
        expected.calibration = Some(record);
        assert_eq!(back, expected);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_date_is_utc_rfc3339() {
        let d = utc_now();
        assert_eq!(d.len(), 20, "{d}");
        assert_eq!(&d[4..5], "-");
        assert_eq!(&d[10..11], "T");
    }
}
