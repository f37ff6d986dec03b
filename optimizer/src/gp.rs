//! A Gaussian process on the unit cube: Matérn 5/2 or squared-exponential kernel with one
//! lengthscale per input (ARD), standardised outputs, learned observation noise.
//!
//! The hyperparameters are the maximum a posteriori estimate on unconstrained log-parameters
//! (`ln ℓ_k`, `ln σf²`, `ln(σn² − floor)`): the negative log marginal likelihood plus the negative
//! log priors, divided by the number of observations so that its scale (and so the tolerances)
//! does not grow with n. Priors, as BoTorch's current defaults: a dimension-scaled LogNormal on the
//! lengthscales (`ln ℓ ~ N(√2 + ½ ln d, 3)`), a LogNormal on the noise (`N(−4, 1)`), and a
//! LogNormal on the signal variance whose mode is 1 (outputs are standardised). Their densities are
//! taken in natural units, as GPyTorch does, so the effective mode of `ln ℓ` is `μ − s²`. The
//! search is our own L-BFGS with a capped, backtracking step, from a warm start (the previous fit)
//! or from the prior's mode plus seeded random starts; values are clamped to wide safety ranges
//! only at the end. Each evaluation computes the kernel matrix and every gradient term in one pass
//! over precomputed pairwise squared differences; the Cholesky factor and solves come from
//! nalgebra, and the inverse the gradient needs (`K⁻¹`, lower half) from `L⁻¹` without a full
//! inverse.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use slimdog_config::Kernel;

/// The smallest noise variance (standardised outputs): the noise parameter is the excess over it.
pub const NOISE_FLOOR: f64 = 1e-6;

/// Safety ranges applied to the fitted log-parameters at the end (never during the search):
/// lengthscale 1e-3 .. 1e3 (unit cube), signal 1e-4 .. 1e4, noise excess 1e-12 .. 100.
const CLAMP_LOG_LENGTHSCALE: (f64, f64) = (-6.907_755, 6.907_755);
const CLAMP_LOG_SIGNAL_VAR: (f64, f64) = (-9.210_340, 9.210_340);
const CLAMP_LOG_NOISE: (f64, f64) = (-27.631_021, 4.605_170);

const SQRT5: f64 = 2.236_067_977_499_79;

/// L-BFGS settings: history length, relative cost tolerance, gradient tolerance (∞-norm of the
/// per-observation objective), largest step in log units, Armijo constant.
const LBFGS_MEMORY: usize = 7;
const LBFGS_FTOL: f64 = 1e-9;
const LBFGS_GTOL: f64 = 1e-5;
const LBFGS_MAX_STEP: f64 = 1.5;
const ARMIJO: f64 = 1e-4;
/// Iterations of each start of a multi-start fit before the best one is run to convergence.
const SCOUT_ITERS: u32 = 6;

/// A LogNormal prior on a positive hyperparameter `v`: `ln v ~ N(mu, sigma²)`. Its density is
/// taken in natural units, so as a function of `θ = ln v` the negative log density is
/// `(θ − mu)² / (2 sigma²) + θ` (plus a constant).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LogNormal {
    /// Mean of `ln v`.
    pub mu: f64,
    /// Standard deviation of `ln v`.
    pub sigma: f64,
}

impl LogNormal {
    /// Negative log density (natural units) at `θ = ln v`, and its derivative in θ.
    fn neg_log(&self, theta: f64) -> (f64, f64) {
        let s2 = self.sigma * self.sigma;
        let z = theta - self.mu;
        (0.5 * z * z / s2 + theta, z / s2 + 1.0)
    }

    /// The mode of the objective's prior term in θ: `mu − sigma²`.
    pub fn mode_log(&self) -> f64 {
        self.mu - self.sigma * self.sigma
    }
}

/// The priors of the hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Priors {
    /// On each lengthscale (inputs in the unit cube).
    pub lengthscale: LogNormal,
    /// On the signal variance (standardised outputs).
    pub signal_var: LogNormal,
    /// On the noise variance's excess over [`NOISE_FLOOR`] (standardised outputs).
    pub noise_var: LogNormal,
}

impl Priors {
    /// The defaults for `d` inputs.
    pub fn for_dim(d: usize) -> Self {
        Self {
            lengthscale: LogNormal {
                mu: std::f64::consts::SQRT_2 + 0.5 * (d.max(1) as f64).ln(),
                sigma: 3f64.sqrt(),
            },
            signal_var: LogNormal {
                mu: 1.0,
                sigma: 1.0,
            },
            noise_var: LogNormal {
                mu: -4.0,
                sigma: 1.0,
            },
        }
    }

    /// The log-parameters at the priors' modes: the default start of a fresh fit.
    fn mode(&self, d: usize) -> Vec<f64> {
        let mut v = vec![self.lengthscale.mode_log(); d];
        v.push(self.signal_var.mode_log());
        v.push(self.noise_var.mode_log());
        v
    }
}

/// Hyperparameters (natural units: inputs in the unit cube, outputs standardised).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hyper {
    /// One lengthscale per input.
    pub lengthscales: Vec<f64>,
    /// Signal variance.
    pub signal_var: f64,
    /// Noise variance.
    pub noise_var: f64,
}

impl Hyper {
    /// From unconstrained log-parameters `[ln ℓ.., ln σf², ln(σn² − floor)]`.
    pub fn from_log(logp: &[f64]) -> Self {
        let d = logp.len() - 2;
        Self {
            lengthscales: logp[..d].iter().map(|v| v.exp()).collect(),
            signal_var: logp[d].exp(),
            noise_var: NOISE_FLOOR + logp[d + 1].exp(),
        }
    }

    /// The unconstrained log-parameters.
    pub fn to_log(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.lengthscales.iter().map(|l| l.ln()).collect();
        v.push(self.signal_var.ln());
        v.push((self.noise_var - NOISE_FLOOR).max(1e-300).ln());
        v
    }
}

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

/// Why a GP could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpError {
    /// No data.
    #[error("gp: no observations")]
    Empty,
    /// Inputs of different dimension.
    #[error("gp: an input has dimension {got}, expected {expected}")]
    Dimension {
        /// Expected.
        expected: usize,
        /// Got.
        got: usize,
    },
    /// A value is not finite.
    #[error("gp: an observation is not finite")]
    NotFinite,
    /// The kernel matrix stayed indefinite even with the largest jitter.
    #[error("gp: the kernel matrix is not positive definite even with jitter {jitter}")]
    NotPositiveDefinite {
        /// The largest jitter tried.
        jitter: f64,
    },
}

/// `exp(x)` for `x ≤ 0` (the kernels' arguments), inline so that kernel loops vectorise:
/// `x = k ln 2 + r` with `|r| ≤ ln 2 / 2` (ln 2 split in two parts for an exact product), a
/// degree-13 Taylor polynomial of `e^r` (truncation below 3e-17 relative), and `2^k` put in the
/// exponent bits. Relative error within a few ulp; below −708 it returns 0 (the kernel values are
/// then far below any jitter).
#[inline]
fn exp_neg(x: f64) -> f64 {
    const LN2_HI: f64 = 0.693_147_180_369_123_8;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52: adding it rounds to an integer
    // Branch-free (so loops over many values vectorise): below −708 the result is e^−708.
    let x = x.max(-708.0);
    let t = x * std::f64::consts::LOG2_E + ROUND;
    let k = t - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    // t's low mantissa bits hold k (two's complement): 2^k from integer adds and a shift.
    let ki = t.to_bits().wrapping_sub(ROUND.to_bits());
    let bits = ki.wrapping_add(1023) << 52;
    p * f64::from_bits(bits)
}

/// Kernel value and the common factor of its derivatives, from the scaled squared distance
/// `r2 = Σ (Δ_k / ℓ_k)²`: `∂k/∂ln ℓ_k = c Δ_k² / ℓ_k²` and `∂k/∂a_k = −c Δ_k / ℓ_k²`.
#[inline]
fn kernel_r2(kind: Kernel, r2: f64, sf2: f64) -> (f64, f64) {
    match kind {
        Kernel::Matern52 => {
            let r = r2.sqrt();
            let e = exp_neg(-SQRT5 * r);
            let k = sf2 * (1.0 + SQRT5 * r + 5.0 / 3.0 * r2) * e;
            (k, sf2 * 5.0 / 3.0 * (1.0 + SQRT5 * r) * e)
        }
        Kernel::SquaredExponential => {
            let k = sf2 * exp_neg(-0.5 * r2);
            (k, k)
        }
    }
}

#[inline]
fn scaled_r2(a: &[f64], b: &[f64], inv_l2: &[f64]) -> f64 {
    let mut r2 = 0.0;
    for k in 0..a.len() {
        let d = a[k] - b[k];
        r2 += d * d * inv_l2[k];
    }
    r2
}

/// Cholesky of `k` with jitter added until it succeeds.
fn cholesky(k: &DMatrix<f64>) -> Result<nalgebra::Cholesky<f64, nalgebra::Dyn>, GpError> {
    if let Some(c) = nalgebra::Cholesky::new(k.clone()) {
        return Ok(c);
    }
    let scale = (0..k.nrows())
        .map(|i| k[(i, i)])
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let mut jitter = 0.0;
    for step in 0..9 {
        jitter = scale * 1e-10 * 10f64.powi(step);
        let mut m = k.clone();
        for i in 0..m.nrows() {
            m[(i, i)] += jitter;
        }
        if let Some(c) = nalgebra::Cholesky::new(m) {
            return Ok(c);
        }
    }
    Err(GpError::NotPositiveDefinite { jitter })
}

/// `L⁻¹` of a lower-triangular `l` (n × n, column-major, upper part ignored), column-major,
/// by forward substitution on each unit vector, skipping the known zeros (n³/6 multiply-adds).
fn lower_inverse(l: &[f64], n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for j in 0..n {
        let col = &mut m[j * n..(j + 1) * n];
        col[j] = 1.0;
        for k in j..n {
            let xk = col[k] / l[k * n + k];
            col[k] = xk;
            if xk != 0.0 {
                let lk = &l[k * n + k + 1..(k + 1) * n];
                for (c, lv) in col[k + 1..].iter_mut().zip(lk) {
                    *c -= lv * xk;
                }
            }
        }
    }
    m
}

/// The negative log posterior of the hyperparameters per observation, with precomputed
/// pairwise squared differences.
struct Objective<'a> {
    kind: Kernel,
    n: usize,
    d: usize,
    /// `(x_i,k − x_j,k)²` for pairs i > j in the order (1,0), (2,0), (2,1), ..., d per pair.
    diffs: Vec<f64>,
    y: &'a DVector<f64>,
    priors: Priors,
    evaluations: std::cell::Cell<u32>,
}

impl<'a> Objective<'a> {
    fn new(kind: Kernel, x: &[Vec<f64>], y: &'a DVector<f64>, priors: Priors) -> Self {
        let n = x.len();
        let d = x.first().map_or(0, Vec::len);
        let mut diffs = Vec::with_capacity(n * n.saturating_sub(1) / 2 * d);
        for i in 1..n {
            for j in 0..i {
                for (a, b) in x[i].iter().zip(&x[j]) {
                    let v = a - b;
                    diffs.push(v * v);
                }
            }
        }
        Self {
            kind,
            n,
            d,
            diffs,
            y,
            priors,
            evaluations: std::cell::Cell::new(0),
        }
    }

    /// The objective and its gradient at `theta`; None when the kernel matrix cannot be
    /// factored or a value is not finite.
    fn eval(&self, theta: &[f64]) -> Option<(f64, Vec<f64>)> {
        self.evaluations.set(self.evaluations.get() + 1);
        let (n, d) = (self.n, self.d);
        if theta.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let inv_l2: Vec<f64> = theta[..d].iter().map(|t| (-2.0 * t).exp()).collect();
        let sf2 = theta[d].exp();
        let noise_excess = theta[d + 1].exp();
        let sn2 = NOISE_FLOOR + noise_excess;
        let pairs = n * (n - 1) / 2;
        let mut kv = Vec::with_capacity(pairs);
        let mut cv = Vec::with_capacity(pairs);
        let mut k = DMatrix::zeros(n, n);
        {
            let ks = k.as_mut_slice();
            let mut p = 0;
            for i in 1..n {
                for j in 0..i {
                    let dp = &self.diffs[p * d..(p + 1) * d];
                    let mut r2 = 0.0;
                    for (dv, w) in dp.iter().zip(&inv_l2) {
                        r2 += dv * w;
                    }
                    let (v, c) = kernel_r2(self.kind, r2, sf2);
                    ks[j * n + i] = v;
                    ks[i * n + j] = v;
                    kv.push(v);
                    cv.push(c);
                    p += 1;
                }
            }
            for i in 0..n {
                ks[i * n + i] = sf2 + sn2;
            }
        }
        let chol = nalgebra::Cholesky::new(k)?;
        let alpha = chol.solve(self.y);
        let l = chol.l_dirty().as_slice();
        let log_det: f64 = (0..n).map(|i| l[i * n + i].ln()).sum::<f64>() * 2.0;
        let nll = 0.5 * self.y.dot(&alpha)
            + 0.5 * log_det
            + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        // K⁻¹ = L⁻ᵀ L⁻¹: entry (i, j), i ≥ j, is the dot of columns i and j of L⁻¹ from row i.
        let m = lower_inverse(l, n);
        let kinv = |i: usize, j: usize| -> f64 {
            dot(&m[i * n + i..(i + 1) * n], &m[j * n + i..(j + 1) * n])
        };
        // W = ααᵀ − K⁻¹; ∂NLL/∂θ = −½ tr(W ∂K/∂θ), one pass over the pairs.
        let mut acc = vec![0.0; d];
        let mut sf2_term = 0.0;
        let mut trace_w = 0.0;
        for i in 0..n {
            trace_w += alpha[i] * alpha[i] - kinv(i, i);
        }
        let mut p = 0;
        for i in 1..n {
            for j in 0..i {
                let w = alpha[i] * alpha[j] - kinv(i, j);
                let wc = w * cv[p];
                let dp = &self.diffs[p * d..(p + 1) * d];
                for (a, dv) in acc.iter_mut().zip(dp) {
                    *a += wc * dv;
                }
                sf2_term += w * kv[p];
                p += 1;
            }
        }
        let mut grad = Vec::with_capacity(d + 2);
        for (a, w) in acc.iter().zip(&inv_l2) {
            grad.push(-a * w);
        }
        grad.push(-0.5 * (trace_w * sf2 + 2.0 * sf2_term));
        grad.push(-0.5 * trace_w * noise_excess);
        // Priors.
        let mut value = nll;
        for (kk, g) in grad.iter_mut().enumerate() {
            let prior = if kk < d {
                &self.priors.lengthscale
            } else if kk == d {
                &self.priors.signal_var
            } else {
                &self.priors.noise_var
            };
            let (pv, pg) = prior.neg_log(theta[kk]);
            value += pv;
            *g += pg;
        }
        let scale = 1.0 / n as f64;
        for g in &mut grad {
            *g *= scale;
        }
        let value = value * scale;
        (value.is_finite() && grad.iter().all(|g| g.is_finite())).then_some((value, grad))
    }
}

/// A dot product with four independent accumulators (a sum in one register is one long chain
/// of dependent additions; four chains keep the FPU busy and let the compiler vectorise).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(u, v)| u * v)
        .sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// L-BFGS with a backtracking (Armijo) line search whose first step is capped at
/// `LBFGS_MAX_STEP` in the ∞-norm. Stops on a small gradient, a relative decrease below
/// `LBFGS_FTOL`, a failed line search, or `max_iters`. Returns the best point and value.
/// A function's value and gradient, None where it cannot be evaluated.
type ValueGrad<'a> = &'a dyn Fn(&[f64]) -> Option<(f64, Vec<f64>)>;

fn lbfgs(f: ValueGrad<'_>, x0: Vec<f64>, max_iters: u32) -> Option<(Vec<f64>, f64)> {
    let (mut fx, mut g) = f(&x0)?;
    let mut x = x0;
    let mut hist: std::collections::VecDeque<(Vec<f64>, Vec<f64>, f64)> =
        std::collections::VecDeque::with_capacity(LBFGS_MEMORY);
    for _ in 0..max_iters {
        if inf_norm(&g) <= LBFGS_GTOL {
            break;
        }
        // Two-loop recursion.
        let mut q = g.clone();
        let mut alphas = Vec::with_capacity(hist.len());
        for (s, y, rho) in hist.iter().rev() {
            let a = rho * dot(s, &q);
            for (qv, yv) in q.iter_mut().zip(y) {
                *qv -= a * yv;
            }
            alphas.push(a);
        }
        let gamma = match hist.back() {
            Some((s, y, _)) => dot(s, y) / dot(y, y),
            None => 1.0 / inf_norm(&g).max(1.0),
        };
        for v in &mut q {
            *v *= gamma;
        }
        for ((s, y, rho), a) in hist.iter().zip(alphas.iter().rev()) {
            let b = rho * dot(y, &q);
            for (qv, sv) in q.iter_mut().zip(s) {
                *qv += sv * (a - b);
            }
        }
        let mut p: Vec<f64> = q.iter().map(|v| -v).collect();
        let mut slope = dot(&g, &p);
        if slope.is_nan() || slope >= 0.0 {
            hist.clear();
            let s = 1.0 / inf_norm(&g).max(1.0);
            p = g.iter().map(|v| -v * s).collect();
            slope = dot(&g, &p);
        }
        let norm = inf_norm(&p);
        if norm > LBFGS_MAX_STEP {
            let s = LBFGS_MAX_STEP / norm;
            for v in &mut p {
                *v *= s;
            }
            slope *= s;
        }
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let xn: Vec<f64> = x.iter().zip(&p).map(|(a, b)| a + t * b).collect();
            if let Some((fnew, gnew)) = f(&xn)
                && fnew <= fx + ARMIJO * t * slope
            {
                accepted = Some((xn, fnew, gnew));
                break;
            }
            t *= 0.5;
        }
        let Some((xn, fnew, gnew)) = accepted else {
            break;
        };
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let yv: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &yv);
        if sy > 1e-12 * dot(&yv, &yv).sqrt() * dot(&s, &s).sqrt() && sy > 0.0 {
            if hist.len() == LBFGS_MEMORY {
                hist.pop_front();
            }
            hist.push_back((s, yv, 1.0 / sy));
        }
        let decrease = fx - fnew;
        x = xn;
        g = gnew;
        let prev = fx;
        fx = fnew;
        if decrease <= LBFGS_FTOL * prev.abs().max(fx.abs()).max(1.0) {
            break;
        }
    }
    Some((x, fx))
}

/// A fitted GP.
#[derive(Debug, Clone)]
pub struct Gp {
    kind: Kernel,
    x: Vec<Vec<f64>>,
    alpha: DVector<f64>,
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    hyper: Hyper,
    inv_l2: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    report: FitReport,
    log_params: Vec<f64>,
}

/// Standardise `y`: mean, standard deviation (1 for a constant) and the standardised values.
fn standardise(y: &[f64]) -> (f64, f64, DVector<f64>) {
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
        let mut starts: Vec<Vec<f64>> = Vec::new();
        if opts.fresh || opts.warm_start.is_none() {
            starts.push(priors.mode(d));
            let mut rng = ChaCha8Rng::seed_from_u64(
                opts.seed ^ (n as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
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
        let mut best: Option<(f64, Vec<f64>)> = None;
        if n > 1 {
            // Several starts: a few iterations each, then only the best is run to convergence
            // (the others' basins are rarely better once they trail after a few steps).
            let f = |t: &[f64]| objective.eval(t);
            let scout = if starts.len() > 1 { SCOUT_ITERS } else { 200 };
            for start in &starts {
                let Some((t, v)) = lbfgs(&f, start.clone(), scout) else {
                    continue;
                };
                if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
                    best = Some((v, t));
                }
            }
            if starts.len() > 1
                && let Some((_, t)) = &best
                && let Some((t2, v2)) = lbfgs(&f, t.clone(), 200)
            {
                best = Some((v2, t2));
            }
        }
        let (objective_per_obs, mut logp) = best.unwrap_or_else(|| (f64::NAN, priors.mode(d)));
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
        let report = FitReport {
            evaluations: objective.evaluations.get(),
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

    /// The fitted hyperparameters (unit-cube inputs, standardised outputs).
    pub fn hyper(&self) -> &Hyper {
        &self.hyper
    }

    /// How the fit went.
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    /// The fitted unconstrained log-parameters (a warm start for the next fit).
    pub fn log_params(&self) -> &[f64] {
        &self.log_params
    }

    /// The output scale: standardised units times this are output units.
    pub fn y_std(&self) -> f64 {
        self.y_std
    }

    /// The output mean.
    pub fn y_mean(&self) -> f64 {
        self.y_mean
    }

    /// The noise's standard deviation in output units.
    pub fn noise_std(&self) -> f64 {
        self.hyper.noise_var.sqrt() * self.y_std
    }

    /// Observations the GP was fitted to.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the GP has no observations (never: fitting needs one).
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Posterior mean and standard deviation of the latent function at `z`, in output units.
    pub fn predict(&self, z: &[f64]) -> (f64, f64) {
        let n = self.x.len();
        let mut ks = DVector::zeros(n);
        for (i, xi) in self.x.iter().enumerate() {
            ks[i] = kernel_r2(
                self.kind,
                scaled_r2(z, xi, &self.inv_l2),
                self.hyper.signal_var,
            )
            .0;
        }
        let mu = ks.dot(&self.alpha);
        let var = if self.chol.l_dirty().solve_lower_triangular_mut(&mut ks) {
            (self.hyper.signal_var - ks.dot(&ks)).max(1e-12)
        } else {
            self.hyper.signal_var
        };
        (self.y_mean + self.y_std * mu, self.y_std * var.sqrt())
    }

    /// Posterior means and standard deviations at many points (output units), in blocks of
    /// points small enough for the first-level cache: the cross-kernel rows, the means as
    /// row sums weighted by α, and the variances by one forward substitution with all the
    /// block's points as right-hand sides (each step an axpy over the points).
    pub fn predict_many(&self, zs: &[Vec<f64>]) -> Vec<(f64, f64)> {
        const BLOCK: usize = 64;
        let n = self.x.len();
        let l = self.chol.l_dirty().as_slice();
        let sf2 = self.hyper.signal_var;
        let mut out = Vec::with_capacity(zs.len());
        let mut v = vec![0.0; n * BLOCK];
        let d = self.inv_l2.len();
        let mut coords = vec![0.0; d * BLOCK];
        for chunk in zs.chunks(BLOCK) {
            let m = chunk.len();
            // The block's coordinates by dimension, so that each kernel row is computed over
            // contiguous values (and vectorises): squared distances, then the kernel.
            for (c, z) in chunk.iter().enumerate() {
                for (k, zk) in z.iter().enumerate().take(d) {
                    coords[k * m + c] = *zk;
                }
            }
            for (i, xi) in self.x.iter().enumerate() {
                let row = &mut v[i * m..(i + 1) * m];
                row.fill(0.0);
                for k in 0..d {
                    let (xk, w) = (xi[k], self.inv_l2[k]);
                    for (r, zc) in row.iter_mut().zip(&coords[k * m..(k + 1) * m]) {
                        let diff = zc - xk;
                        *r += diff * diff * w;
                    }
                }
                match self.kind {
                    Kernel::Matern52 => {
                        for r in row.iter_mut() {
                            let r2 = *r;
                            let rr = r2.sqrt();
                            *r = sf2 * (1.0 + SQRT5 * rr + 5.0 / 3.0 * r2) * exp_neg(-SQRT5 * rr);
                        }
                    }
                    Kernel::SquaredExponential => {
                        for r in row.iter_mut() {
                            *r = sf2 * exp_neg(-0.5 * *r);
                        }
                    }
                }
            }
            let mut mu = [0.0; BLOCK];
            for i in 0..n {
                let a = self.alpha[i];
                for (mv, r) in mu.iter_mut().zip(&v[i * m..(i + 1) * m]) {
                    *mv += a * r;
                }
            }
            let mut ss = [0.0; BLOCK];
            for i in 0..n {
                let (done, rest) = v.split_at_mut(i * m);
                let row = &mut rest[..m];
                for j in 0..i {
                    let lij = l[j * n + i];
                    if lij != 0.0 {
                        for (r, q) in row.iter_mut().zip(&done[j * m..(j + 1) * m]) {
                            *r -= lij * q;
                        }
                    }
                }
                let inv = 1.0 / l[i * n + i];
                for (r, sv) in row.iter_mut().zip(ss.iter_mut()) {
                    *r *= inv;
                    *sv += *r * *r;
                }
            }
            for c in 0..m {
                let var = (sf2 - ss[c]).max(1e-12);
                let var = if var.is_finite() { var } else { sf2 };
                out.push((self.y_mean + self.y_std * mu[c], self.y_std * var.sqrt()));
            }
        }
        out
    }

    /// Posterior mean and standard deviation at `z` (output units) and their gradients with
    /// respect to `z`.
    pub fn predict_with_grad(&self, z: &[f64]) -> (f64, f64, Vec<f64>, Vec<f64>) {
        let n = self.x.len();
        let d = z.len();
        let mut ks = DVector::zeros(n);
        let mut dks = DMatrix::zeros(d, n);
        for (i, xi) in self.x.iter().enumerate() {
            let (k, c) = kernel_r2(
                self.kind,
                scaled_r2(z, xi, &self.inv_l2),
                self.hyper.signal_var,
            );
            ks[i] = k;
            for j in 0..d {
                dks[(j, i)] = -c * (z[j] - xi[j]) * self.inv_l2[j];
            }
        }
        let mu = ks.dot(&self.alpha);
        let w = self.chol.solve(&ks);
        let var = (self.hyper.signal_var - ks.dot(&w)).max(1e-12);
        let sigma = var.sqrt();
        let dmu = &dks * &self.alpha;
        let dvar = &dks * &w * -2.0;
        let dmu_out: Vec<f64> = dmu.iter().map(|v| self.y_std * v).collect();
        let dsigma_out: Vec<f64> = dvar
            .iter()
            .map(|v| self.y_std * v / (2.0 * sigma))
            .collect();
        (
            self.y_mean + self.y_std * mu,
            self.y_std * sigma,
            dmu_out,
            dsigma_out,
        )
    }

    /// UCB `mu + kappa sigma` at `z` (output units) and its gradient with respect to `z`.
    pub fn ucb_with_grad(&self, z: &[f64], kappa: f64) -> (f64, Vec<f64>) {
        let (mu, sigma, dmu, dsigma) = self.predict_with_grad(z);
        let g = dmu
            .iter()
            .zip(&dsigma)
            .map(|(a, b)| a + kappa * b)
            .collect();
        (mu + kappa * sigma, g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(x: &[f64]) -> f64 {
        (3.0 * x[0]).sin() + x[1] * x[1]
    }

    fn grid(n: usize) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        for i in 0..n {
            for j in 0..n {
                out.push(vec![i as f64 / (n - 1) as f64, j as f64 / (n - 1) as f64]);
            }
        }
        out
    }

    fn fresh() -> FitOptions {
        FitOptions::fresh(2, 1)
    }

    #[test]
    fn the_inline_exponential_is_the_exponential() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -707.9 * f64::from(i) / 200_000.0;
            let rel = (exp_neg(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 4e-16, "worst relative error {worst}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert!(exp_neg(-800.0) < 1e-300 && exp_neg(-800.0) >= 0.0);
    }

    #[test]
    fn interpolates_a_smooth_function() {
        let x = grid(5);
        let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
        for kind in [Kernel::Matern52, Kernel::SquaredExponential] {
            let gp = Gp::fit(kind, &x, &y, &fresh()).unwrap();
            let (m, s) = gp.predict(&[0.3, 0.6]);
            assert!(
                (m - f(&[0.3, 0.6])).abs() < 0.05,
                "{kind:?}: {m} vs {}",
                f(&[0.3, 0.6])
            );
            assert!(s < 0.1, "{s}");
            let (m0, s0) = gp.predict(&x[7]);
            assert!((m0 - y[7]).abs() < 0.02 && s0 < 0.05);
            // The batch form agrees with the single one.
            let zs = vec![vec![0.3, 0.6], x[7].clone(), vec![0.95, 0.05]];
            for (z, (mb, sb)) in zs.iter().zip(gp.predict_many(&zs)) {
                let (m1, s1) = gp.predict(z);
                assert!((m1 - mb).abs() < 1e-9 && (s1 - sb).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn posterior_gradient_matches_finite_differences() {
        let x = grid(4);
        let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
        let ys = DVector::from_vec(y);
        for kind in [Kernel::Matern52, Kernel::SquaredExponential] {
            let obj = Objective::new(kind, &x, &ys, Priors::for_dim(2));
            let p = vec![-1.0, -0.5, 0.3, -3.0];
            let (_, g) = obj.eval(&p).unwrap();
            for i in 0..p.len() {
                let mut a = p.clone();
                let mut b = p.clone();
                a[i] += 1e-6;
                b[i] -= 1e-6;
                let fd = (obj.eval(&a).unwrap().0 - obj.eval(&b).unwrap().0) / 2e-6;
                assert!(
                    (fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "{kind:?} {i}: {fd} vs {}",
                    g[i]
                );
            }
        }
    }

    #[test]
    fn ucb_gradient_matches_finite_differences() {
        let x = grid(3);
        let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
        let gp = Gp::fit(Kernel::Matern52, &x, &y, &FitOptions::fresh(1, 3)).unwrap();
        let z = [0.37, 0.81];
        let (_, g) = gp.ucb_with_grad(&z, 2.0);
        for i in 0..2 {
            let mut a = z;
            let mut b = z;
            a[i] += 1e-6;
            b[i] -= 1e-6;
            let fd = (gp.ucb_with_grad(&a, 2.0).0 - gp.ucb_with_grad(&b, 2.0).0) / 2e-6;
            assert!(
                (fd - g[i]).abs() < 1e-4 * (1.0 + fd.abs()),
                "{i}: {fd} vs {}",
                g[i]
            );
        }
    }

    #[test]
    fn the_inverse_from_the_factor_is_the_inverse() {
        let x = grid(4);
        let (_, _, ys) = standardise(&x.iter().map(|v| f(v)).collect::<Vec<_>>());
        let gp = Gp::with_log_params(
            Kernel::Matern52,
            &x,
            ys.as_slice(),
            vec![-1.0, -0.7, 0.0, -4.0],
        )
        .unwrap();
        let n = x.len();
        let l = gp.chol.l();
        let m = lower_inverse(l.as_slice(), n);
        let m = DMatrix::from_column_slice(n, n, &m);
        let eye = &l * &m;
        for i in 0..n {
            for j in 0..n {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (eye[(i, j)] - want).abs() < 1e-9,
                    "({i},{j}) {}",
                    eye[(i, j)]
                );
            }
        }
    }

    /// Box–Muller normal draws.
    fn normals(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| {
                let u1: f64 = rng.random::<f64>().max(1e-300);
                let u2: f64 = rng.random();
                (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
            })
            .collect()
    }

    #[test]
    fn fitted_hyperparameters_recover_those_of_the_gp_that_drew_the_data() {
        // 150 points in 2-D drawn from a Matérn 5/2 GP with lengthscales 0.15 and 0.6, signal
        // variance 1 and noise variance 0.01 (noise std 0.1).
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 150;
        let x: Vec<Vec<f64>> = (0..n)
            .map(|_| vec![rng.random::<f64>(), rng.random::<f64>()])
            .collect();
        let truth = [0.15f64, 0.6];
        let inv_l2: Vec<f64> = truth.iter().map(|l| 1.0 / (l * l)).collect();
        let mut k = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                k[(i, j)] = kernel_r2(Kernel::Matern52, scaled_r2(&x[i], &x[j], &inv_l2), 1.0).0;
            }
            k[(i, i)] += 1e-9;
        }
        let l = nalgebra::Cholesky::new(k).unwrap().l();
        let f = &l * DVector::from_vec(normals(&mut rng, n));
        let eps = normals(&mut rng, n);
        let y: Vec<f64> = (0..n).map(|i| f[i] + 0.1 * eps[i]).collect();
        let gp = Gp::fit(Kernel::Matern52, &x, &y, &FitOptions::fresh(3, 5)).unwrap();
        let h = gp.hyper();
        let s2 = gp.y_std() * gp.y_std();
        for (got, want) in h.lengthscales.iter().zip(truth) {
            assert!(
                (got / want - 1.0).abs() < 0.35,
                "lengthscale {got} for {want}: {h:?}"
            );
        }
        let signal = h.signal_var * s2;
        assert!(
            (0.4..2.5).contains(&signal),
            "signal variance {signal} for 1: {h:?}"
        );
        let noise = h.noise_var * s2;
        assert!(
            (0.004..0.025).contains(&noise),
            "noise variance {noise} for 0.01: {h:?}"
        );
        assert_eq!(gp.report().clamped, 0);
        assert!(gp.report().evaluations > 0);
    }

    #[test]
    fn a_warm_start_from_the_optimum_stays_there_in_few_evaluations() {
        let x = grid(5);
        let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
        let cold = Gp::fit(Kernel::Matern52, &x, &y, &FitOptions::fresh(2, 1)).unwrap();
        let warm = Gp::fit(
            Kernel::Matern52,
            &x,
            &y,
            &FitOptions {
                fresh: false,
                restarts: 0,
                seed: 1,
                warm_start: Some(cold.log_params().to_vec()),
            },
        )
        .unwrap();
        assert!(warm.report().evaluations < cold.report().evaluations / 2);
        assert!(warm.report().objective_per_obs <= cold.report().objective_per_obs + 1e-9);
        assert_eq!(warm.report().starts, 1);
    }

    #[test]
    fn robust_where_naive_gps_break() {
        // One point.
        let gp = Gp::fit(Kernel::Matern52, &[vec![0.5, 0.5]], &[3.0], &fresh()).unwrap();
        let (m, s) = gp.predict(&[0.5, 0.5]);
        assert!((m - 3.0).abs() < 1e-6 && s.is_finite());
        // Duplicate points with different values (noise).
        let x = vec![
            vec![0.2, 0.2],
            vec![0.2, 0.2],
            vec![0.8, 0.1],
            vec![0.8, 0.1],
        ];
        let gp = Gp::fit(Kernel::Matern52, &x, &[1.0, 1.2, -1.0, -0.8], &fresh()).unwrap();
        let (m, _) = gp.predict(&[0.2, 0.2]);
        assert!((m - 1.1).abs() < 0.15, "{m}");
        assert!(
            gp.hyper().noise_var > 1e-4,
            "noise learned: {:?}",
            gp.hyper()
        );
        // A constant objective.
        let x = grid(3);
        let gp = Gp::fit(Kernel::Matern52, &x, &[7.0; 9], &fresh()).unwrap();
        let (m, s) = gp.predict(&[0.1, 0.9]);
        assert!((m - 7.0).abs() < 1e-6 && s.is_finite());
        // A wide output range.
        let y: Vec<f64> = x.iter().map(|v| 1e9 * f(v)).collect();
        let gp = Gp::fit(Kernel::Matern52, &x, &y, &fresh()).unwrap();
        assert!(gp.predict(&[0.3, 0.3]).0.is_finite());
        // Bad input.
        assert_eq!(
            Gp::fit(Kernel::Matern52, &[], &[], &fresh()).unwrap_err(),
            GpError::Empty
        );
        assert_eq!(
            Gp::fit(Kernel::Matern52, &[vec![0.1]], &[f64::NAN], &fresh()).unwrap_err(),
            GpError::NotFinite
        );
    }
}
