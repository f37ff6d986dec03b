//! What one acquisition step maximises: the UCB (with its kappa schedule), log-EI over the
//! incumbent, or the posterior mean at the end of a budget.

use slimdog_config::{Acquisition, KappaSchedule};

use super::Optimizer;
use super::fit::Fitted;
use crate::acq;
use crate::gp::Gp;

/// What one acquisition step maximises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Policy {
    /// The UCB with this kappa.
    Ucb(f64),
    /// Log-EI over this incumbent (the best posterior mean at a tried point).
    LogEi(f64),
    /// The posterior mean.
    Mean,
}

impl Policy {
    /// The policy's name in a suggestion.
    pub(super) fn name(self) -> &'static str {
        match self {
            Policy::Ucb(_) => "ucb",
            Policy::LogEi(_) => "log-ei",
            Policy::Mean => "mean",
        }
    }

    /// The acquisition at posterior mean `mu` and standard deviation `sigma`.
    pub(super) fn value(self, mu: f64, sigma: f64) -> f64 {
        match self {
            Policy::Ucb(k) => mu + k * sigma,
            Policy::LogEi(best) => acq::log_ei_value(mu, sigma, best),
            Policy::Mean => mu,
        }
    }

    /// The acquisition at `z` and its gradient with respect to `z`.
    pub(super) fn value_grad(self, gp: &Gp, z: &[f64]) -> (f64, Vec<f64>) {
        let (mu, sigma, dmu, dsigma) = gp.predict_with_grad(z);
        match self {
            Policy::Ucb(k) => (
                mu + k * sigma,
                dmu.iter().zip(&dsigma).map(|(a, b)| a + k * b).collect(),
            ),
            Policy::LogEi(best) => acq::log_ei(mu, sigma, best, &dmu, &dsigma),
            Policy::Mean => (mu, dmu),
        }
    }

    /// The kappa of a UCB step, 0 for the others.
    pub(super) fn ucb_kappa(self) -> f64 {
        match self {
            Policy::Ucb(k) => k,
            _ => 0.0,
        }
    }
}

impl Optimizer {
    /// The kappa of the UCB schedule at the next acquisition, for `domain` candidates.
    pub(super) fn kappa(&self, domain: usize) -> f64 {
        match self.cfg.kappa_schedule {
            KappaSchedule::Constant => self.cfg.kappa,
            KappaSchedule::GpUcb => {
                // Srinivas et al. (2010), finite domain |D| (the candidates scored), δ = 0.1.
                let t = (self.y.len() + 1) as f64;
                let beta =
                    2.0 * (domain as f64 * t * t * std::f64::consts::PI.powi(2) / (6.0 * 0.1)).ln();
                beta.max(0.0).sqrt()
            }
        }
    }

    /// The step's policy.
    pub(super) fn policy(&self, fitted: &Fitted, domain: usize) -> Policy {
        let n = self.y.len();
        let incumbent = || {
            fitted
                .gp
                .predict_many(&self.z)
                .iter()
                .map(|(m, _)| *m)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        match self.cfg.acquisition {
            Acquisition::Ucb => Policy::Ucb(self.kappa(domain)),
            Acquisition::LogEi => Policy::LogEi(incumbent()),
            Acquisition::Budget => {
                let exploit = self.cfg.budget.is_some_and(|b| {
                    let b = b as usize;
                    let last = (b / 20).max(1);
                    n + last >= b
                });
                if exploit {
                    Policy::Mean
                } else {
                    Policy::LogEi(incumbent())
                }
            }
        }
    }
}
