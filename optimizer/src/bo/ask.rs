//! One acquisition step: the candidates (a shifted scrambled Sobol set and perturbations of
//! the best observations), their scores under the step's policy, a local polish of a few
//! well-spread ones, and the suggestion.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::fit::Fitted;
use super::policy::Policy;
use super::{BoError, ModelSummary, Optimizer, Suggestion, with_context};
use crate::gp::Gp;

/// Polish starts of the acquisition's local search, and the unit-cube distance between them.
const POLISH_STARTS: usize = 4;
const POLISH_SPREAD: f64 = 0.1;

impl Optimizer {
    /// The next point to evaluate (at `context`, when the model takes one). Asking again
    /// without a tell asks the same point.
    pub fn ask(&self, context: Option<f64>) -> Result<Suggestion, BoError> {
        let c = self.context_unit(context)?;
        let n = self.y.len() as u32;
        if n < self.cfg.initial_points {
            return Ok(self.ask_initial(n, c));
        }
        let fitted = self.fitted(self.y.len())?;
        let gp = &fitted.gp;

        // Candidates: a scrambled Sobol set (reseeded per step) and perturbations of the
        // observations with the best posterior means.
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.cfg.seed.wrapping_mul(31).wrapping_add(u64::from(n)));
        let mut candidates = self.sobol_candidates(&mut rng, c);
        self.push_local_candidates(gp, &mut rng, c, &mut candidates);
        let policy = self.policy(&fitted, candidates.len());
        let scored = score(gp, policy, candidates, self.dim());
        let ranked = polish_and_rank(gp, policy, scored, c);
        let choice = self.choose(gp, policy, &ranked, c, &mut rng);
        Ok(Suggestion {
            x: self.to_params(&choice.z),
            initial: false,
            model_wanted_repeat: choice.wanted_repeat,
            repeat: choice.repeat,
            policy: policy.name(),
            kappa: policy.ucb_kappa(),
            model: Some(model_summary(&fitted)),
        })
    }

    /// The step's quasi-random candidates at context `c`: one scrambled Sobol set per
    /// optimiser, shifted by a fresh random vector (mod 1) at each step: a randomised
    /// low-discrepancy set per step at the cost of an add.
    fn sobol_candidates(&self, rng: &mut ChaCha8Rng, c: Option<f64>) -> Vec<Vec<f64>> {
        let d = self.dim();
        let total = self.cfg.candidates as usize;
        let mut candidates: Vec<Vec<f64>> = Vec::with_capacity(total + 64);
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
            candidates.push(with_context(&z, c));
        }
        candidates
    }

    /// Add to `candidates` (at context `c`) random perturbations of the five observations with
    /// the best posterior means: `max(candidates / 50, 4)` each, within half a lengthscale (at
    /// most 0.1) per coordinate.
    fn push_local_candidates(
        &self,
        gp: &Gp,
        rng: &mut ChaCha8Rng,
        c: Option<f64>,
        candidates: &mut Vec<Vec<f64>>,
    ) {
        let d = self.dim();
        let total = self.cfg.candidates as usize;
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
                candidates.push(with_context(&z, c));
            }
        }
    }
}

/// The candidates' acquisitions under `policy`, each with the candidate's parameters (its
/// first `d` coordinates), best first.
fn score(gp: &Gp, policy: Policy, candidates: Vec<Vec<f64>>, d: usize) -> Vec<(f64, Vec<f64>)> {
    let preds = gp.predict_many(&candidates);
    let mut scored: Vec<(f64, Vec<f64>)> = candidates
        .into_iter()
        .zip(preds)
        .map(|(z, (mu, sigma))| (policy.value(mu, sigma), z[..d].to_vec()))
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    scored
}

/// Polish a few well-spread starts by projected gradient ascent inside the box: the polished
/// points and the `scored` ones (at context `c`), best first.
fn polish_and_rank(
    gp: &Gp,
    policy: Policy,
    scored: Vec<(f64, Vec<f64>)>,
    c: Option<f64>,
) -> Vec<(f64, Vec<f64>)> {
    let mut polished: Vec<(f64, Vec<f64>)> = Vec::new();
    for si in polish_starts(&scored) {
        let (s0, z0) = &scored[si];
        polished.push(ascend(gp, policy, z0, *s0, c));
    }
    polished.extend(scored);
    polished.sort_by(|a, b| b.0.total_cmp(&a.0));
    polished
}

/// Indices of up to `POLISH_STARTS` of the `scored` points (best first), each farther than
/// `POLISH_SPREAD` from those before it.
fn polish_starts(scored: &[(f64, Vec<f64>)]) -> Vec<usize> {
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
    starts
}

/// Projected gradient ascent of the acquisition from `z0` (parameters, unit cube; acquisition
/// `s0`) at context `c`, with a step that grows on success and shrinks on failure: the best
/// acquisition and point found.
fn ascend(gp: &Gp, policy: Policy, z0: &[f64], s0: f64, c: Option<f64>) -> (f64, Vec<f64>) {
    let d = z0.len();
    let mut z = z0.to_vec();
    let mut s = s0;
    let mut step = 0.05;
    for _ in 0..30 {
        let (_, g) = policy.value_grad(gp, &with_context(&z, c));
        let norm = g[..d].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 1e-12 {
            break;
        }
        let trial: Vec<f64> = z
            .iter()
            .zip(&g)
            .map(|(v, gv)| (v + step * gv / norm).clamp(0.0, 1.0))
            .collect();
        let (mu, sigma) = gp.predict(&with_context(&trial, c));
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
    (s, z)
}

/// The summary of the model behind a suggestion.
fn model_summary(fitted: &Fitted) -> ModelSummary {
    let gp = &fitted.gp;
    let h = gp.hyper();
    let report = gp.report();
    ModelSummary {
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
    }
}
