//! `slimdog firmware`: the Arduino Mega 2560 firmware (`firmware/`) built for a robot description
//! with avr-gcc (an ELF and the Intel HEX image avrdude writes), and written to a board with
//! avrdude through the Mega's own bootloader. The header of robot numbers and the `make` call
//! are slimdog-sim-avr's (`slimdog_sim_avr::firmware`), the same the workspace build uses.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use clap::Subcommand;
use slimdog_sim_avr::firmware as fw;

/// Where `build` (and `flash` when it builds) writes, relative to the current directory.
pub const DEFAULT_OUT: &str = "target/firmware";

/// The Mega 2560 bootloader's baud rate (stk500v2, "wiring"), bit/s.
pub const BOOTLOADER_BAUD: u32 = 115_200;

/// The name the shipped robot description goes by in messages and in the header.
const SHIPPED_ROBOT: &str = "the shipped config/slimdog.toml";

/// What the header's first line says generated it.
const GENERATOR: &str = "slimdog firmware";

#[derive(Debug, Subcommand)]
pub enum Which {
    /// Build the firmware for a robot description with avr-gcc: slimdog-firmware.elf and
    /// slimdog-firmware.hex (Intel HEX, what avrdude writes) in --out, with its flash and RAM
    /// use.
    Build {
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The directory for config.h, the ELF and the HEX (default: target/firmware).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Write the firmware to an Arduino Mega 2560 through its bootloader with avrdude (`-p m2560
    /// -c wiring -b 115200 -D`: no chip erase, the bootloader stays), building it first unless
    /// --hex is given. The avrdude command line is printed before it runs.
    Flash {
        /// The board's serial port (e.g. /dev/ttyACM0).
        #[arg(long)]
        port: String,
        /// The robot description to build for (default: the shipped config/slimdog.toml).
        #[arg(long, conflicts_with = "hex")]
        robot: Option<PathBuf>,
        /// The build directory (default: target/firmware).
        #[arg(long, conflicts_with = "hex")]
        out: Option<PathBuf>,
        /// Write this Intel HEX file instead of building.
        #[arg(long)]
        hex: Option<PathBuf>,
        /// avrdude's programmer id: wiring (the Mega's stk500v2 bootloader), or e.g. dryrun
        /// (avrdude 7.2 and later: no board, avrdude checks the file against the chip).
        #[arg(long, default_value = "wiring")]
        programmer: String,
        /// Build and print the avrdude command line, but do not run it.
        #[arg(long)]
        dry_run: bool,
    },
    /// Write only the firmware's header of robot numbers (config.h): what firmware/Makefile
    /// runs when `make` is called by hand.
    Header {
        /// The robot description (default: the shipped config/slimdog.toml).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The header file to write.
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(which: &Which) -> anyhow::Result<()> {
    match which {
        Which::Build { robot, out } => {
            build(robot.as_deref(), out.as_deref())?;
        }
        Which::Flash {
            port,
            robot,
            out,
            hex,
            programmer,
            dry_run,
        } => {
            let hex = match hex {
                Some(h) => {
                    if !h.is_file() {
                        bail!(
                            "slimdog firmware flash: --hex {}: no such file",
                            h.display()
                        );
                    }
                    h.clone()
                }
                None => build(robot.as_deref(), out.as_deref())?.hex,
            };
            flash(&hex, port, programmer, *dry_run)?;
        }
        Which::Header { robot, out } => {
            let header = header(robot.as_deref())?;
            write_if_changed(out, &header)?;
            eprintln!(
                "slimdog firmware header: {} from {}",
                out.display(),
                robot_name(robot.as_deref())
            );
        }
    }
    Ok(())
}

fn robot_name(robot: Option<&Path>) -> String {
    robot.map_or_else(|| SHIPPED_ROBOT.to_string(), |p| p.display().to_string())
}

/// The header for the robot description (validated whole first, as every command does), or
/// the error naming the file and the key.
fn header(robot: Option<&Path>) -> anyhow::Result<String> {
    slimdog_config::RobotConfig::load_or_default(robot)
        .with_context(|| format!("robot description {}", robot_name(robot)))?;
    let header = match robot {
        Some(p) => fw::header_for_file(p, GENERATOR)?,
        None => fw::header(
            slimdog_config::DEFAULT_ROBOT_TOML,
            Path::new(SHIPPED_ROBOT),
            GENERATOR,
        )?,
    };
    Ok(header)
}

/// Write `text` to `path` unless it already holds it (so `make` finds the firmware up to date
/// when the robot numbers did not change).
fn write_if_changed(path: &Path, text: &str) -> anyhow::Result<()> {
    if std::fs::read_to_string(path).is_ok_and(|old| old == text) {
        return Ok(());
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// What a build made.
#[derive(Debug)]
pub struct Built {
    /// The ELF (for `slimdog-sim --firmware` and `slimdog run --firmware`).
    pub elf: PathBuf,
    /// The Intel HEX image (what avrdude writes).
    pub hex: PathBuf,
}

/// A tool the build needs, run once to see that it is there; the error names it and the
/// Debian package that has it.
fn require(tool: &str, package: &str) -> anyhow::Result<()> {
    match Command::new(tool).arg("--version").output() {
        Ok(_) => Ok(()),
        Err(e) => bail!(
            "slimdog firmware: {tool} could not run ({e}): is it installed and on PATH? (Debian: apt-get install {package})"
        ),
    }
}

/// Build the firmware for `robot` into `out` (default [`DEFAULT_OUT`]) and print what and where.
fn build(robot: Option<&Path>, out: Option<&Path>) -> anyhow::Result<Built> {
    let header = header(robot)?;
    require("avr-gcc", "gcc-avr avr-libc")?;
    require("avr-objcopy", "binutils-avr")?;
    require("avr-size", "binutils-avr")?;
    require("make", "make")?;
    let source = fw::source_dir();
    if !source.join("Makefile").is_file() {
        bail!(
            "slimdog firmware: the firmware's sources are not at {} (this slimdog builds the firmware of the checkout it was built from)",
            source.display()
        );
    }
    let out = out.unwrap_or(Path::new(DEFAULT_OUT));
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // Absolute: make runs in the firmware's directory.
    let out = std::path::absolute(out).with_context(|| format!("resolving {}", out.display()))?;
    let config_h = out.join(fw::HEADER_NAME);
    write_if_changed(&config_h, &header)?;
    let request = fw::MakeRequest {
        firmware_dir: &source,
        build_dir: &out,
        config_h: &config_h,
        targets: &["all", "hex"],
    };
    let made = request.run()?;
    let size = fw::Size::parse(&String::from_utf8_lossy(&made.stdout));
    let built = Built {
        elf: request.elf(),
        hex: request.hex(),
    };
    println!("firmware for {} in {}:", robot_name(robot), out.display());
    println!("  {}", built.elf.display());
    println!("  {}", built.hex.display());
    match size {
        Some(s) => println!(
            "  flash {} bytes ({} % of the ATmega2560's 256 KiB), RAM {} bytes ({} % of 8 KiB; .data + .bss, the stack comes on top)",
            s.flash_bytes, s.flash_percent, s.ram_bytes, s.ram_percent
        ),
        None => println!("  (avr-size printed no flash and RAM figures)"),
    }
    Ok(built)
}

/// avrdude's arguments that write `hex` to an ATmega2560 through `programmer` on `port`.
pub fn avrdude_args(hex: &Path, port: &str, programmer: &str) -> Vec<String> {
    vec![
        "-p".into(),
        "m2560".into(),
        "-c".into(),
        programmer.into(),
        "-P".into(),
        port.into(),
        "-b".into(),
        BOOTLOADER_BAUD.to_string(),
        "-D".into(),
        "-U".into(),
        format!("flash:w:{}:i", hex.display()),
    ]
}

/// A command line as a POSIX shell reads it back: words with other characters than these in
/// single quotes.
fn shell_line(words: &[String]) -> String {
    words
        .iter()
        .map(|w| {
            let plain = !w.is_empty()
                && w.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_./:=@%+,-".contains(c));
            if plain {
                w.clone()
            } else {
                format!("'{}'", w.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Print the avrdude command line, then (unless `dry_run`) run it with this terminal's output.
fn flash(hex: &Path, port: &str, programmer: &str, dry_run: bool) -> anyhow::Result<()> {
    let args = avrdude_args(hex, port, programmer);
    let mut line = vec!["avrdude".to_string()];
    line.extend(args.iter().cloned());
    println!("{}", shell_line(&line));
    if dry_run {
        eprintln!("slimdog firmware flash: --dry-run: avrdude not run");
        return Ok(());
    }
    // avrdude 7.1 does not stop on a port it cannot open: it spins on the closed descriptor.
    if port.starts_with('/') && !Path::new(port).exists() {
        bail!(
            "slimdog firmware flash: --port {port} does not exist (is the Mega plugged in? `ls /dev/ttyACM* /dev/ttyUSB*` lists the ports)"
        );
    }
    let status = match Command::new("avrdude").args(&args).status() {
        Ok(s) => s,
        Err(e) => bail!(
            "slimdog firmware flash: avrdude could not run ({e}): is it installed and on PATH? (Debian: apt-get install avrdude)"
        ),
    };
    if !status.success() {
        let hint = match programmer {
            "dryrun" => {
                " (the dryrun programmer is in avrdude 7.2 and later; `avrdude -c ?` lists this one's)"
                    .to_string()
            }
            "wiring" => format!(
                " (is the Mega on {port}, with nothing else holding the port, and are you in its group, e.g. dialout?)"
            ),
            _ => String::new(),
        };
        bail!("slimdog firmware flash: avrdude failed ({status}){hint}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_is_the_bootloaders_and_quotes_what_a_shell_would_split() {
        let mut line = vec!["avrdude".to_string()];
        line.extend(avrdude_args(
            Path::new("/tmp/my fw/slimdog-firmware.hex"),
            "/dev/ttyACM0",
            "wiring",
        ));
        assert_eq!(
            shell_line(&line),
            "avrdude -p m2560 -c wiring -P /dev/ttyACM0 -b 115200 -D -U 'flash:w:/tmp/my fw/slimdog-firmware.hex:i'"
        );
        assert_eq!(shell_line(&["it's".to_string()]), r"'it'\''s'");
    }
}
