//! The models behind the suggestions: the observations as the GP sees them (sign, optional
//! Yeo–Johnson warp) and the fit at each prefix of the observations, a fresh multi-start every
//! `hp_period` fits and warm starts between, cached.

use slimdog_config::OutputWarping;

use super::{BoError, Optimizer};
use crate::gp::{FitOptions, Gp, GpError};
use crate::warp;

/// Standardisation and warp of a prefix of the observations, to map model units back.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Transform {
    sign: f64,
    mean: f64,
    sd: f64,
    /// The Yeo–Johnson exponent, when warping.
    pub(super) lambda: Option<f64>,
}

impl Transform {
    /// A value in model units (warped, signed) mapped back to output units.
    pub(super) fn back(&self, v: f64) -> f64 {
        match self.lambda {
            None => self.sign * v,
            Some(l) => self.sign * (self.mean + self.sd * warp::inverse_yeo_johnson(v, l)),
        }
    }
}

/// A fitted prefix.
#[derive(Debug, Clone)]
pub(super) struct Fitted {
    pub(super) gp: Gp,
    pub(super) transform: Transform,
}

impl Optimizer {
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
    pub(super) fn fitted(&self, m: usize) -> Result<Fitted, BoError> {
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
}
