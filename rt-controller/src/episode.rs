//! Per-trial figures: the paper's fitness from the gauge samples of the trot window (each new
//! HX711 sample counted once), the wear a real robot's sensors show ([`ProxyMeter`]), and the
//! loop's timing histograms.

use hdrhistogram::Histogram;
use slimdog_protocol::shm::ProxyWear;
use slimdog_protocol::wear::FallDetector;

/// Timing percentiles, µs: p50, p99, p99.9, max.
pub use slimdog_rundir::controller_report::Percentiles;

/// A latency histogram in µs (1 µs to 10 s, 3 significant digits: values below 2048 µs are
/// recorded exactly). Recording does not allocate.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
}

/// The longest latency a histogram records, µs; longer values are recorded as this.
pub const MAX_RECORDED_US: u64 = 10_000_000;

impl LatencyHistogram {
    /// An empty histogram.
    pub fn new() -> Self {
        // The bounds are constants that hdrhistogram accepts (low >= 1, high >= 2 * low).
        let hist = Histogram::new_with_bounds(1, MAX_RECORDED_US, 3)
            .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable!()));
        Self { hist }
    }

    /// Record one value, µs (0 is recorded as 0; above the range, as the maximum).
    pub fn record(&mut self, us: u64) {
        let _ = self.hist.record(us.min(MAX_RECORDED_US));
    }

    /// p50, p99, p99.9 and max, µs (0 when empty).
    pub fn percentiles(&self) -> Percentiles {
        if self.hist.is_empty() {
            return [0; 4];
        }
        let q = |x: f64| self.hist.value_at_quantile(x).min(u64::from(u32::MAX)) as u32;
        [
            q(0.5),
            q(0.99),
            q(0.999),
            self.hist.max().min(u64::from(u32::MAX)) as u32,
        ]
    }

    /// Number of values recorded.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Forget every value (no allocation).
    pub fn reset(&mut self) {
        self.hist.reset();
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// The gauge figures of one trot window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Fitness {
    /// 100 * (1 - mean force / weight), clipped to 0..=100.
    pub fitness_pct: f64,
    /// Sum over samples of 1 / max(force, floor), 1/N (the paper's literal form).
    pub inverse_force_sum: f64,
    /// Mean rope force, N.
    pub mean_force_n: f64,
    /// Peak rope force, N.
    pub peak_force_n: f64,
    /// Gauge samples counted.
    pub samples: u32,
}

/// Accumulates the gauge samples of a trot window.
#[derive(Debug, Clone)]
pub struct FitnessMeter {
    weight_n: f64,
    floor_n: f64,
    sum: f64,
    inverse_sum: f64,
    peak: f64,
    samples: u32,
}

impl FitnessMeter {
    /// A meter for a robot of weight `weight_n`; `floor_n` keeps 1/force finite (the gauge's
    /// noise level).
    pub fn new(weight_n: f64, floor_n: f64) -> Self {
        Self {
            weight_n,
            floor_n: floor_n.max(1e-6),
            sum: 0.0,
            inverse_sum: 0.0,
            peak: 0.0,
            samples: 0,
        }
    }

    /// Start a new window.
    pub fn reset(&mut self) {
        self.sum = 0.0;
        self.inverse_sum = 0.0;
        self.peak = 0.0;
        self.samples = 0;
    }

    /// Add one new gauge sample, N (negative readings from noise count as 0 force). A
    /// non-finite sample is ignored and returns false.
    pub fn add(&mut self, force_n: f64) -> bool {
        if !force_n.is_finite() {
            return false;
        }
        let f = force_n.max(0.0);
        self.sum += f;
        self.inverse_sum += 1.0 / f.max(self.floor_n);
        self.peak = self.peak.max(f);
        self.samples += 1;
        true
    }

    /// The window's figures. With no samples the robot is scored 0: nothing shows it carried
    /// its weight.
    /// The robot fell with `samples` of the trot window's gauge samples still to come: they
    /// count as the rope carrying all of its weight (a collapsed robot carries nothing of
    /// itself), so a fall never scores above standing (`[falls] policy =
    /// "fallen-carries-nothing"`).
    pub fn fill_fallen(&mut self, samples: u32) {
        let n = f64::from(samples);
        self.sum += n * self.weight_n;
        self.inverse_sum += n / self.weight_n.max(self.floor_n);
        if samples > 0 {
            self.peak = self.peak.max(self.weight_n);
        }
        self.samples += samples;
    }

    /// The fitness of the window so far.
    pub fn result(&self) -> Fitness {
        if self.samples == 0 {
            return Fitness::default();
        }
        let mean = self.sum / f64::from(self.samples);
        Fitness {
            fitness_pct: (100.0 * (1.0 - mean / self.weight_n)).clamp(0.0, 100.0),
            inverse_force_sum: self.inverse_sum,
            mean_force_n: mean,
            peak_force_n: self.peak,
            samples: self.samples,
        }
    }
}

/// The wear a real robot's own sensors show over a trial: the accelerometer's magnitude (its
/// peak and the RMS of its deviation from g), the IMU samples at the end of their range, the
/// gauge's peak and its time at or above the load cell's rated capacity, and the falls its
/// attitude estimate shows.
#[derive(Debug, Clone)]
pub struct ProxyMeter {
    gravity_m_s2: f64,
    capacity_n: f64,
    gauge_period_s: f64,
    /// The fall angle as the up axis' world z (cos of the tilt).
    fall_up_z: f64,
    falls: FallDetector,
    last_tick_us: Option<u64>,
    wear: ProxyWear,
    /// Σ (|a| - g)², (m/s²)².
    square_sum: f64,
    /// IMU samples with a finite magnitude (the RMS's count).
    finite: u32,
}

impl ProxyMeter {
    /// A meter for a load cell rated `capacity_n` (N) read every `gauge_period_s` (s), that
    /// calls the robot fallen when its estimated up axis' world z is below `fall_up_z` and the
    /// fall over after `recovery_s` (the wear ledger's `[wear]` thresholds).
    pub fn new(
        gravity_m_s2: f64,
        capacity_n: f64,
        gauge_period_s: f64,
        fall_up_z: f64,
        recovery_s: f64,
    ) -> Self {
        Self {
            gravity_m_s2,
            capacity_n,
            gauge_period_s,
            fall_up_z,
            falls: FallDetector::new(recovery_s),
            last_tick_us: None,
            wear: ProxyWear::default(),
            square_sum: 0.0,
            finite: 0,
        }
    }

    /// Start a new trial.
    pub fn reset(&mut self) {
        self.wear = ProxyWear::default();
        self.square_sum = 0.0;
        self.finite = 0;
        // A trial starts with the robot stood up.
        self.falls.reset();
        self.last_tick_us = None;
    }

    /// One control tick's attitude estimate (roll and pitch, rad) at device time `t_us`: the
    /// up axis' world z is cos(roll) cos(pitch).
    pub fn add_attitude(&mut self, roll_rad: f64, pitch_rad: f64, t_us: u64) {
        let up_z = roll_rad.cos() * pitch_rad.cos();
        if !up_z.is_finite() {
            return;
        }
        let fallen = up_z < self.fall_up_z;
        if self.falls.update(fallen, t_us) {
            self.wear.attitude_falls += 1;
        }
        if fallen && let Some(last) = self.last_tick_us {
            self.wear.tilted_s += t_us.saturating_sub(last) as f64 / 1e6;
        }
        self.last_tick_us = Some(t_us);
    }

    /// One IMU sample: its acceleration, m/s², and whether any axis sat at the end of its range.
    /// A sample with a non-finite axis counts only as saturated or not.
    pub fn add_imu(&mut self, accel_m_s2: [f64; 3], saturated: bool) {
        self.wear.imu_samples += 1;
        if saturated {
            self.wear.imu_saturated_samples += 1;
        }
        let m = accel_m_s2.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !m.is_finite() {
            return;
        }
        self.wear.accel_peak_m_s2 = self.wear.accel_peak_m_s2.max(m);
        self.square_sum += (m - self.gravity_m_s2).powi(2);
        self.finite += 1;
    }

    /// One new gauge sample, N (non-finite: ignored).
    pub fn add_gauge(&mut self, force_n: f64) {
        if !force_n.is_finite() {
            return;
        }
        self.wear.gauge_samples += 1;
        self.wear.gauge_peak_n = self.wear.gauge_peak_n.max(force_n);
        if force_n >= self.capacity_n {
            self.wear.gauge_over_capacity_s += self.gauge_period_s;
        }
    }

    /// The trial's figures so far.
    pub fn result(&self) -> ProxyWear {
        let mut w = self.wear;
        if self.finite > 0 {
            w.accel_rms_m_s2 = (self.square_sum / f64::from(self.finite)).sqrt();
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fitness_is_the_share_of_weight_carried() {
        let mut m = FitnessMeter::new(20.0, 0.01);
        for f in [5.0, 5.0, 5.0, 5.0] {
            m.add(f);
        }
        let r = m.result();
        assert!((r.fitness_pct - 75.0).abs() < 1e-12);
        assert!((r.inverse_force_sum - 0.8).abs() < 1e-12);
        assert_eq!(r.samples, 4);
        m.reset();
        m.add(40.0);
        assert_eq!(m.result().fitness_pct, 0.0, "clipped at 0");
        m.reset();
        m.add(-0.2);
        m.add(f64::NAN);
        let r = m.result();
        assert_eq!(r.fitness_pct, 100.0);
        assert_eq!(r.samples, 1);
        assert!(
            (r.inverse_force_sum - 100.0).abs() < 1e-9,
            "floored at the noise level"
        );
        assert_eq!(FitnessMeter::new(20.0, 0.01).result().fitness_pct, 0.0);
    }

    #[test]
    fn proxies_of_a_still_robot_a_shock_and_an_overload() {
        let mut m = ProxyMeter::new(9.81, 50.0, 0.0125, 0.5, 1.0);
        for _ in 0..100 {
            m.add_imu([0.0, 0.0, 9.81], false);
            m.add_gauge(10.0);
        }
        let w = m.result();
        assert_eq!(w.imu_samples, 100);
        assert!((w.accel_peak_m_s2 - 9.81).abs() < 1e-12);
        assert!(w.accel_rms_m_s2 < 1e-12, "at rest the RMS of |a| - g is 0");
        assert_eq!(w.gauge_over_capacity_s, 0.0);
        assert_eq!(w.gauge_peak_n, 10.0);
        // One shock of 4 g saturating an axis, and 4 gauge samples at or over capacity.
        m.add_imu([0.0, 3.0 * 9.81, 9.81 * 2.0_f64.sqrt() * 2.0], true);
        m.add_imu([f64::NAN, 0.0, 9.81], false);
        for f in [50.0, 60.0, 70.0, 55.0, 49.9, f64::NAN] {
            m.add_gauge(f);
        }
        let w = m.result();
        assert_eq!(w.imu_samples, 102);
        assert_eq!(w.imu_saturated_samples, 1);
        let shock = (9.0f64 + 8.0).sqrt() * 9.81;
        assert!((w.accel_peak_m_s2 - shock).abs() < 1e-9);
        // Over the 101 finite samples (the NaN one counts only as read).
        let rms = ((shock - 9.81).powi(2) / 101.0).sqrt();
        assert!((w.accel_rms_m_s2 - rms).abs() < 1e-9);
        assert_eq!(w.gauge_samples, 105);
        assert!((w.gauge_over_capacity_s - 4.0 * 0.0125).abs() < 1e-12);
        assert_eq!(w.gauge_peak_n, 70.0);
        m.reset();
        assert_eq!(m.result(), ProxyWear::default());
        // The attitude: tipped past 60° (roll 70°) for 0.5 s, back, tipped again within the
        // second of recovery (one fall), then after 2 s upright, tipped again (a second fall).
        let tip = 70f64.to_radians();
        let mut t = 0;
        let mut step = |m: &mut ProxyMeter, roll: f64, ticks: u64| {
            for _ in 0..ticks {
                m.add_attitude(roll, 0.0, t);
                t += 5000;
            }
        };
        step(&mut m, tip, 100);
        step(&mut m, 0.0, 50);
        step(&mut m, tip, 10);
        step(&mut m, 0.0, 400);
        step(&mut m, -tip, 1);
        let w = m.result();
        assert_eq!(w.attitude_falls, 2, "{w:?}");
        // 99 + 10 + 1 tilted ticks after the first.
        assert!((w.tilted_s - 110.0 * 0.005).abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn percentiles_of_small_values_are_exact() {
        let mut h = LatencyHistogram::new();
        for v in 1..=1000u64 {
            h.record(v);
        }
        assert_eq!(h.percentiles(), [500, 990, 999, 1000]);
        h.reset();
        assert_eq!(h.percentiles(), [0; 4]);
    }
}
