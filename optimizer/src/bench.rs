//! Quality benchmarks: simple regret after a budget on standard test functions, the optimiser
//! beside random search, over several seeds (`optimizer bench-quality`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::bo::{BoConfig, Optimizer};

/// A test function to minimise.
#[derive(Debug, Clone, Copy)]
pub struct TestFunction {
    /// Its name.
    pub name: &'static str,
    /// Its box.
    pub bounds: &'static [[f64; 2]],
    /// Its global minimum.
    pub minimum: f64,
    /// The function.
    pub f: fn(&[f64]) -> f64,
}

fn branin(x: &[f64]) -> f64 {
    let pi = std::f64::consts::PI;
    let b = 5.1 / (4.0 * pi * pi);
    let c = 5.0 / pi;
    let t = 1.0 / (8.0 * pi);
    (x[1] - b * x[0] * x[0] + c * x[0] - 6.0).powi(2) + 10.0 * (1.0 - t) * x[0].cos() + 10.0
}

const HARTMANN6_A: [[f64; 6]; 4] = [
    [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
    [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
    [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
    [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
];
const HARTMANN6_P: [[f64; 6]; 4] = [
    [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
    [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
    [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
    [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
];
const HARTMANN6_ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];

fn hartmann6(x: &[f64]) -> f64 {
    -(0..4)
        .map(|i| {
            let s: f64 = (0..6)
                .map(|j| HARTMANN6_A[i][j] * (x[j] - HARTMANN6_P[i][j]).powi(2))
                .sum();
            HARTMANN6_ALPHA[i] * (-s).exp()
        })
        .sum::<f64>()
}

/// Branin (2-D), minimum 0.397887.
pub const BRANIN: TestFunction = TestFunction {
    name: "Branin",
    bounds: &[[-5.0, 10.0], [0.0, 15.0]],
    minimum: 0.397_887,
    f: branin,
};

/// Hartmann6 (6-D), minimum -3.32237.
pub const HARTMANN6: TestFunction = TestFunction {
    name: "Hartmann6",
    bounds: &[[0.0, 1.0]; 6],
    minimum: -3.322_37,
    f: hartmann6,
};

/// Simple regret of the optimiser after `budget` evaluations.
pub fn bo_regret(tf: &TestFunction, budget: u32, seed: u64, restarts: u32) -> f64 {
    let mut cfg = BoConfig::new(tf.bounds.to_vec(), seed);
    cfg.maximize = false;
    cfg.hyper_restarts = restarts;
    let Ok(mut opt) = Optimizer::new(cfg) else {
        return f64::NAN;
    };
    for _ in 0..budget {
        let Ok(s) = opt.ask(None) else {
            return f64::NAN;
        };
        let y = (tf.f)(&s.x);
        if opt.tell(&s.x, None, y).is_err() {
            return f64::NAN;
        }
    }
    opt.best().map_or(f64::NAN, |(_, y)| y - tf.minimum)
}

/// Simple regret of uniform random search after `budget` evaluations.
pub fn random_regret(tf: &TestFunction, budget: u32, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best = f64::INFINITY;
    for _ in 0..budget {
        let x: Vec<f64> = tf
            .bounds
            .iter()
            .map(|[lo, hi]| rng.random_range(*lo..*hi))
            .collect();
        best = best.min((tf.f)(&x));
    }
    best - tf.minimum
}

/// The median of `v` (NaN when empty).
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_functions_have_their_minima() {
        assert!((branin(&[std::f64::consts::PI, 2.275]) - BRANIN.minimum).abs() < 1e-5);
        let xs = [0.20169, 0.150011, 0.476874, 0.275332, 0.311652, 0.6573];
        assert!((hartmann6(&xs) - HARTMANN6.minimum).abs() < 1e-4);
    }
}
