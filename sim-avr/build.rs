//! Builds the firmware (firmware/ with avr-gcc, through its Makefile, against a header generated
//! from the robot description) and the C shim against libsimavr. Either is skipped, with a
//! warning saying what to install, where its tools are missing: the crate then builds without it
//! and says so at run time (`Avr::load` returns `AvrError::Unavailable`).
//!
//! `SLIMDOG_FIRMWARE_ROBOT=path.toml` builds the firmware for another robot description;
//! `SLIMDOG_NO_AVR=1` builds as on a machine without the AVR packages.

use std::env;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

const F_CPU_HZ: f64 = 16_000_000.0;
const INSTALL: &str = "apt-get install gcc-avr avr-libc libsimavr-dev";

fn main() {
    let manifest = PathBuf::from(env::var("CARGO_MANIFEST_DIR").unwrap_or_default());
    let root = manifest.parent().map(Path::to_path_buf).unwrap_or_default();
    let out = PathBuf::from(env::var("OUT_DIR").unwrap_or_default());
    println!("cargo::rustc-check-cfg=cfg(slimdog_simavr)");
    println!("cargo::rustc-check-cfg=cfg(slimdog_firmware)");
    println!("cargo::rerun-if-env-changed=SLIMDOG_FIRMWARE_ROBOT");
    println!("cargo::rerun-if-env-changed=SLIMDOG_NO_AVR");
    println!("cargo::rerun-if-changed=shim/shim.c");
    println!("cargo::rerun-if-changed=build.rs");
    for f in ["Makefile", "src/main.c", "src/wire.c", "src/wire.h"] {
        println!(
            "cargo::rerun-if-changed={}",
            root.join("firmware").join(f).display()
        );
    }
    let robot = env::var("SLIMDOG_FIRMWARE_ROBOT")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join("config/slimdog.toml"));
    println!("cargo::rerun-if-changed={}", robot.display());
    let no_avr = env::var("SLIMDOG_NO_AVR").is_ok_and(|v| v == "1");

    // The header: robot numbers the firmware bakes in. A description the firmware cannot carry
    // out stops the build with the file, key, value and rule.
    let header = match generate_header(&robot) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let fw_dir = out.join("firmware");
    let _ = std::fs::create_dir_all(&fw_dir);
    let config_h = fw_dir.join("config.h");
    if let Err(e) = std::fs::write(&config_h, header) {
        eprintln!("error: writing {}: {e}", config_h.display());
        std::process::exit(1);
    }

    // The firmware.
    let elf = fw_dir.join("slimdog-firmware.elf");
    let mut missing = Vec::new();
    if no_avr {
        missing.push("SLIMDOG_NO_AVR=1 is set".to_string());
    } else if !tool_runs("avr-gcc", &["--version"]) || !tool_runs("make", &["--version"]) {
        missing.push(format!("avr-gcc or make is missing ({INSTALL} make)"));
    } else {
        let made = Command::new("make")
            .arg("-s")
            .arg("-C")
            .arg(root.join("firmware"))
            .arg(format!("BUILD={}", fw_dir.display()))
            .arg(format!("CONFIG_H={}", config_h.display()))
            .arg(format!("ELF={}", elf.display()))
            .arg("all")
            .output();
        match made {
            Ok(o) if o.status.success() => {
                println!("cargo::rustc-cfg=slimdog_firmware");
                println!("cargo::rustc-env=SLIMDOG_FIRMWARE_ELF={}", elf.display());
                // The flash and RAM use, printed by every build of the firmware.
                let text = String::from_utf8_lossy(&o.stdout);
                let mut line = format!("firmware {}:", elf.display());
                for l in text.lines() {
                    let l = l.trim();
                    if l.starts_with("Program:") || l.starts_with("Data:") {
                        let _ = write!(line, " {l}");
                    }
                }
                println!("cargo::warning={line}");
            }
            Ok(o) => {
                eprintln!(
                    "error: the firmware did not build:\n{}{}",
                    String::from_utf8_lossy(&o.stdout),
                    String::from_utf8_lossy(&o.stderr)
                );
                std::process::exit(1);
            }
            Err(e) => missing.push(format!("make could not run: {e}")),
        }
    }

    // The shim against libsimavr.
    let header_ok = Path::new("/usr/include/simavr/sim_avr.h").exists();
    if no_avr {
        missing.push("the emulator is off (SLIMDOG_NO_AVR=1)".to_string());
    } else if !header_ok {
        missing.push(format!(
            "libsimavr-dev is missing (/usr/include/simavr/sim_avr.h; {INSTALL})"
        ));
    } else {
        let obj = out.join("shim.o");
        let cc = env::var("CC").unwrap_or_else(|_| "cc".to_string());
        let compiled = Command::new(&cc)
            .args([
                "-c",
                "-O2",
                "-fPIC",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-I/usr/include",
            ])
            .arg(manifest.join("shim/shim.c"))
            .arg("-o")
            .arg(&obj)
            .output();
        let archived = match compiled {
            Ok(o) if o.status.success() => Command::new("ar")
                .arg("crs")
                .arg(out.join("libslimdog_simavr_shim.a"))
                .arg(&obj)
                .status()
                .is_ok_and(|s| s.success()),
            Ok(o) => {
                eprintln!(
                    "error: the simavr shim did not compile:\n{}",
                    String::from_utf8_lossy(&o.stderr)
                );
                std::process::exit(1);
            }
            Err(_) => false,
        };
        if archived {
            println!("cargo::rustc-link-search=native={}", out.display());
            println!("cargo::rustc-link-lib=static=slimdog_simavr_shim");
            println!("cargo::rustc-link-lib=dylib=simavr");
            println!("cargo::rustc-cfg=slimdog_simavr");
        } else {
            missing.push(format!("a C compiler ({cc}) or ar is missing"));
        }
    }
    if !missing.is_empty() {
        let why = missing.join("; ");
        println!(
            "cargo::warning=slimdog-sim-avr is built without the AVR emulator or firmware: {why}"
        );
        println!("cargo::rustc-env=SLIMDOG_AVR_MISSING={why}");
    } else {
        println!("cargo::rustc-env=SLIMDOG_AVR_MISSING=");
    }
}

fn tool_runs(tool: &str, args: &[&str]) -> bool {
    Command::new(tool)
        .args(args)
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A number from the description, or an error naming file and key.
fn number(table: &toml::Table, file: &Path, section: &str, key: &str) -> Result<f64, String> {
    let v = table
        .get(section)
        .and_then(|s| s.get(key))
        .ok_or_else(|| format!("{}: [{section}] {key} is missing", file.display()))?;
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .ok_or_else(|| {
            format!(
                "{}: [{section}] {key} = {v} is not a number",
                file.display()
            )
        })
}

fn refuse(file: &Path, section: &str, key: &str, value: f64, rule: &str) -> String {
    format!(
        "{}: [{section}] {key} = {value}: the firmware needs {rule}",
        file.display()
    )
}

/// The index of `value` among `choices`, or the error.
fn choice(
    file: &Path,
    section: &str,
    key: &str,
    value: f64,
    choices: &[f64],
) -> Result<usize, String> {
    choices
        .iter()
        .position(|c| (c - value).abs() < 1e-9)
        .ok_or_else(|| refuse(file, section, key, value, &format!("one of {choices:?}")))
}

fn generate_header(file: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(file).map_err(|e| format!("{}: {e}", file.display()))?;
    let t: toml::Table = text
        .parse()
        .map_err(|e| format!("{}: {e}", file.display()))?;
    let n = |s: &str, k: &str| number(&t, file, s, k);

    let baud = n("serial", "baud")?;
    let ubrr = (F_CPU_HZ / (8.0 * baud)).round() - 1.0;
    if !(0.0..=4095.0).contains(&ubrr) {
        return Err(refuse(
            file,
            "serial",
            "baud",
            baud,
            "a rate the U2X UART reaches at 16 MHz (1953..2000000)",
        ));
    }
    let actual = F_CPU_HZ / (8.0 * (ubrr + 1.0));
    if ((actual - baud) / baud).abs() > 0.02 {
        return Err(refuse(
            file,
            "serial",
            "baud",
            baud,
            "at most 2 % baud error at 16 MHz with U2X (16e6 / (8 (UBRR + 1)))",
        ));
    }

    let refresh = n("servo_model", "refresh_hz")?;
    let pmin = n("servo_model", "pulse_min_us")?;
    let pmax = n("servo_model", "pulse_max_us")?;
    if pmin.fract() != 0.0 || pmin < 1.0 {
        return Err(refuse(
            file,
            "servo_model",
            "pulse_min_us",
            pmin,
            "a whole number of µs, at least 1",
        ));
    }
    if pmax.fract() != 0.0 || pmax <= pmin {
        return Err(refuse(
            file,
            "servo_model",
            "pulse_max_us",
            pmax,
            "a whole number of µs above pulse_min_us",
        ));
    }
    // Timer ticks of 0.5 µs a servo period.
    let ticks = 2.0e6 / refresh;
    if (ticks - ticks.round()).abs() > 1e-6
        || ticks.round() % 2.0 != 0.0
        || ticks > 65536.0
        || ticks < 2.0 * pmax + 1024.0
    {
        return Err(refuse(
            file,
            "servo_model",
            "refresh_hz",
            refresh,
            "a period of an even number of 0.5 µs timer ticks, at most 32.768 ms and 0.5 ms longer than pulse_max_us (e.g. 50)",
        ));
    }

    let watchdog_ms = n("sim", "watchdog_ms")?;
    let watchdog_us = watchdog_ms * 1000.0;
    if watchdog_us.fract() != 0.0 || watchdog_us < 1000.0 {
        return Err(refuse(
            file,
            "sim",
            "watchdog_ms",
            watchdog_ms,
            "a whole number of µs, at least 1 ms",
        ));
    }

    let gyro = n("imu", "gyro_range_dps")?;
    let gyro_fs = choice(
        file,
        "imu",
        "gyro_range_dps",
        gyro,
        &[250.0, 500.0, 1000.0, 2000.0],
    )?;
    let accel = n("imu", "accel_range_g")?;
    let accel_fs = choice(file, "imu", "accel_range_g", accel, &[2.0, 4.0, 8.0, 16.0])?;
    let dlpf = n("imu", "dlpf_hz")?;
    let dlpf_cfg = choice(
        file,
        "imu",
        "dlpf_hz",
        dlpf,
        &[260.0, 184.0, 94.0, 44.0, 21.0, 10.0, 5.0],
    )?;
    let rate = n("imu", "sample_rate_hz")?;
    // With the low-pass filter on (DLPF_CFG 1..6) the gyro's output rate is 1 kHz; at 0, 8 kHz.
    let base = if dlpf_cfg == 0 { 8000.0 } else { 1000.0 };
    let div = base / rate - 1.0;
    if (div - div.round()).abs() > 1e-9 || !(0.0..=255.0).contains(&div) {
        return Err(refuse(
            file,
            "imu",
            "sample_rate_hz",
            rate,
            &format!("{base} Hz / (1 + SMPLRT_DIV), SMPLRT_DIV 0..255"),
        ));
    }
    let gauge_rate = n("gauge", "sample_rate_hz")?;
    // The HX711's RATE pin (10 or 80 samples/s) is wired on its board, not set by the firmware.
    choice(file, "gauge", "sample_rate_hz", gauge_rate, &[10.0, 80.0])?;
    let platform = n("rig", "platform_height_m")?;
    let platform_mm = (platform * 1000.0 - 1e-9).ceil();
    if !(1.0..65535.0).contains(&platform_mm) {
        return Err(refuse(
            file,
            "rig",
            "platform_height_m",
            platform,
            "1 mm .. 65.5 m",
        ));
    }

    let mut h = String::new();
    let _ = writeln!(
        h,
        "/* Generated by sim-avr/build.rs from {}. Do not edit. */",
        file.display()
    );
    let _ = writeln!(h, "#ifndef SLIMDOG_CONFIG_H\n#define SLIMDOG_CONFIG_H");
    let _ = writeln!(
        h,
        "/* [serial] baud = {baud}: UBRR with U2X ({actual} baud at 16 MHz) */"
    );
    let _ = writeln!(h, "#define CFG_UBRR {}u", ubrr as u32);
    let _ = writeln!(
        h,
        "/* [servo_model] refresh_hz = {refresh}: 0.5 us timer ticks a servo period */"
    );
    let _ = writeln!(
        h,
        "#define CFG_SERVO_PERIOD_TICKS {}u",
        ticks.round() as u32
    );
    let _ = writeln!(
        h,
        "/* [servo_model] pulse_min_us, pulse_max_us: the clamp */"
    );
    let _ = writeln!(h, "#define CFG_PULSE_MIN_US {}u", pmin as u32);
    let _ = writeln!(h, "#define CFG_PULSE_MAX_US {}u", pmax as u32);
    let _ = writeln!(
        h,
        "/* [sim] watchdog_ms = {watchdog_ms}: the command watchdog, us */"
    );
    let _ = writeln!(h, "#define CFG_WATCHDOG_US {}UL", watchdog_us as u32);
    let _ = writeln!(
        h,
        "/* [imu] sample_rate_hz = {rate}, dlpf_hz = {dlpf}, gyro_range_dps = {gyro}, accel_range_g = {accel} */"
    );
    let _ = writeln!(h, "#define CFG_MPU_SMPLRT_DIV {}u", div.round() as u32);
    let _ = writeln!(h, "#define CFG_MPU_DLPF_CFG {dlpf_cfg}u");
    let _ = writeln!(h, "#define CFG_MPU_GYRO_FS_SEL {gyro_fs}u");
    let _ = writeln!(h, "#define CFG_MPU_ACCEL_AFS_SEL {accel_fs}u");
    let _ = writeln!(
        h,
        "/* [rig] platform_height_m = {platform}: SetSupport heights at or above are refused */"
    );
    let _ = writeln!(h, "#define CFG_PLATFORM_HEIGHT_MM {}u", platform_mm as u32);
    let _ = writeln!(h, "#endif");
    Ok(h)
}
