//! The header's sections for each table of the robot description (see [`super::header`]):
//! each reads its numbers, refuses those the firmware cannot carry out, and writes its lines.
//! A part of `firmware.rs`, and like it included by `build.rs` by path: it needs nothing but
//! `std`, `toml` and its parent.

use std::fmt::Write as _;
use std::path::Path;

use super::{F_CPU_HZ, HeaderError, choice, number, refuse};

/// `[serial] baud` and the UART's divisor for it (with U2X).
pub(super) struct Serial {
    /// The baud rate asked for.
    pub(super) baud: f64,
    /// The divisor, UBRR.
    pub(super) ubrr: f64,
    /// The baud rate UBRR gives at 16 MHz.
    pub(super) actual: f64,
}

impl Serial {
    /// `[serial] baud` from the description, refused where the UART cannot reach it within 2 %.
    pub(super) fn read(t: &toml::Table, file: &Path) -> Result<Self, HeaderError> {
        let baud = number(t, file, "serial", "baud")?;
        let ubrr = (F_CPU_HZ / (8.0 * baud)).round() - 1.0;
        if !(0.0..=4095.0).contains(&ubrr) {
            return Err(refuse(
                file,
                "serial",
                "baud",
                baud,
                "a rate the U2X UART reaches at 16 MHz (1953..2000000)",
            ));
        }
        let actual = F_CPU_HZ / (8.0 * (ubrr + 1.0));
        if ((actual - baud) / baud).abs() > 0.02 {
            return Err(refuse(
                file,
                "serial",
                "baud",
                baud,
                "at most 2 % baud error at 16 MHz with U2X (16e6 / (8 (UBRR + 1)))",
            ));
        }
        Ok(Serial { baud, ubrr, actual })
    }

    /// Its lines of the header: `CFG_UBRR`.
    pub(super) fn write(&self, h: &mut String) {
        let Serial { baud, ubrr, actual } = self;
        let _ = writeln!(
            h,
            "/* [serial] baud = {baud}: UBRR with U2X ({actual} baud at 16 MHz) */"
        );
        let _ = writeln!(h, "#define CFG_UBRR {}u", *ubrr as u32);
    }
}

/// `[servo_model] refresh_hz`, `pulse_min_us`, `pulse_max_us` and the timer ticks a period.
pub(super) struct Servo {
    /// The servo refresh rate, Hz.
    pub(super) refresh: f64,
    /// The shortest pulse, µs.
    pub(super) pmin: f64,
    /// The longest pulse, µs.
    pub(super) pmax: f64,
    /// Timer ticks of 0.5 µs a servo period.
    pub(super) ticks: f64,
}

impl Servo {
    /// The servo numbers from the description, refused where the firmware's timer cannot
    /// carry them out.
    pub(super) fn read(t: &toml::Table, file: &Path) -> Result<Self, HeaderError> {
        let refresh = number(t, file, "servo_model", "refresh_hz")?;
        let pmin = number(t, file, "servo_model", "pulse_min_us")?;
        let pmax = number(t, file, "servo_model", "pulse_max_us")?;
        if pmin.fract() != 0.0 || pmin < 1.0 {
            return Err(refuse(
                file,
                "servo_model",
                "pulse_min_us",
                pmin,
                "a whole number of µs, at least 1",
            ));
        }
        if pmax.fract() != 0.0 || pmax <= pmin {
            return Err(refuse(
                file,
                "servo_model",
                "pulse_max_us",
                pmax,
                "a whole number of µs above pulse_min_us",
            ));
        }
        // Timer ticks of 0.5 µs a servo period.
        let ticks = 2.0e6 / refresh;
        if (ticks - ticks.round()).abs() > 1e-6
            || ticks.round() % 2.0 != 0.0
            || ticks > 65536.0
            || ticks < 2.0 * pmax + 1024.0
        {
            return Err(refuse(
                file,
                "servo_model",
                "refresh_hz",
                refresh,
                "a period of an even number of 0.5 µs timer ticks, at most 32.768 ms and 0.5 ms longer than pulse_max_us (e.g. 50)",
            ));
        }
        Ok(Servo {
            refresh,
            pmin,
            pmax,
            ticks,
        })
    }

    /// Its lines of the header: the period and the clamp.
    pub(super) fn write(&self, h: &mut String) {
        let Servo {
            refresh,
            pmin,
            pmax,
            ticks,
        } = self;
        let _ = writeln!(
            h,
            "/* [servo_model] refresh_hz = {refresh}: 0.5 us timer ticks a servo period */"
        );
        let _ = writeln!(
            h,
            "#define CFG_SERVO_PERIOD_TICKS {}u",
            ticks.round() as u32
        );
        let _ = writeln!(
            h,
            "/* [servo_model] pulse_min_us, pulse_max_us: the clamp */"
        );
        let _ = writeln!(h, "#define CFG_PULSE_MIN_US {}u", *pmin as u32);
        let _ = writeln!(h, "#define CFG_PULSE_MAX_US {}u", *pmax as u32);
    }
}

/// `[sim] watchdog_ms`, the command watchdog.
pub(super) struct Watchdog {
    /// As written, ms.
    pub(super) ms: f64,
    /// In µs, as the firmware counts it.
    pub(super) us: f64,
}

impl Watchdog {
    /// `[sim] watchdog_ms` from the description, refused unless a whole number of µs, at
    /// least 1 ms.
    pub(super) fn read(t: &toml::Table, file: &Path) -> Result<Self, HeaderError> {
        let ms = number(t, file, "sim", "watchdog_ms")?;
        let us = ms * 1000.0;
        if us.fract() != 0.0 || us < 1000.0 {
            return Err(refuse(
                file,
                "sim",
                "watchdog_ms",
                ms,
                "a whole number of µs, at least 1 ms",
            ));
        }
        Ok(Watchdog { ms, us })
    }

    /// Its lines of the header: `CFG_WATCHDOG_US`.
    pub(super) fn write(&self, h: &mut String) {
        let _ = writeln!(
            h,
            "/* [sim] watchdog_ms = {}: the command watchdog, us */",
            self.ms
        );
        let _ = writeln!(h, "#define CFG_WATCHDOG_US {}UL", self.us as u32);
    }
}

/// `[imu]`'s numbers and the MPU6050 register values for them.
pub(super) struct Imu {
    /// `gyro_range_dps`.
    pub(super) gyro: f64,
    /// Its FS_SEL.
    pub(super) gyro_fs: usize,
    /// `accel_range_g`.
    pub(super) accel: f64,
    /// Its AFS_SEL.
    pub(super) accel_fs: usize,
    /// `dlpf_hz`.
    pub(super) dlpf: f64,
    /// Its DLPF_CFG.
    pub(super) dlpf_cfg: usize,
    /// `sample_rate_hz`.
    pub(super) rate: f64,
    /// Its SMPLRT_DIV (a whole number).
    pub(super) div: f64,
}

impl Imu {
    /// The IMU's numbers from the description, refused where the MPU6050 has no register
    /// value for them.
    pub(super) fn read(t: &toml::Table, file: &Path) -> Result<Self, HeaderError> {
        let gyro = number(t, file, "imu", "gyro_range_dps")?;
        let gyro_fs = choice(
            file,
            "imu",
            "gyro_range_dps",
            gyro,
            &[250.0, 500.0, 1000.0, 2000.0],
        )?;
        let accel = number(t, file, "imu", "accel_range_g")?;
        let accel_fs = choice(file, "imu", "accel_range_g", accel, &[2.0, 4.0, 8.0, 16.0])?;
        let dlpf = number(t, file, "imu", "dlpf_hz")?;
        let dlpf_cfg = choice(
            file,
            "imu",
            "dlpf_hz",
            dlpf,
            &[260.0, 184.0, 94.0, 44.0, 21.0, 10.0, 5.0],
        )?;
        let rate = number(t, file, "imu", "sample_rate_hz")?;
        // With the low-pass filter on (DLPF_CFG 1..6) the gyro's output rate is 1 kHz; at 0, 8 kHz.
        let base = if dlpf_cfg == 0 { 8000.0 } else { 1000.0 };
        let div = base / rate - 1.0;
        if (div - div.round()).abs() > 1e-9 || !(0.0..=255.0).contains(&div) {
            return Err(refuse(
                file,
                "imu",
                "sample_rate_hz",
                rate,
                &format!("{base} Hz / (1 + SMPLRT_DIV), SMPLRT_DIV 0..255"),
            ));
        }
        Ok(Imu {
            gyro,
            gyro_fs,
            accel,
            accel_fs,
            dlpf,
            dlpf_cfg,
            rate,
            div,
        })
    }

    /// Its lines of the header: the MPU6050's register values.
    pub(super) fn write(&self, h: &mut String) {
        let Imu {
            gyro,
            gyro_fs,
            accel,
            accel_fs,
            dlpf,
            dlpf_cfg,
            rate,
            div,
        } = self;
        let _ = writeln!(
            h,
            "/* [imu] sample_rate_hz = {rate}, dlpf_hz = {dlpf}, gyro_range_dps = {gyro}, accel_range_g = {accel} */"
        );
        let _ = writeln!(h, "#define CFG_MPU_SMPLRT_DIV {}u", div.round() as u32);
        let _ = writeln!(h, "#define CFG_MPU_DLPF_CFG {dlpf_cfg}u");
        let _ = writeln!(h, "#define CFG_MPU_GYRO_FS_SEL {gyro_fs}u");
        let _ = writeln!(h, "#define CFG_MPU_ACCEL_AFS_SEL {accel_fs}u");
    }
}

/// `[gauge] sample_rate_hz`, refused unless 10 or 80: it gives no line of the header.
pub(super) fn check_gauge(t: &toml::Table, file: &Path) -> Result<(), HeaderError> {
    let gauge_rate = number(t, file, "gauge", "sample_rate_hz")?;
    // The HX711's RATE pin (10 or 80 samples/s) is wired on its board, not set by the firmware.
    choice(file, "gauge", "sample_rate_hz", gauge_rate, &[10.0, 80.0])?;
    Ok(())
}

/// `[rig] platform_height_m`, in whole mm for the firmware.
pub(super) struct Rig {
    /// As written, m.
    pub(super) platform: f64,
    /// Rounded up to whole mm.
    pub(super) platform_mm: f64,
}

impl Rig {
    /// `[rig] platform_height_m` from the description, refused outside 1 mm .. 65.5 m.
    pub(super) fn read(t: &toml::Table, file: &Path) -> Result<Self, HeaderError> {
        let platform = number(t, file, "rig", "platform_height_m")?;
        let platform_mm = (platform * 1000.0 - 1e-9).ceil();
        if !(1.0..65535.0).contains(&platform_mm) {
            return Err(refuse(
                file,
                "rig",
                "platform_height_m",
                platform,
                "1 mm .. 65.5 m",
            ));
        }
        Ok(Rig {
            platform,
            platform_mm,
        })
    }

    /// Its lines of the header: `CFG_PLATFORM_HEIGHT_MM`.
    pub(super) fn write(&self, h: &mut String) {
        let _ = writeln!(
            h,
            "/* [rig] platform_height_m = {}: SetSupport heights at or above are refused */",
            self.platform
        );
        let _ = writeln!(
            h,
            "#define CFG_PLATFORM_HEIGHT_MM {}u",
            self.platform_mm as u32
        );
    }
}
