//! What the serve loop serves, behind one trait: the Rust device model ([`Device`]) or, with
//! the `firmware` feature, the real firmware on the emulated board.

use super::LinkError;
use super::records::{Truth, TruthSink};
use crate::device::{Clocking, Device, DeviceStats};
use crate::operator::OperatorAction;
use crate::physics::Physics;

/// What the serve loop serves: the Rust device model or the emulated firmware.
pub(super) trait Served {
    /// Act on received bytes; in lockstep, record the ground truth of every period they stepped.
    fn answer_bytes(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        clocking: Clocking,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError>;
    /// Real time: advance to `now_s`, recording the ground truth once a period; answers the
    /// device sends meanwhile go to `out`.
    fn advance_realtime(
        &mut self,
        now_s: f64,
        out: &mut Vec<u8>,
        next_truth_s: &mut f64,
        period_s: f64,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError>;
    fn stats(&self) -> DeviceStats;
    fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats;
    fn simulated_s(&self) -> f64;
    /// The board resets, its bootloader holding it for `bootloader_s` (`--reset-on-open`).
    fn reboot(&mut self, bootloader_s: f64) -> Result<(), LinkError>;
    /// The operator acts on the bench (`--operator-stdin`).
    fn operate(&mut self, action: OperatorAction);
}

impl<P: Physics> Served for Device<P> {
    fn answer_bytes(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        clocking: Clocking,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        match (clocking, truth) {
            (Clocking::Lockstep, Some(t)) => {
                let mut sink = TruthSink::new(Some(t));
                self.on_bytes_with(bytes, out, &mut |d| sink.take(d.ground_truth()))?;
                sink.finish()
            }
            _ => self.on_bytes(bytes, out).map(|_| ()).map_err(Into::into),
        }
    }

    fn advance_realtime(
        &mut self,
        now_s: f64,
        _out: &mut Vec<u8>,
        next_truth_s: &mut f64,
        period_s: f64,
        mut truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        while self.world().time_s() + self.world().dt() <= now_s {
            self.physics_step();
            if self.world().time_s() + 1e-9 >= *next_truth_s {
                *next_truth_s += period_s;
                if let Some(t) = truth.as_deref_mut() {
                    t.publish(self.ground_truth())?;
                }
            }
        }
        Ok(())
    }

    fn stats(&self) -> DeviceStats {
        Device::stats(self)
    }

    fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats {
        Device::decoder_stats(self)
    }

    fn simulated_s(&self) -> f64 {
        self.world().time_s()
    }

    fn reboot(&mut self, bootloader_s: f64) -> Result<(), LinkError> {
        Device::reboot(self, bootloader_s);
        Ok(())
    }

    fn operate(&mut self, action: OperatorAction) {
        self.world_mut().operate(action);
    }
}

#[cfg(feature = "firmware")]
impl Served for crate::firmware::FirmwareDevice {
    fn answer_bytes(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        clocking: Clocking,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        match clocking {
            Clocking::Realtime => self.push_bytes(bytes).map_err(Into::into),
            Clocking::Lockstep => {
                let mut sink = TruthSink::new(truth);
                self.on_bytes_with(bytes, out, &mut |g| sink.take(g))?;
                sink.finish()
            }
        }
    }

    fn advance_realtime(
        &mut self,
        now_s: f64,
        out: &mut Vec<u8>,
        _next_truth_s: &mut f64,
        _period_s: f64,
        truth: Option<&mut Truth>,
    ) -> Result<(), LinkError> {
        let mut sink = TruthSink::new(truth);
        self.advance_to(now_s, out, &mut |g| sink.take(g))?;
        sink.finish()
    }

    fn stats(&self) -> DeviceStats {
        crate::firmware::FirmwareDevice::stats(self)
    }

    fn decoder_stats(&self) -> slimdog_protocol::wire::DecoderStats {
        crate::firmware::FirmwareDevice::decoder_stats(self)
    }

    fn simulated_s(&self) -> f64 {
        self.world().time_s()
    }

    fn reboot(&mut self, _bootloader_s: f64) -> Result<(), LinkError> {
        Err(LinkError::Unsupported(
            "--reset-on-open runs with the Rust device model only (not --firmware)",
        ))
    }

    fn operate(&mut self, action: OperatorAction) {
        crate::firmware::FirmwareDevice::operate(self, action);
    }
}
