//! A sweep: experiments × robot variants × seeds, each combination one `slimdog run`.
//!
//! ```toml
//! [sweep]
//! name = "paper"
//! experiments = ["minimum-support", "reducing-support", "no-support"]
//! seeds = [1, 2, 3]
//!
//! [run]                  # options of every run (all optional)
//! trials = 60            # search trials (the schedule is compressed to fit)
//! trot_seconds = 15.0    # s
//! re_stand = true        # stand the robot up before each trial
//! replays = 3            # replays of each run's P1 and P3 the report compares on
//! recording = false      # a Rerun recording of each run
//! across_engines = false # each run's P1, P2 and P3 also replayed on the other engine
//!
//! [[variants]]
//! name = "shipped"       # no overrides: the robot as described
//!
//! [[variants]]
//! name = "mass-x1.2"
//! scale = { "robot.total_mass_kg" = 1.2 }
//!
//! [[variants]]
//! name = "stiff-rope"
//! set = { "rig.ropes[*].stiffness_n_per_m" = 125.0 }
//!
//! [[variants]]
//! name = "mujoco"
//! physics = "mujoco"     # the same robot moved by MuJoCo (slimdog-sim's feature `mujoco`)
//! ```
//!
//! A variant may name its physics engine (`physics = "mujoco"`: its runs are `slimdog run
//! --physics mujoco`), so one sweep compares the engines as it compares robots, and the report
//! checks the claims per variant. A variant's keys are those of the robot description, dotted as in its error messages
//! (`rig.ropes[0].stiffness_n_per_m`; `[*]` is every element). A key must already be in the
//! description and keep its type. Masses stay consistent: the body and segment masses must sum to
//! `robot.total_mass_kg`, so a variant that changes only the total scales every part by the same
//! factor (the same build, heavier or lighter, its mass distribution kept), and one that changes a
//! part without the total is refused. The resulting description is validated whole, like any
//! robot file, and every experiment is validated against every variant.
//!
//! The expansion is variant-major, then experiment, then seed, in the order the file gives them;
//! entry `i` is the same run on every machine and in every invocation.
//!
//! Here: the sweep's types and its expansion into entries; `load` reads and checks a sweep file,
//! `variant` makes each variant's robot description, `keys` reads and writes the dotted keys of
//! a TOML table.

mod keys;
mod load;
mod variant;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::{ExperimentConfig, RobotConfig};

/// The options of every run of a sweep (`slimdog run`'s options).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunOptions {
    /// Search trials of each run (None: the experiment's schedule).
    pub trials: Option<u32>,
    /// Trot time of each trial, s (None: the experiment's).
    pub trot_seconds: Option<f64>,
    /// Stand the robot up before each trial (None: the experiment's `timing.re_stand`).
    pub re_stand: Option<bool>,
    /// Replays of each run's P1 and P3 that the report compares on (None: the experiment's
    /// `evaluation.replays`; written into each entry's experiment).
    #[serde(default)]
    pub replays: Option<u32>,
    /// A Rerun recording of each run (default false: a sweep's runs are read from their files).
    #[serde(default)]
    pub recording: bool,
    /// Each entry's report also replays its P1, P2 and P3 on the engine it did not learn on
    /// (the report's "Across engines"; needs a slimdog-sim with both). Default false.
    #[serde(default)]
    pub across_engines: bool,
}

/// What a cluster's scheduler is asked for each entry (`slimdog sweep --emit`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchedulerSettings {
    /// CPUs of one entry (a lockstep run's simulator and controller take turns on one, the
    /// optimizer works on the other).
    pub cpus_per_task: u32,
    /// Memory of one entry, MiB.
    pub memory_mb: u32,
    /// Wall time per simulated second of one entry on one node, s/s (measured; see the README).
    pub wall_s_per_simulated_s: f64,
    /// The time limit is the estimate times this.
    pub time_margin: f64,
    /// Added to each entry's estimate for start-up and the files, s.
    pub overhead_s: f64,
    /// The Slurm partition (None: the cluster's default).
    pub partition: Option<String>,
    /// The container image that holds the slimdog binaries (Kubernetes).
    pub image: Option<String>,
    /// The persistent volume claim the results go to (Kubernetes), mounted at `/results`.
    pub results_claim: Option<String>,
    /// How many entries run at once on Kubernetes (None: all).
    pub parallelism: Option<u32>,
}

/// One change of a robot key by a variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotOverride {
    /// The key, dotted as in the robot's error messages (`[*]`: every element).
    pub key: String,
    /// What is done to it.
    #[serde(flatten)]
    pub op: OverrideOp,
}

/// Set a value, or multiply a number.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrideOp {
    /// The new value.
    Set(toml::Value),
    /// The factor.
    Scale(f64),
}

/// A named robot: the base description with a variant's overrides, validated.
#[derive(Debug, Clone)]
pub struct RobotVariant {
    /// Its name (a directory-name component).
    pub name: String,
    /// What it is, for people.
    pub description: String,
    /// The overrides as written (sorted by key; sets before scales).
    pub overrides: Vec<RobotOverride>,
    /// The resulting robot description as TOML text (what the runs are given).
    pub robot_toml: String,
    /// The same, parsed and validated.
    pub robot: RobotConfig,
    /// The engine that moves it (`slimdog run --physics`; default rapier).
    pub physics: crate::Physics,
}

/// An experiment of the sweep, with the sweep's run options applied to its text.
#[derive(Debug, Clone)]
pub struct SweepExperiment {
    /// Its `name`.
    pub name: String,
    /// Its TOML text (what the runs are given).
    pub text: String,
    /// Parsed (validated against every variant).
    pub config: ExperimentConfig,
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SweepEntry {
    /// 0-based position in the expansion (the Slurm array index).
    pub index: usize,
    /// Index into [`Sweep::experiments`].
    pub experiment: usize,
    /// Index into [`Sweep::variants`].
    pub variant: usize,
    /// The run's seed.
    pub seed: u64,
    /// Its run directory's name, e.g. `007-reducing-support-shipped-seed3`.
    pub dir_name: String,
}

/// A validated sweep.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The file it came from.
    pub file: PathBuf,
    /// Its name.
    pub name: String,
    /// What it is for.
    pub description: String,
    /// The experiments, in file order.
    pub experiments: Vec<SweepExperiment>,
    /// The seeds, in file order.
    pub seeds: Vec<u64>,
    /// The robot variants, in file order.
    pub variants: Vec<RobotVariant>,
    /// Every run's options.
    pub run: RunOptions,
    /// What a scheduler is asked (needed for `--emit`).
    pub scheduler: Option<SchedulerSettings>,
}

/// Letters, digits, `-`, `_` and `.`, not starting with `.`: safe in a directory name.
fn name_ok(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

impl Sweep {
    /// The runs, numbered: variant-major, then experiment, then seed, in file order.
    pub fn entries(&self) -> Vec<SweepEntry> {
        let count = self.variants.len() * self.experiments.len() * self.seeds.len();
        let width = count.saturating_sub(1).to_string().len().max(3);
        let mut out = Vec::with_capacity(count);
        for (vi, v) in self.variants.iter().enumerate() {
            for (ei, e) in self.experiments.iter().enumerate() {
                for &seed in &self.seeds {
                    let index = out.len();
                    out.push(SweepEntry {
                        index,
                        experiment: ei,
                        variant: vi,
                        seed,
                        dir_name: format!("{index:0width$}-{}-{}-seed{seed}", e.name, v.name),
                    });
                }
            }
        }
        out
    }

    /// Simulated time of one entry's run and its replays, s: each trial's settle, trot and
    /// rest, the P3 evaluation, and `evaluation.replays` replays each of P1 and P3.
    pub fn simulated_s(&self, entry: &SweepEntry) -> f64 {
        let e = &self.experiments[entry.experiment].config;
        let trials = self
            .run
            .trials
            .map_or(e.trial_count(), |t| t.min(e.trial_count()))
            + u32::from(e.evaluation.p3);
        let trot = self.run.trot_seconds.unwrap_or(e.timing.trot_s);
        let per_trial = e.timing.settle_s + trot + e.timing.rest_s;
        // The replays of P1 (and P3) the report compares on trot for the experiment's own
        // trot time, `evaluation.replays` times each.
        let replay = e.timing.settle_s + e.timing.trot_s + e.timing.rest_s;
        let replays =
            f64::from(e.evaluation.replays) * (1.0 + f64::from(u8::from(e.evaluation.p3)));
        f64::from(trials) * per_trial + replays * replay
    }
}
