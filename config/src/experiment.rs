//! An experiment: `config/experiments/*.toml` — the support schedule, the parameter bounds of
//! the paper's Table 1, trial timing, the optimiser's settings and the seed.

use serde::{Deserialize, Serialize};

use crate::ConfigError;
use crate::robot::RobotConfig;
use crate::validate::Check;

pub use slimdog_protocol::{PARAM_COUNT, PARAM_NAMES};

/// One experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Short name, used for run directories (e.g. `reducing-support`).
    pub name: String,
    /// One line for reports.
    pub description: String,
    /// Seed of everything random in a run (optimiser design, sensor noise).
    pub seed: u64,
    /// The support schedule: blocks of trials at one support height, in order.
    pub schedule: Vec<ScheduleBlock>,
    /// The search box of the five parameters.
    pub bounds: ParameterBounds,
    /// How long each phase of a trial lasts.
    pub timing: TrialTiming,
    /// The Bayesian optimiser.
    pub optimizer: OptimizerSettings,
    /// The paper's figures of merit.
    pub evaluation: Evaluation,
}

/// A block of the schedule: `trials` trials at `support_cm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleBlock {
    /// How many trials, at least 1.
    pub trials: u32,
    /// Height of the support above the ground, cm, or `"none"` (no rope: the robot can fall).
    pub support_cm: Support,
}

/// The support height of a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Support {
    /// The rope goes taut when the robot's belly drops below this height, cm.
    Height(f64),
    /// The word `"none"`: no rope at all.
    Word(SupportWord),
}

/// The only word allowed for a support height.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SupportWord {
    /// No rope.
    None,
}

/// A support height on a command line that is neither a positive height in cm nor "none".
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is neither a height in cm nor \"none\"")]
pub struct SupportParseError(pub String);

impl std::str::FromStr for Support {
    type Err = SupportParseError;

    /// A command line's support: a positive, finite height in cm, or `none` (any case). The one
    /// parser of `--support` (`slimdog replay`, `slimdog drive`, `optimizer --fixed`).
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        if text.eq_ignore_ascii_case("none") {
            return Ok(Support::Word(SupportWord::None));
        }
        text.parse::<f64>()
            .ok()
            .filter(|cm| cm.is_finite() && *cm > 0.0)
            .map(Support::Height)
            .ok_or_else(|| SupportParseError(text.to_string()))
    }
}

impl Support {
    /// The height in metres, or `None` when there is no rope.
    pub fn height_m(self) -> Option<f64> {
        match self {
            Support::Height(cm) => Some(cm / 100.0),
            Support::Word(SupportWord::None) => None,
        }
    }
}

impl std::fmt::Display for Support {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Support::Height(cm) => write!(f, "{cm}"),
            Support::Word(SupportWord::None) => write!(f, "\"none\""),
        }
    }
}

/// The search box of Table 1; each entry is `[lo, hi]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterBounds {
    /// x0: hopping height h, mm (paper: [60, 120]).
    #[serde(deserialize_with = "interval")]
    pub h_mm: [f64; 2],
    /// x1: pitch position gain kp1 (paper: [-1, 1]).
    #[serde(deserialize_with = "interval")]
    pub kp1: [f64; 2],
    /// x2: pitch rate gain kv1 (paper: [-1, 1]).
    #[serde(deserialize_with = "interval")]
    pub kv1: [f64; 2],
    /// x3: roll position gain kp2 (paper: [-1, 1]).
    #[serde(deserialize_with = "interval")]
    pub kp2: [f64; 2],
    /// x4: roll rate gain kv2 (paper: [-1, 1]).
    #[serde(deserialize_with = "interval")]
    pub kv2: [f64; 2],
}

impl ParameterBounds {
    /// The five intervals in parameter order x0..x4.
    pub fn as_array(&self) -> [[f64; 2]; PARAM_COUNT] {
        [self.h_mm, self.kp1, self.kv1, self.kp2, self.kv2]
    }

    /// Whether `x` lies inside the box (bounds included).
    pub fn contains(&self, x: &[f64; PARAM_COUNT]) -> bool {
        self.as_array()
            .iter()
            .zip(x)
            .all(|([lo, hi], v)| v.is_finite() && *lo <= *v && *v <= *hi)
    }
}

/// Read a `[lo, hi]` pair, refusing any other count (serde's fixed arrays would silently drop
/// extra elements).
fn interval<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<[f64; 2], D::Error> {
    crate::validate::fixed_numbers(deserializer, "an interval of two numbers [lo, hi]")
}

/// How long each phase of a trial lasts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialTiming {
    /// Standing still at the new support height before the trot, s.
    pub settle_s: f64,
    /// The trot whose gauge readings give the fitness, s (paper: 15).
    pub trot_s: f64,
    /// Standing after the trot, s.
    pub rest_s: f64,
    /// Stand the robot up before each trial: an operator on the real rig (asked to, with
    /// `--serial`), a reset of the robot's pose in the simulator (standing at the rig's centre,
    /// its clock, sensors, rope and command stream going on). Default true: the paper's operator
    /// stood the robot up, and the optimiser assumes trials that do not depend on the one before.
    /// false: each trial starts as the last one left the robot, tipped over on the rope included.
    #[serde(default = "default_re_stand")]
    pub re_stand: bool,
}

fn default_re_stand() -> bool {
    true
}

/// The kernel of the Gaussian process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    /// Matérn 5/2 with one lengthscale per input.
    Matern52,
    /// Squared exponential with one lengthscale per input.
    SquaredExponential,
}

/// How the UCB exploration weight is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KappaSchedule {
    /// A constant `kappa`.
    Constant,
    /// The GP-UCB beta_t schedule of Srinivas et al.
    GpUcb,
}

/// The initial space-filling design.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialDesign {
    /// Scrambled Sobol points.
    Sobol,
    /// Latin hypercube.
    LatinHypercube,
}

/// What the acquisition maximises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Acquisition {
    /// The paper's upper confidence bound `mu + kappa sigma` (`kappa`, `kappa_schedule`).
    #[default]
    Ucb,
    /// Log expected improvement over the best posterior mean of the tried points.
    LogEi,
    /// Budget-aware: log expected improvement, then the last evaluations (a twentieth of the
    /// budget, at least one) on the best posterior mean.
    Budget,
}

/// A transform of the observations before the GP sees them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OutputWarping {
    /// None: the GP models the raw (standardised) values.
    #[default]
    None,
    /// The Yeo–Johnson power transform, its exponent fitted by maximum likelihood.
    YeoJohnson,
}

fn default_hp_period() -> u32 {
    5
}

fn default_max_cut_short() -> u32 {
    3
}

/// Settings of the Bayesian optimiser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerSettings {
    /// The GP kernel.
    pub kernel: Kernel,
    /// UCB exploration weight (default 2.576).
    pub kappa: f64,
    /// Constant kappa or the GP-UCB schedule.
    pub kappa_schedule: KappaSchedule,
    /// How the first points are chosen.
    pub initial_design: InitialDesign,
    /// How many points the initial design has.
    pub initial_points: u32,
    /// Whether the support height is a context input of the GP (beyond the paper).
    pub support_context: bool,
    /// Random restarts of the hyperparameter fit.
    pub hyper_restarts: u32,
    /// Quasi-random candidates for maximising the acquisition.
    pub candidates: u32,
    /// The acquisition (default "ucb", the paper's).
    #[serde(default)]
    pub acquisition: Acquisition,
    /// Output warping (default "none").
    #[serde(default)]
    pub output_warping: OutputWarping,
    /// A fresh multi-start fit of the hyperparameters every this-many model fits; the ones
    /// between start from the previous fit (default 5).
    #[serde(default = "default_hp_period")]
    pub hp_period: u32,
    /// A parameter set whose trial is cut short this many times in a row is told as a failure
    /// (fitness 0, the reason journaled) instead of being run again (default 3).
    #[serde(default = "default_max_cut_short")]
    pub max_cut_short: u32,
}

/// The paper's figures of merit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// P2 is the best of the first this-many trials (paper: 50).
    pub p2_trials: u32,
    /// Whether a P3 trial re-runs P2's parameters at the final support height.
    pub p3: bool,
    /// `slimdog report` replays P1 (and P3) this many times, each with its own sensor-noise
    /// seed, and compares schedules on the replays, not on the best observed trial (the best of
    /// ~60 noisy trials is biased upward). Default 3: the spread of three shows whether one
    /// replay is typical, at about 20 s of lockstep time per run and parameter set.
    #[serde(default = "default_replays")]
    pub replays: u32,
    /// A replay in which the world z of the body's up axis fell below this has fallen: its
    /// Delta and joint angles are not a gait's and are left out (the fall is counted).
    /// Default 0.5, a tilt of 60 degrees: the rope holds a trotting robot well within 30
    /// degrees, and past 60 the feet no longer carry the body.
    #[serde(default = "default_fall_up_z")]
    pub fall_up_z: f64,
}

fn default_replays() -> u32 {
    3
}

fn default_fall_up_z() -> f64 {
    0.5
}

impl ExperimentConfig {
    /// The total number of scheduled trials.
    pub fn trial_count(&self) -> u32 {
        self.schedule.iter().map(|b| b.trials).sum()
    }

    /// The support of trial `index` (0-based), or `None` past the end of the schedule.
    pub fn support_of_trial(&self, index: u32) -> Option<Support> {
        let mut start = 0u32;
        for block in &self.schedule {
            if index < start + block.trials {
                return Some(block.support_cm);
            }
            start += block.trials;
        }
        None
    }

    /// The support of the last block (where P3 is evaluated).
    pub fn final_support(&self) -> Option<Support> {
        self.schedule.last().map(|b| b.support_cm)
    }

    /// Second loading step: every rule an experiment file must keep, given the robot it runs on.
    pub(crate) fn validate(&self, check: &Check, robot: &RobotConfig) -> Result<(), ConfigError> {
        self.validate_name(check)?;
        self.validate_schedule(check, robot)?;
        self.validate_bounds(check)?;
        self.validate_timing(check, robot)?;
        self.validate_optimizer(check)?;
        self.validate_evaluation(check)
    }

    /// `name`: not empty, and only what a directory name may safely hold.
    fn validate_name(&self, check: &Check) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() {
            return Err(check.fail("name", "\"\"", "must not be empty"));
        }
        if !self
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(check.fail(
                "name",
                format!("{:?}", self.name),
                "may hold only ASCII letters, digits, '-' and '_' (it names directories)",
            ));
        }
        Ok(())
    }

    /// `schedule`: at least one block, each of at least one trial at a support within the
    /// robot's extended height, and 1..10000 trials in all.
    fn validate_schedule(&self, check: &Check, robot: &RobotConfig) -> Result<(), ConfigError> {
        if self.schedule.is_empty() {
            return Err(check.fail("schedule", "[]", "must have at least one block"));
        }
        let max_cm = robot.robot.extended_height_m * 100.0;
        for (i, block) in self.schedule.iter().enumerate() {
            if block.trials == 0 {
                return Err(check.fail(&format!("schedule[{i}].trials"), 0, "must be >= 1"));
            }
            if let Support::Height(cm) = block.support_cm {
                check.within(&format!("schedule[{i}].support_cm"), cm, 0.0, max_cm)?;
            }
        }
        let total = self.trial_count();
        check.within_int("schedule", u64::from(total), 1, 10_000)?;
        Ok(())
    }

    /// `bounds`: each an interval, the trot height's within 0..300 mm.
    fn validate_bounds(&self, check: &Check) -> Result<(), ConfigError> {
        for (name, range) in PARAM_NAMES.iter().zip(self.bounds.as_array()) {
            check.interval(&format!("bounds.{name}"), range)?;
        }
        let [hlo, hhi] = self.bounds.h_mm;
        check.within("bounds.h_mm[0]", hlo, 0.0, 300.0)?;
        check.within("bounds.h_mm[1]", hhi, 0.0, 300.0)?;
        Ok(())
    }

    /// `timing`: no negative times, and a trot of at least two of the robot's gait periods.
    fn validate_timing(&self, check: &Check, robot: &RobotConfig) -> Result<(), ConfigError> {
        let t = &self.timing;
        check.non_negative("timing.settle_s", t.settle_s)?;
        check.positive("timing.trot_s", t.trot_s)?;
        check.non_negative("timing.rest_s", t.rest_s)?;
        if t.trot_s < 2.0 * robot.controller.gait_period_s {
            return Err(check.fail(
                "timing.trot_s",
                t.trot_s,
                format!(
                    "must last at least two gait periods ({} s)",
                    2.0 * robot.controller.gait_period_s
                ),
            ));
        }
        Ok(())
    }

    /// `optimizer`: a positive kappa and each count within its range.
    fn validate_optimizer(&self, check: &Check) -> Result<(), ConfigError> {
        let o = &self.optimizer;
        check.positive("optimizer.kappa", o.kappa)?;
        check.within_int(
            "optimizer.initial_points",
            u64::from(o.initial_points),
            1,
            1000,
        )?;
        check.within_int(
            "optimizer.hyper_restarts",
            u64::from(o.hyper_restarts),
            1,
            100,
        )?;
        check.within_int(
            "optimizer.candidates",
            u64::from(o.candidates),
            10,
            1_000_000,
        )?;
        check.within_int("optimizer.hp_period", u64::from(o.hp_period), 1, 1000)?;
        check.within_int(
            "optimizer.max_cut_short",
            u64::from(o.max_cut_short),
            1,
            100,
        )?;
        Ok(())
    }

    /// `evaluation`: P2's trials among the scheduled ones, 1..50 replays, `fall_up_z` a
    /// cosine.
    fn validate_evaluation(&self, check: &Check) -> Result<(), ConfigError> {
        let e = &self.evaluation;
        check.within_int(
            "evaluation.p2_trials",
            u64::from(e.p2_trials),
            1,
            u64::from(self.trial_count()),
        )?;
        check.within_int("evaluation.replays", u64::from(e.replays), 1, 50)?;
        check.within("evaluation.fall_up_z", e.fall_up_z, -1.0, 1.0)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_line_support_is_a_positive_height_in_cm_or_none() {
        assert_eq!(
            "32.5".parse::<Support>().map(Support::height_m),
            Ok(Some(0.325))
        );
        for none in ["none", "NONE", " None "] {
            assert_eq!(none.parse::<Support>().map(Support::height_m), Ok(None));
        }
        for bad in ["-3", "0", "inf", "NaN", "abc", ""] {
            let e = bad.parse::<Support>().unwrap_err();
            assert_eq!(
                e.to_string(),
                format!("{:?} is neither a height in cm nor \"none\"", bad.trim())
            );
        }
    }
}
