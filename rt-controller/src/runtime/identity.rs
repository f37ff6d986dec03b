//! What the device says of itself at the hello (docs/PROTOCOL.md, HelloAck): its firmware must
//! have been built for this robot description's numbers (the robot fingerprint, one hash per
//! key group of `slimdog_protocol::identity`), or the controller refuses to start, naming the
//! keys that differ and the command that builds and flashes the right firmware; and why it last
//! reset, kept for the log and the report.

use crate::controller::DeviceIdentity;
use slimdog_protocol::wire::{HelloAck, PROTOCOL_VERSION};

use super::{Bus, Runtime, RuntimeError};
use crate::clock::Clock;
use crate::device::Device;

impl<C: Clock, D: Device, B: Bus> Runtime<C, D, B> {
    /// Keep what the device said of itself; refuse a firmware built for other robot numbers
    /// than this robot description's, naming the keys of each group that differs.
    pub(super) fn check_identity(&mut self, hello: &HelloAck) -> Result<(), RuntimeError> {
        self.ctl.stats_mut().device = Some(DeviceIdentity {
            firmware_version: hello.firmware_version,
            reset_cause: hello.reset_cause,
            robot_fingerprint: hello.robot_fingerprint,
        });
        let check = &self.cfg().firmware;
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
            fix: self.cfg().firmware.fix.clone(),
        })
    }
}
