//! The priors of the GP's hyperparameters: a LogNormal on each lengthscale, on the signal
//! variance and on the noise variance's excess over the floor, and their mode (the default start
//! of a fresh fit).

use serde::Serialize;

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
    pub(super) fn neg_log(&self, theta: f64) -> (f64, f64) {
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
    /// On the noise variance's excess over [`NOISE_FLOOR`](super::NOISE_FLOOR) (standardised outputs).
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
    pub(super) fn mode(&self, d: usize) -> Vec<f64> {
        let mut v = vec![self.lengthscale.mode_log(); d];
        v.push(self.signal_var.mode_log());
        v.push(self.noise_var.mode_log());
        v
    }
}
