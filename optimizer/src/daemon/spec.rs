//! What the daemon runs ([`RunSpec`]: the experiment, the robot, the run directory, a fixed
//! parameter set) and the run's identity (its id, and the id of the previous scheme).

use std::path::PathBuf;

use slimdog_config::{ExperimentConfig, RobotConfig, Support};

use crate::bo::BoConfig;
use crate::identity;

/// What the daemon runs.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The experiment.
    pub experiment: ExperimentConfig,
    /// The instance name.
    pub instance: String,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Run only the first this-many search trials (quick looks).
    pub trials: Option<u32>,
    /// Override the trot time, s.
    pub trot_s: Option<f64>,
    /// Highest support height any plan may ask for, m (for the context's bounds).
    pub max_support_m: f64,
    /// Run one fixed parameter set instead of the search (`slimdog replay`).
    pub fixed: Option<Fixed>,
    /// The robot description as parsed, JSON (for the run id).
    pub robot_parsed: serde_json::Value,
    /// The experiment's and the robot's TOML files as written, JSON: the run id hashes only
    /// the keys they wrote (see [`crate::identity`]). None: every parsed key.
    pub written: Option<Written>,
}

/// The files a run was made from, as written (parsed TOML as JSON).
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The experiment file.
    pub experiment: serde_json::Value,
    /// The robot description.
    pub robot: serde_json::Value,
}

/// One parameter set run once, at one support (no search, no model).
#[derive(Debug, Clone, PartialEq)]
pub struct Fixed {
    /// h (mm), kp1, kv1, kp2, kv2.
    pub x: [f64; slimdog_protocol::PARAM_COUNT],
    /// The support height, m (None: no rope).
    pub support_m: Option<f64>,
}

impl RunSpec {
    /// The spec for `experiment` on `robot`.
    pub fn new(
        experiment: ExperimentConfig,
        robot: &RobotConfig,
        instance: String,
        run_dir: PathBuf,
    ) -> Self {
        Self {
            experiment,
            instance,
            run_dir,
            trials: None,
            trot_s: None,
            max_support_m: robot.robot.extended_height_m,
            fixed: None,
            robot_parsed: serde_json::to_value(robot).unwrap_or(serde_json::Value::Null),
            written: None,
        }
    }

    /// Hash only what the experiment's and the robot's files wrote (their texts, already
    /// accepted by the config loader).
    pub fn with_files(mut self, experiment_toml: &str, robot_toml: &str) -> Self {
        self.written = match (
            identity::toml_as_json(experiment_toml),
            identity::toml_as_json(robot_toml),
        ) {
            (Some(experiment), Some(robot)) => Some(Written { experiment, robot }),
            _ => None,
        };
        self
    }

    /// Search trials to run (none in a fixed run).
    pub fn search_trials(&self) -> u32 {
        if self.fixed.is_some() {
            return 0;
        }
        let all = self.experiment.trial_count();
        self.trials.map_or(all, |t| t.min(all))
    }

    /// Whether a P3 trial follows the search.
    pub fn has_p3(&self) -> bool {
        self.fixed.is_none() && self.experiment.evaluation.p3
    }

    /// Trials in all: the search, P3, or the one fixed run.
    pub fn total_trials(&self) -> u32 {
        if self.fixed.is_some() {
            1
        } else {
            self.search_trials() + u32::from(self.has_p3())
        }
    }

    /// The support of search trial `i`, m (None: no rope). With `--trials N` the schedule is
    /// compressed in proportion, so a quick look still lowers the rope.
    pub fn support_m(&self, i: u32) -> Option<f64> {
        let all = self.experiment.trial_count();
        let n = self.search_trials();
        let j = if n == all {
            i
        } else {
            ((u64::from(i) * u64::from(all)) / u64::from(n.max(1))) as u32
        };
        self.experiment
            .support_of_trial(j.min(all - 1))
            .and_then(Support::height_m)
    }

    /// P2 is the best of the first this-many trials.
    pub fn p2_trials(&self) -> u32 {
        let all = self.experiment.trial_count();
        let n = self.search_trials();
        if n == all {
            self.experiment.evaluation.p2_trials
        } else {
            ((u64::from(self.experiment.evaluation.p2_trials) * u64::from(n))
                .div_ceil(u64::from(all))) as u32
        }
        .max(1)
    }

    pub(super) fn trot_s(&self) -> f64 {
        self.trot_s.unwrap_or(self.experiment.timing.trot_s)
    }

    /// What decides the run's plans, as one JSON document (see [`crate::identity`]): the
    /// experiment and the robot (pruned to what their files wrote), the seed, the search
    /// trials, the trot time and a fixed run's parameters.
    pub fn identity(&self) -> serde_json::Value {
        let experiment = serde_json::to_value(&self.experiment).unwrap_or(serde_json::Value::Null);
        let (experiment, robot) = match &self.written {
            Some(w) => (
                identity::pruned(&experiment, &w.experiment),
                identity::pruned(&self.robot_parsed, &w.robot),
            ),
            None => (experiment, self.robot_parsed.clone()),
        };
        serde_json::json!({
            "experiment": experiment,
            "robot": robot,
            "seed": self.experiment.seed,
            "search_trials": self.search_trials(),
            "trot_s": self.trot_s(),
            "fixed": self.fixed.as_ref().map(|f| serde_json::json!({"x": f.x, "support_m": f.support_m})),
        })
    }

    /// The run's id: the hash of its canonical, versioned identity.
    pub fn run_id(&self) -> String {
        identity::id_of(&self.identity())
    }

    /// The id the previous scheme gave this run (a `{:?}` text of the experiment's parts,
    /// without the robot): journals written before the canonical id still resume.
    pub fn legacy_run_id(&self) -> String {
        let e = &self.experiment;
        identity::legacy::id_of(&format!(
            "{}|{}|{:?}|{:?}|{}|{:?}|{:?}|{}|{}|{}|{:?}",
            e.name,
            e.seed,
            e.schedule,
            e.bounds,
            self.search_trials(),
            e.optimizer,
            e.timing,
            // Evaluation as it was printed before it gained `replays` and `fall_up_z`.
            format_args!(
                "Evaluation {{ p2_trials: {}, p3: {} }}",
                e.evaluation.p2_trials, e.evaluation.p3
            ),
            self.trot_s(),
            self.max_support_m,
            self.fixed
        ))
    }

    pub(super) fn run_id_u64(&self) -> u64 {
        u64::from_str_radix(&self.run_id(), 16).unwrap_or(0)
    }

    /// The optimiser's settings for this experiment.
    pub fn bo_config(&self) -> BoConfig {
        let e = &self.experiment;
        let o = &e.optimizer;
        let mut cfg = BoConfig::new(e.bounds.as_array().to_vec(), e.seed);
        cfg.kernel = o.kernel;
        cfg.acquisition = o.acquisition;
        cfg.output_warping = o.output_warping;
        cfg.hp_period = o.hp_period;
        cfg.budget = Some(self.search_trials());
        cfg.kappa = o.kappa;
        cfg.kappa_schedule = o.kappa_schedule;
        cfg.initial_design = o.initial_design;
        cfg.initial_points = o.initial_points;
        cfg.hyper_restarts = o.hyper_restarts;
        cfg.candidates = o.candidates;
        cfg.context_bounds = o.support_context.then_some([0.0, self.max_support_m]);
        cfg
    }

    pub(super) fn context(&self, support: Option<f64>) -> Option<f64> {
        self.experiment
            .optimizer
            .support_context
            .then(|| support.unwrap_or(0.0))
    }
}
