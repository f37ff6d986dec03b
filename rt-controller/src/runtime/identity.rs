//! What the device says of itself at the hello (docs/PROTOCOL.md, HelloAck): its firmware must
//! have been built for this robot description's numbers (the robot fingerprint, one hash per
//! key group of `slimdog_protocol::identity`), or the controller refuses to start, naming the
//! keys that differ and the command that builds and flashes the right firmware; and why it last
//! reset, kept for the log and the report.

use std::path::Path;

use slimdog_config::RobotConfig;
use slimdog_protocol::identity::{FirmwareNumbers, ResetCause, RobotFingerprint};
use slimdog_protocol::wire::{HelloAck, PROTOCOL_VERSION};

use super::{Bus, Runtime, RuntimeError};
use crate::clock::Clock;
use crate::device::Device;

/// What the device's firmware must have been built for, and what to do when it was not.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareCheck {
    /// This robot description's numbers: the firmware's fingerprint must be theirs.
    pub numbers: FirmwareNumbers,
    /// The robot description, as a refusal names it.
    pub robot: String,
    /// What gives the device a firmware of this controller for this robot description (the
    /// command to run).
    pub fix: String,
}

impl FirmwareCheck {
    /// For `robot`, on a board whose port and file are not known yet ([`FirmwareCheck::board`]
    /// and [`FirmwareCheck::emulated`] name them).
    pub fn new(robot: &RobotConfig) -> Self {
        Self {
            numbers: robot.firmware_numbers(),
            robot: "the robot description".to_string(),
            fix: "build and flash the firmware for the robot description: `slimdog firmware flash --port PORT --robot FILE`"
                .to_string(),
        }
    }

    /// The robot description read from `file` (`None`: the shipped one), named in a refusal.
    fn robot_name(file: Option<&Path>) -> String {
        file.map_or_else(
            || "the shipped config/slimdog.toml".to_string(),
            |f| f.display().to_string(),
        )
    }

    /// A board on `port`, the robot description read from `file` (`None`: the shipped one):
    /// the fix builds and flashes its firmware.
    pub fn board(mut self, port: &str, file: Option<&Path>) -> Self {
        let arg = file.map_or(String::new(), |f| format!(" --robot {}", f.display()));
        self.robot = Self::robot_name(file);
        self.fix = format!(
            "build and flash the firmware for {}: `slimdog firmware flash --port {port}{arg}`",
            self.robot
        );
        self
    }

    /// The simulator's port: its device is the Rust model (always built for the robot
    /// description it runs) or an emulated firmware (`slimdog-sim --firmware ELF`), which the
    /// fix builds for the robot description.
    pub fn emulated(mut self, file: Option<&Path>) -> Self {
        let arg = file.map_or(String::new(), |f| format!(" --robot {}", f.display()));
        self.robot = Self::robot_name(file);
        self.fix = format!(
            "build the simulator's firmware (slimdog-sim --firmware ELF) for {}: `slimdog firmware build{arg}`, and give slimdog-sim that ELF",
            self.robot
        );
        self
    }
}

/// What the device said of itself at the hello.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceIdentity {
    /// Its firmware version.
    pub firmware_version: u16,
    /// Why it last reset.
    pub reset_cause: ResetCause,
    /// The robot numbers its firmware was built with.
    pub robot_fingerprint: RobotFingerprint,
}

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Keep what the device said of itself; refuse a firmware built for other robot numbers
    /// than this robot description's, naming the keys of each group that differs.
    pub(super) fn check_identity(&mut self, hello: &HelloAck) -> Result<(), RuntimeError> {
        self.stats.device = Some(DeviceIdentity {
            firmware_version: hello.firmware_version,
            reset_cause: hello.reset_cause,
            robot_fingerprint: hello.robot_fingerprint,
        });
        let check = &self.cfg.firmware;
        let differing = hello
            .robot_fingerprint
            .differing(&check.numbers.fingerprint());
        if differing.is_empty() {
            return Ok(());
        }
        let keys: Vec<&str> = differing.iter().flat_map(|g| g.keys()).copied().collect();
        let ours: Vec<String> = differing
            .iter()
            .map(|g| check.numbers.describe(*g))
            .collect();
        Err(RuntimeError::FirmwareMismatch {
            robot: check.robot.clone(),
            keys: keys.join(", "),
            ours: ours.join(", "),
            fix: check.fix.clone(),
        })
    }

    /// No hello was answered: a device whose HelloAcks were of another protocol version (an
    /// older firmware: the decoder named their version) is told as such.
    pub(super) fn other_version(&self) -> Option<RuntimeError> {
        let device = self.device.decoder_stats().peer_version?;
        Some(RuntimeError::Version {
            device,
            host: PROTOCOL_VERSION,
            fix: self.cfg.firmware.fix.clone(),
        })
    }
}
