//! Repeats of tried points: which points count as tried (the never-repeat radius), and, when
//! the model says the noise is high, when a tried point is suggested again on purpose.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::policy::Policy;
use super::{Optimizer, with_context};
use crate::gp::Gp;

/// Points closer than this (in the unit cube, per coordinate) always count as the same point.
pub(super) const SAME_POINT: f64 = 1e-6;
/// The never-repeat radius per coordinate, as a fraction of the lengthscale (capped at
/// `MAX_REPEAT_RADIUS` of the unit cube).
const REPEAT_RADIUS: f64 = 0.01;
const MAX_REPEAT_RADIUS: f64 = 0.02;
/// Repeats are allowed when the fitted noise variance is at least this fraction of the signal
/// variance.
pub(super) const NOISY: f64 = 0.1;
/// Under noise, the best tried point is taken when its acquisition is within this many
/// posterior standard deviations (UCB, mean) or this much log-EI of the best.
const REPLICATE_SIGMA: f64 = 0.1;
const REPLICATE_LOG_EI: f64 = 0.1;

/// The point a step suggests (parameters only, unit cube) and what the repeat rules said.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Choice {
    /// The point.
    pub(super) z: Vec<f64>,
    /// The best of the ranked points was within the never-repeat radius of a tried point.
    pub(super) wanted_repeat: bool,
    /// The point repeats a tried one on purpose (the noise is high).
    pub(super) repeat: bool,
}

/// Whether the observation `o` (unit cube, the context at index `d` when used) was made at
/// context `context`: always, when either has none.
fn same_context(context: Option<f64>, o: &[f64], d: usize) -> bool {
    match (context, o.get(d)) {
        (Some(c), Some(oc)) => (c - oc).abs() <= SAME_POINT,
        _ => true,
    }
}

impl Optimizer {
    /// Whether `z` (parameters only, unit cube) at context `context` lies within `radius` (per
    /// coordinate, unit cube) of a tried point.
    fn is_tried_within(&self, z: &[f64], context: Option<f64>, radius: &[f64]) -> bool {
        let d = self.dim();
        self.z.iter().any(|o| {
            same_context(context, o, d)
                && o[..d]
                    .iter()
                    .zip(z)
                    .zip(radius)
                    .all(|((a, b), r)| (a - b).abs() <= *r)
        })
    }

    /// Whether `z` (parameters only, unit cube) at context `context` is a tried point.
    pub(super) fn is_tried(&self, z: &[f64], context: Option<f64>) -> bool {
        self.is_tried_within(z, context, &vec![SAME_POINT; self.dim()])
    }

    /// The point to suggest from `ranked` (acquisition and parameters, unit cube, best first)
    /// at context `c`. Repeats: allowed when the model says the noise is high; otherwise
    /// nothing within a radius relative to the lengthscales of a tried point.
    pub(super) fn choose(
        &self,
        gp: &Gp,
        policy: Policy,
        ranked: &[(f64, Vec<f64>)],
        c: Option<f64>,
        rng: &mut ChaCha8Rng,
    ) -> Choice {
        let d = self.dim();
        let h = gp.hyper();
        let constant = self.y.iter().all(|v| *v == self.y[0]);
        let noisy = !constant && h.noise_var >= NOISY * h.signal_var;
        let radius: Vec<f64> = h.lengthscales[..d]
            .iter()
            .map(|l| (REPEAT_RADIUS * l).clamp(SAME_POINT, MAX_REPEAT_RADIUS))
            .collect();
        let tried = |z: &[f64]| !noisy && self.is_tried_within(z, c, &radius);
        let wanted_repeat = ranked.first().is_some_and(|(_, z)| tried(z));
        let repeat = noisy && ranked.first().is_some_and(|(_, z)| self.is_tried(z, c));
        let replicate = if noisy {
            self.replicate(gp, policy, ranked.first(), c)
        } else {
            None
        };
        let repeat = repeat || replicate.is_some();
        let z = match replicate.or_else(|| {
            ranked
                .iter()
                .find(|(_, z)| !tried(z))
                .map(|(_, z)| z.clone())
        }) {
            Some(z) => z,
            None => self.random_untried(rng, c, &radius),
        };
        Choice {
            z,
            wanted_repeat,
            repeat,
        }
    }

    /// Under noise a replicate is worth as much as a point next to it: the best tried point at
    /// context `c` (parameters, unit cube), when its acquisition is within a tolerance of that
    /// of `top` (the best ranked point).
    fn replicate(
        &self,
        gp: &Gp,
        policy: Policy,
        top: Option<&(f64, Vec<f64>)>,
        c: Option<f64>,
    ) -> Option<Vec<f64>> {
        let d = self.dim();
        let tried_best = self
            .z
            .iter()
            .filter(|o| same_context(c, o, d))
            .map(|o| {
                let (mu, sigma) = gp.predict(o);
                (policy.value(mu, sigma), o[..d].to_vec())
            })
            .max_by(|a, b| a.0.total_cmp(&b.0));
        top.zip(tried_best).and_then(|((best, z), (v, zt))| {
            let tol = match policy {
                Policy::LogEi(_) => REPLICATE_LOG_EI,
                _ => REPLICATE_SIGMA * gp.predict(&with_context(z, c)).1,
            };
            (v >= best - tol).then_some(zt)
        })
    }

    /// For when everything scored was tried: a random point, itself checked (redrawn up to 100
    /// times while it lies within `radius` of a tried point).
    fn random_untried(&self, rng: &mut ChaCha8Rng, c: Option<f64>, radius: &[f64]) -> Vec<f64> {
        let d = self.dim();
        let mut z: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
        for _ in 0..100 {
            if !self.is_tried_within(&z, c, radius) {
                break;
            }
            z = (0..d).map(|_| rng.random::<f64>()).collect();
        }
        z
    }
}
