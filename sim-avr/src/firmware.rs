//! Building the firmware (`firmware/`): the header of robot numbers it bakes in (`config.h`,
//! generated from a robot description), the `make` call that compiles it with avr-gcc against
//! that header, and the flash and RAM use `avr-size` reports.
//!
//! One copy for both of its users: this crate's build script (which includes this file with
//! `#[path]`, so it must need nothing but `std`, `toml`, `thiserror` and `slimdog-protocol`
//! without its shared-memory feature, all of them build-dependencies too) and `slimdog
//! firmware`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use slimdog_protocol::identity::{FirmwareNumbers, KeyGroup};

// The header's sections, one a table of the description; beside this file by path, as it is
// also compiled into build.rs.
#[path = "firmware_sections.rs"]
mod sections;

/// The board's clock the header's figures are computed for, Hz (an Arduino Mega 2560).
pub const F_CPU_HZ: f64 = 16_000_000.0;

/// The ELF's file name in a build directory.
pub const ELF_NAME: &str = "slimdog-firmware.elf";

/// The Intel HEX image's file name in a build directory (`make hex`).
pub const HEX_NAME: &str = "slimdog-firmware.hex";

/// The generated header's file name in a build directory.
pub const HEADER_NAME: &str = "config.h";

/// The firmware's sources (`firmware/` with its `Makefile`) in the checkout this crate was
/// built from.
pub fn source_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware")
}

/// Why a robot description gives no header: each names the file, and where it is the
/// description's fault, the key, the value and the rule the firmware needs.
#[derive(Debug, thiserror::Error)]
pub enum HeaderError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The robot description.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not TOML.
    #[error("{}: {message}", path.display())]
    Parse {
        /// The robot description.
        path: PathBuf,
        /// The TOML parser's message (with the line and column).
        message: String,
    },
    /// A key the firmware needs is not there.
    #[error("{}: [{section}] {key} is missing", path.display())]
    Missing {
        /// The robot description.
        path: PathBuf,
        /// The table.
        section: String,
        /// The key.
        key: String,
    },
    /// A key the firmware needs is not a number.
    #[error("{}: [{section}] {key} = {value} is not a number", path.display())]
    NotANumber {
        /// The robot description.
        path: PathBuf,
        /// The table.
        section: String,
        /// The key.
        key: String,
        /// The value as written.
        value: String,
    },
    /// A value the firmware cannot carry out.
    #[error("{}: [{section}] {key} = {value}: the firmware needs {rule}", path.display())]
    Refused {
        /// The robot description.
        path: PathBuf,
        /// The table.
        section: String,
        /// The key.
        key: String,
        /// The value.
        value: f64,
        /// What the firmware needs instead.
        rule: String,
    },
}

/// Why `make` gave no firmware.
#[derive(Debug, thiserror::Error)]
pub enum MakeError {
    /// `make` could not be started (not installed, or not on `PATH`).
    #[error("make could not run in {}: {source}", dir.display())]
    NotRun {
        /// The firmware's source directory.
        dir: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `make` ran and failed (a compile error, a missing avr-gcc, avr-size or avr-objcopy).
    #[error("the firmware did not build (make in {}):\n{stdout}{stderr}", dir.display())]
    Failed {
        /// The firmware's source directory.
        dir: PathBuf,
        /// What make printed on stdout.
        stdout: String,
        /// What make printed on stderr.
        stderr: String,
    },
}

/// The header for the robot description in `file`, or why not. `generated_by` names the
/// generator in the header's first line (e.g. `sim-avr/build.rs`).
///
/// # Errors
/// The file cannot be read or parsed, or a value is missing or one the firmware cannot carry
/// out ([`HeaderError`] names the file, key, value and rule).
pub fn header_for_file(file: &Path, generated_by: &str) -> Result<String, HeaderError> {
    let text = std::fs::read_to_string(file).map_err(|source| HeaderError::Read {
        path: file.to_path_buf(),
        source,
    })?;
    header(&text, file, generated_by)
}

/// A number from the description, or an error naming file and key.
fn number(table: &toml::Table, file: &Path, section: &str, key: &str) -> Result<f64, HeaderError> {
    let v = table
        .get(section)
        .and_then(|s| s.get(key))
        .ok_or_else(|| HeaderError::Missing {
            path: file.to_path_buf(),
            section: section.to_string(),
            key: key.to_string(),
        })?;
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .ok_or_else(|| HeaderError::NotANumber {
            path: file.to_path_buf(),
            section: section.to_string(),
            key: key.to_string(),
            value: v.to_string(),
        })
}

fn refuse(file: &Path, section: &str, key: &str, value: f64, rule: &str) -> HeaderError {
    HeaderError::Refused {
        path: file.to_path_buf(),
        section: section.to_string(),
        key: key.to_string(),
        value,
        rule: rule.to_string(),
    }
}

/// The index of `value` among `choices`, or the error.
fn choice(
    file: &Path,
    section: &str,
    key: &str,
    value: f64,
    choices: &[f64],
) -> Result<usize, HeaderError> {
    choices
        .iter()
        .position(|c| (c - value).abs() < 1e-9)
        .ok_or_else(|| refuse(file, section, key, value, &format!("one of {choices:?}")))
}

/// The header (`config.h`) for a robot description's `text`, read from `file` (named in errors
/// and in the header). What it takes: `serial.baud` (UBRR with U2X, at most 2 % error),
/// `servo_model.refresh_hz`, `pulse_min_us`, `pulse_max_us` (0.5 µs timer ticks a period, the
/// clamp), `sim.watchdog_ms` (the command watchdog, µs), `imu.sample_rate_hz`, `dlpf_hz`,
/// `gyro_range_dps`, `accel_range_g` (the MPU6050's registers), `gauge.sample_rate_hz` (10 or 80
/// samples/s, the HX711 board's RATE pin) and `rig.platform_height_m` (mm); and the robot
/// fingerprint of these numbers (`CFG_FINGERPRINT`, one hash per
/// [`KeyGroup`], which the firmware sends in its HelloAck).
///
/// # Errors
/// As [`header_for_file`], but never [`HeaderError::Read`].
pub fn header(text: &str, file: &Path, generated_by: &str) -> Result<String, HeaderError> {
    let t: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| HeaderError::Parse {
            path: file.to_path_buf(),
            message: e.to_string(),
        })?;
    let serial = sections::Serial::read(&t, file)?;
    let servo = sections::Servo::read(&t, file)?;
    let watchdog = sections::Watchdog::read(&t, file)?;
    let imu = sections::Imu::read(&t, file)?;
    sections::check_gauge(&t, file)?;
    let rig = sections::Rig::read(&t, file)?;

    let numbers = FirmwareNumbers {
        serial_baud: serial.baud,
        servo_refresh_hz: servo.refresh,
        servo_pulse_min_us: servo.pmin,
        servo_pulse_max_us: servo.pmax,
        watchdog_ms: watchdog.ms,
        imu_gyro_range_dps: imu.gyro,
        imu_accel_range_g: imu.accel,
        imu_sample_rate_hz: imu.rate,
        imu_dlpf_hz: imu.dlpf,
        rig_platform_height_m: rig.platform,
    };

    let mut h = String::new();
    let _ = writeln!(
        h,
        "/* Generated by {generated_by} from {}. Do not edit. */",
        file.display()
    );
    let _ = writeln!(h, "#ifndef SLIMDOG_CONFIG_H\n#define SLIMDOG_CONFIG_H");
    serial.write(&mut h);
    servo.write(&mut h);
    watchdog.write(&mut h);
    imu.write(&mut h);
    rig.write(&mut h);
    fingerprint_section(&mut h, &numbers);
    wire_section(&mut h);
    let _ = writeln!(h, "#endif");
    Ok(h)
}

/// The robot fingerprint of `numbers` (one hash a [`KeyGroup`], which the firmware sends in
/// its HelloAck): the comment describing each group, and `CFG_FINGERPRINT`.
fn fingerprint_section(h: &mut String, numbers: &FirmwareNumbers) {
    let fingerprint = numbers.fingerprint();
    let _ = writeln!(
        h,
        "/* The robot fingerprint of these numbers (slimdog_protocol::identity), sent in the\n * HelloAck: one hash a key group, in this order:"
    );
    for g in KeyGroup::ALL {
        let _ = writeln!(
            h,
            " *   {:#06x} {}: {}",
            fingerprint.get(g),
            g.name(),
            numbers.describe(g)
        );
    }
    let _ = writeln!(h, " */");
    let _ = writeln!(h, "#define CFG_FINGERPRINT_GROUPS {}u", KeyGroup::ALL.len());
    let hashes: Vec<String> = fingerprint.0.iter().map(|x| format!("{x:#06x}u")).collect();
    let _ = writeln!(h, "#define CFG_FINGERPRINT {{{}}}", hashes.join(", "));
}

/// The wire format's numbers as `slimdog_protocol::wire` has them (docs/PROTOCOL.md): the
/// protocol version, the frame types and their body lengths, the largest frame, the flags and
/// the codes, so the firmware's framing (`firmware/src/wire.h`) cannot drift from the
/// controller's.
fn wire_section(h: &mut String) {
    use slimdog_protocol::wire::{self as w, FrameType};
    // `HelloAck` -> `HELLO_ACK`.
    let snake = |t: FrameType| {
        let mut out = String::new();
        for (i, c) in format!("{t:?}").chars().enumerate() {
            if c.is_ascii_uppercase() && i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_uppercase());
        }
        out
    };
    let _ = writeln!(h, "/* The wire format, from slimdog_protocol::wire. */");
    let _ = writeln!(h, "#define PROTOCOL_VERSION {}u", w::PROTOCOL_VERSION);
    let _ = writeln!(h, "enum frame_type {{");
    for t in FrameType::ALL {
        let _ = writeln!(h, "    FT_{} = {:#04x},", snake(t), t as u8);
    }
    let _ = writeln!(h, "}};");
    for t in FrameType::ALL {
        let _ = writeln!(h, "#define BODY_{} {}u", snake(t), t.body_len());
    }
    let _ = writeln!(
        h,
        "/* the largest body; type + body + crc; COBS and delimiter */"
    );
    let _ = writeln!(h, "#define MAX_BODY {}u", w::MAX_BODY_LEN);
    let _ = writeln!(h, "#define MAX_RAW {}u", w::MAX_RAW_LEN);
    let _ = writeln!(h, "#define MAX_WIRE {}u", w::MAX_WIRE_LEN);
    let _ = writeln!(h, "#define SERVO_MASK_ALL {:#06x}u", w::SERVO_MASK_ALL);
    for (name, flag) in [
        ("SENSOR_FLAG_IMU_NEW", w::SENSOR_FLAG_IMU_NEW),
        ("SENSOR_FLAG_GAUGE_NEW", w::SENSOR_FLAG_GAUGE_NEW),
        ("SENSOR_FLAG_SERVOS_ENABLED", w::SENSOR_FLAG_SERVOS_ENABLED),
        ("SENSOR_FLAG_WATCHDOG", w::SENSOR_FLAG_WATCHDOG),
        ("SENSOR_FLAG_PULSE_CLAMPED", w::SENSOR_FLAG_PULSE_CLAMPED),
        ("SENSOR_FLAG_IMU_FAULT", w::SENSOR_FLAG_IMU_FAULT),
        ("COMMAND_FLAG_LIMP", w::COMMAND_FLAG_LIMP),
    ] {
        let _ = writeln!(h, "#define {name} {flag:#04x}u");
    }
    let _ = writeln!(h, "#define NO_SUPPORT_MM {:#06x}u", w::NO_SUPPORT_MM);
    let _ = writeln!(h, "#define ACK_OK {}u", w::ACK_OK);
    let _ = writeln!(h, "#define ACK_REFUSED {}u", w::ACK_REFUSED);
}

/// What `make` is asked to build: the firmware in `firmware_dir` (its `Makefile`), against the
/// header `config_h` already written, into `build_dir`.
#[derive(Debug, Clone)]
pub struct MakeRequest<'a> {
    /// The firmware's source directory (holds the `Makefile`).
    pub firmware_dir: &'a Path,
    /// Where the ELF (and with the `hex` target the HEX image) go.
    pub build_dir: &'a Path,
    /// The header, already written. Given on make's command line, it is the Makefile's input
    /// and not its target: its own rule for the header (a `cargo run`, for `make` by hand) is
    /// then not defined, and never runs inside a cargo build.
    pub config_h: &'a Path,
    /// The Makefile's targets (`all` builds the ELF and prints its size; `hex` the HEX image).
    pub targets: &'a [&'a str],
}

impl MakeRequest<'_> {
    /// The ELF this request builds.
    pub fn elf(&self) -> PathBuf {
        self.build_dir.join(ELF_NAME)
    }

    /// The HEX image this request builds (with the `hex` target).
    pub fn hex(&self) -> PathBuf {
        self.build_dir.join(HEX_NAME)
    }

    /// Run `make -s` (commands not echoed; what the targets print, such as `avr-size`'s table,
    /// is in the output's stdout).
    ///
    /// # Errors
    /// `make` cannot be started, or fails ([`MakeError`] carries what it printed).
    pub fn run(&self) -> Result<Output, MakeError> {
        let made = Command::new("make")
            .arg("-s")
            .arg("-C")
            .arg(self.firmware_dir)
            .arg(format!("BUILD={}", self.build_dir.display()))
            .arg(format!("CONFIG_H={}", self.config_h.display()))
            .arg(format!("ELF={}", self.elf().display()))
            .arg(format!("HEX={}", self.hex().display()))
            .args(self.targets)
            .output()
            .map_err(|source| MakeError::NotRun {
                dir: self.firmware_dir.to_path_buf(),
                source,
            })?;
        if made.status.success() {
            Ok(made)
        } else {
            Err(MakeError::Failed {
                dir: self.firmware_dir.to_path_buf(),
                stdout: String::from_utf8_lossy(&made.stdout).into_owned(),
                stderr: String::from_utf8_lossy(&made.stderr).into_owned(),
            })
        }
    }
}

/// The lines of `avr-size -C` output that give the use: `Program: N bytes (P% Full)` (flash:
/// .text + .data + .bootloader) and `Data: N bytes (P% Full)` (RAM: .data + .bss + .noinit).
pub fn size_lines(avr_size_output: &str) -> Vec<&str> {
    avr_size_output
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("Program:") || l.starts_with("Data:"))
        .collect()
}

/// The flash and RAM use `avr-size -C` reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Size {
    /// Flash: .text + .data (+ .bootloader), bytes.
    pub flash_bytes: u64,
    /// Of the chip's flash, %.
    pub flash_percent: f64,
    /// RAM: .data + .bss (+ .noinit), bytes, before any stack.
    pub ram_bytes: u64,
    /// Of the chip's RAM, %.
    pub ram_percent: f64,
}

impl Size {
    /// The figures in `avr-size -C` output, if it has both lines.
    pub fn parse(avr_size_output: &str) -> Option<Size> {
        // "Program:    3604 bytes (1.4% Full)" -> (3604, 1.4)
        fn figures(line: &str) -> Option<(u64, f64)> {
            let mut words = line.split_whitespace().skip(1);
            let bytes = words.next()?.parse().ok()?;
            let percent = words
                .nth(1)?
                .trim_start_matches('(')
                .trim_end_matches('%')
                .parse()
                .ok()?;
            Some((bytes, percent))
        }
        let lines = size_lines(avr_size_output);
        let find = |head: &str| {
            lines
                .iter()
                .find(|l| l.starts_with(head))
                .and_then(|l| figures(l))
        };
        let (flash_bytes, flash_percent) = find("Program:")?;
        let (ram_bytes, ram_percent) = find("Data:")?;
        Some(Size {
            flash_bytes,
            flash_percent,
            ram_bytes,
            ram_percent,
        })
    }
}

// The file is also compiled into build.rs (by path), so its tests live beside it by path.
#[cfg(test)]
#[path = "firmware_tests.rs"]
mod tests;
