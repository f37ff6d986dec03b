//! The public types of the optimiser: its settings, its errors, a suggestion and a
//! recommendation.

use serde::Serialize;
use slimdog_config::{Acquisition, InitialDesign, KappaSchedule, Kernel, OutputWarping};

use super::ModelSummary;
use crate::gp::GpError;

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
    /// 20 seeds: the best mean rank of our settings, docs/MEASUREMENTS.md, "Optimizer speed and quality"): Matérn 5/2, the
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
