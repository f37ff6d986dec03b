//! The sensor checks of a trial, as a pure state machine fed with each sensor frame's device
//! time, flags and gauge reading: an IMU or a gauge that stops giving new samples, a gauge whose
//! raw value does not move (a live load cell always shows noise), one at the end of its ADC's
//! range, one that reads nothing while the rope is known to carry the robot, and a trot with too
//! few gauge samples. Each failure is a [`TrialEnd`] of its own with the figures that show it
//! ([`SensorFault`]); the runtime ends the trial unscored and stops the run.

use slimdog_config::{HX711_MAX_COUNTS, RobotConfig};
use slimdog_protocol::shm::{TrialEnd, TrialPhase};
use slimdog_protocol::wire::{SENSOR_FLAG_GAUGE_NEW, SENSOR_FLAG_IMU_FAULT, SENSOR_FLAG_IMU_NEW};

use crate::clock::Micros;

/// The limits of the checks (`[checks]` of the robot description).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorLimits {
    /// Device time without a new IMU sample that is a silent IMU, µs.
    pub imu_stale_us: Micros,
    /// Device time without a new gauge sample that is a silent gauge, µs.
    pub gauge_stale_us: Micros,
    /// The least share of a trot's expected gauge samples.
    pub gauge_min_sample_share: f64,
    /// Samples in a row with one raw value that are a stuck gauge.
    pub gauge_stuck_samples: u32,
    /// Samples in a row at the ADC's end that are a saturated gauge.
    pub gauge_saturated_samples: u32,
    /// The dead-gauge check runs when the settle's expected load is at least this, N.
    pub gauge_dead_min_load_n: f64,
    /// A settle whose mean reading is below this share of its expected load is a dead gauge.
    pub gauge_dead_share: f64,
    /// The gauge's sample rate, Hz (the trot's expected samples).
    pub gauge_rate_hz: f64,
}

impl SensorLimits {
    /// From the robot description.
    pub fn new(robot: &RobotConfig) -> Self {
        let k = &robot.checks;
        let us = |s: f64| (s * 1e6).round() as Micros;
        Self {
            imu_stale_us: us(k.imu_stale_s),
            gauge_stale_us: us(k.gauge_stale_s),
            gauge_min_sample_share: k.gauge_min_sample_share,
            gauge_stuck_samples: k.gauge_stuck_samples,
            gauge_saturated_samples: k.gauge_saturated_samples,
            gauge_dead_min_load_n: k.gauge_dead_min_load_n,
            gauge_dead_share: k.gauge_dead_share,
            gauge_rate_hz: robot.gauge.sample_rate_hz,
        }
    }
}

/// A failed sensor: which check, and what it saw against what it expected (units by check:
/// seconds of silence, samples, N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFault {
    /// The trial's end reason.
    pub end: TrialEnd,
    /// What was seen.
    pub observed: f64,
    /// What was expected (a limit, or the load the rope should carry).
    pub expected: f64,
    /// The device flagged its IMU's I²C bus as failing.
    pub imu_bus_fault: bool,
}

impl SensorFault {
    /// What failed and what the operator should check, in words.
    pub fn explain(&self) -> String {
        let (o, e) = (self.observed, self.expected);
        match self.end {
            TrialEnd::ImuSilent if self.imu_bus_fault => format!(
                "the IMU gave no new sample for {o:.3} s (limit {e:.3} s, checks.imu_stale_s) and the device reports its I²C reads timing out: check the MPU6050's SDA/SCL wires to the Mega's pins 20/21, its 3.3-5 V supply and ground"
            ),
            TrialEnd::ImuSilent => format!(
                "the IMU gave no new sample for {o:.3} s (limit {e:.3} s, checks.imu_stale_s): check the MPU6050's wiring (SDA/SCL to the Mega's pins 20/21, supply, ground) and that the firmware is the one `slimdog firmware flash` builds"
            ),
            TrialEnd::GaugeSilent => format!(
                "the gauge gave {o:.0} new samples where {e:.0} were expected (checks.gauge_stale_s, checks.gauge_min_sample_share): check the HX711's DOUT and SCK wires and its supply, and that its RATE pin selects gauge.sample_rate_hz"
            ),
            TrialEnd::GaugeStuck => format!(
                "the gauge's raw reading did not change for {o:.0} samples (limit {e:.0}, checks.gauge_stuck_samples); a live load cell always shows noise: check the load cell's four wires to the HX711 (E+, E-, A+, A-) and the amplifier's supply"
            ),
            TrialEnd::GaugeDead => format!(
                "the gauge read {o:.1} N while standing on the rope should load it with about {e:.1} N: check that the load cell is in the rope's line (the hook hangs from it), its wires to the HX711, and the tare and scale (`slimdog calibrate`)"
            ),
            TrialEnd::GaugeSaturated => format!(
                "the gauge read the end of its ADC's range for {o:.0} samples (limit {e:.0}, checks.gauge_saturated_samples): a broken bridge wire drives the HX711's input past its range; check the load cell's wires"
            ),
            other => format!("a sensor check failed ({})", other.name()),
        }
    }
}

/// The checks' state over one trial.
#[derive(Debug, Clone)]
pub struct SensorWatch {
    limits: SensorLimits,
    active: bool,
    last_imu_us: Micros,
    last_gauge_us: Micros,
    imu_bus_fault: bool,
    last_raw: Option<i32>,
    same_raw: u32,
    saturated: u32,
    expected_settle_load_n: f64,
    settle_sum_n: f64,
    settle_samples: u32,
    settle_checked: bool,
    trot_samples: u32,
}

impl SensorWatch {
    /// Checks with these limits, idle until a trial starts.
    pub fn new(limits: SensorLimits) -> Self {
        Self {
            limits,
            active: false,
            last_imu_us: 0,
            last_gauge_us: 0,
            imu_bus_fault: false,
            last_raw: None,
            same_raw: 0,
            saturated: 0,
            expected_settle_load_n: 0.0,
            settle_sum_n: 0.0,
            settle_samples: 0,
            settle_checked: false,
            trot_samples: 0,
        }
    }

    /// A trial starts at device time `now_us`; standing in its settle, the rope should carry
    /// `expected_settle_load_n` (0: slack, or no rope).
    pub fn start_trial(&mut self, now_us: Micros, expected_settle_load_n: f64) {
        *self = Self {
            active: true,
            last_imu_us: now_us,
            last_gauge_us: now_us,
            expected_settle_load_n,
            ..Self::new(self.limits)
        };
    }

    /// The trial is over (or cut short): no more checks until the next one.
    pub fn stop(&mut self) {
        self.active = false;
    }

    fn fault(&self, end: TrialEnd, observed: f64, expected: f64) -> Option<SensorFault> {
        Some(SensorFault {
            end,
            observed,
            expected,
            imu_bus_fault: self.imu_bus_fault,
        })
    }

    /// One sensor frame of device time `now_us` in trial phase `phase`, its flags, its raw
    /// gauge reading and that reading in N. A failure, if this frame shows one.
    pub fn on_frame(
        &mut self,
        now_us: Micros,
        phase: TrialPhase,
        flags: u8,
        gauge_raw: i32,
        gauge_n: f64,
    ) -> Option<SensorFault> {
        if !self.active {
            return None;
        }
        if flags & SENSOR_FLAG_IMU_FAULT != 0 {
            self.imu_bus_fault = true;
        }
        if flags & SENSOR_FLAG_IMU_NEW != 0 {
            self.last_imu_us = now_us;
        }
        if flags & SENSOR_FLAG_GAUGE_NEW != 0 {
            self.last_gauge_us = now_us;
            if let Some(f) = self.on_gauge(phase, gauge_raw, gauge_n) {
                return Some(f);
            }
        }
        if phase != TrialPhase::Settle
            && !self.settle_checked
            && let Some(f) = self.settle_ended()
        {
            return Some(f);
        }
        self.check_time(now_us)
    }

    fn on_gauge(&mut self, phase: TrialPhase, raw: i32, n: f64) -> Option<SensorFault> {
        let l = self.limits;
        self.same_raw = match self.last_raw {
            Some(last) if last == raw => self.same_raw + 1,
            _ => 1,
        };
        self.last_raw = Some(raw);
        if self.same_raw >= l.gauge_stuck_samples {
            return self.fault(
                TrialEnd::GaugeStuck,
                f64::from(self.same_raw),
                f64::from(l.gauge_stuck_samples),
            );
        }
        let end = f64::from(raw) >= HX711_MAX_COUNTS || f64::from(raw) <= -HX711_MAX_COUNTS - 1.0;
        self.saturated = if end { self.saturated + 1 } else { 0 };
        if self.saturated >= l.gauge_saturated_samples {
            return self.fault(
                TrialEnd::GaugeSaturated,
                f64::from(self.saturated),
                f64::from(l.gauge_saturated_samples),
            );
        }
        match phase {
            TrialPhase::Settle => {
                self.settle_sum_n += n;
                self.settle_samples += 1;
            }
            TrialPhase::Trot => self.trot_samples += 1,
            _ => {}
        }
        None
    }

    /// The settle is over: did the gauge see the rope's load?
    fn settle_ended(&mut self) -> Option<SensorFault> {
        self.settle_checked = true;
        let l = self.limits;
        let expected = self.expected_settle_load_n;
        if expected < l.gauge_dead_min_load_n || self.settle_samples == 0 {
            return None;
        }
        let mean = self.settle_sum_n / f64::from(self.settle_samples);
        (mean < l.gauge_dead_share * expected).then_some(())?;
        self.fault(TrialEnd::GaugeDead, mean, expected)
    }

    /// The freshness of both sensors at device time `now_us`.
    pub fn check_time(&mut self, now_us: Micros) -> Option<SensorFault> {
        if !self.active {
            return None;
        }
        let l = self.limits;
        let imu_gap = now_us.saturating_sub(self.last_imu_us);
        if imu_gap > l.imu_stale_us {
            return self.fault(
                TrialEnd::ImuSilent,
                imu_gap as f64 / 1e6,
                l.imu_stale_us as f64 / 1e6,
            );
        }
        let gauge_gap = now_us.saturating_sub(self.last_gauge_us);
        if gauge_gap > l.gauge_stale_us {
            let expected = gauge_gap as f64 / 1e6 * l.gauge_rate_hz;
            return self.fault(TrialEnd::GaugeSilent, 0.0, expected.floor());
        }
        None
    }

    /// The trot of `trot_s` is over: did it hold enough gauge samples?
    pub fn trot_ended(&mut self, trot_s: f64) -> Option<SensorFault> {
        if !self.active {
            return None;
        }
        let expected = (trot_s * self.limits.gauge_rate_hz).floor();
        let got = f64::from(self.trot_samples);
        if got < self.limits.gauge_min_sample_share * expected {
            return self.fault(TrialEnd::GaugeSilent, got, expected);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn limits() -> SensorLimits {
        SensorLimits::new(&RobotConfig::embedded_default().expect("the shipped robot"))
    }

    const P: Micros = 5000;

    /// Feed `n` frames of one period each from `t0`, with the gauge new every other frame and
    /// the IMU every frame, the gauge's raw value from `raw(i)`; the first fault.
    fn feed(
        w: &mut SensorWatch,
        t0: Micros,
        n: u64,
        phase: impl Fn(u64) -> TrialPhase,
        raw: impl Fn(u64) -> i32,
        flags: impl Fn(u64) -> u8,
    ) -> Option<(u64, SensorFault)> {
        (0..n).find_map(|i| {
            let r = raw(i);
            let n_ = (f64::from(r) - 50_000.0) / 10_000.0;
            w.on_frame(t0 + i * P, phase(i), flags(i), r, n_)
                .map(|f| (i, f))
        })
    }

    /// A trial's phase at frame `i`: 2 s of settle (400 frames), then the trot.
    fn settle_2s(i: u64) -> TrialPhase {
        if i < 400 {
            TrialPhase::Settle
        } else {
            TrialPhase::Trot
        }
    }

    fn healthy(i: u64) -> u8 {
        SENSOR_FLAG_IMU_NEW
            | if i.is_multiple_of(2) {
                SENSOR_FLAG_GAUGE_NEW
            } else {
                0
            }
    }

    /// A noisy gauge around `n` newtons (offset 50000 counts, 10000 counts/N, ±150 counts).
    fn noisy(n: f64) -> impl Fn(u64) -> i32 {
        move |i| (50_000.0 + n * 10_000.0) as i32 + ((i * 7919) % 301) as i32 - 150
    }

    #[test]
    fn a_healthy_trial_raises_nothing() {
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 16.0);
        assert_eq!(feed(&mut w, 0, 3400, settle_2s, noisy(15.0), healthy), None);
        assert_eq!(w.trot_ended(15.0), None);
    }

    #[test]
    fn a_gauge_stuck_on_one_value_is_caught_after_its_sample_count() {
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 0.0);
        let (i, f) = feed(&mut w, 0, 1000, |_| TrialPhase::Trot, |_| 50_000, healthy).unwrap();
        assert_eq!(f.end, TrialEnd::GaugeStuck);
        // 40 gauge samples, one every other frame: frame 78.
        assert_eq!(i, 78);
        assert!(
            f.explain().contains("did not change for 40 samples"),
            "{}",
            f.explain()
        );
    }

    #[test]
    fn a_noisy_zero_while_the_rope_should_carry_16_n_is_a_dead_gauge_at_the_settles_end() {
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 16.0);
        let (i, f) = feed(&mut w, 0, 1000, settle_2s, noisy(0.0), healthy).unwrap();
        assert_eq!((i, f.end), (400, TrialEnd::GaugeDead));
        assert!(f.observed.abs() < 0.1 && f.expected == 16.0, "{f:?}");
        // The same reading with a slack rope (a low support) is a trial like any.
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 2.5);
        assert_eq!(feed(&mut w, 0, 1000, settle_2s, noisy(0.0), healthy), None);
    }

    #[test]
    fn a_saturated_gauge_is_caught() {
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 0.0);
        let raw = |i: u64| if i >= 100 { 8_388_607 } else { noisy(3.0)(i) };
        let (i, f) = feed(&mut w, 0, 1000, |_| TrialPhase::Trot, raw, healthy).unwrap();
        assert_eq!(f.end, TrialEnd::GaugeSaturated);
        // Eight saturated samples from frame 100: frames 100, 102, ..., 114.
        assert_eq!(i, 114);
    }

    #[test]
    fn an_imu_that_stops_is_caught_after_its_stale_time_and_the_bus_fault_is_named() {
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 0.0);
        let flags = |i: u64| {
            if i >= 200 {
                SENSOR_FLAG_GAUGE_NEW | SENSOR_FLAG_IMU_FAULT
            } else {
                healthy(i)
            }
        };
        let (i, f) = feed(&mut w, 0, 1000, |_| TrialPhase::Trot, noisy(3.0), flags).unwrap();
        assert_eq!(f.end, TrialEnd::ImuSilent);
        // The last new sample at frame 199 (995 ms); more than 50 ms later: frame 210.
        assert_eq!(i, 210);
        assert!(
            f.explain().contains("I²C reads timing out"),
            "{}",
            f.explain()
        );
    }

    #[test]
    fn a_silent_gauge_and_a_thin_trot_are_caught() {
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 0.0);
        let flags = |i: u64| {
            if i >= 300 {
                SENSOR_FLAG_IMU_NEW
            } else {
                healthy(i)
            }
        };
        let (i, f) = feed(&mut w, 0, 1000, |_| TrialPhase::Trot, noisy(3.0), flags).unwrap();
        assert_eq!(f.end, TrialEnd::GaugeSilent);
        // The last sample at frame 298 (1.49 s); more than 0.25 s later: frame 349.
        assert_eq!(i, 349);
        // A trot whose gauge gave a sample every fourth frame (50 Hz of the promised 80 Hz).
        let mut w = SensorWatch::new(limits());
        w.start_trial(0, 0.0);
        let flags = |i: u64| {
            SENSOR_FLAG_IMU_NEW
                | if i.is_multiple_of(4) {
                    SENSOR_FLAG_GAUGE_NEW
                } else {
                    0
                }
        };
        assert_eq!(
            feed(&mut w, 0, 3000, |_| TrialPhase::Trot, noisy(3.0), flags),
            None
        );
        let f = w.trot_ended(15.0).unwrap();
        assert_eq!(
            (f.end, f.observed, f.expected),
            (TrialEnd::GaugeSilent, 750.0, 1200.0)
        );
    }
}
