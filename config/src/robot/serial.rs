//! `[serial]`: the serial link to the microcontroller and what carries its bytes.

use serde::{Deserialize, Serialize};

use super::defaults::{shipped_mega_usb_answer_lag_periods, shipped_mega_usb_settle_ms};

/// The serial link to the microcontroller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialConfig {
    /// Device path, e.g. `/dev/ttyACM0`; empty when the simulator supplies its pseudo-terminal.
    pub port: String,
    /// Baud rate, 8N1 (default 1,000,000).
    pub baud: u32,
    /// Time to wait after opening the port before the hello, ms (on top of the transport's).
    pub open_settle_ms: u64,
    /// What carries the bytes (a description written before it: `auto`).
    #[serde(default)]
    pub transport: Transport,
    /// A Mega's own USB: the wait after opening the port (it resets on DTR and its bootloader
    /// listens first), ms, after which what arrived is dropped.
    #[serde(default = "shipped_mega_usb_settle_ms")]
    pub mega_usb_settle_ms: u64,
    /// A Mega's own USB: the periods an answer comes late by design (its 16U2's flush timer).
    #[serde(default = "shipped_mega_usb_answer_lag_periods")]
    pub mega_usb_answer_lag_periods: u32,
}

/// What carries the serial bytes between the PC and the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// From the port's name: `/dev/ttyACM*` a Mega's own USB, `/dev/ttyUSB*` an FTDI
    /// adapter, anything else (the simulator's `/dev/pts/*`) a pseudo-terminal.
    #[default]
    Auto,
    /// The simulator's pseudo-terminal: no latency, no reset.
    Pty,
    /// An FTDI USB-serial adapter on the Mega's Serial1 (pins 18/19): its latency timer set
    /// to 1 ms, no reset on open.
    Ftdi,
    /// A genuine Mega's own USB port (its ATmega16U2 running the USB-CDC firmware): it resets
    /// when the port opens and its answers come about 4 ms after they leave the 2560.
    MegaUsb,
}

/// How a transport is used: the wait after opening, whether to drop what arrived in it, and
/// the periods an answer may come late by design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransportUse {
    /// The transport, resolved (never `Auto`).
    pub transport: Transport,
    /// The wait after opening the port, ms.
    pub settle_ms: u64,
    /// Drop what arrived while settling (a bootloader's bytes).
    pub flush_input: bool,
    /// Periods an answer may come late and still be fresh.
    pub answer_lag_periods: u32,
}

impl Transport {
    /// Its name in the robot file.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Auto => "auto",
            Transport::Pty => "pty",
            Transport::Ftdi => "ftdi",
            Transport::MegaUsb => "mega-usb",
        }
    }
}

impl SerialConfig {
    /// How the link to `port` is used.
    pub fn transport_for(&self, port: &str) -> TransportUse {
        let transport = match self.transport {
            Transport::Auto => {
                let name = std::fs::canonicalize(port)
                    .ok()
                    .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                    .unwrap_or_else(|| port.rsplit('/').next().unwrap_or(port).to_string());
                if name.starts_with("ttyACM") {
                    Transport::MegaUsb
                } else if name.starts_with("ttyUSB") {
                    Transport::Ftdi
                } else {
                    Transport::Pty
                }
            }
            t => t,
        };
        match transport {
            Transport::MegaUsb => TransportUse {
                transport,
                settle_ms: self.mega_usb_settle_ms + self.open_settle_ms,
                flush_input: true,
                answer_lag_periods: self.mega_usb_answer_lag_periods,
            },
            _ => TransportUse {
                transport,
                settle_ms: self.open_settle_ms,
                flush_input: self.open_settle_ms > 0,
                answer_lag_periods: 0,
            },
        }
    }
}
