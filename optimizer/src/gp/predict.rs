//! The posterior of a fitted [`Gp`]: mean and standard deviation at one point or at many (in
//! cache-sized blocks), their gradients, and the UCB with its gradient.

use nalgebra::{DMatrix, DVector};

use super::Gp;
use super::kernel::{cross_row, kernel_r2, scaled_r2};
use super::linalg::forward_substitute_rows;

impl Gp {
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
                cross_row(self.kind, sf2, xi, &self.inv_l2, &coords, row);
            }
            let mut mu = [0.0; BLOCK];
            for i in 0..n {
                let a = self.alpha[i];
                for (mv, r) in mu.iter_mut().zip(&v[i * m..(i + 1) * m]) {
                    *mv += a * r;
                }
            }
            let mut ss = [0.0; BLOCK];
            forward_substitute_rows(l, n, &mut v, m, &mut ss);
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
