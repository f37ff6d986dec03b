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
//!
//! The parts, one file each: `prior` (the hyperparameters' priors), `kernel` (kernel values),
//! `linalg` (the factor and triangular solves), `likelihood` (the objective of the fit and its
//! gradient), `fit` (fitting a [`Gp`]) and `predict` (its posterior); the minimiser is the
//! crate's `lbfgs`. This file holds the public types.

mod fit;
mod kernel;
mod likelihood;
mod linalg;
mod predict;
mod prior;
#[cfg(test)]
mod tests;

use nalgebra::DVector;
use serde::Serialize;
use slimdog_config::Kernel;

pub use fit::{FitOptions, FitReport};
pub use prior::{LogNormal, Priors};

/// The smallest noise variance (standardised outputs): the noise parameter is the excess over it.
pub const NOISE_FLOOR: f64 = 1e-6;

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

impl Gp {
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
}
