//! The decimation: how often each kind of data goes into the recording ([`Rates`]), and the
//! device-time clocks that say which sample is due ([`due`], [`Pace`], [`Due`]).

use crate::series;

/// How often each kind of data goes into the recording, Hz of device time. A rate of 0 (or
/// below) takes every sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// The 3-D scene.
    pub scene_hz: f64,
    /// The time series of [`series::Rate::Series`] (attitude, joints, forces, CoG) and the
    /// per-trial traces.
    pub series_hz: f64,
    /// The time series of [`series::Rate::Status`] (the loop's health, the controller's state).
    pub status_hz: f64,
}

impl Default for Rates {
    /// What a recording holds unless asked: see `docs/MEASUREMENTS.md` for what each costs.
    fn default() -> Self {
        Self {
            scene_hz: 25.0,
            series_hz: 50.0,
            status_hz: 10.0,
        }
    }
}

impl Rates {
    /// Every series sample (the controller's 200 Hz), the scene at `scene_hz`.
    pub fn full(scene_hz: f64) -> Self {
        Self {
            scene_hz,
            series_hz: 0.0,
            status_hz: 0.0,
        }
    }
}

/// The period of a rate, µs (0: every sample).
pub(crate) fn period_us(hz: f64) -> u64 {
    if hz > 0.0 { (1e6 / hz) as u64 } else { 0 }
}

/// Whether a frame is due at `now_us` on the clock `next` (and advance it).
pub(crate) fn due(next: &mut Option<u64>, now_us: u64, period_us: u64) -> bool {
    match *next {
        Some(n) if now_us < n && now_us + period_us >= n => false,
        // A frame due on schedule: the next one a period after this one was due, so a
        // period that is not a multiple of the samples' spacing keeps its mean rate.
        Some(n) if now_us >= n && now_us < n + period_us => {
            *next = Some(n + period_us);
            true
        }
        // The first sample, a gap of more than a period, or device time gone backwards (a
        // new simulator): start again from now.
        _ => {
            *next = Some(now_us + period_us);
            true
        }
    }
}

/// A device-time clock that says when the next row of a decimated stream is due.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pace {
    period_us: u64,
    next_us: Option<u64>,
}

impl Pace {
    pub(crate) fn new(hz: f64) -> Self {
        Self {
            period_us: period_us(hz),
            next_us: None,
        }
    }

    /// Whether a row is due at `now_us` (and advance).
    pub(crate) fn due(&mut self, now_us: u64) -> bool {
        self.period_us == 0 || due(&mut self.next_us, now_us, self.period_us)
    }
}

/// Which rates are due for one sample.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Due {
    pub(crate) series: bool,
    pub(crate) status: bool,
}

impl Due {
    pub(crate) fn takes(self, rate: series::Rate) -> bool {
        match rate {
            series::Rate::Every => true,
            series::Rate::Series => self.series,
            series::Rate::Status => self.status,
        }
    }
}
