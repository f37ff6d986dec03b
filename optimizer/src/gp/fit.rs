//! Fitting a [`Gp`]: checking and standardising the data, the starts of the hyperparameter
//! search (the priors' mode, seeded random starts, a warm start), the multi-start L-BFGS search,
//! the final safety clamp, and the factor of the fitted kernel matrix.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use slimdog_config::Kernel;

use super::kernel::{kernel_r2, scaled_r2};
use super::likelihood::Objective;
use super::linalg::cholesky;
use super::prior::Priors;
use super::{Gp, GpError, Hyper};
use crate::lbfgs;

/// Safety ranges applied to the fitted log-parameters at the end (never during the search):
/// lengthscale 1e-3 .. 1e3 (unit cube), signal 1e-4 .. 1e4, noise excess 1e-12 .. 100.
const CLAMP_LOG_LENGTHSCALE: (f64, f64) = (-6.907_755, 6.907_755);
const CLAMP_LOG_SIGNAL_VAR: (f64, f64) = (-9.210_340, 9.210_340);
const CLAMP_LOG_NOISE: (f64, f64) = (-27.631_021, 4.605_170);

/// Iterations of each start of a multi-start fit before the best one is run to convergence.
const SCOUT_ITERS: u32 = 6;

/// How a fit searched and what it found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitReport {
    /// Evaluations of the likelihood (value and gradient) over all starts.
    pub evaluations: u32,
    /// Starts of the search.
    pub starts: u32,
    /// Whether the fit was a fresh multi-start (false: only the warm start).
    pub fresh: bool,
    /// The per-observation negative log posterior at the optimum.
    pub objective_per_obs: f64,
    /// Parameters the safety clamp moved (0: none sat at a clamp).
    pub clamped: u32,
}

/// How to fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// A fresh search: the priors' mode plus `restarts` seeded random starts.
    pub fresh: bool,
    /// Random starts besides the priors' mode (fresh fits only).
    pub restarts: u32,
    /// Seed of the random starts.
    pub seed: u64,
    /// Log-parameters to start from (the previous fit), searched in addition.
    pub warm_start: Option<Vec<f64>>,
}

impl FitOptions {
    /// A fresh multi-start fit.
    pub fn fresh(restarts: u32, seed: u64) -> Self {
        Self {
            fresh: true,
            restarts,
            seed,
            warm_start: None,
        }
    }
}

/// Standardise `y`: mean, standard deviation (1 for a constant) and the standardised values.
pub(super) fn standardise(y: &[f64]) -> (f64, f64, DVector<f64>) {
    let n = y.len();
    let y_mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - y_mean).powi(2)).sum::<f64>() / n as f64;
    let y_std = if var.sqrt() > 1e-12 * y_mean.abs().max(1.0) {
        var.sqrt()
    } else {
        1.0
    };
    let ys = DVector::from_iterator(n, y.iter().map(|v| (v - y_mean) / y_std));
    (y_mean, y_std, ys)
}

/// The inputs' dimension, after checking that there are data, as many outputs as inputs, one
/// dimension and only finite values.
fn check_data(x: &[Vec<f64>], y: &[f64]) -> Result<usize, GpError> {
    if x.is_empty() || y.len() != x.len() {
        return Err(GpError::Empty);
    }
    let d = x[0].len();
    if let Some(bad) = x.iter().find(|v| v.len() != d) {
        return Err(GpError::Dimension {
            expected: d,
            got: bad.len(),
        });
    }
    if !y.iter().all(|v| v.is_finite()) || !x.iter().flatten().all(|v| v.is_finite()) {
        return Err(GpError::NotFinite);
    }
    Ok(d)
}

/// The starts of the search: for a fresh fit (or one without a warm start) the priors' mode and
/// `opts.restarts` seeded random starts, then the warm start when it fits `d`.
fn search_starts(opts: &FitOptions, priors: &Priors, d: usize, n: usize) -> Vec<Vec<f64>> {
    let mut starts: Vec<Vec<f64>> = Vec::new();
    if opts.fresh || opts.warm_start.is_none() {
        starts.push(priors.mode(d));
        let mut rng =
            ChaCha8Rng::seed_from_u64(opts.seed ^ (n as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        for _ in 0..opts.restarts {
            // Spread over plausible models: short to long lengthscales, low to high noise.
            let mut v: Vec<f64> = (0..d)
                .map(|_| rng.random_range(0.05f64.ln()..2f64.ln()))
                .collect();
            v.push(rng.random_range(0.3f64.ln()..3f64.ln()));
            v.push(rng.random_range(1e-5f64.ln()..0.1f64.ln()));
            starts.push(v);
        }
    }
    if let Some(w) = &opts.warm_start
        && w.len() == d + 2
        && w.iter().all(|v| v.is_finite())
    {
        starts.push(w.clone());
    }
    starts
}

/// The best (value, log-parameters) the search finds from `starts`, None when every start
/// failed. Several starts: a few iterations each, then only the best is run to convergence
/// (the others' basins are rarely better once they trail after a few steps).
fn search(objective: &Objective<'_>, starts: &[Vec<f64>]) -> Option<(f64, Vec<f64>)> {
    let mut best: Option<(f64, Vec<f64>)> = None;
    let f = |t: &[f64]| objective.eval(t);
    let scout = if starts.len() > 1 { SCOUT_ITERS } else { 200 };
    for start in starts {
        let Some((t, v)) = lbfgs::minimize(&f, start.clone(), scout) else {
            continue;
        };
        if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
            best = Some((v, t));
        }
    }
    if starts.len() > 1
        && let Some((_, t)) = &best
        && let Some((t2, v2)) = lbfgs::minimize(&f, t.clone(), 200)
    {
        best = Some((v2, t2));
    }
    best
}

/// Clamp the log-parameters (`d` lengthscales, the signal, the noise) to the safety ranges;
/// returns how many the clamp moved.
fn clamp_log_params(logp: &mut [f64], d: usize) -> u32 {
    let mut clamped = 0;
    for (i, v) in logp.iter_mut().enumerate() {
        let (lo, hi) = if i < d {
            CLAMP_LOG_LENGTHSCALE
        } else if i == d {
            CLAMP_LOG_SIGNAL_VAR
        } else {
            CLAMP_LOG_NOISE
        };
        if *v < lo || *v > hi {
            clamped += 1;
            *v = v.clamp(lo, hi);
        }
    }
    clamped
}

impl Gp {
    /// Fit to inputs `x` (unit cube) and outputs `y`.
    pub fn fit(
        kind: Kernel,
        x: &[Vec<f64>],
        y: &[f64],
        opts: &FitOptions,
    ) -> Result<Self, GpError> {
        let d = check_data(x, y)?;
        let n = x.len();
        let (y_mean, y_std, ys) = standardise(y);
        let priors = Priors::for_dim(d);
        let objective = Objective::new(kind, x, &ys, priors);
        let starts = search_starts(opts, &priors, d, n);
        let best = if n > 1 {
            search(&objective, &starts)
        } else {
            None
        };
        let (objective_per_obs, mut logp) = best.unwrap_or_else(|| (f64::NAN, priors.mode(d)));
        let clamped = clamp_log_params(&mut logp, d);
        let report = FitReport {
            evaluations: objective.evaluations(),
            starts: if n > 1 { starts.len() as u32 } else { 0 },
            fresh: opts.fresh || opts.warm_start.is_none(),
            objective_per_obs,
            clamped,
        };
        Self::build(kind, x, y_mean, y_std, &ys, logp, report)
    }

    /// A GP with given log-parameters (`[ln ℓ.., ln σf², ln(σn² − floor)]`), no search.
    pub fn with_log_params(
        kind: Kernel,
        x: &[Vec<f64>],
        y: &[f64],
        logp: Vec<f64>,
    ) -> Result<Self, GpError> {
        let d = check_data(x, y)?;
        if logp.len() != d + 2 {
            return Err(GpError::Dimension {
                expected: d + 2,
                got: logp.len(),
            });
        }
        let (y_mean, y_std, ys) = standardise(y);
        let report = FitReport {
            evaluations: 0,
            starts: 0,
            fresh: false,
            objective_per_obs: f64::NAN,
            clamped: 0,
        };
        Self::build(kind, x, y_mean, y_std, &ys, logp, report)
    }

    /// The GP at log-parameters `logp`: the factor of its kernel matrix and `α = K⁻¹ y`, and
    /// the objective there when `report` lacks it.
    fn build(
        kind: Kernel,
        x: &[Vec<f64>],
        y_mean: f64,
        y_std: f64,
        ys: &DVector<f64>,
        logp: Vec<f64>,
        mut report: FitReport,
    ) -> Result<Self, GpError> {
        let n = x.len();
        let hyper = Hyper::from_log(&logp);
        let inv_l2: Vec<f64> = hyper.lengthscales.iter().map(|l| 1.0 / (l * l)).collect();
        let mut k = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in 0..i {
                let (v, _) = kernel_r2(kind, scaled_r2(&x[i], &x[j], &inv_l2), hyper.signal_var);
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
            k[(i, i)] = hyper.signal_var + hyper.noise_var;
        }
        let chol = cholesky(&k)?;
        let alpha = chol.solve(ys);
        if report.objective_per_obs.is_nan() {
            let objective = Objective::new(kind, x, ys, Priors::for_dim(x[0].len()));
            report.objective_per_obs = objective.eval(&logp).map_or(f64::NAN, |(v, _)| v);
        }
        Ok(Self {
            kind,
            x: x.to_vec(),
            alpha,
            chol,
            hyper,
            inv_l2,
            y_mean,
            y_std,
            report,
            log_params: logp,
        })
    }
}
