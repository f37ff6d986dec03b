//! Per-trial figures: the paper's fitness from the gauge samples of the trot window (each new
//! HX711 sample counted once), and the loop's timing histograms.

use hdrhistogram::Histogram;

/// Timing percentiles, µs: p50, p99, p99.9, max.
pub type Percentiles = [u32; 4];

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
