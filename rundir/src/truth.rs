//! `ground_truth.csv`: the simulator's truth every control period, written by
//! `slimdog-sim --truth-csv FILE` and read back by `slimdog report` (and the wear ledger)
//! through [`TruthRow`] and its header: columns are found by name, so a column added later does
//! not shift the others, and a file without a column a reader needs is refused naming it.

use std::io::Write;
use std::path::Path;

use crate::csv::{self, CsvError, Table};

use slimdog_protocol::MAX_ROPE_LINES;
use slimdog_protocol::shm::{GroundTruth, LEG_COUNT};
use slimdog_protocol::wire::SERVO_COUNT;

/// The feet's columns, in the leg order of the protocol.
const CONTACT_COLUMNS: [&str; LEG_COUNT] = ["contact_fl", "contact_fr", "contact_rl", "contact_rr"];

/// One row: the truth at one control period.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRow {
    /// Device time, µs.
    pub device_time_us: u64,
    /// Height of the centre of gravity above the ground, m.
    pub cog_height_m: f64,
    /// Body position x, y, z in the world, m.
    pub body_position_m: [f64; 3],
    /// What the gauge feels: the vertical sum of the rope lines, N.
    pub rope_force_n: f64,
    /// The rope's support height, m.
    pub support_height_m: f64,
    /// Whether a rope holds the robot.
    pub has_support: bool,
    /// Whether the servos are powered.
    pub servos_enabled: bool,
    /// Feet touching the ground (FL, FR, RL, RR).
    pub foot_contact: [bool; LEG_COUNT],
    /// Joint angles, rad, index 3 * leg + joint.
    pub joint_angles_rad: [f64; SERVO_COUNT],
    /// World z of the body's up axis (1 upright, 0 on its side, below 0 upside down).
    pub up_z: f64,
    /// Each rope line's tension in the rig's order, N (0 for lines the rig does not have).
    pub rope_line_tension_n: [f64; MAX_ROPE_LINES],
    /// How deep any rope line's path ran inside a part of the robot it wraps, m (column
    /// `line_penetration_mm`, in mm).
    pub rope_line_penetration_m: f64,
}

/// The world z of the body's up axis (its one definition is the wear ledger's).
pub use slimdog_protocol::wear::up_z;

/// The column names, in the order they are written.
pub fn columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "device_time_us",
        "cog_height_m",
        "body_z_m",
        "rope_force_n",
        "support_height_m",
        "has_support",
        "servos_enabled",
    ]
    .map(String::from)
    .to_vec();
    c.extend(CONTACT_COLUMNS.map(String::from));
    c.extend((0..SERVO_COUNT).map(|i| format!("q{i}")));
    c.extend(["body_x_m", "body_y_m", "up_z"].map(String::from));
    c.extend((0..MAX_ROPE_LINES).map(|k| format!("line{k}_n")));
    c.push("line_penetration_mm".to_string());
    c
}

/// The header line (no line end).
pub fn header() -> String {
    columns().join(",")
}

impl TruthRow {
    /// The row of a ground-truth sample.
    pub fn from_ground_truth(g: &GroundTruth) -> Self {
        Self {
            device_time_us: g.device_time_us,
            cog_height_m: g.cog_height_m,
            body_position_m: g.body_position_m,
            rope_force_n: g.rope_force_n,
            support_height_m: g.support_height_m,
            has_support: g.has_support != 0,
            servos_enabled: g.servos_enabled != 0,
            foot_contact: g.foot_contact.map(|c| c != 0),
            joint_angles_rad: g.joint_angles_rad.map(f64::from),
            up_z: up_z(g.body_orientation_xyzw),
            rope_line_tension_n: g.rope_line_tension_n.map(f64::from),
            rope_line_penetration_m: g.rope_line_penetration_m,
        }
    }

    /// Write the row as one CSV line in [`columns`] order (µm and mN-ish precision: six, five
    /// and four decimals).
    pub fn write_csv(&self, w: &mut impl Write) -> std::io::Result<()> {
        let b = |v: bool| u8::from(v);
        write!(
            w,
            "{},{:.6},{:.6},{:.4},{:.4},{},{}",
            self.device_time_us,
            self.cog_height_m,
            self.body_position_m[2],
            self.rope_force_n,
            self.support_height_m,
            b(self.has_support),
            b(self.servos_enabled)
        )?;
        for c in self.foot_contact {
            write!(w, ",{}", b(c))?;
        }
        for q in self.joint_angles_rad {
            write!(w, ",{q:.5}")?;
        }
        write!(
            w,
            ",{:.5},{:.5},{:.5}",
            self.body_position_m[0], self.body_position_m[1], self.up_z
        )?;
        for t in self.rope_line_tension_n {
            write!(w, ",{t:.4}")?;
        }
        writeln!(w, ",{:.3}", self.rope_line_penetration_m * 1000.0)
    }
}

/// Read `path`'s rows.
pub fn read_truth_csv(path: &Path) -> Result<Vec<TruthRow>, CsvError> {
    parse_truth_csv(path, &csv::read(path)?)
}

/// Parse a file's text through its header (`path` names it in errors).
pub fn parse_truth_csv(path: &Path, text: &str) -> Result<Vec<TruthRow>, CsvError> {
    let table = Table::parse(path, text);
    let cols = table.columns(&columns())?;
    let mut rows = Vec::new();
    for row in table.rows() {
        let mut k = 0;
        let mut next = || {
            k += 1;
            row.number(&cols, k - 1)
        };
        let device_time_us = next()? as u64;
        let cog_height_m = next()?;
        let body_z = next()?;
        let rope_force_n = next()?;
        let support_height_m = next()?;
        let has_support = next()? != 0.0;
        let servos_enabled = next()? != 0.0;
        let mut foot_contact = [false; LEG_COUNT];
        for c in &mut foot_contact {
            *c = next()? != 0.0;
        }
        let mut joint_angles_rad = [0.0; SERVO_COUNT];
        for q in &mut joint_angles_rad {
            *q = next()?;
        }
        let body_x = next()?;
        let body_y = next()?;
        let up_z = next()?;
        let mut rope_line_tension_n = [0.0; MAX_ROPE_LINES];
        for t in &mut rope_line_tension_n {
            *t = next()?;
        }
        let rope_line_penetration_m = next()? / 1000.0;
        rows.push(TruthRow {
            device_time_us,
            cog_height_m,
            body_position_m: [body_x, body_y, body_z],
            rope_force_n,
            support_height_m,
            has_support,
            servos_enabled,
            foot_contact,
            joint_angles_rad,
            up_z,
            rope_line_tension_n,
            rope_line_penetration_m,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: u64) -> TruthRow {
        TruthRow {
            device_time_us: t,
            cog_height_m: 0.25,
            body_position_m: [0.01, -0.02, 0.3],
            rope_force_n: 4.5,
            support_height_m: 0.39,
            has_support: true,
            servos_enabled: true,
            foot_contact: [true, false, false, true],
            joint_angles_rad: std::array::from_fn(|i| i as f64 * 0.125),
            up_z: 0.99,
            rope_line_tension_n: [1.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            rope_line_penetration_m: 0.0125,
        }
    }

    #[test]
    fn rows_read_back_through_the_header_in_any_column_order() {
        let mut text = format!("{}\n", header());
        for t in [5000, 10000] {
            row(t).write_csv(&mut text_writer(&mut text)).unwrap();
        }
        let rows = parse_truth_csv(Path::new("t.csv"), &text).unwrap();
        assert_eq!(rows, vec![row(5000), row(10000)]);
        // Swap two columns (header and cells): the same rows.
        let swap = |line: &str| {
            let mut c: Vec<&str> = line.split(',').collect();
            c.swap(1, 12);
            c.join(",")
        };
        let swapped: String = text.lines().map(|l| swap(l) + "\n").collect();
        assert_eq!(parse_truth_csv(Path::new("t.csv"), &swapped).unwrap(), rows);
    }

    #[test]
    fn a_missing_column_or_a_bad_cell_is_named() {
        let text = header().replace("up_z", "upz") + "\n";
        let e = parse_truth_csv(Path::new("t.csv"), &text).unwrap_err();
        assert_eq!(e.to_string(), "t.csv: no column up_z in the header");
        let mut text = format!("{}\n", header());
        row(0).write_csv(&mut text_writer(&mut text)).unwrap();
        let text = text.replacen("0.250000", "x", 1);
        let e = parse_truth_csv(Path::new("t.csv"), &text).unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.csv:2: column cog_height_m: \"x\" is not a number"
        );
    }

    /// A `Write` into a String.
    fn text_writer(s: &mut String) -> impl Write + '_ {
        struct W<'a>(&'a mut String);
        impl Write for W<'_> {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0
                    .push_str(std::str::from_utf8(b).map_err(std::io::Error::other)?);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        W(s)
    }
}
