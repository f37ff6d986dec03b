//! A Gaussian process on the unit cube: Matérn 5/2 or squared-exponential kernel with one
//! lengthscale per input (ARD), standardised outputs, learned observation noise. The
//! hyperparameters maximise the log marginal likelihood (analytic gradients, L-BFGS from several
//! starts, on log-parameters squashed into bounds). Cholesky with jitter escalation.

use argmin::core::{CostFunction, Executor, Gradient};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slimdog_config::Kernel;

/// Bounds of the log-hyperparameters (inputs in the unit cube, outputs standardised).
const LOG_LENGTHSCALE: (f64, f64) = (-4.6, 2.3); // 0.01 .. 10
const LOG_SIGNAL_VAR: (f64, f64) = (-3.0, 3.0); // 0.05 .. 20
const LOG_NOISE_VAR: (f64, f64) = (-13.8, 0.0); // 1e-6 .. 1

const SQRT5: f64 = 2.236_067_977_499_79;

/// Hyperparameters (natural units).
#[derive(Debug, Clone, PartialEq)]
pub struct Hyper {
    /// One lengthscale per input.
    pub lengthscales: Vec<f64>,
    /// Signal variance.
    pub signal_var: f64,
    /// Noise variance.
    pub noise_var: f64,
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

/// The kernel value and, per lengthscale, its derivative with respect to log ℓ.
fn kernel_with_grad(
    kind: Kernel,
    a: &[f64],
    b: &[f64],
    ls: &[f64],
    sf2: f64,
    grad: Option<&mut [f64]>,
) -> f64 {
    let mut r2 = 0.0;
    for i in 0..a.len() {
        let d = (a[i] - b[i]) / ls[i];
        r2 += d * d;
    }
    match kind {
        Kernel::Matern52 => {
            let r = r2.sqrt();
            let e = (-SQRT5 * r).exp();
            let k = sf2 * (1.0 + SQRT5 * r + 5.0 / 3.0 * r2) * e;
            if let Some(g) = grad {
                let c = sf2 * 5.0 / 3.0 * (1.0 + SQRT5 * r) * e;
                for i in 0..a.len() {
                    let d = (a[i] - b[i]) / ls[i];
                    g[i] = c * d * d;
                }
            }
            k
        }
        Kernel::SquaredExponential => {
            let k = sf2 * (-0.5 * r2).exp();
            if let Some(g) = grad {
                for i in 0..a.len() {
                    let d = (a[i] - b[i]) / ls[i];
                    g[i] = k * d * d;
                }
            }
            k
        }
    }
}

/// The kernel value and its gradient with respect to `a`.
fn kernel_grad_x(
    kind: Kernel,
    a: &[f64],
    b: &[f64],
    ls: &[f64],
    sf2: f64,
    grad: &mut [f64],
) -> f64 {
    let mut r2 = 0.0;
    for i in 0..a.len() {
        let d = (a[i] - b[i]) / ls[i];
        r2 += d * d;
    }
    match kind {
        Kernel::Matern52 => {
            let r = r2.sqrt();
            let e = (-SQRT5 * r).exp();
            let c = -sf2 * 5.0 / 3.0 * (1.0 + SQRT5 * r) * e;
            for i in 0..a.len() {
                grad[i] = c * (a[i] - b[i]) / (ls[i] * ls[i]);
            }
            sf2 * (1.0 + SQRT5 * r + 5.0 / 3.0 * r2) * e
        }
        Kernel::SquaredExponential => {
            let k = sf2 * (-0.5 * r2).exp();
            for i in 0..a.len() {
                grad[i] = -k * (a[i] - b[i]) / (ls[i] * ls[i]);
            }
            k
        }
    }
}

fn sigmoid(u: f64) -> f64 {
    1.0 / (1.0 + (-u).exp())
}

fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-9, 1.0 - 1e-9);
    (p / (1.0 - p)).ln()
}

/// Bounds of each log-hyperparameter: d lengthscales, signal, noise.
fn log_bounds(d: usize) -> Vec<(f64, f64)> {
    let mut b = vec![LOG_LENGTHSCALE; d];
    b.push(LOG_SIGNAL_VAR);
    b.push(LOG_NOISE_VAR);
    b
}

/// Cholesky of `k` with jitter added until it succeeds.
fn cholesky(k: &DMatrix<f64>) -> Result<(nalgebra::Cholesky<f64, nalgebra::Dyn>, f64), GpError> {
    let scale = (0..k.nrows())
        .map(|i| k[(i, i)])
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let mut jitter = 0.0;
    for step in 0..10 {
        let mut m = k.clone();
        if jitter > 0.0 {
            for i in 0..m.nrows() {
                m[(i, i)] += jitter;
            }
        }
        if let Some(c) = nalgebra::Cholesky::new(m) {
            return Ok((c, jitter));
        }
        jitter = scale * 1e-10 * 10f64.powi(step);
    }
    Err(GpError::NotPositiveDefinite { jitter })
}

/// A remembered evaluation: log-parameters, value, gradient.
type Memo = (Vec<f64>, f64, Vec<f64>);

/// The negative log marginal likelihood as a function of the squashed hyperparameters.
struct Objective<'a> {
    kind: Kernel,
    x: &'a [Vec<f64>],
    y: &'a DVector<f64>,
    bounds: Vec<(f64, f64)>,
    /// The last evaluation (the line search asks for cost and gradient at the same point).
    memo: std::cell::RefCell<Option<Memo>>,
}

impl Objective<'_> {
    fn unsquash(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .zip(&self.bounds)
            .map(|(u, (lo, hi))| lo + (hi - lo) * sigmoid(*u))
            .collect()
    }

    /// Negative LML and its gradient with respect to the log-hyperparameters.
    fn nll(&self, logp: &[f64]) -> Option<(f64, Vec<f64>)> {
        if let Some((p, v, g)) = self.memo.borrow().as_ref()
            && p.as_slice() == logp
        {
            return Some((*v, g.clone()));
        }
        let d = self.x[0].len();
        let n = self.x.len();
        let ls: Vec<f64> = logp[..d].iter().map(|v| v.exp()).collect();
        let sf2 = logp[d].exp();
        let sn2 = logp[d + 1].exp();
        let mut k = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in 0..i {
                let v = kernel_with_grad(self.kind, &self.x[i], &self.x[j], &ls, sf2, None);
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
            k[(i, i)] = sf2 + sn2;
        }
        let (chol, _) = cholesky(&k).ok()?;
        let alpha = chol.solve(self.y);
        let log_det: f64 = chol
            .l_dirty()
            .diagonal()
            .iter()
            .take(n)
            .map(|v| v.ln())
            .sum::<f64>()
            * 2.0;
        let nll = 0.5 * self.y.dot(&alpha)
            + 0.5 * log_det
            + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        let kinv = chol.inverse();
        // W = alpha alpha^T - K^-1; dNLL/dθ = -0.5 tr(W dK/dθ), accumulated pair by pair.
        let mut grad = vec![0.0; d + 2];
        let mut g = vec![0.0; d];
        let mut trace_w = 0.0;
        for i in 0..n {
            let wii = alpha[i] * alpha[i] - kinv[(i, i)];
            trace_w += wii;
            // Diagonal: dk/dlog l = 0, dk/dlog sf2 = sf2.
            grad[d] += wii * sf2;
            for j in 0..i {
                let wij = alpha[i] * alpha[j] - kinv[(i, j)];
                let kv =
                    kernel_with_grad(self.kind, &self.x[i], &self.x[j], &ls, sf2, Some(&mut g));
                for (gl, gv) in grad.iter_mut().zip(&g) {
                    *gl += 2.0 * wij * gv;
                }
                grad[d] += 2.0 * wij * kv;
            }
        }
        grad[d + 1] = trace_w * sn2;
        for v in &mut grad {
            *v *= -0.5;
        }
        *self.memo.borrow_mut() = Some((logp.to_vec(), nll, grad.clone()));
        Some((nll, grad))
    }
}

impl CostFunction for Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> Result<Self::Output, argmin::core::Error> {
        let logp = self.unsquash(u);
        Ok(self.nll(&logp).map_or(1e300, |(v, _)| v))
    }
}

impl Gradient for Objective<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;

    fn gradient(&self, u: &Self::Param) -> Result<Self::Gradient, argmin::core::Error> {
        let logp = self.unsquash(u);
        let Some((_, g)) = self.nll(&logp) else {
            return Ok(vec![0.0; u.len()]);
        };
        Ok(g.iter()
            .zip(u)
            .zip(&self.bounds)
            .map(|((g, u), (lo, hi))| {
                let s = sigmoid(*u);
                g * (hi - lo) * s * (1.0 - s)
            })
            .collect())
    }
}

/// A fitted GP.
#[derive(Debug, Clone)]
pub struct Gp {
    kind: Kernel,
    x: Vec<Vec<f64>>,
    alpha: DVector<f64>,
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    hyper: Hyper,
    y_mean: f64,
    y_std: f64,
    /// Negative log marginal likelihood at the fitted hyperparameters.
    pub nll: f64,
}

impl Gp {
    /// Fit to inputs `x` (unit cube) and outputs `y`, with `restarts` random starts of the
    /// hyperparameter search besides the default one; `seed` fixes those starts.
    pub fn fit(
        kind: Kernel,
        x: &[Vec<f64>],
        y: &[f64],
        restarts: u32,
        seed: u64,
    ) -> Result<Self, GpError> {
        let n = x.len();
        if n == 0 {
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
        let y_mean = y.iter().sum::<f64>() / n as f64;
        let var = y.iter().map(|v| (v - y_mean).powi(2)).sum::<f64>() / n as f64;
        let y_std = if var.sqrt() > 1e-12 { var.sqrt() } else { 1.0 };
        let ys = DVector::from_iterator(n, y.iter().map(|v| (v - y_mean) / y_std));

        let objective = Objective {
            kind,
            x,
            y: &ys,
            bounds: log_bounds(d),
            memo: std::cell::RefCell::new(None),
        };
        // The default start: lengthscale 0.3, unit signal, noise 1e-2.
        let default_log = {
            let mut v = vec![0.3f64.ln(); d];
            v.push(0.0);
            v.push((1e-2f64).ln());
            v
        };
        let to_u = |logp: &[f64]| -> Vec<f64> {
            logp.iter()
                .zip(&objective.bounds)
                .map(|(v, (lo, hi))| logit((v - lo) / (hi - lo)))
                .collect()
        };
        let mut starts = vec![to_u(&default_log)];
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (n as u64).wrapping_mul(0x9E37_79B9));
        for _ in 0..restarts {
            let logp: Vec<f64> = objective
                .bounds
                .iter()
                .map(|(lo, hi)| rng.random_range(*lo..*hi))
                .collect();
            starts.push(to_u(&logp));
        }
        let mut best: Option<(f64, Vec<f64>)> = None;
        if n > 1 {
            for start in starts {
                // Loose tolerances: the hyperparameters need no more digits than the
                // acquisition can use, and each evaluation of the likelihood costs O(n^3).
                let linesearch = MoreThuenteLineSearch::new();
                let Ok(solver) = LBFGS::new(linesearch, 7)
                    .with_tolerance_grad(1e-3)
                    .and_then(|s| s.with_tolerance_cost(1e-7))
                else {
                    continue;
                };
                let run = Executor::new(
                    Objective {
                        kind,
                        x,
                        y: &ys,
                        bounds: objective.bounds.clone(),
                        memo: std::cell::RefCell::new(None),
                    },
                    solver,
                )
                .configure(|state| state.param(start.clone()).max_iters(40))
                .run();
                let (u, cost) = match run {
                    Ok(res) => {
                        let st = res.state();
                        match st.best_param.clone() {
                            Some(p) => (p, st.best_cost),
                            None => (
                                start.clone(),
                                objective.cost(&start).unwrap_or(f64::INFINITY),
                            ),
                        }
                    }
                    Err(_) => (
                        start.clone(),
                        objective.cost(&start).unwrap_or(f64::INFINITY),
                    ),
                };
                if cost.is_finite() && best.as_ref().is_none_or(|(c, _)| cost < *c) {
                    best = Some((cost, u));
                }
            }
        }
        let logp = match best {
            Some((_, u)) => objective.unsquash(&u),
            None => default_log,
        };
        let hyper = Hyper {
            lengthscales: logp[..d].iter().map(|v| v.exp()).collect(),
            signal_var: logp[d].exp(),
            noise_var: logp[d + 1].exp(),
        };
        Self::with_hyper(kind, x, &ys, hyper, y_mean, y_std)
    }

    fn with_hyper(
        kind: Kernel,
        x: &[Vec<f64>],
        ys: &DVector<f64>,
        hyper: Hyper,
        y_mean: f64,
        y_std: f64,
    ) -> Result<Self, GpError> {
        let n = x.len();
        let mut k = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in 0..=i {
                let v = kernel_with_grad(
                    kind,
                    &x[i],
                    &x[j],
                    &hyper.lengthscales,
                    hyper.signal_var,
                    None,
                );
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
            k[(i, i)] += hyper.noise_var;
        }
        let (chol, _) = cholesky(&k)?;
        let alpha = chol.solve(ys);
        let log_det: f64 = chol
            .l_dirty()
            .diagonal()
            .iter()
            .take(n)
            .map(|v| v.ln())
            .sum::<f64>()
            * 2.0;
        let nll = 0.5 * ys.dot(&alpha)
            + 0.5 * log_det
            + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        Ok(Self {
            kind,
            x: x.to_vec(),
            alpha,
            chol,
            hyper,
            y_mean,
            y_std,
            nll,
        })
    }

    /// The fitted hyperparameters.
    pub fn hyper(&self) -> &Hyper {
        &self.hyper
    }

    /// Posterior mean and standard deviation of the latent function at `z`, in output units.
    pub fn predict(&self, z: &[f64]) -> (f64, f64) {
        let n = self.x.len();
        let ks = DVector::from_iterator(
            n,
            self.x.iter().map(|xi| {
                kernel_with_grad(
                    self.kind,
                    z,
                    xi,
                    &self.hyper.lengthscales,
                    self.hyper.signal_var,
                    None,
                )
            }),
        );
        let mu = ks.dot(&self.alpha);
        let v = self
            .chol
            .l()
            .solve_lower_triangular(&ks)
            .unwrap_or_else(|| DVector::zeros(n));
        let var = (self.hyper.signal_var - v.dot(&v)).max(1e-12);
        (self.y_mean + self.y_std * mu, self.y_std * var.sqrt())
    }

    /// UCB `mu + kappa sigma` at `z`, output units, using `buf` (length n) as scratch: no
    /// allocation, for scoring many candidates.
    pub fn ucb(&self, z: &[f64], kappa: f64, buf: &mut DVector<f64>) -> f64 {
        for (i, xi) in self.x.iter().enumerate() {
            buf[i] = kernel_with_grad(
                self.kind,
                z,
                xi,
                &self.hyper.lengthscales,
                self.hyper.signal_var,
                None,
            );
        }
        let mu = buf.dot(&self.alpha);
        let var = if self.chol.l_dirty().solve_lower_triangular_mut(buf) {
            (self.hyper.signal_var - buf.dot(buf)).max(1e-12)
        } else {
            self.hyper.signal_var
        };
        self.y_mean + self.y_std * (mu + kappa * var.sqrt())
    }

    /// Observations the GP was fitted to.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the GP has no observations (never: fitting needs one).
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// UCB `mu + kappa sigma` at `z` (output units) and its gradient with respect to `z`.
    pub fn ucb_with_grad(&self, z: &[f64], kappa: f64) -> (f64, Vec<f64>) {
        let n = self.x.len();
        let d = z.len();
        let mut ks = DVector::zeros(n);
        let mut dks = DMatrix::zeros(n, d);
        let mut g = vec![0.0; d];
        for (i, xi) in self.x.iter().enumerate() {
            ks[i] = kernel_grad_x(
                self.kind,
                z,
                xi,
                &self.hyper.lengthscales,
                self.hyper.signal_var,
                &mut g,
            );
            for j in 0..d {
                dks[(i, j)] = g[j];
            }
        }
        let mu = ks.dot(&self.alpha);
        let w = self.chol.solve(&ks);
        let var = (self.hyper.signal_var - ks.dot(&w)).max(1e-12);
        let sigma = var.sqrt();
        let dmu = dks.transpose() * &self.alpha;
        let dvar = dks.transpose() * &w * -2.0;
        let grad: Vec<f64> = (0..d)
            .map(|j| self.y_std * (dmu[j] + kappa * dvar[j] / (2.0 * sigma)))
            .collect();
        (self.y_mean + self.y_std * (mu + kappa * sigma), grad)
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

    #[test]
    fn interpolates_a_smooth_function() {
        let x = grid(5);
        let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
        for kind in [Kernel::Matern52, Kernel::SquaredExponential] {
            let gp = Gp::fit(kind, &x, &y, 2, 1).unwrap();
            let (m, s) = gp.predict(&[0.3, 0.6]);
            assert!(
                (m - f(&[0.3, 0.6])).abs() < 0.05,
                "{kind:?}: {m} vs {}",
                f(&[0.3, 0.6])
            );
            assert!(s < 0.1, "{s}");
            let (m0, s0) = gp.predict(&x[7]);
            assert!((m0 - y[7]).abs() < 0.02 && s0 < 0.05);
        }
    }

    #[test]
    fn lml_gradient_matches_finite_differences() {
        let x = grid(4);
        let y: Vec<f64> = x.iter().map(|v| f(v)).collect();
        let ys = DVector::from_vec(y);
        for kind in [Kernel::Matern52, Kernel::SquaredExponential] {
            let obj = Objective {
                kind,
                x: &x,
                y: &ys,
                bounds: log_bounds(2),
                memo: std::cell::RefCell::new(None),
            };
            let p = vec![-1.0, -0.5, 0.3, -3.0];
            let (_, g) = obj.nll(&p).unwrap();
            for i in 0..p.len() {
                let mut a = p.clone();
                let mut b = p.clone();
                a[i] += 1e-6;
                b[i] -= 1e-6;
                let fd = (obj.nll(&a).unwrap().0 - obj.nll(&b).unwrap().0) / 2e-6;
                assert!(
                    (fd - g[i]).abs() < 1e-4 * (1.0 + fd.abs()),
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
        let gp = Gp::fit(Kernel::Matern52, &x, &y, 1, 3).unwrap();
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
    fn robust_where_naive_gps_break() {
        // One point.
        let gp = Gp::fit(Kernel::Matern52, &[vec![0.5, 0.5]], &[3.0], 2, 1).unwrap();
        let (m, s) = gp.predict(&[0.5, 0.5]);
        assert!((m - 3.0).abs() < 1e-6 && s.is_finite());
        // Duplicate points with different values (noise).
        let x = vec![
            vec![0.2, 0.2],
            vec![0.2, 0.2],
            vec![0.8, 0.1],
            vec![0.8, 0.1],
        ];
        let gp = Gp::fit(Kernel::Matern52, &x, &[1.0, 1.2, -1.0, -0.8], 2, 1).unwrap();
        let (m, _) = gp.predict(&[0.2, 0.2]);
        assert!((m - 1.1).abs() < 0.15, "{m}");
        assert!(
            gp.hyper().noise_var > 1e-4,
            "noise learned: {:?}",
            gp.hyper()
        );
        // A constant objective.
        let x = grid(3);
        let gp = Gp::fit(Kernel::Matern52, &x, &[7.0; 9], 2, 1).unwrap();
        let (m, s) = gp.predict(&[0.1, 0.9]);
        assert!((m - 7.0).abs() < 1e-6 && s.is_finite());
        // A wide output range.
        let y: Vec<f64> = x.iter().map(|v| 1e9 * f(v)).collect();
        let gp = Gp::fit(Kernel::Matern52, &x, &y, 2, 1).unwrap();
        assert!(gp.predict(&[0.3, 0.3]).0.is_finite());
        // Bad input.
        assert_eq!(
            Gp::fit(Kernel::Matern52, &[], &[], 1, 1).unwrap_err(),
            GpError::Empty
        );
        assert_eq!(
            Gp::fit(Kernel::Matern52, &[vec![0.1]], &[f64::NAN], 1, 1).unwrap_err(),
            GpError::NotFinite
        );
    }
}
