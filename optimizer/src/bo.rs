//! The ask/tell optimiser. `ask` is a pure function of the settings and the observations told
//! so far (hyperparameter starts and candidate sets are seeded from the seed and the number of
//! observations), so a run restarted from its journal asks exactly what it would have asked.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slimdog_config::{InitialDesign, KappaSchedule, Kernel};

use crate::gp::{Gp, GpError};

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
    /// UCB exploration weight.
    pub kappa: f64,
    /// Constant kappa or the GP-UCB schedule.
    pub kappa_schedule: KappaSchedule,
    /// Sobol or Latin hypercube.
    pub initial_design: InitialDesign,
    /// Points of the initial design.
    pub initial_points: u32,
    /// Random restarts of the hyperparameter fit.
    pub hyper_restarts: u32,
    /// Quasi-random candidates per acquisition.
    pub candidates: u32,
    /// Bounds of a context input (the support height), when the model takes one.
    pub context_bounds: Option<[f64; 2]>,
}

impl BoConfig {
    /// Defaults for a box: Matérn 5/2, kappa 2.576, 5 Sobol points, maximising.
    pub fn new(bounds: Vec<[f64; 2]>, seed: u64) -> Self {
        Self {
            bounds,
            seed,
            maximize: true,
            kernel: Kernel::Matern52,
            kappa: 2.576,
            kappa_schedule: KappaSchedule::Constant,
            initial_design: InitialDesign::Sobol,
            initial_points: 5,
            hyper_restarts: 1,
            candidates: 2000,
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
    /// The acquisition's maximum was at an already-tried point, and the best untried candidate
    /// was taken instead.
    pub model_wanted_repeat: bool,
    /// The kappa used.
    pub kappa: f64,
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
}

/// Points closer than this (in the unit cube, per coordinate) count as the same point.
const SAME_POINT: f64 = 1e-6;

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
        Ok(Self {
            cfg,
            z: Vec::new(),
            x: Vec::new(),
            ctx: Vec::new(),
            y: Vec::new(),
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

    /// The best observation so far (in the optimiser's sense).
    pub fn best(&self) -> Option<(Vec<f64>, f64)> {
        let better = |a: f64, b: f64| if self.cfg.maximize { a > b } else { a < b };
        let mut best: Option<usize> = None;
        for (i, y) in self.y.iter().enumerate() {
            if best.is_none_or(|b| better(*y, self.y[b])) {
                best = Some(i);
            }
        }
        best.map(|i| (self.x[i].clone(), self.y[i]))
    }

    /// The kappa of the next acquisition.
    fn kappa(&self) -> f64 {
        match self.cfg.kappa_schedule {
            KappaSchedule::Constant => self.cfg.kappa,
            KappaSchedule::GpUcb => {
                // Srinivas et al. (2010), finite domain form with delta = 0.1.
                let t = (self.y.len() + 1) as f64;
                let d = self.z.first().map_or(self.dim(), Vec::len) as f64;
                let beta = 2.0 * (d * t * t * std::f64::consts::PI.powi(2) / (6.0 * 0.1)).ln();
                beta.max(0.0).sqrt()
            }
        }
    }

    /// The `index`-th point of the initial design, in the unit cube.
    fn design_point(&self, index: u32) -> Vec<f64> {
        let d = self.dim();
        let n = self.cfg.initial_points.max(1);
        let seed = self.cfg.seed as u32 ^ (self.cfg.seed >> 32) as u32;
        match self.cfg.initial_design {
            InitialDesign::Sobol => (0..d)
                .map(|j| f64::from(sobol_burley::sample(index, j as u32, seed)))
                .collect(),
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
                        let i = (index % n) as usize;
                        (f64::from(perm[i]) + jitter[i]) / f64::from(n)
                    })
                    .collect()
            }
        }
    }

    fn is_tried(&self, z: &[f64], context: Option<f64>) -> bool {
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
                    .all(|(a, b)| (a - b).abs() <= SAME_POINT)
        })
    }

    /// The next point to evaluate (at `context`, when the model takes one).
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
                kappa: self.kappa(),
            });
        }
        let sign = if self.cfg.maximize { 1.0 } else { -1.0 };
        let y: Vec<f64> = self.y.iter().map(|v| sign * v).collect();
        let gp = Gp::fit(
            self.cfg.kernel,
            &self.z,
            &y,
            self.cfg.hyper_restarts,
            self.cfg.seed,
        )?;
        let kappa = self.kappa();
        let d = self.dim();
        let full = |z: &[f64]| -> Vec<f64> {
            let mut v = z.to_vec();
            if let Some(c) = c {
                v.push(c);
            }
            v
        };
        let buf = std::cell::RefCell::new(nalgebra::DVector::zeros(gp.len()));
        let score = |z: &[f64]| gp.ucb(&full(z), kappa, &mut buf.borrow_mut());

        // Candidates: a scrambled Sobol set (reseeded per step) and perturbations of the best
        // observations.
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.cfg.seed.wrapping_mul(31).wrapping_add(u64::from(n)));
        let sobol_seed: u32 = rng.random();
        let total = self.cfg.candidates as usize;
        let mut candidates: Vec<Vec<f64>> = Vec::with_capacity(total + 64);
        for i in 0..total {
            candidates.push(
                (0..d)
                    .map(|j| f64::from(sobol_burley::sample(i as u32, j as u32, sobol_seed)))
                    .collect(),
            );
        }
        let mut order: Vec<usize> = (0..self.y.len()).collect();
        order.sort_by(|a, b| y[*b].total_cmp(&y[*a]));
        for &i in order.iter().take(5) {
            for _ in 0..(total / 50).max(4) {
                let z: Vec<f64> = self.z[i][..d]
                    .iter()
                    .map(|v| (v + 0.05 * (rng.random::<f64>() * 2.0 - 1.0) * 1.732).clamp(0.0, 1.0))
                    .collect();
                candidates.push(z);
            }
        }
        let mut scored: Vec<(f64, Vec<f64>)> =
            candidates.into_iter().map(|z| (score(&z), z)).collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));

        // Polish the best few by projected gradient ascent inside the box.
        let mut polished: Vec<(f64, Vec<f64>)> = Vec::new();
        for (s0, z0) in scored.iter().take(5) {
            let mut z = z0.clone();
            let mut s = *s0;
            let mut step = 0.05;
            for _ in 0..40 {
                let (_, g) = gp.ucb_with_grad(&full(&z), kappa);
                let norm = g[..d].iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm < 1e-12 {
                    break;
                }
                let trial: Vec<f64> = z
                    .iter()
                    .zip(&g)
                    .map(|(v, gv)| (v + step * gv / norm).clamp(0.0, 1.0))
                    .collect();
                let st = score(&trial);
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
        polished.extend(scored.into_iter().skip(5));
        polished.sort_by(|a, b| b.0.total_cmp(&a.0));
        let wanted_repeat = polished.first().is_some_and(|(_, z)| self.is_tried(z, c));
        let chosen = polished
            .iter()
            .find(|(_, z)| !self.is_tried(z, c))
            .map(|(_, z)| z.clone())
            .unwrap_or_else(|| (0..d).map(|_| rng.random::<f64>()).collect());
        Ok(Suggestion {
            x: self.to_params(&chosen),
            initial: false,
            model_wanted_repeat: wanted_repeat,
            kappa,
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
        let mut cfg = BoConfig::new(vec![[-5.0, 10.0], [0.0, 15.0]], 7);
        cfg.maximize = false;
        cfg.candidates = 500;
        let mut opt = Optimizer::new(cfg).unwrap();
        for _ in 0..30 {
            let s = opt.ask(None).unwrap();
            opt.tell(&s.x, None, branin(&s.x)).unwrap();
        }
        let (_, best) = opt.best().unwrap();
        assert!(
            best < 0.398 + 0.5,
            "best {best} after 30 evaluations (optimum 0.398)"
        );
    }

    #[test]
    fn ask_is_a_function_of_the_observations() {
        let cfg = BoConfig::new(vec![[0.0, 1.0]; 3], 3);
        let mut a = Optimizer::new(cfg.clone()).unwrap();
        for _ in 0..8 {
            let s = a.ask(None).unwrap();
            let y = s.x.iter().sum::<f64>();
            a.tell(&s.x, None, y).unwrap();
        }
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
