//! What a device says about itself in its [`HelloAck`](crate::wire::HelloAck): the robot
//! numbers its firmware was built with (a [`RobotFingerprint`], one small hash per
//! [`KeyGroup`]) and why it last reset ([`ResetCause`]).
//!
//! The fingerprint is computed here and nowhere else: the firmware's header generator
//! (`slimdog_sim_avr::firmware`) computes it from the robot description it compiles into
//! `config.h` and writes it there as constants the firmware only sends; the simulator's device
//! model and the controller compute it from the robot description they run
//! (`slimdog_config::RobotConfig::firmware_numbers`). A group whose hash differs names the keys
//! the firmware and the robot description disagree on.

use crate::crc::CRC16;

/// A group of the robot description's keys the firmware compiles in, hashed together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KeyGroup {
    /// The UART's rate.
    Serial,
    /// The servo timers' period.
    ServoPeriod,
    /// The pulse clamp.
    PulseRange,
    /// The command watchdog.
    Watchdog,
    /// The MPU6050's full-scale ranges (the counts' scale).
    ImuRanges,
    /// The MPU6050's sample rate and low-pass filter.
    ImuSampling,
    /// The rig's platform (SetSupport at or above it is refused).
    Rig,
}

/// Number of [`KeyGroup`]s: the fingerprint's length in the HelloAck.
pub const KEY_GROUP_COUNT: usize = 7;

impl KeyGroup {
    /// Every group, in the order of the HelloAck's fingerprint.
    pub const ALL: [KeyGroup; KEY_GROUP_COUNT] = [
        KeyGroup::Serial,
        KeyGroup::ServoPeriod,
        KeyGroup::PulseRange,
        KeyGroup::Watchdog,
        KeyGroup::ImuRanges,
        KeyGroup::ImuSampling,
        KeyGroup::Rig,
    ];

    /// The group's keys, `table.key` as in the robot description.
    pub const fn keys(self) -> &'static [&'static str] {
        match self {
            KeyGroup::Serial => &["serial.baud"],
            KeyGroup::ServoPeriod => &["servo_model.refresh_hz"],
            KeyGroup::PulseRange => &["servo_model.pulse_min_us", "servo_model.pulse_max_us"],
            KeyGroup::Watchdog => &["sim.watchdog_ms"],
            KeyGroup::ImuRanges => &["imu.gyro_range_dps", "imu.accel_range_g"],
            KeyGroup::ImuSampling => &["imu.sample_rate_hz", "imu.dlpf_hz"],
            KeyGroup::Rig => &["rig.platform_height_m"],
        }
    }

    /// A short name (the header's comments, logs).
    pub const fn name(self) -> &'static str {
        match self {
            KeyGroup::Serial => "serial",
            KeyGroup::ServoPeriod => "servo period",
            KeyGroup::PulseRange => "pulse range",
            KeyGroup::Watchdog => "watchdog",
            KeyGroup::ImuRanges => "IMU ranges",
            KeyGroup::ImuSampling => "IMU sampling",
            KeyGroup::Rig => "rig",
        }
    }
}

/// The robot description's numbers the firmware compiles in (what `config.h` is made from), as
/// the description gives them, in its units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareNumbers {
    /// `serial.baud`, bit/s.
    pub serial_baud: f64,
    /// `servo_model.refresh_hz`, Hz.
    pub servo_refresh_hz: f64,
    /// `servo_model.pulse_min_us`, µs.
    pub servo_pulse_min_us: f64,
    /// `servo_model.pulse_max_us`, µs.
    pub servo_pulse_max_us: f64,
    /// `sim.watchdog_ms`, ms.
    pub watchdog_ms: f64,
    /// `imu.gyro_range_dps`, °/s.
    pub imu_gyro_range_dps: f64,
    /// `imu.accel_range_g`, g.
    pub imu_accel_range_g: f64,
    /// `imu.sample_rate_hz`, Hz.
    pub imu_sample_rate_hz: f64,
    /// `imu.dlpf_hz`, Hz.
    pub imu_dlpf_hz: f64,
    /// `rig.platform_height_m`, m.
    pub rig_platform_height_m: f64,
}

impl FirmwareNumbers {
    /// The values of `group`'s keys, in the order of [`KeyGroup::keys`].
    pub fn values(&self, group: KeyGroup) -> Vec<f64> {
        match group {
            KeyGroup::Serial => vec![self.serial_baud],
            KeyGroup::ServoPeriod => vec![self.servo_refresh_hz],
            KeyGroup::PulseRange => vec![self.servo_pulse_min_us, self.servo_pulse_max_us],
            KeyGroup::Watchdog => vec![self.watchdog_ms],
            KeyGroup::ImuRanges => vec![self.imu_gyro_range_dps, self.imu_accel_range_g],
            KeyGroup::ImuSampling => vec![self.imu_sample_rate_hz, self.imu_dlpf_hz],
            KeyGroup::Rig => vec![self.rig_platform_height_m],
        }
    }

    /// `group`'s keys with these values, e.g. `imu.gyro_range_dps = 500, imu.accel_range_g = 4`.
    pub fn describe(&self, group: KeyGroup) -> String {
        group
            .keys()
            .iter()
            .zip(self.values(group))
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The hash of one group: CRC-16/IBM-3740 over each key's name, `=` and its value's
    /// IEEE-754 bits (little-endian; -0 taken as 0).
    pub fn group_hash(&self, group: KeyGroup) -> u16 {
        let mut digest = CRC16.digest();
        for (key, value) in group.keys().iter().zip(self.values(group)) {
            let value = if value == 0.0 { 0.0f64 } else { value };
            digest.update(key.as_bytes());
            digest.update(b"=");
            digest.update(&value.to_bits().to_le_bytes());
        }
        digest.finalize()
    }

    /// The fingerprint of these numbers.
    pub fn fingerprint(&self) -> RobotFingerprint {
        RobotFingerprint(KeyGroup::ALL.map(|g| self.group_hash(g)))
    }
}

/// One hash per [`KeyGroup`], in the order of [`KeyGroup::ALL`]: the robot numbers a firmware
/// was built with, as its HelloAck carries them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RobotFingerprint(pub [u16; KEY_GROUP_COUNT]);

impl RobotFingerprint {
    /// The hash of `group`.
    pub fn get(&self, group: KeyGroup) -> u16 {
        self.0[group as usize]
    }

    /// The groups whose hashes differ from `other`'s.
    pub fn differing(&self, other: &RobotFingerprint) -> Vec<KeyGroup> {
        KeyGroup::ALL
            .into_iter()
            .filter(|g| self.get(*g) != other.get(*g))
            .collect()
    }
}

/// Why the device last reset: the ATmega's MCUSR flags as the firmware read them at start-up
/// (bit 0 power-on, 1 external, 2 brown-out, 3 watchdog, 4 JTAG). 0 means the flags were
/// cleared before the firmware ran: the Arduino Mega 2560's stock stk500v2 bootloader reads and
/// clears MCUSR at every reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ResetCause(pub u8);

impl ResetCause {
    /// Power-on reset (PORF).
    pub const POWER_ON: u8 = 0x01;
    /// External reset: the reset pin, pulled by the USB adapter's DTR when the port opens or by
    /// the reset button (EXTRF).
    pub const EXTERNAL: u8 = 0x02;
    /// Brown-out reset: the supply fell below the brown-out level (BORF).
    pub const BROWN_OUT: u8 = 0x04;
    /// Watchdog reset: the firmware's loop stopped resetting the AVR watchdog (WDRF).
    pub const WATCHDOG: u8 = 0x08;
    /// JTAG reset (JTRF).
    pub const JTAG: u8 = 0x10;

    /// A brown-out or a watchdog reset, not at power-on: something went wrong on the board.
    pub fn is_alarming(self) -> bool {
        self.0 & Self::POWER_ON == 0 && self.0 & (Self::BROWN_OUT | Self::WATCHDOG) != 0
    }

    /// In words: `power-on`, `brown-out`, `watchdog`, `external`, `JTAG` (several joined with
    /// "and"; at power-on the other flags may be set too and are not named), or `unknown`.
    pub fn name(self) -> String {
        if self.0 & Self::POWER_ON != 0 {
            return "power-on".to_string();
        }
        let names: Vec<&str> = [
            (Self::BROWN_OUT, "brown-out"),
            (Self::WATCHDOG, "watchdog"),
            (Self::EXTERNAL, "external"),
            (Self::JTAG, "JTAG"),
        ]
        .into_iter()
        .filter(|(bit, _)| self.0 & bit != 0)
        .map(|(_, name)| name)
        .collect();
        if names.is_empty() {
            "unknown".to_string()
        } else {
            names.join(" and ")
        }
    }

    /// What the cause means for the operator.
    pub fn meaning(self) -> &'static str {
        if self.0 & Self::POWER_ON != 0 {
            "the board was powered up"
        } else if self.0 & Self::BROWN_OUT != 0 {
            "the board's supply dipped below the brown-out level: check the Mega's supply and that the servos have their own"
        } else if self.0 & Self::WATCHDOG != 0 {
            "the firmware's loop stopped and the AVR watchdog reset the board"
        } else if self.0 & Self::EXTERNAL != 0 {
            "the reset pin: opening the port (the adapter's DTR) or the reset button"
        } else if self.0 & Self::JTAG != 0 {
            "a JTAG reset"
        } else {
            "no reset flag: the bootloader cleared them before the firmware ran (the Mega 2560's stock stk500v2 bootloader does)"
        }
    }
}

impl std::fmt::Display for ResetCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.name(), self.meaning())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> FirmwareNumbers {
        FirmwareNumbers {
            serial_baud: 1_000_000.0,
            servo_refresh_hz: 50.0,
            servo_pulse_min_us: 500.0,
            servo_pulse_max_us: 2500.0,
            watchdog_ms: 100.0,
            imu_gyro_range_dps: 500.0,
            imu_accel_range_g: 4.0,
            imu_sample_rate_hz: 1000.0,
            imu_dlpf_hz: 44.0,
            rig_platform_height_m: 1.5,
        }
    }

    #[test]
    fn every_group_has_a_value_per_key() {
        let n = shipped();
        for g in KeyGroup::ALL {
            assert_eq!(n.values(g).len(), g.keys().len(), "{g:?}");
            assert_eq!(KeyGroup::ALL[g as usize], g);
        }
    }

    #[test]
    fn a_changed_key_changes_its_group_only() {
        let a = shipped();
        let mut b = a;
        b.imu_gyro_range_dps = 1000.0;
        assert_eq!(
            a.fingerprint().differing(&b.fingerprint()),
            [KeyGroup::ImuRanges]
        );
        let mut c = a;
        c.serial_baud = 500_000.0;
        c.rig_platform_height_m = 1.2;
        assert_eq!(
            a.fingerprint().differing(&c.fingerprint()),
            [KeyGroup::Serial, KeyGroup::Rig]
        );
        assert!(a.fingerprint().differing(&a.fingerprint()).is_empty());
        // Groups of one key with equal values still hash apart (the key's name is hashed).
        let mut d = a;
        d.servo_refresh_hz = 100.0;
        d.watchdog_ms = 100.0;
        assert_ne!(
            d.group_hash(KeyGroup::ServoPeriod),
            d.group_hash(KeyGroup::Watchdog)
        );
        assert_eq!(
            a.describe(KeyGroup::ImuRanges),
            "imu.gyro_range_dps = 500, imu.accel_range_g = 4"
        );
    }

    #[test]
    fn reset_causes_are_named() {
        assert_eq!(ResetCause(0x01).name(), "power-on");
        // At power-on the brown-out detector fires too: still a power-on.
        assert_eq!(ResetCause(0x05).name(), "power-on");
        assert!(!ResetCause(0x05).is_alarming());
        assert_eq!(ResetCause(0x04).name(), "brown-out");
        assert!(ResetCause(0x04).is_alarming());
        assert_eq!(ResetCause(0x0a).name(), "watchdog and external");
        assert!(ResetCause(0x08).is_alarming());
        assert_eq!(ResetCause(0x02).name(), "external");
        assert!(!ResetCause(0x02).is_alarming());
        assert_eq!(ResetCause(0).name(), "unknown");
        assert!(!ResetCause(0).is_alarming());
    }
}
