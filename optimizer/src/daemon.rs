//! The optimizer daemon: for each trial of the schedule it asks the model, publishes the plan
//! (parameters, support height, timing) on iceoryx2, waits for the controller's episode summary,
//! journals it (fsync) and tells the model. After the search it runs the paper's P3 trial (P2's
//! parameters at the final support) when the experiment asks for it, writes `best.toml` and
//! publishes that the experiment is done. Restarted on the same run directory it resumes exactly:
//! the journal's trials are told again and the plan in flight is re-issued.
//!
//! A trial cut short (`EpisodeSummary.completed = 0`, `end_reason` a `TrialEnd` code) is not
//! scored. When its end is retryable (a host stall, a slow transport, a link loss the controller
//! came back from: it is alive and standing, waiting for a plan) the same plan is published again
//! at once; otherwise the daemon waits (a restarted controller takes the plan from the
//! service's history). Either way a parameter set cut short `max_cut_short` times in a row is
//! told as a failure, fitness 0, with the last reason in the journal. An operator's stop
//! (`terminated`) is not counted against the parameters.
//!
//! One daemon per run directory: `optimizer.lock` in it is held (flock) for the daemon's life,
//! and a second daemon is refused.

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use serde::{Deserialize, Serialize};
use slimdog_config::{ExperimentConfig, RobotConfig, Support};
use slimdog_protocol::shm::{
    EpisodeSummary, PlanKind, ServiceKind, ShmError, TrialEnd, TrialPlan, cleanup_dead_nodes,
    open_service,
};

use crate::bo::{BoConfig, BoError, Optimizer};
use crate::identity;
use crate::journal::{
    Figures, Header, JOURNAL_NAME, JOURNAL_VERSION, Journal, JournalError, TrialRecord, sync_dir,
};

/// Why the daemon stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The journal.
    #[error(transparent)]
    Journal(#[from] Box<JournalError>),
    /// The model.
    #[error(transparent)]
    Bo(#[from] BoError),
    /// iceoryx2.
    #[error("optimizer: {0}")]
    Shm(#[from] ShmError),
    /// iceoryx2 node or port.
    #[error("optimizer: iceoryx2: {0}")]
    Ipc(String),
    /// Files of the run directory.
    #[error("optimizer: {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Another daemon holds the run directory.
    #[error(
        "optimizer: another optimizer is running on {path} (it holds the lock {lock}); stop it first, or use another run directory"
    )]
    Locked {
        /// The run directory.
        path: PathBuf,
        /// The lock file.
        lock: PathBuf,
    },
    /// The journal does not fit the schedule.
    #[error("optimizer: the journal holds trial {found} where trial {expected} was due")]
    Sequence {
        /// Expected index.
        expected: u32,
        /// Found index.
        found: u32,
    },
}

impl DaemonError {
    /// Whether starting the daemon again on the same run directory would only fail again: a
    /// journal of another run or a newer format, a damaged journal, a directory held by
    /// another daemon, a journal out of sequence.
    pub fn is_permanent(&self) -> bool {
        match self {
            DaemonError::Journal(e) => !matches!(**e, JournalError::Io { .. }),
            DaemonError::Locked { .. } | DaemonError::Sequence { .. } => true,
            DaemonError::Bo(_)
            | DaemonError::Shm(_)
            | DaemonError::Ipc(_)
            | DaemonError::Io { .. } => false,
        }
    }
}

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
    pub x: [f64; 5],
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

    fn trot_s(&self) -> f64 {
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

    fn run_id_u64(&self) -> u64 {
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

    fn context(&self, support: Option<f64>) -> Option<f64> {
        self.experiment
            .optimizer
            .support_context
            .then(|| support.unwrap_or(0.0))
    }
}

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
    /// The parameters: h (mm), kp1, kv1, kp2, kv2.
    pub fn x(&self) -> [f64; 5] {
        [self.h_mm, self.kp1, self.kv1, self.kp2, self.kv2]
    }
}

/// Why `best.toml` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BestFileError {
    /// Not readable.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not a best.toml.
    #[error("{path} is not a best.toml: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        reason: String,
    },
}

impl BestFile {
    /// The name in a run directory.
    pub const NAME: &'static str = "best.toml";

    /// Read `path`.
    pub fn load(path: &Path) -> Result<Self, BestFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| BestFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| BestFileError::Parse {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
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

fn merit(r: &TrialRecord) -> Merit {
    Merit {
        trial: r.trial,
        fitness_pct: r.figures.fitness_pct,
        support_cm: r.support_m.map(|m| m * 100.0),
        h_mm: r.x[0],
        kp1: r.x[1],
        kv1: r.x[2],
        kp2: r.x[3],
        kv2: r.x[4],
        posterior_mean_pct: None,
    }
}

/// P1, P2 and P3 of the journaled trials.
pub fn merits(spec: &RunSpec, records: &[TrialRecord]) -> Option<BestFile> {
    let search: Vec<&TrialRecord> = records.iter().filter(|r| r.kind == "search").collect();
    let best_of = |rs: &[&TrialRecord]| -> Option<Merit> {
        rs.iter()
            .max_by(|a, b| a.y.total_cmp(&b.y))
            .map(|r| merit(r))
    };
    if search.is_empty() {
        // A fixed run: its one trial is all three.
        let only = records.first().map(merit)?;
        return Some(BestFile {
            experiment: spec.experiment.name.clone(),
            seed: spec.experiment.seed,
            run_id: spec.run_id(),
            trials: 0,
            p1: only.clone(),
            p2: only,
            p3: None,
            p1_mean: None,
            p2_mean: None,
        });
    }
    let p1 = best_of(&search)?;
    let first: Vec<&TrialRecord> = search
        .iter()
        .copied()
        .filter(|r| r.trial < spec.p2_trials())
        .collect();
    let p2 = best_of(&first)?;
    let p3 = records.iter().find(|r| r.kind == "replay").map(merit);
    Some(BestFile {
        experiment: spec.experiment.name.clone(),
        seed: spec.experiment.seed,
        run_id: spec.run_id(),
        trials: spec.search_trials(),
        p1,
        p2,
        p3,
        p1_mean: None,
        p2_mean: None,
    })
}

/// The noise-aware recommendations: the search trials with the best posterior mean over all
/// search trials and over the first `p2_trials` (the model fitted to those trials).
pub fn mean_merits(
    spec: &RunSpec,
    records: &[TrialRecord],
) -> Result<(Option<Merit>, Option<Merit>), BoError> {
    let search: Vec<&TrialRecord> = records.iter().filter(|r| r.kind == "search").collect();
    if search.is_empty() {
        return Ok((None, None));
    }
    let mut model = Optimizer::new(spec.bo_config())?;
    for r in &search {
        model.tell(&r.x, spec.context(r.support_m), r.y)?;
    }
    let pick = |n: usize| -> Result<Option<Merit>, BoError> {
        Ok(model.best_mean(n)?.map(|rec| {
            let mut m = merit(search[rec.index]);
            m.posterior_mean_pct = Some(rec.mean);
            m
        }))
    };
    let p2_n = search.iter().filter(|r| r.trial < spec.p2_trials()).count();
    Ok((pick(search.len())?, pick(p2_n)?))
}

/// How the daemon ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// All trials ran; best.toml written.
    Done(Box<BestFile>),
    /// SIGINT/SIGTERM: the journal is complete up to the last told trial.
    Interrupted,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> DaemonError + '_ {
    move |source| DaemonError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_best(dir: &Path, best: &BestFile) -> Result<(), DaemonError> {
    let path = dir.join("best.toml");
    let text = toml::to_string(best).map_err(|e| DaemonError::Io {
        path: path.clone(),
        source: std::io::Error::other(e),
    })?;
    let tmp = dir.join("best.toml.tmp");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(text.as_bytes()).map_err(io_err(&tmp))?;
        // The data reaches the disk before the rename makes it the file.
        f.sync_all().map_err(io_err(&tmp))?;
    }
    std::fs::rename(&tmp, &path).map_err(io_err(&path))?;
    sync_dir(&path).map_err(io_err(&path))
}

/// Hold `optimizer.lock` in the run directory for the daemon's life (flock, released by the
/// kernel when the process dies).
fn lock_run_dir(dir: &Path) -> Result<std::fs::File, DaemonError> {
    let lock = dir.join("optimizer.lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock)
        .map_err(io_err(&lock))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(DaemonError::Locked {
            path: dir.to_path_buf(),
            lock,
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(DaemonError::Io {
            path: lock,
            source: e,
        }),
    }
}

/// How waiting for a trial's summary ended.
enum Waited {
    /// A complete run: score it.
    Completed(Box<EpisodeSummary>, u32),
    /// Cut short `max_cut_short` times in a row: told as a failure.
    Failed(Box<EpisodeSummary>, u32, String),
    /// SIGINT/SIGTERM.
    Interrupted,
}

fn figures_of(s: &EpisodeSummary) -> Figures {
    Figures {
        fitness_pct: s.fitness_pct,
        inverse_force_sum: s.inverse_force_sum,
        mean_force_n: s.mean_force_n,
        peak_force_n: s.peak_force_n,
        gauge_samples: s.gauge_samples,
        stale_ticks: s.stale_ticks,
        overruns: s.overruns,
        safe_stops: s.safe_stops,
        completed: s.completed,
        lateness_us: s.lateness_us,
        trot_device_time_us: s.trot_device_time_us,
        trial_device_time_us: s.trial_device_time_us,
        proxy_wear: s.proxy_wear,
        end_reason: TrialEnd::from_code(s.end_reason)
            .filter(|e| e.fall())
            .map_or_else(crate::journal::completed_name, |e| e.name().to_string()),
        fall_trot_s: (s.fall_trot_s >= 0.0).then_some(s.fall_trot_s),
        ..Figures::default()
    }
}

/// Run (or resume) the experiment.
pub fn run(spec: &RunSpec) -> Result<Outcome, DaemonError> {
    run_gated(spec, &mut |_, _| true)
}

/// Run (or resume) the experiment, asking `gate(trial, support_m)` before each trial whose
/// support differs from the one before (and before the first; before every trial with
/// `timing.re_stand`): a real robot's rope is set, and the robot stood up, by hand. `false`
/// stops the run as an interruption (the journal stays resumable).
pub fn run_gated(
    spec: &RunSpec,
    gate: &mut dyn FnMut(u32, Option<f64>) -> bool,
) -> Result<Outcome, DaemonError> {
    std::fs::create_dir_all(&spec.run_dir).map_err(io_err(&spec.run_dir))?;
    let _lock = lock_run_dir(&spec.run_dir)?;
    let total = spec.total_trials();
    let header = Header {
        journal: JOURNAL_NAME.to_string(),
        version: JOURNAL_VERSION,
        experiment: spec.experiment.name.clone(),
        run_id: spec.run_id(),
        seed: spec.experiment.seed,
        trials: total,
    };
    let journal_path = spec.run_dir.join("journal.jsonl");
    let (mut journal, opened) =
        Journal::open_accepting(&journal_path, &header, &[spec.legacy_run_id()])
            .map_err(Box::new)?;
    if let Some(torn) = &opened.dropped_torn_line {
        tracing::warn!(
            "optimizer: {}: dropped a torn last line ({} bytes, a write cut short): {torn:?}",
            journal_path.display(),
            torn.len()
        );
    }
    let mut records = opened.records;
    let mut model = Optimizer::new(spec.bo_config())?;
    for (i, r) in records.iter().enumerate() {
        if r.trial != i as u32 {
            return Err(DaemonError::Sequence {
                expected: i as u32,
                found: r.trial,
            });
        }
        if r.kind == "search" {
            model.tell(&r.x, spec.context(r.support_m), r.y)?;
        }
    }
    if !records.is_empty() {
        tracing::info!(
            "optimizer: resuming after {} journaled trials",
            records.len()
        );
    }

    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| DaemonError::Ipc(format!("node: {e:?}")))?;
    let cleaned = cleanup_dead_nodes(&node);
    if cleaned > 0 {
        tracing::info!("optimizer: cleaned the iceoryx2 resources of {cleaned} dead processes");
    }
    let plans = open_service::<TrialPlan>(&node, &spec.instance, ServiceKind::TrialPlan)?
        .publisher_builder()
        .create()
        .map_err(|e| DaemonError::Ipc(format!("plan publisher: {e:?}")))?;
    let summaries =
        open_service::<EpisodeSummary>(&node, &spec.instance, ServiceKind::EpisodeSummary)?
            .subscriber_builder()
            .create()
            .map_err(|e| DaemonError::Ipc(format!("summary subscriber: {e:?}")))?;
    let publish = |plan: TrialPlan| -> Result<(), DaemonError> {
        let sample = plans
            .loan_uninit()
            .map_err(|e| DaemonError::Ipc(format!("loan: {e:?}")))?;
        sample
            .write_payload(plan)
            .send()
            .map_err(|e| DaemonError::Ipc(format!("send: {e:?}")))?;
        Ok(())
    };
    let run_id = spec.run_id_u64();
    let timing = &spec.experiment.timing;
    let base_plan = |trial: u32, kind: PlanKind, x: &[f64], support: Option<f64>| {
        let mut params = [0.0; 5];
        params.copy_from_slice(&x[..5]);
        TrialPlan {
            trial,
            kind: kind as u32,
            run_id,
            params,
            support_height_m: support.unwrap_or(0.0),
            has_support: u8::from(support.is_some()),
            reserved: [0; 7],
            settle_s: timing.settle_s,
            trot_s: spec.trot_s(),
            rest_s: timing.rest_s,
        }
    };

    let mut last_support: Option<Option<f64>> = None;
    while (records.len() as u32) < total {
        let trial = records.len() as u32;
        let (kind, x, support, model_fit) = if let Some(f) = &spec.fixed {
            (PlanKind::Replay, f.x.to_vec(), f.support_m, None)
        } else if trial < spec.search_trials() {
            let support = spec.support_m(trial);
            let s = model.ask(spec.context(support))?;
            if s.model_wanted_repeat {
                tracing::info!(
                    "optimizer: trial {trial}: the model's best point was already tried; took the best untried one"
                );
            }
            if let Some(m) = &s.model {
                tracing::info!(
                    "optimizer: trial {trial}: {} on a model with lengthscales {:?}, signal variance {:.3}, noise std {:.3} % ({} likelihood evaluations, {} fit)",
                    s.policy,
                    m.lengthscales,
                    m.signal_var,
                    m.noise_std,
                    m.evaluations,
                    if m.fresh { "fresh" } else { "warm" }
                );
            }
            (PlanKind::Search, s.x, support, s.model)
        } else {
            let best = merits(spec, &records).ok_or(DaemonError::Sequence {
                expected: trial,
                found: 0,
            })?;
            let p2 = best.p2;
            let support = spec.experiment.final_support().and_then(Support::height_m);
            (
                PlanKind::Replay,
                vec![p2.h_mm, p2.kp1, p2.kv1, p2.kp2, p2.kv2],
                support,
                None,
            )
        };
        // A new support height, or a robot to be stood up before every trial.
        if last_support != Some(support) || spec.experiment.timing.re_stand {
            if !gate(trial, support) {
                tracing::info!(
                    "optimizer: the support of trial {trial} was not confirmed; stopping (the journal holds {} trials)",
                    records.len()
                );
                return Ok(Outcome::Interrupted);
            }
            last_support = Some(support);
        }
        let plan = base_plan(trial, kind, &x, support);
        publish(plan)?;
        tracing::info!(
            "optimizer: trial {trial} planned ({kind:?}): x = {x:?}, support {support:?}"
        );
        let max_cut_short = spec.experiment.optimizer.max_cut_short.max(1);
        let mut cut_short = 0u32;
        let waited = loop {
            if SignalHandler::termination_requested() {
                break Waited::Interrupted;
            }
            match summaries.receive() {
                Ok(Some(s)) => {
                    let s = *s.payload();
                    if s.run_id != run_id || s.trial != trial {
                        continue;
                    }
                    if s.completed != 0 {
                        break Waited::Completed(Box::new(s), cut_short);
                    }
                    let end = TrialEnd::from_code(s.end_reason);
                    let reason = match end {
                        // Cut short, yet "completed": a controller that does not say why.
                        Some(TrialEnd::Completed) => "cut-short".to_string(),
                        Some(e) => e.name().to_string(),
                        None => format!("unknown-end-{}", s.end_reason),
                    };
                    if end == Some(TrialEnd::Terminated) {
                        tracing::warn!(
                            "optimizer: trial {trial}: the controller was stopped during the trial; waiting for it to run the trial again (not counted against the parameters)"
                        );
                        continue;
                    }
                    if end.is_some_and(TrialEnd::sensor_fault) {
                        tracing::warn!(
                            "optimizer: trial {trial}: a sensor failed ({reason}); not scored, not counted against the parameters: the trial runs again once the sensor is fixed"
                        );
                        continue;
                    }
                    cut_short += 1;
                    if cut_short >= max_cut_short {
                        tracing::warn!(
                            "optimizer: trial {trial}: cut short {cut_short} times in a row (last: {reason}); told as a failure, fitness 0"
                        );
                        break Waited::Failed(Box::new(s), cut_short, reason);
                    }
                    if end.is_some_and(TrialEnd::retryable) {
                        tracing::warn!(
                            "optimizer: trial {trial}: cut short ({reason}, {cut_short} of {max_cut_short}); the controller is holding, publishing the plan again"
                        );
                        publish(plan)?;
                    } else {
                        tracing::warn!(
                            "optimizer: trial {trial}: cut short ({reason}, {cut_short} of {max_cut_short}); not retryable: waiting for the controller to run it again"
                        );
                    }
                }
                Ok(None) => {
                    // A controller that subscribed after the plan went out gets it from the
                    // history only when the publisher updates its connections.
                    if let Err(e) = plans.update_connections() {
                        tracing::warn!("optimizer: updating the plan connections failed: {e:?}");
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => return Err(DaemonError::Ipc(format!("receive: {e:?}"))),
            }
        };
        let (y, figures) = match waited {
            Waited::Interrupted => {
                tracing::info!(
                    "optimizer: termination requested; the journal holds {} trials",
                    records.len()
                );
                return Ok(Outcome::Interrupted);
            }
            Waited::Completed(s, cut) => {
                let mut f = figures_of(&s);
                f.cut_short = cut;
                (s.fitness_pct, f)
            }
            Waited::Failed(s, cut, reason) => {
                let mut f = figures_of(&s);
                f.cut_short = cut;
                f.end_reason = reason;
                f.fitness_pct = 0.0;
                (0.0, f)
            }
        };
        let record = TrialRecord {
            trial,
            kind: if kind == PlanKind::Search {
                "search"
            } else {
                "replay"
            }
            .to_string(),
            x: x.clone(),
            support_m: support,
            y,
            figures: Figures {
                model: model_fit,
                ..figures
            },
        };
        journal.append(&record).map_err(Box::new)?;
        if kind == PlanKind::Search {
            model.tell(&x, spec.context(support), y)?;
        }
        records.push(record);
    }
    let mut best = merits(spec, &records).ok_or(DaemonError::Sequence {
        expected: 0,
        found: 0,
    })?;
    let (p1_mean, p2_mean) = mean_merits(spec, &records)?;
    best.p1_mean = p1_mean;
    best.p2_mean = p2_mean;
    write_best(&spec.run_dir, &best)?;
    let last = records
        .last()
        .map(|r| r.x.clone())
        .unwrap_or_else(|| vec![0.0; 5]);
    publish(base_plan(total, PlanKind::Done, &last, None))?;
    // Linger a moment so the controller takes the last plan before this publisher goes away.
    std::thread::sleep(Duration::from_millis(300));
    tracing::info!(
        "optimizer: done: P1 {:.2}% (trial {}), P2 {:.2}% (trial {}){}",
        best.p1.fitness_pct,
        best.p1.trial,
        best.p2.fitness_pct,
        best.p2.trial,
        best.p3
            .as_ref()
            .map_or(String::new(), |p| format!(", P3 {:.2}%", p.fitness_pct))
    );
    Ok(Outcome::Done(Box::new(best)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> RunSpec {
        let robot = RobotConfig::embedded_default().unwrap();
        let text = slimdog_config::embedded_experiment_text(name).unwrap();
        let experiment =
            ExperimentConfig::from_toml_str(Path::new("e.toml"), text, &robot).unwrap();
        RunSpec::new(experiment, &robot, "i".into(), PathBuf::from("/tmp/x"))
            .with_files(text, slimdog_config::DEFAULT_ROBOT_TOML)
    }

    #[test]
    fn a_journal_of_the_previous_id_scheme_is_still_this_run() {
        // The header of a reducing-support run (seed 1, 60 trials, the shipped robot) written
        // by the code before the canonical id, before `evaluation.replays` and `fall_up_z`.
        let spec = shipped("reducing-support");
        assert_eq!(spec.legacy_run_id(), "afb7516a5b6debbe");
        let dir = std::env::temp_dir().join(format!("slimdog-legacy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("journal.jsonl");
        std::fs::write(
            &path,
            "{\"journal\":\"slimdog-optimizer\",\"version\":2,\"experiment\":\"reducing-support\",\"run_id\":\"afb7516a5b6debbe\",\"seed\":1,\"trials\":61}\n",
        )
        .unwrap();
        let header = Header {
            journal: JOURNAL_NAME.to_string(),
            version: JOURNAL_VERSION,
            experiment: "reducing-support".into(),
            run_id: spec.run_id(),
            seed: 1,
            trials: 61,
        };
        assert!(Journal::open(&path, &header).is_err(), "another id");
        let (_, opened) = Journal::open_accepting(&path, &header, &[spec.legacy_run_id()]).unwrap();
        assert!(opened.records.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fields_added_with_defaults_do_not_change_the_id_of_a_file_that_never_set_them() {
        // `evaluation.replays` and `evaluation.fall_up_z` came after the shipped files were
        // written: the id hashes only what the file wrote.
        let spec = shipped("reducing-support");
        let doc = identity::canonical(&spec.identity());
        assert!(
            !doc.contains("fall_up_z") && !doc.contains("replays"),
            "{doc}"
        );
        assert!(doc.contains("\"p2_trials\":50"), "{doc}");
        // The robot is part of the identity: another controller setting is another run.
        let robot_text = slimdog_config::DEFAULT_ROBOT_TOML.replacen(
            "stale_limit_ticks = 4\n",
            "stale_limit_ticks = 5\n",
            1,
        );
        assert_ne!(robot_text, slimdog_config::DEFAULT_ROBOT_TOML);
        let robot = RobotConfig::from_toml_str(Path::new("r.toml"), &robot_text).unwrap();
        let text = slimdog_config::embedded_experiment_text("reducing-support").unwrap();
        let experiment =
            ExperimentConfig::from_toml_str(Path::new("e.toml"), text, &robot).unwrap();
        let heavier = RunSpec::new(experiment, &robot, "i".into(), PathBuf::from("/tmp/x"))
            .with_files(text, &robot_text);
        assert_ne!(heavier.run_id(), spec.run_id());
        // Comments and spacing are not the run.
        let spaced = format!("# a comment\n{}", text.replace(" = ", "   =   "));
        let robot0 = RobotConfig::embedded_default().unwrap();
        let experiment =
            ExperimentConfig::from_toml_str(Path::new("e.toml"), &spaced, &robot0).unwrap();
        let same = RunSpec::new(experiment, &robot0, "j".into(), PathBuf::from("/tmp/y"))
            .with_files(&spaced, slimdog_config::DEFAULT_ROBOT_TOML);
        assert_eq!(same.run_id(), spec.run_id());
        // The seed and the trial count are.
        let mut seeded = spec.clone();
        seeded.experiment.seed = 2;
        assert_ne!(seeded.run_id(), spec.run_id());
        let mut shorter = spec.clone();
        shorter.trials = Some(6);
        assert_ne!(shorter.run_id(), spec.run_id());
    }
}
