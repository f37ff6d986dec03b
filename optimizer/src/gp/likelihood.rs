//! The objective of a fit: the negative log posterior of the hyperparameters per observation
//! and its gradient, in one pass over precomputed pairwise squared differences.

use nalgebra::{DMatrix, DVector};
use slimdog_config::Kernel;

use super::NOISE_FLOOR;
use super::kernel::kernel_r2;
use super::linalg::lower_inverse;
use super::prior::Priors;
use crate::lbfgs::dot;

/// The negative log posterior of the hyperparameters per observation, with precomputed
/// pairwise squared differences.
pub(super) struct Objective<'a> {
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
    pub(super) fn new(kind: Kernel, x: &[Vec<f64>], y: &'a DVector<f64>, priors: Priors) -> Self {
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

    /// Evaluations so far (value and gradient).
    pub(super) fn evaluations(&self) -> u32 {
        self.evaluations.get()
    }

    /// The objective and its gradient at `theta`; None when the kernel matrix cannot be
    /// factored or a value is not finite.
    pub(super) fn eval(&self, theta: &[f64]) -> Option<(f64, Vec<f64>)> {
        self.evaluations.set(self.evaluations.get() + 1);
        let (n, d) = (self.n, self.d);
        if theta.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let inv_l2: Vec<f64> = theta[..d].iter().map(|t| (-2.0 * t).exp()).collect();
        let sf2 = theta[d].exp();
        let noise_excess = theta[d + 1].exp();
        let sn2 = NOISE_FLOOR + noise_excess;
        let (k, kv, cv) = self.kernel_matrix(&inv_l2, sf2, sn2);
        let chol = nalgebra::Cholesky::new(k)?;
        let alpha = chol.solve(self.y);
        let l = chol.l_dirty().as_slice();
        let log_det: f64 = (0..n).map(|i| l[i * n + i].ln()).sum::<f64>() * 2.0;
        let nll = 0.5 * self.y.dot(&alpha)
            + 0.5 * log_det
            + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        let m = lower_inverse(l, n);
        let (acc, sf2_term, trace_w) = self.trace_terms(&alpha, &m, &kv, &cv);
        let mut grad = Vec::with_capacity(d + 2);
        for (a, w) in acc.iter().zip(&inv_l2) {
            grad.push(-a * w);
        }
        grad.push(-0.5 * (trace_w * sf2 + 2.0 * sf2_term));
        grad.push(-0.5 * trace_w * noise_excess);
        let value = self.add_priors(theta, nll, &mut grad);
        let scale = 1.0 / n as f64;
        for g in &mut grad {
            *g *= scale;
        }
        let value = value * scale;
        (value.is_finite() && grad.iter().all(|g| g.is_finite())).then_some((value, grad))
    }

    /// The kernel matrix `K` (noise on the diagonal) at inverse squared lengthscales `inv_l2`,
    /// signal variance `sf2` and noise variance `sn2`, with the kernel values and the common
    /// factors of their derivatives for the pairs i > j, in the order of `diffs`.
    fn kernel_matrix(
        &self,
        inv_l2: &[f64],
        sf2: f64,
        sn2: f64,
    ) -> (DMatrix<f64>, Vec<f64>, Vec<f64>) {
        let (n, d) = (self.n, self.d);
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
                    for (dv, w) in dp.iter().zip(inv_l2) {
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
        (k, kv, cv)
    }

    /// The traces the likelihood's gradient needs, from `α = K⁻¹ y`, `m = L⁻¹` (column-major)
    /// and the pairs' kernel values `kv` and derivative factors `cv`: with `W = ααᵀ − K⁻¹`, per
    /// lengthscale `Σ_pairs W c Δ²`, then `Σ_pairs W k`, then `tr W`.
    fn trace_terms(
        &self,
        alpha: &DVector<f64>,
        m: &[f64],
        kv: &[f64],
        cv: &[f64],
    ) -> (Vec<f64>, f64, f64) {
        let (n, d) = (self.n, self.d);
        // K⁻¹ = L⁻ᵀ L⁻¹: entry (i, j), i ≥ j, is the dot of columns i and j of L⁻¹ from row i.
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
        (acc, sf2_term, trace_w)
    }

    /// The priors' negative log densities added to `nll` (returned) and their derivatives to
    /// `grad`.
    fn add_priors(&self, theta: &[f64], nll: f64, grad: &mut [f64]) -> f64 {
        let d = self.d;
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
        value
    }
}
