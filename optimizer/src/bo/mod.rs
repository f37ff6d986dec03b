//! The ask/tell optimiser. `ask` is a pure function of the settings and the observations told
//! so far: hyperparameter starts and candidate sets are seeded from the seed and the number of
//! observations, and the fit at n observations warm-starts from the fit at n − 1 except every
//! `hp_period`-th fit, which is a fresh multi-start and does not look back. So a run restarted
//! from its journal recomputes at most `hp_period` fits and asks exactly what it would have
//! asked.
//!
//! The parts, one file each: `types` (the settings, errors, suggestions and recommendations),
//! `fit` (the model of each prefix of the observations), `policy` (what a step maximises),
//! `design` (the initial design), `ask` (an acquisition step) and `repeat` (the never-repeat
//! and replicate rules). This file holds the optimiser and its tell side.

mod ask;
mod design;
mod fit;
mod policy;
mod repeat;
#[cfg(test)]
mod tests;
mod types;

use std::cell::RefCell;
use std::collections::BTreeMap;

pub use slimdog_rundir::journal::ModelSummary;
pub use types::{BoConfig, BoError, Recommendation, Suggestion};

use fit::Fitted;

/// The optimiser.
#[derive(Debug, Clone)]
pub struct Optimizer {
    cfg: BoConfig,
    /// Observations in the unit cube (with the context last, when used).
    z: Vec<Vec<f64>>,
    /// Observations in parameter units.
    x: Vec<Vec<f64>>,
    ctx: Vec<Option<f64>>,
    y: Vec<f64>,
    /// Fits by the number of observations they saw (a cache: every entry is a pure function
    /// of that prefix).
    fits: RefCell<BTreeMap<usize, Fitted>>,
    /// The unshifted candidate set (a function of the seed and the settings).
    sobol: RefCell<Vec<Vec<f64>>>,
}

impl Optimizer {
    /// A fresh optimiser.
    pub fn new(cfg: BoConfig) -> Result<Self, BoError> {
        if cfg.bounds.is_empty() || cfg.bounds.len() > 64 {
            return Err(BoError::Config(format!(
                "{} parameters (1 to 64 allowed)",
                cfg.bounds.len()
            )));
        }
        for (i, [lo, hi]) in cfg
            .bounds
            .iter()
            .chain(cfg.context_bounds.iter())
            .enumerate()
        {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(BoError::Config(format!(
                    "bounds[{i}] = [{lo}, {hi}]: need finite lo < hi"
                )));
            }
        }
        if !(cfg.kappa.is_finite() && cfg.kappa >= 0.0) {
            return Err(BoError::Config(format!(
                "kappa = {}: need a finite number >= 0",
                cfg.kappa
            )));
        }
        if cfg.candidates < 1 {
            return Err(BoError::Config("candidates must be >= 1".to_string()));
        }
        if cfg.initial_points < 1 {
            return Err(BoError::Config(
                "initial_points must be >= 1 (the model needs an observation to fit)".to_string(),
            ));
        }
        if cfg.hp_period < 1 {
            return Err(BoError::Config("hp_period must be >= 1".to_string()));
        }
        Ok(Self {
            cfg,
            z: Vec::new(),
            x: Vec::new(),
            ctx: Vec::new(),
            y: Vec::new(),
            fits: RefCell::new(BTreeMap::new()),
            sobol: RefCell::new(Vec::new()),
        })
    }

    /// The settings.
    pub fn config(&self) -> &BoConfig {
        &self.cfg
    }

    /// Observations told so far.
    pub fn len(&self) -> usize {
        self.y.len()
    }

    /// Whether nothing was told yet.
    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    fn dim(&self) -> usize {
        self.cfg.bounds.len()
    }

    fn to_unit(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(&self.cfg.bounds)
            .map(|(v, [lo, hi])| (v - lo) / (hi - lo))
            .collect()
    }

    fn to_params(&self, z: &[f64]) -> Vec<f64> {
        z.iter()
            .zip(&self.cfg.bounds)
            .map(|(v, [lo, hi])| (lo + v.clamp(0.0, 1.0) * (hi - lo)).clamp(*lo, *hi))
            .collect()
    }

    fn context_unit(&self, context: Option<f64>) -> Result<Option<f64>, BoError> {
        match (self.cfg.context_bounds, context) {
            (None, None) => Ok(None),
            // A context given to a model without one is ignored (the plain form of the paper).
            (None, Some(_)) => Ok(None),
            (Some(_), None) => Err(BoError::Context(
                "this model takes a context (the support height)".to_string(),
            )),
            (Some([lo, hi]), Some(c)) => {
                if c.is_finite() && (lo..=hi).contains(&c) {
                    Ok(Some((c - lo) / (hi - lo)))
                } else {
                    Err(BoError::Context(format!(
                        "context {c} is outside [{lo}, {hi}]"
                    )))
                }
            }
        }
    }

    /// Check `x` against the dimension and the bounds.
    pub fn check_x(&self, x: &[f64]) -> Result<(), BoError> {
        if x.len() != self.dim() {
            return Err(BoError::Dimension {
                expected: self.dim(),
                got: x.len(),
            });
        }
        for (i, (v, [lo, hi])) in x.iter().zip(&self.cfg.bounds).enumerate() {
            if !(v.is_finite() && lo <= v && v <= hi) {
                return Err(BoError::OutOfBounds {
                    index: i,
                    value: *v,
                    lo: *lo,
                    hi: *hi,
                });
            }
        }
        Ok(())
    }

    /// Record an evaluation. Nothing changes when it is refused.
    pub fn tell(&mut self, x: &[f64], context: Option<f64>, y: f64) -> Result<(), BoError> {
        self.check_x(x)?;
        if !y.is_finite() {
            return Err(BoError::BadY(y));
        }
        let c = self.context_unit(context)?;
        let mut z = self.to_unit(x);
        if let Some(c) = c {
            z.push(c);
        }
        self.z.push(z);
        self.x.push(x.to_vec());
        self.ctx.push(context);
        self.y.push(y);
        Ok(())
    }

    /// The best observation so far (in the optimiser's sense): raw observed values.
    pub fn best(&self) -> Option<(Vec<f64>, f64)> {
        self.best_index().map(|i| (self.x[i].clone(), self.y[i]))
    }

    fn best_index(&self) -> Option<usize> {
        let better = |a: f64, b: f64| if self.cfg.maximize { a > b } else { a < b };
        let mut best: Option<usize> = None;
        for (i, y) in self.y.iter().enumerate() {
            if best.is_none_or(|b| better(*y, self.y[b])) {
                best = Some(i);
            }
        }
        best
    }

    /// The tried point with the best posterior mean among the first `n` observations (the
    /// noise-aware recommendation), from the model fitted to those `n`. None before any tell.
    pub fn best_mean(&self, n: usize) -> Result<Option<Recommendation>, BoError> {
        let n = n.min(self.y.len());
        if n == 0 {
            return Ok(None);
        }
        let fitted = self.fitted(n)?;
        let means = fitted.gp.predict_many(&self.z[..n]);
        let mut best: Option<(usize, f64)> = None;
        for (i, (mu, _)) in means.iter().enumerate() {
            if best.is_none_or(|(_, b)| *mu > b) {
                best = Some((i, *mu));
            }
        }
        Ok(best.map(|(i, mu)| Recommendation {
            index: i,
            x: self.x[i].clone(),
            context: self.ctx[i],
            y: self.y[i],
            mean: fitted.transform.back(mu),
        }))
    }
}

/// The unit-cube point `z` (parameters only) with the context `c` appended, when there is one.
fn with_context(z: &[f64], c: Option<f64>) -> Vec<f64> {
    let mut v = z.to_vec();
    if let Some(c) = c {
        v.push(c);
    }
    v
}
