//! The initial design: Sobol or Latin-hypercube points in the unit cube, and the suggestions
//! of the design before the model has its observations.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slimdog_config::InitialDesign;

use super::{Optimizer, Suggestion};

impl Optimizer {
    /// The `index`-th point of the initial design, in the unit cube. A Latin hypercube has
    /// `initial_points` strata; points past them (when design points were already tried) come
    /// from the Sobol sequence, so none repeats.
    pub(super) fn design_point(&self, index: u32) -> Vec<f64> {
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

    /// The suggestion of the initial design for the `n`-th observation: the design's `n`-th
    /// point, or the next one not yet tried at context `c` (at most 64 on).
    pub(super) fn ask_initial(&self, n: u32, c: Option<f64>) -> Suggestion {
        let mut index = n;
        let mut z = self.design_point(index);
        while self.is_tried(&z, c) && index < n + 64 {
            index += 1;
            z = self.design_point(index);
        }
        Suggestion {
            x: self.to_params(&z),
            initial: true,
            model_wanted_repeat: false,
            repeat: false,
            policy: "initial",
            kappa: self.kappa(self.cfg.candidates as usize),
            model: None,
        }
    }
}
