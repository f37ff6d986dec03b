//! The ask/tell optimiser. `ask` is a pure function of the settings and the observations told
//! so far: hyperparameter starts and candidate sets are seeded from the seed and the number of
//! observations, and the fit at n observations warm-starts from the fit at n − 1 except every
//! `hp_period`-th fit, which is a fresh multi-start and does not look back. So a run restarted
//! from its journal recomputes at most `hp_period` fits and asks exactly what it would have
//! asked.

use std::cell::RefCell;
use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use slimdog_config::{Acquisition, InitialDesign, KappaSchedule, Kernel, OutputWarping};

use crate::acq;
use crate::gp::{FitOptions, Gp, GpError};
use crate::warp;

/// Settings of an optimiser.
#[derive(Debug, Clone, PartialEq)]
pub struct BoConfig {
    /// `[lo, hi]` per parameter.
    pub bounds: Vec<[f64; 2]>,
    /// Seed of the initial design, the hyperparameter restarts and the candidates.
    pub seed: u64,
    /// Maximise (true) or minimise.
    pub maximize: bool,
    /// The GP kernel.
    pub kernel: Kernel,
    /// What the acquisition maximises.
    pub acquisition: Acquisition,
    /// UCB exploration weight.
    pub kappa: f64,
    /// Constant kappa or the GP-UCB schedule.
    pub kappa_schedule: KappaSchedule,
    /// Sobol or Latin hypercube.
    pub initial_design: InitialDesign,
    /// Points of the initial design (at least 1).
    pub initial_points: u32,
    /// Random restarts of a fresh hyperparameter fit (besides the priors' mode).
    pub hyper_restarts: u32,
    /// A fresh multi-start fit every this-many fits; warm starts between (at least 1).
    pub hp_period: u32,
    /// Quasi-random candidates per acquisition.
    pub candidates: u32,
    /// A transform of the observations before the GP sees them.
    pub output_warping: OutputWarping,
    /// Evaluations the run will have (the budget-aware policy needs it).
    pub budget: Option<u32>,
    /// Bounds of a context input (the support height), when the model takes one.
    pub context_bounds: Option<[f64; 2]>,
}

impl BoConfig {
    /// Defaults for a box, chosen on the quality suite (`optimizer bench-quality`, 11 functions,
    /// 20 seeds: the best mean rank of our settings, docs/ARCHITECTURE.md): Matérn 5/2, the
    /// budget-aware policy (log-EI, then the best posterior mean), Yeo–Johnson output warping,
    /// 5 Sobol points, maximising. `kappa` 2.576 applies when `acquisition` is UCB.
    pub fn new(bounds: Vec<[f64; 2]>, seed: u64) -> Self {
        Self {
            bounds,
            seed,
            maximize: true,
            kernel: Kernel::Matern52,
            acquisition: Acquisition::Budget,
            kappa: 2.576,
            kappa_schedule: KappaSchedule::Constant,
            initial_design: InitialDesign::Sobol,
            initial_points: 5,
            hyper_restarts: 2,
            hp_period: 5,
            candidates: 2000,
            output_warping: OutputWarping::YeoJohnson,
            budget: None,
            context_bounds: None,
        }
    }
}

/// Why an ask or a tell was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoError {
    /// The settings are unusable.
    #[error("optimizer: bad settings: {0}")]
    Config(String),
    /// `x` has the wrong number of parameters.
    #[error("optimizer: x has {got} values, expected {expected}")]
    Dimension {
        /// Expected.
        expected: usize,
        /// Got.
        got: usize,
    },
    /// A parameter lies outside its bounds (or is not finite).
    #[error("optimizer: x[{index}] = {value} is outside its bounds [{lo}, {hi}]")]
    OutOfBounds {
        /// Which parameter.
        index: usize,
        /// Its value.
        value: f64,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// y is not finite.
    #[error("optimizer: y = {0} is not a finite number")]
    BadY(f64),
    /// The context is missing, unexpected, or outside its bounds.
    #[error("optimizer: {0}")]
    Context(String),
    /// The surrogate could not be fitted.
    #[error("optimizer: {0}")]
    Gp(#[from] GpError),
}

/// The model behind a suggestion: the fitted hyperparameters and how they were found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSummary {
    /// Lengthscales, unit-cube units (the context's last, when used).
    pub lengthscales: Vec<f64>,
    /// Signal variance, standardised output units.
    pub signal_var: f64,
    /// Noise variance, standardised output units.
    pub noise_var: f64,
    /// Noise standard deviation in output units (of the warped output when warping).
    pub noise_std: f64,
    /// Likelihood evaluations of this fit.
    pub evaluations: u32,
    /// Starts of this fit's search.
    pub starts: u32,
    /// A fresh multi-start (true) or a warm start from the previous fit.
    pub fresh: bool,
    /// The per-observation negative log posterior at the fit.
    pub objective_per_obs: f64,
    /// Parameters the final safety clamp moved (0: none sat at a clamp).
    pub clamped: u32,
    /// The Yeo–Johnson exponent, when warping.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warp_lambda: Option<f64>,
}

/// One suggestion.
#[derive(Debug, Clone, PartialEq)]
pub struct Suggestion {
    /// The point, in parameter units.
    pub x: Vec<f64>,
    /// From the initial design (true) or the acquisition.
    pub initial: bool,
    /// The acquisition's maximum was at an already-tried point (within the never-repeat
    /// radius), and the best untried candidate was taken instead.
    pub model_wanted_repeat: bool,
    /// The suggestion repeats a tried point on purpose: the model's noise is high.
    pub repeat: bool,
    /// The policy of this step: "initial", "ucb", "log-ei" or "mean".
    pub policy: &'static str,
    /// The kappa used (UCB).
    pub kappa: f64,
    /// The model, for every suggestion of the acquisition.
    pub model: Option<ModelSummary>,
}

/// A recommendation: a tried point, its observed value and the model's mean there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recommendation {
    /// Index of the observation.
    pub index: usize,
    /// Its parameters.
    pub x: Vec<f64>,
    /// Its context, when the model takes one.
    pub context: Option<f64>,
    /// Its observed value.
    pub y: f64,
    /// The posterior mean there, output units (for a warped model, the warped mean mapped
    /// back: the predictive median).
    pub mean: f64,
}

/// Standardisation and warp of a prefix of the observations, to map model units back.
#[derive(Debug, Clone, PartialEq)]
struct Transform {
    sign: f64,
    mean: f64,
    sd: f64,
    lambda: Option<f64>,
}

impl Transform {
    fn back(&self, v: f64) -> f64 {
        match self.lambda {
            None => self.sign * v,
            Some(l) => self.sign * (self.mean + self.sd * warp::inverse_yeo_johnson(v, l)),
        }
    }
}

/// A fitted prefix.
#[derive(Debug, Clone)]
struct Fitted {
    gp: Gp,
    transform: Transform,
}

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

/// Points closer than this (in the unit cube, per coordinate) always count as the same point.
const SAME_POINT: f64 = 1e-6;
/// The never-repeat radius per coordinate, as a fraction of the lengthscale (capped at
/// `MAX_REPEAT_RADIUS` of the unit cube).
const REPEAT_RADIUS: f64 = 0.01;
const MAX_REPEAT_RADIUS: f64 = 0.02;
/// Repeats are allowed when the fitted noise variance is at least this fraction of the signal
/// variance.
const NOISY: f64 = 0.1;
/// Under noise, the best tried point is taken when its acquisition is within this many
/// posterior standard deviations (UCB, mean) or this much log-EI of the best.
const REPLICATE_SIGMA: f64 = 0.1;
const REPLICATE_LOG_EI: f64 = 0.1;
/// Polish starts of the acquisition's local search, and the unit-cube distance between them.
const POLISH_STARTS: usize = 4;
const POLISH_SPREAD: f64 = 0.1;

/// What one acquisition step maximises.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Policy {
    Ucb(f64),
    LogEi(f64),
    Mean,
}

impl Policy {
    fn name(self) -> &'static str {
        match self {
            Policy::Ucb(_) => "ucb",
            Policy::LogEi(_) => "log-ei",
            Policy::Mean => "mean",
        }
    }

    fn value(self, mu: f64, sigma: f64) -> f64 {
        match self {
            Policy::Ucb(k) => mu + k * sigma,
            Policy::LogEi(best) => acq::log_ei_value(mu, sigma, best),
            Policy::Mean => mu,
        }
    }

    fn value_grad(self, gp: &Gp, z: &[f64]) -> (f64, Vec<f64>) {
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

    /// Whether the fit at `m` observations is a fresh multi-start.
    fn is_fresh(&self, m: usize) -> bool {
        let n0 = self.cfg.initial_points as usize;
        m <= n0 || (m - n0).is_multiple_of(self.cfg.hp_period as usize)
    }

    /// The model-space observations of the first `m` and their transform.
    fn model_y(&self, m: usize) -> (Vec<f64>, Transform) {
        let sign = if self.cfg.maximize { 1.0 } else { -1.0 };
        let y: Vec<f64> = self.y[..m].iter().map(|v| sign * v).collect();
        match self.cfg.output_warping {
            OutputWarping::None => (
                y,
                Transform {
                    sign,
                    mean: 0.0,
                    sd: 1.0,
                    lambda: None,
                },
            ),
            OutputWarping::YeoJohnson => {
                let n = m as f64;
                let mean = y.iter().sum::<f64>() / n;
                let sd = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
                let (w, lambda) = warp::warp(&y);
                if (lambda - 1.0).abs() < f64::EPSILON && w == y {
                    // Too few distinct values: left as they are.
                    return (
                        w,
                        Transform {
                            sign,
                            mean: 0.0,
                            sd: 1.0,
                            lambda: None,
                        },
                    );
                }
                (
                    w,
                    Transform {
                        sign,
                        mean,
                        sd,
                        lambda: Some(lambda),
                    },
                )
            }
        }
    }

    /// The model fitted to the first `m` observations: from the cache, or by the chain of warm
    /// starts from the last fresh fit at or before `m`.
    fn fitted(&self, m: usize) -> Result<Fitted, BoError> {
        if let Some(f) = self.fits.borrow().get(&m) {
            return Ok(f.clone());
        }
        let mut start = m;
        while !self.is_fresh(start) && !self.fits.borrow().contains_key(&(start - 1)) {
            start -= 1;
        }
        // `start` is fresh, or its predecessor is cached.
        let mut last: Option<Fitted> = None;
        for j in start..=m {
            if let Some(f) = self.fits.borrow().get(&j) {
                last = Some(f.clone());
                continue;
            }
            let fresh = self.is_fresh(j);
            let warm = if fresh {
                None
            } else {
                match &last {
                    Some(f) => Some(f.gp.log_params().to_vec()),
                    None => self
                        .fits
                        .borrow()
                        .get(&(j - 1))
                        .map(|f| f.gp.log_params().to_vec()),
                }
            };
            let (y, transform) = self.model_y(j);
            let opts = FitOptions {
                fresh,
                restarts: self.cfg.hyper_restarts,
                seed: self.cfg.seed,
                warm_start: warm,
            };
            let gp = Gp::fit(self.cfg.kernel, &self.z[..j], &y, &opts)?;
            let f = Fitted { gp, transform };
            let mut cache = self.fits.borrow_mut();
            cache.insert(j, f.clone());
            // Keep the recent fits only (enough for the chain and a repeated ask).
            let keep = 2 * self.cfg.hp_period as usize + 2;
            while cache.len() > keep {
                let Some(first) = cache.keys().next().copied() else {
                    break;
                };
                cache.remove(&first);
            }
            last = Some(f);
        }
        last.ok_or(BoError::Gp(GpError::Empty))
    }

    /// The kappa of the UCB schedule at the next acquisition, for `domain` candidates.
    fn kappa(&self, domain: usize) -> f64 {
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

    /// The `index`-th point of the initial design, in the unit cube. A Latin hypercube has
    /// `initial_points` strata; points past them (when design points were already tried) come
    /// from the Sobol sequence, so none repeats.
    fn design_point(&self, index: u32) -> Vec<f64> {
        let d = self.dim();
        let n = self.cfg.initial_points.max(1);
        let seed = self.cfg.seed as u32 ^ (self.cfg.seed >> 32) as u32;
        let sobol = |index: u32| -> Vec<f64> {
            (0..d)
                .map(|j| f64::from(sobol_burley::sample(index, j as u32, seed)))
                .collect()
        };
        match self.cfg.initial_design {
            InitialDesign::Sobol => sobol(index),
            InitialDesign::LatinHypercube if index >= n => sobol(index),
            InitialDesign::LatinHypercube => {
                // One random permutation of the n strata per dimension, fixed by the seed.
                let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed ^ 0x4c48_5300);
                (0..d)
                    .map(|_| {
                        let mut perm: Vec<u32> = (0..n).collect();
                        for i in (1..perm.len()).rev() {
                            let k = rng.random_range(0..=i);
                            perm.swap(i, k);
                        }
                        let jitter: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
                        let i = index as usize;
                        (f64::from(perm[i]) + jitter[i]) / f64::from(n)
                    })
                    .collect()
            }
        }
    }

    /// Whether `z` (parameters only, unit cube) at context `context` lies within `radius` (per
    /// coordinate, unit cube) of a tried point.
    fn is_tried_within(&self, z: &[f64], context: Option<f64>, radius: &[f64]) -> bool {
        let d = self.dim();
        self.z.iter().any(|o| {
            let same_ctx = match (context, o.get(d)) {
                (Some(c), Some(oc)) => (c - oc).abs() <= SAME_POINT,
                _ => true,
            };
            same_ctx
                && o[..d]
                    .iter()
                    .zip(z)
                    .zip(radius)
                    .all(|((a, b), r)| (a - b).abs() <= *r)
        })
    }

    fn is_tried(&self, z: &[f64], context: Option<f64>) -> bool {
        self.is_tried_within(z, context, &vec![SAME_POINT; self.dim()])
    }

    /// The step's policy.
    fn policy(&self, fitted: &Fitted, domain: usize) -> Policy {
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

    /// The next point to evaluate (at `context`, when the model takes one). Asking again
    /// without a tell asks the same point.
    pub fn ask(&self, context: Option<f64>) -> Result<Suggestion, BoError> {
        let c = self.context_unit(context)?;
        let n = self.y.len() as u32;
        if n < self.cfg.initial_points {
            let mut index = n;
            let mut z = self.design_point(index);
            while self.is_tried(&z, c) && index < n + 64 {
                index += 1;
                z = self.design_point(index);
            }
            return Ok(Suggestion {
                x: self.to_params(&z),
                initial: true,
                model_wanted_repeat: false,
                repeat: false,
                policy: "initial",
                kappa: self.kappa(self.cfg.candidates as usize),
                model: None,
            });
        }
        let fitted = self.fitted(self.y.len())?;
        let gp = &fitted.gp;
        let d = self.dim();
        let full = |z: &[f64]| -> Vec<f64> {
            let mut v = z.to_vec();
            if let Some(c) = c {
                v.push(c);
            }
            v
        };

        // Candidates: a scrambled Sobol set (reseeded per step) and perturbations of the
        // observations with the best posterior means.
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.cfg.seed.wrapping_mul(31).wrapping_add(u64::from(n)));
        let total = self.cfg.candidates as usize;
        let mut candidates: Vec<Vec<f64>> = Vec::with_capacity(total + 64);
        {
            // One scrambled Sobol set per optimiser, shifted by a fresh random vector (mod 1)
            // at each step: a randomised low-discrepancy set per step at the cost of an add.
            let mut cache = self.sobol.borrow_mut();
            if cache.is_empty() {
                let seed = (self.cfg.seed ^ (self.cfg.seed >> 32)) as u32 ^ 0x5eed_50b0;
                *cache = (0..total)
                    .map(|i| {
                        (0..d)
                            .map(|j| f64::from(sobol_burley::sample(i as u32, j as u32, seed)))
                            .collect()
                    })
                    .collect();
            }
            let shift: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
            for p in cache.iter() {
                let z: Vec<f64> = p
                    .iter()
                    .zip(&shift)
                    .map(|(a, b)| {
                        let v = a + b;
                        if v >= 1.0 { v - 1.0 } else { v }
                    })
                    .collect();
                candidates.push(full(&z));
            }
        }
        let tried_means = gp.predict_many(&self.z);
        let mut order: Vec<usize> = (0..self.y.len()).collect();
        order.sort_by(|a, b| tried_means[*b].0.total_cmp(&tried_means[*a].0));
        let ls = &gp.hyper().lengthscales;
        for &i in order.iter().take(5) {
            for _ in 0..(total / 50).max(4) {
                let z: Vec<f64> = self.z[i][..d]
                    .iter()
                    .zip(ls)
                    .map(|(v, l)| {
                        let w = (0.5 * l).min(0.1);
                        (v + w * (rng.random::<f64>() * 2.0 - 1.0)).clamp(0.0, 1.0)
                    })
                    .collect();
                candidates.push(full(&z));
            }
        }
        let policy = self.policy(&fitted, candidates.len());
        let preds = gp.predict_many(&candidates);
        let mut scored: Vec<(f64, Vec<f64>)> = candidates
            .into_iter()
            .zip(preds)
            .map(|(z, (mu, sigma))| (policy.value(mu, sigma), z[..d].to_vec()))
            .collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));

        // Polish a few well-spread starts by projected gradient ascent inside the box.
        let mut starts: Vec<usize> = Vec::new();
        for (i, (_, z)) in scored.iter().enumerate() {
            if starts.len() == POLISH_STARTS {
                break;
            }
            let far = starts.iter().all(|&s| {
                scored[s]
                    .1
                    .iter()
                    .zip(z)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    > POLISH_SPREAD
            });
            if far {
                starts.push(i);
            }
        }
        let mut polished: Vec<(f64, Vec<f64>)> = Vec::new();
        for &si in &starts {
            let (s0, z0) = &scored[si];
            let mut z = z0.clone();
            let mut s = *s0;
            let mut step = 0.05;
            for _ in 0..30 {
                let (_, g) = policy.value_grad(gp, &full(&z));
                let norm = g[..d].iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm.is_nan() || norm <= 1e-12 {
                    break;
                }
                let trial: Vec<f64> = z
                    .iter()
                    .zip(&g)
                    .map(|(v, gv)| (v + step * gv / norm).clamp(0.0, 1.0))
                    .collect();
                let (mu, sigma) = gp.predict(&full(&trial));
                let st = policy.value(mu, sigma);
                if st > s {
                    z = trial;
                    s = st;
                    step *= 1.5;
                } else {
                    step *= 0.5;
                    if step < 1e-6 {
                        break;
                    }
                }
            }
            polished.push((s, z));
        }
        polished.extend(scored);
        polished.sort_by(|a, b| b.0.total_cmp(&a.0));

        // Repeats: allowed when the model says the noise is high; otherwise nothing within a
        // radius relative to the lengthscales of a tried point.
        let h = gp.hyper();
        let constant = self.y.iter().all(|v| *v == self.y[0]);
        let noisy = !constant && h.noise_var >= NOISY * h.signal_var;
        let radius: Vec<f64> = ls[..d]
            .iter()
            .map(|l| (REPEAT_RADIUS * l).clamp(SAME_POINT, MAX_REPEAT_RADIUS))
            .collect();
        let tried = |z: &[f64]| !noisy && self.is_tried_within(z, c, &radius);
        let wanted_repeat = polished.first().is_some_and(|(_, z)| tried(z));
        let repeat = noisy && polished.first().is_some_and(|(_, z)| self.is_tried(z, c));
        // Under noise a replicate is worth as much as a point next to it: the best tried point
        // is taken when its acquisition is within a tolerance of the best.
        let replicate = if noisy {
            let tried_best = self
                .z
                .iter()
                .filter(|o| match (c, o.get(d)) {
                    (Some(cv), Some(oc)) => (cv - oc).abs() <= SAME_POINT,
                    _ => true,
                })
                .map(|o| {
                    let (mu, sigma) = gp.predict(o);
                    (policy.value(mu, sigma), o[..d].to_vec())
                })
                .max_by(|a, b| a.0.total_cmp(&b.0));
            polished
                .first()
                .zip(tried_best)
                .and_then(|((best, z), (v, zt))| {
                    let tol = match policy {
                        Policy::LogEi(_) => REPLICATE_LOG_EI,
                        _ => REPLICATE_SIGMA * gp.predict(&full(z)).1,
                    };
                    (v >= best - tol).then_some(zt)
                })
        } else {
            None
        };
        let repeat = repeat || replicate.is_some();
        let chosen = match replicate.or_else(|| {
            polished
                .iter()
                .find(|(_, z)| !tried(z))
                .map(|(_, z)| z.clone())
        }) {
            Some(z) => z,
            None => {
                // Everything scored was tried: a random point, itself checked.
                let mut z: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
                for _ in 0..100 {
                    if !self.is_tried_within(&z, c, &radius) {
                        break;
                    }
                    z = (0..d).map(|_| rng.random::<f64>()).collect();
                }
                z
            }
        };
        let report = gp.report();
        Ok(Suggestion {
            x: self.to_params(&chosen),
            initial: false,
            model_wanted_repeat: wanted_repeat,
            repeat,
            policy: policy.name(),
            kappa: match policy {
                Policy::Ucb(k) => k,
                _ => 0.0,
            },
            model: Some(ModelSummary {
                lengthscales: h.lengthscales.clone(),
                signal_var: h.signal_var,
                noise_var: h.noise_var,
                noise_std: gp.noise_std(),
                evaluations: report.evaluations,
                starts: report.starts,
                fresh: report.fresh,
                objective_per_obs: report.objective_per_obs,
                clamped: report.clamped,
                warp_lambda: fitted.transform.lambda,
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn branin(x: &[f64]) -> f64 {
        let (a, b, c) = (
            1.0,
            5.1 / (4.0 * std::f64::consts::PI.powi(2)),
            5.0 / std::f64::consts::PI,
        );
        let (r, s, t) = (6.0, 10.0, 1.0 / (8.0 * std::f64::consts::PI));
        a * (x[1] - b * x[0] * x[0] + c * x[0] - r).powi(2) + s * (1.0 - t) * x[0].cos() + s
    }

    #[test]
    fn finds_branins_minimum() {
        for acquisition in [Acquisition::Ucb, Acquisition::LogEi, Acquisition::Budget] {
            let mut cfg = BoConfig::new(vec![[-5.0, 10.0], [0.0, 15.0]], 7);
            cfg.maximize = false;
            cfg.candidates = 500;
            cfg.acquisition = acquisition;
            cfg.budget = Some(30);
            let mut opt = Optimizer::new(cfg).unwrap();
            for _ in 0..30 {
                let s = opt.ask(None).unwrap();
                opt.tell(&s.x, None, branin(&s.x)).unwrap();
            }
            let (_, best) = opt.best().unwrap();
            // UCB keeps the threshold this test always had; the EI policies are held to more.
            let allowed = if acquisition == Acquisition::Ucb {
                0.5
            } else {
                0.1
            };
            assert!(
                best < 0.398 + allowed,
                "{acquisition:?}: best {best} after 30 evaluations (optimum 0.398)"
            );
        }
    }

    #[test]
    fn ask_is_a_function_of_the_observations() {
        // 14 observations with a fresh fit every 3: the chain of warm starts is exercised, and
        // an optimiser told the same observations at once (no cached fits) asks the same.
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 3], 3);
        cfg.hp_period = 3;
        cfg.candidates = 300;
        cfg.output_warping = OutputWarping::YeoJohnson;
        let mut a = Optimizer::new(cfg.clone()).unwrap();
        let mut fresh_flags = Vec::new();
        for _ in 0..14 {
            let s = a.ask(None).unwrap();
            if let Some(m) = &s.model {
                fresh_flags.push(m.fresh);
            }
            let y = s.x.iter().map(|v| (v - 0.3).powi(2)).sum::<f64>();
            a.tell(&s.x, None, y).unwrap();
        }
        assert!(fresh_flags.contains(&true) && fresh_flags.contains(&false));
        let mut b = Optimizer::new(cfg).unwrap();
        for (x, y) in a.x.iter().zip(&a.y) {
            b.tell(x, None, *y).unwrap();
        }
        assert_eq!(a.ask(None).unwrap(), b.ask(None).unwrap());
        assert_eq!(
            a.ask(None).unwrap(),
            a.ask(None).unwrap(),
            "asking twice asks the same"
        );
    }

    #[test]
    fn no_hyperparameter_sticks_at_a_bound_on_the_standard_functions() {
        // Every fit of 30-evaluation runs on four functions of the suite (2, 4, 5 and 6
        // dimensions; smooth, heavy-tailed, multimodal): nothing at the final safety clamp, the
        // lengthscales strictly inside it, the search converged (a finite objective).
        for name in ["Branin", "Rosenbrock4", "Ackley5", "Hartmann6"] {
            let tf = crate::bench::SUITE.iter().find(|t| t.name == name).unwrap();
            let mut cfg = BoConfig::new(tf.bounds.to_vec(), 3);
            cfg.maximize = false;
            cfg.candidates = 300;
            cfg.budget = Some(30);
            let mut opt = Optimizer::new(cfg).unwrap();
            for _ in 0..30 {
                let s = opt.ask(None).unwrap();
                if let Some(m) = &s.model {
                    assert_eq!(m.clamped, 0, "{name}: {m:?}");
                    assert!(m.objective_per_obs.is_finite(), "{name}: {m:?}");
                    for l in &m.lengthscales {
                        assert!((1.01e-3..0.99e3).contains(l), "{name}: {m:?}");
                    }
                    assert!(
                        m.noise_var > crate::gp::NOISE_FLOOR * 1.000_001,
                        "{name}: {m:?}"
                    );
                }
                opt.tell(&s.x, None, (tf.f)(&s.x)).unwrap();
            }
        }
    }

    #[test]
    fn warm_starts_are_cheaper_than_fresh_fits() {
        let mut cfg = BoConfig::new(vec![[-5.0, 10.0], [0.0, 15.0]], 2);
        cfg.maximize = false;
        cfg.candidates = 300;
        let mut opt = Optimizer::new(cfg).unwrap();
        let (mut warm, mut fresh) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let s = opt.ask(None).unwrap();
            if let Some(m) = &s.model {
                if m.fresh { &mut fresh } else { &mut warm }.push(f64::from(m.evaluations));
            }
            opt.tell(&s.x, None, branin(&s.x)).unwrap();
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!(
            mean(&warm) < 0.5 * mean(&fresh),
            "likelihood evaluations per fit: warm {} fresh {}",
            mean(&warm),
            mean(&fresh)
        );
    }

    #[test]
    fn suggestions_stay_in_bounds_and_never_repeat() {
        let mut cfg = BoConfig::new(vec![[60.0, 120.0], [-1.0, 1.0]], 1);
        cfg.candidates = 200;
        let mut opt = Optimizer::new(cfg).unwrap();
        for _ in 0..20 {
            let s = opt.ask(None).unwrap();
            opt.check_x(&s.x).unwrap();
            assert!(!opt.x.iter().any(|x| x == &s.x), "{:?} repeated", s.x);
            // A flat objective makes the model want to revisit.
            opt.tell(&s.x, None, 1.0).unwrap();
        }
    }

    /// Three points of a 1-D line, 5 − 10 x, the best at the boundary x = 0; each told `reps`
    /// times with noise of standard deviation `noise`.
    fn line(noise: f64, reps: usize) -> Optimizer {
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]], 4);
        cfg.initial_points = 3;
        cfg.candidates = 100;
        cfg.budget = Some(3 * reps as u32 + 1);
        let mut opt = Optimizer::new(cfg).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..reps {
            for x in [0.0, 0.5, 1.0] {
                let e: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
                opt.tell(&[x], None, 5.0 - 10.0 * x + noise * e).unwrap();
            }
        }
        opt
    }

    #[test]
    fn repeats_only_when_the_model_says_the_noise_is_high() {
        // The last evaluation of the budget goes to the best posterior mean: x = 0, tried.
        let quiet = line(0.0, 1);
        let s = quiet.ask(None).unwrap();
        assert_eq!(s.policy, "mean");
        assert!(s.model_wanted_repeat && !s.repeat, "{s:?}");
        assert!(
            s.x[0] > SAME_POINT,
            "the tried point is not repeated: {s:?}"
        );
        let noisy = line(3.0, 8);
        let s = noisy.ask(None).unwrap();
        let m = s.model.as_ref().unwrap();
        assert!(m.noise_var >= NOISY * m.signal_var, "{m:?}");
        assert!(s.repeat && !s.model_wanted_repeat, "{s:?}");
        assert_eq!(s.x, vec![0.0]);
        // The noise-aware recommendation is a tried point with its observed value.
        let r = noisy.best_mean(noisy.len()).unwrap().unwrap();
        assert_eq!(r.x, vec![0.0]);
        assert_eq!(r.y, noisy.y[r.index]);
        // Its mean is near the average of the replicates there, not the inflated best draw.
        let at0: Vec<f64> = (0..noisy.len())
            .filter(|i| noisy.x[*i][0] == 0.0)
            .map(|i| noisy.y[i])
            .collect();
        let avg = at0.iter().sum::<f64>() / at0.len() as f64;
        let best = noisy.best().unwrap().1;
        assert!((r.mean - avg).abs() < 0.5, "{r:?}, average {avg}");
        assert!(r.mean < best - 2.0, "{r:?}, best draw {best}");
    }

    #[test]
    fn the_budget_policy_ends_on_the_posterior_mean() {
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 5);
        cfg.candidates = 200;
        cfg.budget = Some(40);
        let mut opt = Optimizer::new(cfg).unwrap();
        let mut policies = Vec::new();
        for _ in 0..40 {
            let s = opt.ask(None).unwrap();
            policies.push(s.policy);
            let y = -(s.x[0] - 0.4).powi(2) - (s.x[1] - 0.7).powi(2);
            opt.tell(&s.x, None, y).unwrap();
        }
        assert_eq!(&policies[..5], &["initial"; 5]);
        assert!(
            policies[5..38].iter().all(|p| *p == "log-ei"),
            "{policies:?}"
        );
        assert_eq!(&policies[38..], &["mean"; 2]);
    }

    #[test]
    fn settings_that_cannot_work_are_refused_and_a_latin_hypercube_never_repeats() {
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 1);
        cfg.initial_points = 0;
        assert!(matches!(Optimizer::new(cfg), Err(BoError::Config(_))));
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 1);
        cfg.hp_period = 0;
        assert!(matches!(Optimizer::new(cfg), Err(BoError::Config(_))));
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]; 2], 1);
        cfg.initial_design = InitialDesign::LatinHypercube;
        cfg.initial_points = 4;
        let opt = Optimizer::new(cfg).unwrap();
        let points: Vec<Vec<f64>> = (0..12).map(|i| opt.design_point(i)).collect();
        for i in 0..points.len() {
            for j in 0..i {
                assert_ne!(points[i], points[j], "design points {i} and {j}");
            }
        }
        // The first four are one per stratum in each dimension.
        for k in 0..2 {
            let mut strata: Vec<usize> =
                points[..4].iter().map(|p| (p[k] * 4.0) as usize).collect();
            strata.sort_unstable();
            assert_eq!(strata, vec![0, 1, 2, 3]);
        }
    }

    #[test]
    fn bad_tells_change_nothing() {
        let mut opt = Optimizer::new(BoConfig::new(vec![[0.0, 1.0]; 2], 1)).unwrap();
        assert!(matches!(
            opt.tell(&[0.5], None, 1.0),
            Err(BoError::Dimension { .. })
        ));
        assert!(matches!(
            opt.tell(&[0.5, 2.0], None, 1.0),
            Err(BoError::OutOfBounds { index: 1, .. })
        ));
        assert!(matches!(
            opt.tell(&[0.5, 0.5], None, f64::NAN),
            Err(BoError::BadY(_))
        ));
        assert!(opt.is_empty());
    }

    #[test]
    fn the_context_is_an_input_held_at_its_value() {
        let mut cfg = BoConfig::new(vec![[0.0, 1.0]], 2);
        cfg.context_bounds = Some([0.3, 0.5]);
        cfg.candidates = 200;
        let mut opt = Optimizer::new(cfg).unwrap();
        assert!(opt.ask(None).is_err(), "a context model needs the context");
        for i in 0..12 {
            let c = if i % 2 == 0 { 0.3 } else { 0.5 };
            let s = opt.ask(Some(c)).unwrap();
            // The best x moves with the context.
            let y = -(s.x[0] - (c - 0.3) * 4.0).powi(2);
            opt.tell(&s.x, Some(c), y).unwrap();
        }
        let s = opt.ask(Some(0.5)).unwrap();
        assert!(
            s.x[0] > 0.5,
            "at context 0.5 the optimum is near 0.8: {:?}",
            s.x
        );
    }
}
