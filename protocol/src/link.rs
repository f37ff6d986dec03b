//! The link budget: can a serial link carry the control loop?

use crate::wire::FrameType;

/// Bits on the wire per byte for 8N1 framing: start bit, eight data bits, stop bit.
pub const BITS_PER_BYTE_8N1: u32 = 10;

/// The wire time of one control period's traffic: a command frame out and a sensor frame back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkBudget {
    /// Baud rate of the link, bit/s.
    pub baud: u32,
    /// Control period, s.
    pub period_s: f64,
    /// Bytes of one command frame on the wire.
    pub command_bytes: usize,
    /// Bytes of one sensor frame on the wire.
    pub sensor_bytes: usize,
    /// Time the two frames take on the wire, s (the link is full duplex, but the pipeline sends
    /// the command only after the sensor frame it answers, so the two add up).
    pub wire_time_s: f64,
    /// `wire_time_s / period_s`.
    pub share_of_period: f64,
}

impl LinkBudget {
    /// The budget of one command plus one sensor frame at `baud` for a loop at `rate_hz`.
    pub fn new(baud: u32, rate_hz: f64) -> Self {
        let command_bytes = FrameType::Command.wire_len();
        let sensor_bytes = FrameType::Sensor.wire_len();
        let bits = (command_bytes + sensor_bytes) as f64 * f64::from(BITS_PER_BYTE_8N1);
        let wire_time_s = bits / f64::from(baud.max(1));
        let period_s = 1.0 / rate_hz;
        Self {
            baud,
            period_s,
            command_bytes,
            sensor_bytes,
            wire_time_s,
            share_of_period: wire_time_s / period_s,
        }
    }

    /// Whether the frames take at most `max_share` of the period (the controller asks for 0.5).
    pub fn fits(&self, max_share: f64) -> bool {
        self.share_of_period <= max_share
    }
}

impl std::fmt::Display for LinkBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} baud: command {} B + sensor {} B = {:.3} ms on the wire, {:.1}% of the {:.3} ms period",
            self.baud,
            self.command_bytes,
            self.sensor_bytes,
            self.wire_time_s * 1e3,
            self.share_of_period * 100.0,
            self.period_s * 1e3
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_megabaud_fits_and_115200_does_not() {
        let fast = LinkBudget::new(1_000_000, 200.0);
        assert_eq!(fast.command_bytes, 32);
        assert_eq!(fast.sensor_bytes, 29);
        assert!((fast.wire_time_s - 0.000_61).abs() < 1e-9, "{fast}");
        assert!(fast.fits(0.5));
        let slow = LinkBudget::new(115_200, 200.0);
        assert!(slow.wire_time_s > slow.period_s, "{slow}");
        assert!(!slow.fits(0.5));
        let mid = LinkBudget::new(500_000, 200.0);
        assert!((mid.share_of_period - 0.244).abs() < 1e-9, "{mid}");
    }
}
