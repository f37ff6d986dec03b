//! `best.toml`: the optimizer's result when the run is done, P1, P2 and P3 ([`Merit`]), written
//! by the optimizer (`slimdog_optimizer::daemon::merits` chooses them) and read by `slimdog run`,
//! `replay`, `drive` and `report`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::FileError;

/// One of the paper's figures of merit: a trial of `best.toml` (P1, P2, P3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Merit {
    /// The trial.
    pub trial: u32,
    /// Its fitness, %.
    pub fitness_pct: f64,
    /// Its support height, cm (absent: no rope).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub support_cm: Option<f64>,
    /// x0: hopping height, mm.
    pub h_mm: f64,
    /// x1.
    pub kp1: f64,
    /// x2.
    pub kv1: f64,
    /// x3.
    pub kp2: f64,
    /// x4.
    pub kv2: f64,
    /// The model's posterior mean of the fitness there, % (the noise-aware recommendations
    /// only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub posterior_mean_pct: Option<f64>,
}

/// `best.toml`: the optimizer's result, written when the run is done; the one definition that
/// `slimdog run`, `replay` and `report` read it through ([`BestFile::load`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestFile {
    /// The experiment.
    pub experiment: String,
    /// The seed.
    pub seed: u64,
    /// The run id.
    pub run_id: String,
    /// Search trials run.
    pub trials: u32,
    /// P1: the best over all search trials.
    pub p1: Merit,
    /// P2: the best over the first `p2_trials`.
    pub p2: Merit,
    /// P3: P2's parameters re-run at the final support.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p3: Option<Merit>,
    /// Under noise the best observed fitness is inflated: the search trial with the best
    /// posterior mean over all search trials (the model fitted to them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p1_mean: Option<Merit>,
    /// The same over the first `p2_trials`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p2_mean: Option<Merit>,
}

impl Merit {
    /// Trial `trial` with its fitness (%), support (cm; None: no rope) and parameters `x` in
    /// the order of `PARAM_NAMES` (the named fields are best.toml's keys).
    pub fn new(
        trial: u32,
        fitness_pct: f64,
        support_cm: Option<f64>,
        x: [f64; slimdog_protocol::PARAM_COUNT],
    ) -> Self {
        let [h_mm, kp1, kv1, kp2, kv2] = x;
        Self {
            trial,
            fitness_pct,
            support_cm,
            h_mm,
            kp1,
            kv1,
            kp2,
            kv2,
            posterior_mean_pct: None,
        }
    }

    /// The parameters in the order of `PARAM_NAMES`: h (mm), kp1, kv1, kp2, kv2.
    pub fn x(&self) -> [f64; slimdog_protocol::PARAM_COUNT] {
        [self.h_mm, self.kp1, self.kv1, self.kp2, self.kv2]
    }
}

impl BestFile {
    /// Read `path`.
    pub fn load(path: &Path) -> Result<Self, FileError> {
        toml::from_str(&crate::read_text(path)?).map_err(|e| FileError::parse(path, e))
    }

    /// Write it to `path`, atomically.
    pub fn write(&self, path: &Path) -> Result<(), FileError> {
        let text = toml::to_string(self).map_err(|e| FileError::parse(path, e))?;
        slimdog_protocol::files::write_atomic(path, text.as_bytes())
            .map_err(|e| FileError::io(path, e))
    }

    /// P1, P2 or P3 by name ("p1", "p2", "p3").
    pub fn get(&self, which: &str) -> Option<&Merit> {
        match which {
            "p1" => Some(&self.p1),
            "p2" => Some(&self.p2),
            "p3" => self.p3.as_ref(),
            _ => None,
        }
    }
}
