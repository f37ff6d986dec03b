//! The robot numbers the firmware compiles in, as this description gives them: what the
//! firmware's fingerprint (`slimdog_protocol::identity`) is computed from, by the simulator's
//! device model (its HelloAck) and by the controller (to check the device's).

use slimdog_protocol::identity::FirmwareNumbers;

use crate::RobotConfig;

impl RobotConfig {
    /// The numbers of the keys `config.h` is generated from (firmware/README.md lists them).
    pub fn firmware_numbers(&self) -> FirmwareNumbers {
        FirmwareNumbers {
            serial_baud: f64::from(self.serial.baud),
            servo_refresh_hz: self.servo_model.refresh_hz,
            servo_pulse_min_us: self.servo_model.pulse_min_us,
            servo_pulse_max_us: self.servo_model.pulse_max_us,
            watchdog_ms: self.sim.watchdog_ms,
            imu_gyro_range_dps: self.imu.gyro_range_dps,
            imu_accel_range_g: self.imu.accel_range_g,
            imu_sample_rate_hz: self.imu.sample_rate_hz,
            imu_dlpf_hz: self.imu.dlpf_hz,
            rig_platform_height_m: self.rig.platform_height_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use slimdog_protocol::identity::{KeyGroup, RobotFingerprint};

    use crate::RobotConfig;

    /// The shipped robot's fingerprint, as docs/PROTOCOL.md gives it: a firmware built for
    /// config/slimdog.toml sends these hashes. A change here is a change of the hash (every
    /// flashed firmware would be refused) or of the shipped numbers (reflash).
    #[test]
    fn the_shipped_robot_has_the_documented_fingerprint() {
        let robot = RobotConfig::embedded_default().expect("the shipped robot");
        let fp = robot.firmware_numbers().fingerprint();
        assert_eq!(
            fp,
            RobotFingerprint([0x20c8, 0x947e, 0x3d49, 0x63f6, 0x75b0, 0xd0dc, 0x8b66]),
            "{fp:04x?}"
        );
        let mut other = robot.clone();
        other.imu.gyro_range_dps = 1000.0;
        assert_eq!(
            other.firmware_numbers().fingerprint().differing(&fp),
            [KeyGroup::ImuRanges]
        );
    }
}
