//! Slimdog's firmware (`firmware/`, C for the ATmega2560, built by this crate's build script with
//! avr-gcc) and an emulated ATmega2560 to run it: [`Avr`] wraps simavr through a small C shim
//! with what the robot's board wires to the microcontroller: the UART to the PC, the twelve servo
//! pins (every pulse's edges, cycle-exact), an MPU6050 on the I2C bus and an HX711 on two pins,
//! each answering from samples the caller gives; a test can hang the MPU6050 (it holds SDA low
//! and answers nothing) and reset the chip with given reset flags.
//!
//! The emulator and the firmware are optional at build time: without `gcc-avr`, `avr-libc` and
//! `libsimavr-dev` the crate builds, [`firmware_elf`] is `None` and [`Avr::load`] returns
//! [`AvrError::Unavailable`] saying what to install.
//!
//! [`firmware`] is how the firmware is built (its header from a robot description, the `make`
//! call, `avr-size`'s figures): one copy for the build script and `slimdog firmware`.

pub mod firmware;

use std::path::{Path, PathBuf};

/// The board's clock, Hz (an Arduino Mega 2560).
pub const CPU_HZ: u64 = 16_000_000;

/// Cycles a microsecond.
pub const CYCLES_PER_US: u64 = CPU_HZ / 1_000_000;

/// Servo channels.
pub const SERVO_COUNT: usize = 12;

/// The MPU6050's register file size.
pub const MPU_REGISTERS: usize = 128;

/// Why the emulator could not do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum AvrError {
    /// This build has no emulator.
    #[error(
        "slimdog-sim-avr was built without the AVR emulator ({reason}); install gcc-avr avr-libc libsimavr-dev and rebuild"
    )]
    Unavailable {
        /// What the build was missing.
        reason: String,
    },
    /// simavr could not load the firmware.
    #[error("{path}: {message}")]
    Load {
        /// The ELF file.
        path: PathBuf,
        /// simavr's complaint.
        message: String,
    },
    /// The emulated core stopped (crashed, or the firmware ended).
    #[error("the emulated ATmega2560 stopped (simavr state {state}) at cycle {cycle}")]
    Stopped {
        /// simavr's state code.
        state: i32,
        /// The cycle it stopped at.
        cycle: u64,
    },
}

/// What the build was missing, if anything.
pub fn missing() -> Option<&'static str> {
    let why = env!("SLIMDOG_AVR_MISSING");
    (!why.is_empty()).then_some(why)
}

/// The firmware ELF this build made, if it had avr-gcc.
pub fn firmware_elf() -> Option<&'static Path> {
    #[cfg(slimdog_firmware)]
    {
        Some(Path::new(env!("SLIMDOG_FIRMWARE_ELF")))
    }
    #[cfg(not(slimdog_firmware))]
    {
        None
    }
}

/// The robot description this build's firmware was built for (`config/slimdog.toml`, or
/// `SLIMDOG_FIRMWARE_ROBOT` at build time): the robot numbers its HelloAck's fingerprint names.
pub fn firmware_robot() -> &'static Path {
    Path::new(env!("SLIMDOG_FIRMWARE_ROBOT_FILE"))
}

/// Whether this build has the emulator.
pub const fn emulator_built() -> bool {
    cfg!(slimdog_simavr)
}

/// A byte the firmware sent, with the cycle at which it wrote it to the UART's data register.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub struct TimedByte {
    /// The byte.
    pub byte: u8,
    /// The cycle of the write.
    pub cycle: u64,
}

/// One pulse seen on a servo pin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub struct Pulse {
    /// Servo channel 0..11.
    pub channel: u32,
    /// The cycle of the rising edge.
    pub rise_cycle: u64,
    /// Cycles from the rising to the falling edge.
    pub width_cycles: u64,
}

/// What the firmware did by hand on the I2C lines (SCL on PD0, SDA on PD1) while its TWI unit
/// was off: the bus recovery.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct I2cRecovery {
    /// SCL clocks (rising edges with SDA released).
    pub clocks: u64,
    /// Times it pulled SDA low (the start of a STOP): one a recovery.
    pub sda_pulls: u64,
    /// STOP conditions on the bus (SDA rising while SCL is high): none while a slave holds SDA
    /// low.
    pub stops: u64,
}

impl Pulse {
    /// The width, µs.
    pub fn width_us(&self) -> f64 {
        self.width_cycles as f64 / CYCLES_PER_US as f64
    }
}

#[cfg(slimdog_simavr)]
mod ffi {
    use super::{Pulse, TimedByte};
    use std::ffi::c_char;

    #[repr(C)]
    pub struct Sd {
        _private: [u8; 0],
    }

    unsafe extern "C" {
        pub fn sd_new(
            elf: *const c_char,
            frequency: u32,
            err: *mut c_char,
            err_len: usize,
        ) -> *mut Sd;
        pub fn sd_free(s: *mut Sd);
        pub fn sd_cycle(s: *const Sd) -> u64;
        pub fn sd_run_until(s: *mut Sd, until: u64) -> i32;
        pub fn sd_uart_push(s: *mut Sd, bytes: *const u8, n: usize) -> usize;
        pub fn sd_uart_queued(s: *const Sd) -> usize;
        pub fn sd_uart_take(s: *mut Sd, out: *mut TimedByte, cap: usize) -> usize;
        pub fn sd_rx_take(s: *mut Sd, out: *mut u64, cap: usize) -> usize;
        pub fn sd_pulses_take(s: *mut Sd, out: *mut Pulse, cap: usize) -> usize;
        pub fn sd_servo_levels(s: *const Sd) -> u32;
        pub fn sd_imu_sample(s: *mut Sd, accel: *const i16, gyro: *const i16);
        pub fn sd_mpu_registers(s: *const Sd, out: *mut u8);
        pub fn sd_mpu_reads(s: *const Sd) -> u64;
        pub fn sd_gauge_sample(s: *mut Sd, counts: i32);
        pub fn sd_gauge_reads(s: *const Sd) -> u64;
        pub fn sd_gauge_max_sck_high_cycles(s: *const Sd) -> u64;
        pub fn sd_mpu_hang(s: *mut Sd, clocks: u32);
        pub fn sd_mpu_hung(s: *const Sd) -> i32;
        pub fn sd_i2c_recovery(
            s: *const Sd,
            clocks: *mut u64,
            sda_pulls: *mut u64,
            stops: *mut u64,
        );
        pub fn sd_reset(s: *mut Sd, mcusr: u8);
    }
}

/// An emulated ATmega2560 at 16 MHz running a firmware ELF, with Slimdog's board around it.
///
/// Time moves only in [`Avr::run_until`]; everything the firmware sends or drives meanwhile is
/// queued with its cycle and drained by the `take_*` methods.
#[derive(Debug)]
pub struct Avr {
    #[cfg(slimdog_simavr)]
    sd: std::ptr::NonNull<ffi::Sd>,
    #[cfg(not(slimdog_simavr))]
    _none: (),
}

// The simulator state is owned by this value alone and used from one thread at a time.
#[cfg(slimdog_simavr)]
unsafe impl Send for Avr {}

#[cfg(slimdog_simavr)]
impl Drop for Avr {
    fn drop(&mut self) {
        // SAFETY: `sd` came from `sd_new` and is freed once, here.
        unsafe { ffi::sd_free(self.sd.as_ptr()) }
    }
}

#[cfg(slimdog_simavr)]
impl Avr {
    /// Load `elf` into a fresh ATmega2560 (reset state, cycle 0).
    pub fn load(elf: &Path) -> Result<Self, AvrError> {
        let load_err = |message: String| AvrError::Load {
            path: elf.to_path_buf(),
            message,
        };
        if !elf.is_file() {
            return Err(load_err("no such firmware file".to_string()));
        }
        let c_path = std::ffi::CString::new(elf.as_os_str().as_encoded_bytes())
            .map_err(|_| load_err("the path has a NUL byte".to_string()))?;
        let mut err = [0 as std::ffi::c_char; 256];
        // SAFETY: the path is NUL-terminated, the error buffer's length is passed.
        let p = unsafe { ffi::sd_new(c_path.as_ptr(), CPU_HZ as u32, err.as_mut_ptr(), err.len()) };
        match std::ptr::NonNull::new(p) {
            Some(sd) => Ok(Self { sd }),
            None => {
                // SAFETY: sd_new wrote a NUL-terminated message (snprintf) into `err`.
                let msg = unsafe { std::ffi::CStr::from_ptr(err.as_ptr()) };
                Err(load_err(msg.to_string_lossy().into_owned()))
            }
        }
    }

    /// The cycle counter.
    pub fn cycle(&self) -> u64 {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_cycle(self.sd.as_ptr()) }
    }

    /// Run until the cycle counter reaches `cycle` (an instruction may end a few cycles past it).
    pub fn run_until(&mut self, cycle: u64) -> Result<(), AvrError> {
        // SAFETY: `sd` is live.
        let state = unsafe { ffi::sd_run_until(self.sd.as_ptr(), cycle) };
        if state == 0 {
            Ok(())
        } else {
            Err(AvrError::Stopped {
                state,
                cycle: self.cycle(),
            })
        }
    }

    /// Queue bytes for the UART receiver (delivered at the programmed baud rate); returns how
    /// many were taken (all, unless 8 KiB are already waiting).
    pub fn uart_write(&mut self, bytes: &[u8]) -> usize {
        // SAFETY: pointer and length of a live slice.
        unsafe { ffi::sd_uart_push(self.sd.as_ptr(), bytes.as_ptr(), bytes.len()) }
    }

    /// Bytes queued for the receiver and not yet handed to the UART.
    pub fn uart_queued(&self) -> usize {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_uart_queued(self.sd.as_ptr()) }
    }

    /// Append the bytes the firmware sent since the last call.
    pub fn take_uart(&mut self, out: &mut Vec<TimedByte>) {
        let mut buf = [TimedByte { byte: 0, cycle: 0 }; 256];
        loop {
            // SAFETY: the buffer's pointer and capacity.
            let n = unsafe { ffi::sd_uart_take(self.sd.as_ptr(), buf.as_mut_ptr(), buf.len()) };
            out.extend_from_slice(&buf[..n]);
            if n < buf.len() {
                return;
            }
        }
    }

    /// Append the cycles at which received bytes completed (the receive interrupt went pending).
    pub fn take_rx_cycles(&mut self, out: &mut Vec<u64>) {
        let mut buf = [0u64; 256];
        loop {
            // SAFETY: the buffer's pointer and capacity.
            let n = unsafe { ffi::sd_rx_take(self.sd.as_ptr(), buf.as_mut_ptr(), buf.len()) };
            out.extend_from_slice(&buf[..n]);
            if n < buf.len() {
                return;
            }
        }
    }

    /// Append the servo pulses that ended since the last call.
    pub fn take_pulses(&mut self, out: &mut Vec<Pulse>) {
        let mut buf = [Pulse {
            channel: 0,
            rise_cycle: 0,
            width_cycles: 0,
        }; 64];
        loop {
            // SAFETY: the buffer's pointer and capacity.
            let n = unsafe { ffi::sd_pulses_take(self.sd.as_ptr(), buf.as_mut_ptr(), buf.len()) };
            out.extend_from_slice(&buf[..n]);
            if n < buf.len() {
                return;
            }
        }
    }

    /// Which servo pins are high now (bit c for channel c).
    pub fn servo_levels(&self) -> u16 {
        // SAFETY: `sd` is live.
        (unsafe { ffi::sd_servo_levels(self.sd.as_ptr()) }) as u16
    }

    /// A new MPU6050 sample (raw counts), visible to the next burst read once the bus is idle.
    pub fn imu_sample(&mut self, accel_raw: [i16; 3], gyro_raw: [i16; 3]) {
        // SAFETY: two arrays of three.
        unsafe { ffi::sd_imu_sample(self.sd.as_ptr(), accel_raw.as_ptr(), gyro_raw.as_ptr()) }
    }

    /// The MPU6050 model's registers (what the firmware configured).
    pub fn mpu_registers(&self) -> [u8; MPU_REGISTERS] {
        let mut r = [0u8; MPU_REGISTERS];
        // SAFETY: 128 bytes.
        unsafe { ffi::sd_mpu_registers(self.sd.as_ptr(), r.as_mut_ptr()) };
        r
    }

    /// Burst reads of the MPU6050's data registers so far.
    pub fn imu_reads(&self) -> u64 {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_mpu_reads(self.sd.as_ptr()) }
    }

    /// A finished HX711 conversion (24-bit signed counts): DOUT goes low for the firmware.
    pub fn gauge_sample(&mut self, counts: i32) {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_gauge_sample(self.sd.as_ptr(), counts) }
    }

    /// HX711 read-outs completed (25 clock pulses each).
    pub fn gauge_reads(&self) -> u64 {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_gauge_reads(self.sd.as_ptr()) }
    }

    /// The longest PD_SCK high time so far, cycles (the HX711 powers down past 60 µs).
    pub fn gauge_max_sck_high_cycles(&self) -> u64 {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_gauge_max_sck_high_cycles(self.sd.as_ptr()) }
    }

    /// Hang the MPU6050 as a chip glitched in the middle of a byte: it holds SDA low and
    /// answers nothing (no TWI step completes), and its registers are back at their power-up
    /// values. It lets go after `release_after_clocks` SCL clocks of the firmware's bus
    /// recovery, or with `None` only at [`Avr::mpu_release`].
    pub fn mpu_hang(&mut self, release_after_clocks: Option<u32>) {
        let clocks = release_after_clocks.map_or(u32::MAX, |n| n.clamp(1, u32::MAX - 1));
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_mpu_hang(self.sd.as_ptr(), clocks) }
    }

    /// The MPU6050 lets SDA go and answers again.
    pub fn mpu_release(&mut self) {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_mpu_hang(self.sd.as_ptr(), 0) }
    }

    /// Whether the MPU6050 is hung.
    pub fn mpu_hung(&self) -> bool {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_mpu_hung(self.sd.as_ptr()) != 0 }
    }

    /// The clocks and STOPs the firmware made by hand on the I2C lines so far.
    pub fn i2c_recovery(&self) -> I2cRecovery {
        let mut r = I2cRecovery::default();
        // SAFETY: `sd` is live; three u64s to write.
        unsafe {
            ffi::sd_i2c_recovery(
                self.sd.as_ptr(),
                &mut r.clocks,
                &mut r.sda_pulls,
                &mut r.stops,
            )
        };
        r
    }

    /// Reset the chip (registers, I/O, the program counter; SRAM kept, as on the chip) with
    /// the MCUSR flags `mcusr` (`slimdog_protocol::identity::ResetCause`'s bits), as an
    /// external reset or a brown-out would leave them. The firmware starts again.
    pub fn reset(&mut self, mcusr: u8) {
        // SAFETY: `sd` is live.
        unsafe { ffi::sd_reset(self.sd.as_ptr(), mcusr) }
    }
}

#[cfg(not(slimdog_simavr))]
impl Avr {
    /// Load `elf`: this build has no emulator, so always [`AvrError::Unavailable`].
    pub fn load(_elf: &Path) -> Result<Self, AvrError> {
        Err(AvrError::Unavailable {
            reason: missing().unwrap_or("no simavr").to_string(),
        })
    }

    /// The cycle counter.
    pub fn cycle(&self) -> u64 {
        0
    }

    /// Run until `cycle` (never reached: no [`Avr`] exists in this build).
    pub fn run_until(&mut self, _cycle: u64) -> Result<(), AvrError> {
        Ok(())
    }

    /// Queue bytes for the receiver.
    pub fn uart_write(&mut self, _bytes: &[u8]) -> usize {
        0
    }

    /// Bytes queued for the receiver.
    pub fn uart_queued(&self) -> usize {
        0
    }

    /// Bytes the firmware sent.
    pub fn take_uart(&mut self, _out: &mut Vec<TimedByte>) {}

    /// Receive completions.
    pub fn take_rx_cycles(&mut self, _out: &mut Vec<u64>) {}

    /// Servo pulses.
    pub fn take_pulses(&mut self, _out: &mut Vec<Pulse>) {}

    /// Servo pin levels.
    pub fn servo_levels(&self) -> u16 {
        0
    }

    /// A new MPU6050 sample.
    pub fn imu_sample(&mut self, _accel_raw: [i16; 3], _gyro_raw: [i16; 3]) {}

    /// The MPU6050 model's registers.
    pub fn mpu_registers(&self) -> [u8; MPU_REGISTERS] {
        [0; MPU_REGISTERS]
    }

    /// Burst reads of the MPU6050.
    pub fn imu_reads(&self) -> u64 {
        0
    }

    /// A finished HX711 conversion.
    pub fn gauge_sample(&mut self, _counts: i32) {}

    /// HX711 read-outs.
    pub fn gauge_reads(&self) -> u64 {
        0
    }

    /// The longest PD_SCK high time.
    pub fn gauge_max_sck_high_cycles(&self) -> u64 {
        0
    }

    /// Hang the MPU6050.
    pub fn mpu_hang(&mut self, _release_after_clocks: Option<u32>) {}

    /// Release the MPU6050.
    pub fn mpu_release(&mut self) {}

    /// Whether the MPU6050 is hung.
    pub fn mpu_hung(&self) -> bool {
        false
    }

    /// The bus recovery's clocks and STOPs.
    pub fn i2c_recovery(&self) -> I2cRecovery {
        I2cRecovery::default()
    }

    /// Reset the chip.
    pub fn reset(&mut self, _mcusr: u8) {}
}
