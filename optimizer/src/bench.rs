//! Quality benchmarks (`optimizer bench-quality`): final simple regret after a budget on a suite
//! of standard test functions from the literature (2 to 10 dimensions; multimodal,
//! heavy-tailed and noisy ones), over seeds, with the time per suggestion. The same functions
//! are implemented by the peers' script (`optimizer/peers/peers.py`), which runs the open BO
//! libraries on them.
//!
//! Regret is always measured on the noiseless function at the recommended point: for noiseless
//! functions the best observed point; for noisy ones, our noise-aware recommendation (the tried
//! point with the best posterior mean), the peers' own (the best observed point).

use std::f64::consts::{E, PI};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use slimdog_config::{Acquisition, OutputWarping};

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
    /// Standard deviation of the Gaussian noise added to each observation (0: noiseless).
    pub noise_std: f64,
}

fn branin(x: &[f64]) -> f64 {
    let b = 5.1 / (4.0 * PI * PI);
    let c = 5.0 / PI;
    let t = 1.0 / (8.0 * PI);
    (x[1] - b * x[0] * x[0] + c * x[0] - 6.0).powi(2) + 10.0 * (1.0 - t) * x[0].cos() + 10.0
}

fn six_hump_camel(x: &[f64]) -> f64 {
    let (a, b) = (x[0], x[1]);
    (4.0 - 2.1 * a * a + a.powi(4) / 3.0) * a * a + a * b + (-4.0 + 4.0 * b * b) * b * b
}

const HARTMANN3_A: [[f64; 3]; 4] = [
    [3.0, 10.0, 30.0],
    [0.1, 10.0, 35.0],
    [3.0, 10.0, 30.0],
    [0.1, 10.0, 35.0],
];
const HARTMANN3_P: [[f64; 3]; 4] = [
    [0.3689, 0.1170, 0.2673],
    [0.4699, 0.4387, 0.7470],
    [0.1091, 0.8732, 0.5547],
    [0.0381, 0.5743, 0.8828],
];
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
const HARTMANN_ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];

fn hartmann3(x: &[f64]) -> f64 {
    -(0..4)
        .map(|i| {
            let s: f64 = (0..3)
                .map(|j| HARTMANN3_A[i][j] * (x[j] - HARTMANN3_P[i][j]).powi(2))
                .sum();
            HARTMANN_ALPHA[i] * (-s).exp()
        })
        .sum::<f64>()
}

fn hartmann6(x: &[f64]) -> f64 {
    -(0..4)
        .map(|i| {
            let s: f64 = (0..6)
                .map(|j| HARTMANN6_A[i][j] * (x[j] - HARTMANN6_P[i][j]).powi(2))
                .sum();
            HARTMANN_ALPHA[i] * (-s).exp()
        })
        .sum::<f64>()
}

fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

fn ackley(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let s2 = x.iter().map(|v| v * v).sum::<f64>() / n;
    let sc = x.iter().map(|v| (2.0 * PI * v).cos()).sum::<f64>() / n;
    -20.0 * (-0.2 * s2.sqrt()).exp() - sc.exp() + 20.0 + E
}

fn michalewicz(x: &[f64]) -> f64 {
    -x.iter()
        .enumerate()
        .map(|(i, v)| v.sin() * ((i as f64 + 1.0) * v * v / PI).sin().powi(20))
        .sum::<f64>()
}

fn levy(x: &[f64]) -> f64 {
    let w: Vec<f64> = x.iter().map(|v| 1.0 + (v - 1.0) / 4.0).collect();
    let d = w.len();
    let mut s = (PI * w[0]).sin().powi(2);
    for wi in &w[..d - 1] {
        s += (wi - 1.0).powi(2) * (1.0 + 10.0 * (PI * wi + 1.0).sin().powi(2));
    }
    s + (w[d - 1] - 1.0).powi(2) * (1.0 + (2.0 * PI * w[d - 1]).sin().powi(2))
}

fn styblinski_tang(x: &[f64]) -> f64 {
    0.5 * x
        .iter()
        .map(|v| v.powi(4) - 16.0 * v * v + 5.0 * v)
        .sum::<f64>()
}

/// Branin (2-D), minimum 0.397887.
pub const BRANIN: TestFunction = TestFunction {
    name: "Branin",
    bounds: &[[-5.0, 10.0], [0.0, 15.0]],
    minimum: 0.397_887_357_729_738,
    f: branin,
    noise_std: 0.0,
};

/// Hartmann6 (6-D), minimum −3.32237.
pub const HARTMANN6: TestFunction = TestFunction {
    name: "Hartmann6",
    bounds: &[[0.0, 1.0]; 6],
    minimum: -3.322_368_011_415_51,
    f: hartmann6,
    noise_std: 0.0,
};

/// The suite: eleven functions of 2 to 10 dimensions.
pub const SUITE: [TestFunction; 11] = [
    BRANIN,
    TestFunction {
        name: "SixHumpCamel",
        bounds: &[[-3.0, 3.0], [-2.0, 2.0]],
        minimum: -1.031_628_453_489_877,
        f: six_hump_camel,
        noise_std: 0.0,
    },
    TestFunction {
        name: "Hartmann3",
        bounds: &[[0.0, 1.0]; 3],
        minimum: -3.862_782_147_820_756,
        f: hartmann3,
        noise_std: 0.0,
    },
    TestFunction {
        name: "Rosenbrock4",
        bounds: &[[-5.0, 10.0]; 4],
        minimum: 0.0,
        f: rosenbrock,
        noise_std: 0.0,
    },
    TestFunction {
        name: "Ackley5",
        bounds: &[[-32.768, 32.768]; 5],
        minimum: 0.0,
        f: ackley,
        noise_std: 0.0,
    },
    TestFunction {
        name: "Michalewicz5",
        bounds: &[[0.0, PI]; 5],
        minimum: -4.687_658,
        f: michalewicz,
        noise_std: 0.0,
    },
    HARTMANN6,
    TestFunction {
        name: "Levy8",
        bounds: &[[-10.0, 10.0]; 8],
        minimum: 0.0,
        f: levy,
        noise_std: 0.0,
    },
    TestFunction {
        name: "StyblinskiTang10",
        bounds: &[[-5.0, 5.0]; 10],
        minimum: -391.661_657_037_714_2,
        f: styblinski_tang,
        noise_std: 0.0,
    },
    TestFunction {
        name: "Branin+noise",
        bounds: &[[-5.0, 10.0], [0.0, 15.0]],
        minimum: 0.397_887_357_729_738,
        f: branin,
        noise_std: 2.0,
    },
    TestFunction {
        name: "Hartmann6+noise",
        bounds: &[[0.0, 1.0]; 6],
        minimum: -3.322_368_011_415_51,
        f: hartmann6,
        noise_std: 0.1,
    },
];

/// Settings of one of our configurations in the suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    /// The acquisition.
    pub acquisition: Acquisition,
    /// Output warping.
    pub warping: OutputWarping,
    /// Candidates per acquisition (None: the library's default).
    pub candidates: Option<u32>,
}

impl Setting {
    /// A short name for tables.
    pub fn name(&self) -> String {
        let a = match self.acquisition {
            Acquisition::Ucb => "ucb",
            Acquisition::LogEi => "log-ei",
            Acquisition::Budget => "budget",
        };
        let c = self.candidates.map_or(String::new(), |c| format!(" c{c}"));
        match self.warping {
            OutputWarping::None => format!("slimdog {a}{c}"),
            OutputWarping::YeoJohnson => format!("slimdog {a}+yj{c}"),
        }
    }
}

/// One run of the suite.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResult {
    /// Who ran.
    pub peer: String,
    /// The function.
    pub function: String,
    /// The seed.
    pub seed: u64,
    /// Final simple regret on the noiseless function.
    pub regret: f64,
    /// Wall time per suggestion (ask), s.
    pub seconds_per_suggestion: f64,
    /// CPU time of the asking thread per suggestion, s (Linux `/proc/thread-self/schedstat`;
    /// NaN elsewhere): unlike the wall time, not inflated by other processes on the machine.
    pub cpu_seconds_per_suggestion: f64,
    /// Mean likelihood evaluations per model fit.
    pub evaluations_per_fit: f64,
}

/// CPU time this thread has run, s (NaN where the kernel does not say).
fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<u64>().ok())
        .map_or(f64::NAN, |ns| ns as f64 * 1e-9)
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// Run our optimiser on `tf` for `budget` evaluations.
pub fn bo_run(tf: &TestFunction, budget: u32, seed: u64, setting: Setting) -> RunResult {
    let failed = RunResult {
        peer: setting.name(),
        function: tf.name.to_string(),
        seed,
        regret: f64::NAN,
        seconds_per_suggestion: f64::NAN,
        cpu_seconds_per_suggestion: f64::NAN,
        evaluations_per_fit: f64::NAN,
    };
    let mut cfg = BoConfig::new(tf.bounds.to_vec(), seed);
    cfg.maximize = false;
    cfg.acquisition = setting.acquisition;
    cfg.output_warping = setting.warping;
    cfg.budget = Some(budget);
    if let Some(c) = setting.candidates {
        cfg.candidates = c;
    }
    let Ok(mut opt) = Optimizer::new(cfg) else {
        return failed;
    };
    let mut noise = ChaCha8Rng::seed_from_u64(seed ^ 0x6e6f_6973_6521);
    let mut seconds = 0.0;
    let mut cpu = 0.0;
    let (mut fits, mut evaluations) = (0u32, 0u64);
    for _ in 0..budget {
        let c0 = thread_cpu_seconds();
        let t0 = Instant::now();
        let Ok(s) = opt.ask(None) else {
            return failed;
        };
        seconds += t0.elapsed().as_secs_f64();
        cpu += thread_cpu_seconds() - c0;
        if let Some(m) = &s.model {
            fits += 1;
            evaluations += u64::from(m.evaluations);
        }
        let y = (tf.f)(&s.x) + tf.noise_std * gaussian(&mut noise);
        if opt.tell(&s.x, None, y).is_err() {
            return failed;
        }
    }
    let x = if tf.noise_std > 0.0 {
        match opt.best_mean(opt.len()) {
            Ok(Some(r)) => r.x,
            _ => return failed,
        }
    } else {
        match opt.best() {
            Some((x, _)) => x,
            None => return failed,
        }
    };
    RunResult {
        regret: (tf.f)(&x) - tf.minimum,
        seconds_per_suggestion: seconds / f64::from(budget.max(1)),
        cpu_seconds_per_suggestion: cpu / f64::from(budget.max(1)),
        evaluations_per_fit: evaluations as f64 / f64::from(fits.max(1)),
        ..failed
    }
}

/// Uniform random search on `tf`.
pub fn random_run(tf: &TestFunction, budget: u32, seed: u64) -> RunResult {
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
    RunResult {
        peer: "random search".to_string(),
        function: tf.name.to_string(),
        seed,
        regret: best - tf.minimum,
        seconds_per_suggestion: 0.0,
        cpu_seconds_per_suggestion: 0.0,
        evaluations_per_fit: 0.0,
    }
}

/// Simple regret of the default optimiser after `budget` evaluations.
pub fn bo_regret(tf: &TestFunction, budget: u32, seed: u64) -> f64 {
    bo_run(
        tf,
        budget,
        seed,
        Setting {
            acquisition: Acquisition::Budget,
            warping: OutputWarping::YeoJohnson,
            candidates: None,
        },
    )
    .regret
}

/// The median of `v` (NaN when empty).
pub fn median(v: &mut [f64]) -> f64 {
    quantile(v, 0.5)
}

/// The `q`-quantile of `v` by linear interpolation between order statistics (NaN when
/// empty).
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_functions_have_their_minima() {
        let at = |name: &str, x: &[f64]| {
            let tf = SUITE.iter().find(|t| t.name == name).unwrap();
            (tf.f)(x) - tf.minimum
        };
        assert!(at("Branin", &[PI, 2.275]).abs() < 1e-6);
        assert!(at("SixHumpCamel", &[0.089_842, -0.712_656]).abs() < 1e-6);
        assert!(at("Hartmann3", &[0.114_614, 0.555_649, 0.852_547]).abs() < 1e-5);
        let xs = [0.20169, 0.150011, 0.476874, 0.275332, 0.311652, 0.6573];
        assert!(at("Hartmann6", &xs).abs() < 1e-4);
        assert!(at("Rosenbrock4", &[1.0; 4]).abs() < 1e-12);
        assert!(at("Ackley5", &[0.0; 5]).abs() < 1e-12);
        assert!(at("Levy8", &[1.0; 8]).abs() < 1e-12);
        assert!(at("StyblinskiTang10", &[-2.903_534_027_771_178; 10]).abs() < 1e-9);
        // Michalewicz: no point of a coarse random sample goes below the stated minimum.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20_000 {
            let x: Vec<f64> = (0..5).map(|_| rng.random_range(0.0..PI)).collect();
            assert!(at("Michalewicz5", &x) >= 0.0);
        }
        // Every function is finite over its box, and its dimension is 2 to 10.
        for tf in SUITE {
            assert!((2..=10).contains(&tf.bounds.len()), "{}", tf.name);
            let x: Vec<f64> = tf.bounds.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
            assert!(
                (tf.f)(&x).is_finite() && (tf.f)(&x) >= tf.minimum,
                "{}",
                tf.name
            );
        }
    }

    #[test]
    fn quantiles_interpolate() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&mut v, 0.0), 1.0);
        assert_eq!(quantile(&mut v, 1.0), 4.0);
        assert_eq!(median(&mut v), 2.5);
        assert_eq!(quantile(&mut v, 0.25), 1.75);
    }
}
