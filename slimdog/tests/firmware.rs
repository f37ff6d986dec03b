//! `slimdog firmware build` and `flash`, and `make -C firmware flash` from a clean build
//! directory: the HEX they write is the ELF's flash image, and avrdude, with the command line
//! they print, writes exactly it through a Mega 2560 bootloader. The bootloader is a stand-in on
//! a pseudo-terminal that speaks the STK500v2 protocol (Atmel AVR068) as the Mega's does and
//! keeps what it is sent in a 256 KiB flash; with avrdude 7.2 and later, avrdude's own dryrun
//! programmer checks the HEX too. Tests that need avr-gcc or avrdude skip (saying so) without
//! them.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The ATmega2560's flash, bytes.
const FLASH_BYTES: usize = 256 * 1024;

fn slimdog(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slimdog"))
        .args(args)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Whether `tool` can be started; if not, print that the test skips and why.
fn have(tools: &[&str], test: &str) -> bool {
    for tool in tools {
        // avrdude has no --version; -? prints its usage. Only whether it starts matters.
        if Command::new(tool).arg("-?").output().is_err() {
            eprintln!(
                "SKIP {test}: {tool} is not installed (apt-get install gcc-avr avr-libc avrdude make)"
            );
            return false;
        }
    }
    true
}

const BUILD_TOOLS: &[&str] = &["avr-gcc", "avr-objcopy", "avr-size", "make"];

/// An Intel HEX file's data records as a flash image (0xFF where none wrote), after checking
/// every record's checksum and that it ends with an end-of-file record; and the bytes written.
fn read_hex(path: &Path) -> (Vec<u8>, usize) {
    let hex = std::fs::read_to_string(path).unwrap();
    let mut image = vec![0xFFu8; FLASH_BYTES];
    let mut base = 0usize;
    let mut written = 0;
    let mut ended = false;
    for (n, line) in hex.lines().enumerate() {
        assert!(!ended, "{}: record {} after the end", path.display(), n + 1);
        let digits = line
            .strip_prefix(':')
            .unwrap_or_else(|| panic!("{}:{}: not a record: {line}", path.display(), n + 1));
        let bytes: Vec<u8> = (0..digits.len() / 2)
            .map(|i| u8::from_str_radix(&digits[2 * i..2 * i + 2], 16).unwrap())
            .collect();
        let sum = bytes.iter().fold(0u8, |a, b| a.wrapping_add(*b));
        assert_eq!(sum, 0, "{}:{}: bad checksum", path.display(), n + 1);
        let len = bytes[0] as usize;
        assert_eq!(
            bytes.len(),
            len + 5,
            "{}:{}: bad length",
            path.display(),
            n + 1
        );
        let offset = u16::from_be_bytes([bytes[1], bytes[2]]) as usize;
        let data = &bytes[4..4 + len];
        match bytes[3] {
            0 => {
                let at = base + offset;
                assert!(
                    at + len <= FLASH_BYTES,
                    "{}: data past the flash",
                    path.display()
                );
                image[at..at + len].copy_from_slice(data);
                written += len;
            }
            1 => ended = true,
            2 => base = (u16::from_be_bytes([data[0], data[1]]) as usize) << 4,
            4 => base = (u16::from_be_bytes([data[0], data[1]]) as usize) << 16,
            3 | 5 => {}
            t => panic!("{}:{}: record type {t}", path.display(), n + 1),
        }
    }
    assert!(ended, "{}: no end-of-file record", path.display());
    (image, written)
}

/// The number before "bytes" after `what` in `slimdog firmware build`'s output.
fn figure(out: &str, what: &str) -> usize {
    let rest = &out[out
        .find(what)
        .unwrap_or_else(|| panic!("no {what:?} in {out}"))
        + what.len()..];
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

/// `slimdog firmware build --out <dir>`: what it printed, after checking the files it names.
fn build(dir: &Path) -> (String, PathBuf) {
    let o = slimdog(&["firmware", "build", "--out", dir.to_str().unwrap()]);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}{}", text(&o.stderr));
    let elf = dir.join("slimdog-firmware.elf");
    let hex = dir.join("slimdog-firmware.hex");
    assert!(out.contains(&format!("in {}:", dir.display())), "{out}");
    assert!(out.contains(&format!("  {}\n", elf.display())), "{out}");
    assert!(out.contains(&format!("  {}\n", hex.display())), "{out}");
    assert!(std::fs::read(&elf).unwrap().starts_with(b"\x7fELF"));
    (out, hex)
}

#[test]
fn build_writes_the_elf_and_a_hex_of_the_flash_it_reports() {
    if !have(
        BUILD_TOOLS,
        "build_writes_the_elf_and_a_hex_of_the_flash_it_reports",
    ) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, hex) = build(dir.path());
    let flash = figure(&out, "flash ");
    let ram = figure(&out, "RAM ");
    let (image, written) = read_hex(&hex);
    // avr-size's flash figure is .text + .data: what the HEX holds, byte for byte.
    assert_eq!(written, flash, "{out}");
    // The reset vector at 0 is a JMP (0x940C, little-endian) to the start-up code.
    assert_eq!(&image[..2], &[0x0C, 0x94], "{out}");
    // 8 KiB of RAM; the firmware has no heap.
    assert!(ram > 0 && ram < 8192, "{out}");
    let header = std::fs::read_to_string(dir.path().join("config.h")).unwrap();
    assert!(
        header.starts_with(
            "/* Generated by slimdog firmware from the shipped config/slimdog.toml. Do not edit. */"
        ),
        "{header}"
    );
    // The shipped 1 Mbaud: UBRR 1 with U2X.
    assert!(header.contains("#define CFG_UBRR 1u\n"), "{header}");
}

/// `slimdog firmware build --robot <the shipped robot with `from` replaced by `to`>`: its
/// stderr, after checking that it failed before writing anything.
fn build_refused(from: &str, to: &str) -> (String, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let robot = dir.path().join("robot.toml");
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/slimdog.toml"),
    )
    .unwrap();
    let bad = shipped.replacen(from, to, 1);
    assert_ne!(bad, shipped, "the shipped robot has no {from:?}");
    std::fs::write(&robot, bad).unwrap();
    let out = dir.path().join("out");
    let o = slimdog(&[
        "firmware",
        "build",
        "--robot",
        robot.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(!out.exists(), "refused, yet {} was made", out.display());
    (text(&o.stderr), robot)
}

#[test]
fn a_robot_the_firmware_cannot_carry_out_is_refused_naming_the_file_and_the_key() {
    // A baud rate the controller takes but the Mega's UART misses by 19 %.
    let (err, robot) = build_refused("\nbaud = 1000000", "\nbaud = 1234567");
    assert!(
        err.contains(&format!(
            "{}: [serial] baud = 1234567: the firmware needs at most 2 % baud error",
            robot.display()
        )),
        "{err}"
    );
    // One no part of slimdog takes: the robot description's own check, as every command's.
    let (err, robot) = build_refused("accel_range_g = 4.0", "accel_range_g = 3.0");
    assert!(
        err.contains(&format!("{}: imu.accel_range_g = 3", robot.display())),
        "{err}"
    );
}

#[test]
fn a_missing_avr_gcc_is_named_with_its_package() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_slimdog"))
        .args(["firmware", "build", "--out"])
        .arg(dir.path().join("out"))
        .env("PATH", dir.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("avr-gcc could not run") && err.contains("apt-get install gcc-avr avr-libc"),
        "{err}"
    );
}

#[test]
fn dry_run_prints_the_bootloader_command_line_and_runs_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let hex = dir.path().join("given.hex");
    std::fs::write(&hex, ":00000001FF\n").unwrap();
    // No avrdude on this PATH: a dry run must not need it.
    let o = Command::new(env!("CARGO_BIN_EXE_slimdog"))
        .args([
            "firmware",
            "flash",
            "--port",
            "/dev/ttyACM7",
            "--dry-run",
            "--hex",
        ])
        .arg(&hex)
        .env("PATH", dir.path())
        .output()
        .unwrap();
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}{}", text(&o.stderr));
    assert_eq!(
        out,
        format!(
            "avrdude -p m2560 -c wiring -P /dev/ttyACM7 -b 115200 -D -U flash:w:{}:i\n",
            hex.display()
        )
    );
    // A real run: a port that is not there is refused before avrdude (7.1 would spin on it) ...
    let flash = |port: &str| {
        Command::new(env!("CARGO_BIN_EXE_slimdog"))
            .args(["firmware", "flash", "--port", port, "--hex"])
            .arg(&hex)
            .env("PATH", dir.path())
            .output()
            .unwrap()
    };
    let o = flash("/dev/ttyACM7-not-here");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--port /dev/ttyACM7-not-here does not exist"),
        "{}",
        text(&o.stderr)
    );
    // ... and without avrdude, that is what it names.
    let o = flash("/dev/null");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("avrdude could not run")
            && text(&o.stderr).contains("apt-get install avrdude"),
        "{}",
        text(&o.stderr)
    );
}

/// Whether this avrdude has its dryrun programmer (avrdude 7.2 and later).
fn avrdude_has_dryrun() -> bool {
    let o = Command::new("avrdude").args(["-c", "?"]).output().unwrap();
    let list = text(&o.stderr) + &text(&o.stdout);
    list.lines().any(|l| l.trim_start().starts_with("dryrun "))
}

#[test]
fn avrdude_dryrun_accepts_the_hex_and_flash_runs_it_with_the_printed_command_line() {
    let test = "avrdude_dryrun_accepts_the_hex_and_flash_runs_it_with_the_printed_command_line";
    if !have(BUILD_TOOLS, test) || !have(&["avrdude"], test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, hex) = build(dir.path());
    let hex_arg = format!("flash:w:{}:i", hex.display());
    let o = slimdog(&[
        "firmware",
        "flash",
        "--port",
        "X",
        "--programmer",
        "dryrun",
        "--hex",
        hex.to_str().unwrap(),
    ]);
    let out = text(&o.stdout);
    // The command line comes first, whatever avrdude then makes of it.
    assert!(
        out.starts_with(&format!(
            "avrdude -p m2560 -c dryrun -P X -b 115200 -D -U {hex_arg}\n"
        )),
        "{out}"
    );
    if !avrdude_has_dryrun() {
        // avrdude 7.1 (Debian 12): the flash fails, saying why. The bootloader test below
        // checks the HEX with this avrdude instead.
        assert!(!o.status.success());
        assert!(
            text(&o.stderr).contains("the dryrun programmer is in avrdude 7.2 and later"),
            "{}",
            text(&o.stderr)
        );
        eprintln!(
            "SKIP the dryrun half of {test}: this avrdude has no dryrun programmer (7.2 and later)"
        );
        return;
    }
    assert!(o.status.success(), "{out}{}", text(&o.stderr));
    let o = Command::new("avrdude")
        .args(["-p", "m2560", "-c", "dryrun", "-U", &hex_arg])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
}

// The bootloader's side of STK500v2 (AVR068): a message is 0x1B, a sequence number, a 2-byte
// big-endian body length, 0x0E, the body, and the XOR of all of them; each answer echoes the
// command byte and the sequence number, then a status (0x00 OK).
const MESSAGE_START: u8 = 0x1B;
const TOKEN: u8 = 0x0E;
const CMD_SIGN_ON: u8 = 0x01;
const CMD_SET_PARAMETER: u8 = 0x02;
const CMD_GET_PARAMETER: u8 = 0x03;
const CMD_LOAD_ADDRESS: u8 = 0x06;
const CMD_ENTER_PROGMODE_ISP: u8 = 0x10;
const CMD_LEAVE_PROGMODE_ISP: u8 = 0x11;
const CMD_CHIP_ERASE_ISP: u8 = 0x12;
const CMD_PROGRAM_FLASH_ISP: u8 = 0x13;
const CMD_READ_FLASH_ISP: u8 = 0x14;
const CMD_READ_FUSE_ISP: u8 = 0x18;
const CMD_READ_LOCK_ISP: u8 = 0x1A;
const CMD_READ_SIGNATURE_ISP: u8 = 0x1B;
const CMD_SPI_MULTI: u8 = 0x1D;
const STATUS_CMD_OK: u8 = 0x00;
const STATUS_CMD_UNKNOWN: u8 = 0xC9;
/// The ATmega2560's signature bytes.
const SIGNATURE: [u8; 3] = [0x1E, 0x98, 0x01];

/// What the stand-in bootloader was sent.
#[derive(Debug)]
struct Bootloader {
    flash: Vec<u8>,
    /// The next byte address (LOAD_ADDRESS gives words; reads and writes advance it).
    address: usize,
    erased: bool,
    pages_written: usize,
    pages_read: usize,
    signed_on: bool,
    unknown: Vec<u8>,
}

impl Bootloader {
    fn new() -> Self {
        Bootloader {
            flash: vec![0xFF; FLASH_BYTES],
            address: 0,
            erased: false,
            pages_written: 0,
            pages_read: 0,
            signed_on: false,
            unknown: Vec::new(),
        }
    }

    fn answer(&mut self, body: &[u8]) -> Vec<u8> {
        let cmd = body[0];
        let len = |b: &[u8]| u16::from_be_bytes([b[1], b[2]]) as usize;
        match cmd {
            CMD_SIGN_ON => {
                self.signed_on = true;
                let mut a = vec![cmd, STATUS_CMD_OK, 8];
                a.extend_from_slice(b"AVRISP_2");
                a
            }
            CMD_GET_PARAMETER => vec![cmd, STATUS_CMD_OK, 0x01],
            CMD_SET_PARAMETER | CMD_ENTER_PROGMODE_ISP | CMD_LEAVE_PROGMODE_ISP => {
                vec![cmd, STATUS_CMD_OK]
            }
            CMD_CHIP_ERASE_ISP => {
                self.erased = true;
                self.flash.fill(0xFF);
                vec![cmd, STATUS_CMD_OK]
            }
            CMD_LOAD_ADDRESS => {
                // Bit 31 asks for the extended address (flash past 64 KiB): a word address.
                let word = u32::from_be_bytes([body[1], body[2], body[3], body[4]]) & 0x7FFF_FFFF;
                self.address = word as usize * 2;
                vec![cmd, STATUS_CMD_OK]
            }
            CMD_PROGRAM_FLASH_ISP => {
                let n = len(body);
                let data = &body[10..10 + n];
                self.flash[self.address..self.address + n].copy_from_slice(data);
                self.address += n;
                self.pages_written += 1;
                vec![cmd, STATUS_CMD_OK]
            }
            CMD_READ_FLASH_ISP => {
                let n = len(body);
                let mut a = vec![cmd, STATUS_CMD_OK];
                a.extend_from_slice(&self.flash[self.address..self.address + n]);
                a.push(STATUS_CMD_OK);
                self.address += n;
                self.pages_read += 1;
                a
            }
            // The byte's index is the third byte of the 4-byte SPI instruction (0x30 0 i 0).
            CMD_READ_SIGNATURE_ISP => {
                vec![
                    cmd,
                    STATUS_CMD_OK,
                    SIGNATURE[body[4] as usize % 3],
                    STATUS_CMD_OK,
                ]
            }
            CMD_READ_FUSE_ISP | CMD_READ_LOCK_ISP => vec![cmd, STATUS_CMD_OK, 0xFF, STATUS_CMD_OK],
            CMD_SPI_MULTI => {
                let mut a = vec![cmd, STATUS_CMD_OK];
                a.extend(std::iter::repeat_n(0, body[2] as usize));
                a.push(STATUS_CMD_OK);
                a
            }
            _ => {
                self.unknown.push(cmd);
                vec![cmd, STATUS_CMD_UNKNOWN]
            }
        }
    }
}

fn message(seq: u8, body: &[u8]) -> Vec<u8> {
    let mut m = vec![
        MESSAGE_START,
        seq,
        (body.len() >> 8) as u8,
        body.len() as u8,
        TOKEN,
    ];
    m.extend_from_slice(body);
    m.push(m.iter().fold(0, |a, b| a ^ b));
    m
}

/// A pseudo-terminal with the stand-in bootloader on its master side until `stop`; its
/// slave's path is the port to give avrdude.
struct Board {
    port: String,
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Bootloader>,
    _slave: OwnedFd,
}

impl Board {
    fn start() -> Board {
        let (mut master, mut slave) = (-1, -1);
        // SAFETY: openpty writes two descriptors; no name buffer, default termios and size.
        let r = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
        // SAFETY: both descriptors were just opened and are owned here alone.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: the buffer is as long as said.
        let r = unsafe { libc::ttyname_r(slave.as_raw_fd(), name.as_mut_ptr(), name.len()) };
        assert_eq!(r, 0, "ttyname_r");
        // SAFETY: ttyname_r wrote a NUL-terminated string into the buffer.
        let port = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        // Raw until avrdude sets its own (no echo of the bootloader's bytes back to it).
        // SAFETY: termios is plain data, filled by tcgetattr before use.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            assert_eq!(libc::tcgetattr(slave.as_raw_fd(), &mut t), 0);
            libc::cfmakeraw(&mut t);
            assert_eq!(libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t), 0);
        }
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::spawn(move || serve(&master, &stopped));
        Board {
            port,
            stop,
            thread,
            _slave: slave,
        }
    }

    fn finish(self) -> Bootloader {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.join().unwrap()
    }
}

/// Answer STK500v2 messages on `fd` until `stop`.
fn serve(fd: &OwnedFd, stop: &AtomicBool) -> Bootloader {
    let mut boot = Bootloader::new();
    let mut pending: Vec<u8> = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        let mut poll = libc::pollfd {
            fd: fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd, valid for the call.
        let ready = unsafe { libc::poll(&mut poll, 1, 20) };
        if ready <= 0 {
            continue;
        }
        let mut buf = [0u8; 1024];
        // SAFETY: the buffer is as long as said.
        let n = unsafe { libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n <= 0 {
            std::thread::sleep(std::time::Duration::from_millis(5));
            continue;
        }
        pending.extend_from_slice(&buf[..n as usize]);
        // Whole messages off the front; bytes before a start byte are line noise.
        loop {
            match pending.iter().position(|&b| b == MESSAGE_START) {
                Some(0) => {}
                Some(i) => {
                    pending.drain(..i);
                }
                None => {
                    pending.clear();
                    break;
                }
            }
            if pending.len() < 5 {
                break;
            }
            let body_len = u16::from_be_bytes([pending[2], pending[3]]) as usize;
            if pending[4] != TOKEN {
                pending.drain(..1);
                continue;
            }
            if pending.len() < 6 + body_len {
                break;
            }
            let m: Vec<u8> = pending.drain(..6 + body_len).collect();
            if m.iter().fold(0, |a, b| a ^ b) != 0 {
                continue; // a bad checksum: no answer, avrdude retries
            }
            let reply = message(m[1], &boot.answer(&m[5..5 + body_len]));
            // SAFETY: the reply buffer is as long as said.
            let w = unsafe { libc::write(fd.as_raw_fd(), reply.as_ptr().cast(), reply.len()) };
            assert_eq!(w, reply.len() as isize, "writing to the pty");
        }
    }
    boot
}

/// That the bootloader's flash is the HEX's image (pages padded with 0xFF), written without a
/// chip erase and read back by avrdude's verify.
fn assert_flashed(boot: &Bootloader, hex: &Path, log: &str) {
    let (image, written) = read_hex(hex);
    assert!(boot.signed_on, "avrdude never signed on:\n{log}");
    assert!(
        boot.unknown.is_empty(),
        "commands it does not know: {:?}\n{log}",
        boot.unknown
    );
    assert!(
        !boot.erased,
        "-D must keep the bootloader: no chip erase\n{log}"
    );
    // 256-byte pages: at least the image's, and its verify read them back.
    assert!(boot.pages_written >= written.div_ceil(256), "{log}");
    assert!(boot.pages_read >= written.div_ceil(256), "{log}");
    let first_difference = (0..FLASH_BYTES).find(|&a| boot.flash[a] != image[a]);
    assert_eq!(
        first_difference, None,
        "the board's flash is not the HEX\n{log}"
    );
}

#[test]
fn flash_writes_the_hex_through_the_mega_bootloader_with_the_printed_command_line() {
    let test = "flash_writes_the_hex_through_the_mega_bootloader_with_the_printed_command_line";
    if !have(BUILD_TOOLS, test) || !have(&["avrdude"], test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let board = Board::start();
    let port = board.port.clone();
    let o = slimdog(&[
        "firmware",
        "flash",
        "--port",
        &port,
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let boot = board.finish();
    let out = text(&o.stdout);
    let log = format!("{out}{}", text(&o.stderr));
    assert!(o.status.success(), "{log}");
    let hex = dir.path().join("slimdog-firmware.hex");
    // The build's report, then the exact command line it ran.
    assert!(out.contains(&format!("  {}\n", hex.display())), "{log}");
    assert!(
        out.ends_with(&format!(
            "\navrdude -p m2560 -c wiring -P {port} -b 115200 -D -U flash:w:{}:i\n",
            hex.display()
        )),
        "{log}"
    );
    assert!(text(&o.stderr).contains("verified"), "{log}");
    assert_flashed(&boot, &hex, &log);
}

#[test]
fn make_flash_works_from_a_clean_build_directory() {
    let test = "make_flash_works_from_a_clean_build_directory";
    if !have(BUILD_TOOLS, test) || !have(&["avrdude"], test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let build_dir = dir.path().join("build");
    let board = Board::start();
    let port = board.port.clone();
    // The header from the Makefile's own rule, with this build's slimdog instead of `cargo run`
    // (a cargo inside this test's cargo would wait for its lock).
    let o = Command::new("make")
        .arg("-C")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware"))
        .arg(format!("BUILD={}", build_dir.display()))
        .arg(format!("SLIMDOG={}", env!("CARGO_BIN_EXE_slimdog")))
        .arg(format!("PORT={port}"))
        .arg("flash")
        .output()
        .unwrap();
    let boot = board.finish();
    let log = format!("{}{}", text(&o.stdout), text(&o.stderr));
    assert!(o.status.success(), "{log}");
    let header = std::fs::read_to_string(build_dir.join("config.h")).unwrap();
    assert!(
        header.starts_with("/* Generated by slimdog firmware from ../config/slimdog.toml."),
        "{header}"
    );
    let hex = build_dir.join("slimdog-firmware.hex");
    assert!(
        log.contains(&format!(
            "avrdude -p m2560 -c wiring -P {port} -b 115200 -D -U flash:w:{}:i",
            hex.display()
        )),
        "{log}"
    );
    assert_flashed(&boot, &hex, &log);
    // The same firmware as `slimdog firmware build` makes of the same robot.
    let cli = dir.path().join("cli");
    let (_, cli_hex) = build(&cli);
    assert_eq!(
        std::fs::read(&hex).unwrap(),
        std::fs::read(&cli_hex).unwrap(),
        "make's and slimdog's HEX differ"
    );
}
