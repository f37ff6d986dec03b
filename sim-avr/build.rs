//! Builds the firmware (firmware/ with avr-gcc, through its Makefile, against a header generated
//! from the robot description) and the C shim against libsimavr. Either is skipped, with a
//! warning saying what to install, where its tools are missing: the crate then builds without it
//! and says so at run time (`Avr::load` returns `AvrError::Unavailable`).
//!
//! `SLIMDOG_FIRMWARE_ROBOT=path.toml` builds the firmware for another robot description;
//! `SLIMDOG_NO_AVR=1` builds as on a machine without the AVR packages.

// The header's generation and the make call, one copy shared with `slimdog firmware`
// (src/firmware.rs; what only the CLI uses is dead code here).
#[allow(dead_code)]
#[path = "src/firmware.rs"]
mod firmware;

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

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
    println!("cargo::rerun-if-changed=src/firmware.rs");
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
    // The robot description the firmware is built for (its fingerprint is in the HelloAck).
    println!(
        "cargo::rustc-env=SLIMDOG_FIRMWARE_ROBOT_FILE={}",
        robot.display()
    );
    let no_avr = env::var("SLIMDOG_NO_AVR").is_ok_and(|v| v == "1");

    // The header: robot numbers the firmware bakes in. A description the firmware cannot carry
    // out stops the build with the file, key, value and rule.
    let header = match firmware::header_for_file(&robot, "sim-avr/build.rs") {
        Ok(h) => h,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let fw_dir = out.join("firmware");
    let _ = std::fs::create_dir_all(&fw_dir);
    let config_h = fw_dir.join(firmware::HEADER_NAME);
    if let Err(e) = std::fs::write(&config_h, header) {
        eprintln!("error: writing {}: {e}", config_h.display());
        std::process::exit(1);
    }

    // The firmware.
    let made = firmware::MakeRequest {
        firmware_dir: &root.join("firmware"),
        build_dir: &fw_dir,
        config_h: &config_h,
        targets: &["all"],
    };
    let elf = made.elf();
    let mut missing = Vec::new();
    if no_avr {
        missing.push("SLIMDOG_NO_AVR=1 is set".to_string());
    } else if !tool_runs("avr-gcc", &["--version"]) || !tool_runs("make", &["--version"]) {
        missing.push(format!("avr-gcc or make is missing ({INSTALL} make)"));
    } else {
        match made.run() {
            Ok(o) => {
                println!("cargo::rustc-cfg=slimdog_firmware");
                println!("cargo::rustc-env=SLIMDOG_FIRMWARE_ELF={}", elf.display());
                // The flash and RAM use, printed by every build of the firmware.
                let text = String::from_utf8_lossy(&o.stdout);
                let mut line = format!("firmware {}:", elf.display());
                for l in firmware::size_lines(&text) {
                    line.push(' ');
                    line.push_str(l);
                }
                println!("cargo::warning={line}");
            }
            Err(e @ firmware::MakeError::Failed { .. }) => {
                eprintln!("error: {e}");
                std::process::exit(1);
            }
            Err(firmware::MakeError::NotRun { source, .. }) => {
                missing.push(format!("make could not run: {source}"))
            }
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
