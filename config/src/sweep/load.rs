//! Reading a sweep file: its header, run options and scheduler settings checked, the base robot
//! and the variants made, and every experiment read, given the run options and validated
//! against every variant.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::variant::{VariantFile, variants};
use super::{RobotVariant, RunOptions, SchedulerSettings, Sweep, SweepExperiment, name_ok};
use crate::validate::Check;
use crate::{ConfigError, ExperimentConfig, RobotConfig};

/// The sweep file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    sweep: SweepHeader,
    #[serde(default)]
    run: RunOptions,
    #[serde(default)]
    variants: Vec<VariantFile>,
    scheduler: Option<SchedulerSettings>,
}

/// `[sweep]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepHeader {
    name: String,
    #[serde(default)]
    description: String,
    /// The base robot description, relative to the sweep file (default: the shipped one).
    robot: Option<PathBuf>,
    /// Shipped experiment names or files relative to the sweep file.
    experiments: Vec<String>,
    seeds: Vec<u64>,
}

impl Sweep {
    /// Read, parse and validate a sweep file. Experiment files and the base robot are found
    /// relative to it.
    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        Self::from_toml_str(file, &crate::read(file)?)
    }

    /// Parse and validate a sweep given as text; `file` names it in messages and is where
    /// relative paths start.
    pub fn from_toml_str(file: &Path, text: &str) -> Result<Self, ConfigError> {
        let raw: SweepFile = crate::parse(file, text)?;
        let check = Check::new(file);
        let base_dir = file.parent().unwrap_or(Path::new("."));
        let h = &raw.sweep;
        check_header(&check, h)?;
        let run = raw.run.clone();
        check_run(&check, &run)?;
        if let Some(s) = &raw.scheduler {
            validate_scheduler(&check, s)?;
        }
        let base = base_robot(h, base_dir)?;
        let variants = variants(file, &check, &raw.variants, &base)?;
        let loader = ExperimentLoader {
            check: &check,
            base_dir,
            run: &run,
            variants: &variants,
        };
        let mut experiments: Vec<SweepExperiment> = Vec::new();
        for (i, given) in h.experiments.iter().enumerate() {
            if let Some(experiment) = loader.load(i, given, &experiments)? {
                experiments.push(experiment);
            }
        }
        Ok(Sweep {
            file: file.to_path_buf(),
            name: h.name.clone(),
            description: h.description.clone(),
            experiments,
            seeds: h.seeds.clone(),
            variants,
            run,
            scheduler: raw.scheduler,
        })
    }
}

/// `[sweep]`: a name fit for directories, at least one experiment, distinct seeds.
fn check_header(check: &Check, h: &SweepHeader) -> Result<(), ConfigError> {
    if !name_ok(&h.name) {
        return Err(check.fail(
            "sweep.name",
            format!("{:?}", h.name),
            "must be letters, digits, '-', '_' or '.' (it names directories and jobs)",
        ));
    }
    if h.experiments.is_empty() {
        return Err(check.fail(
            "sweep.experiments",
            "[]",
            "must name at least one experiment",
        ));
    }
    if h.seeds.is_empty() {
        return Err(check.fail("sweep.seeds", "[]", "must hold at least one seed"));
    }
    let mut seen = BTreeSet::new();
    for (i, s) in h.seeds.iter().enumerate() {
        if !seen.insert(*s) {
            return Err(check.fail(
                &format!("sweep.seeds[{i}]"),
                s,
                "is given twice (a seed repeats its run exactly)",
            ));
        }
    }
    Ok(())
}

/// `[run]`: at least one trial, a positive trot time.
fn check_run(check: &Check, run: &RunOptions) -> Result<(), ConfigError> {
    if let Some(t) = run.trials
        && t == 0
    {
        return Err(check.fail("run.trials", t, "must be >= 1"));
    }
    if let Some(t) = run.trot_seconds {
        check.positive("run.trot_seconds", t)?;
    }
    Ok(())
}

/// The base robot description's table (`sweep.robot`, or the shipped one), validated.
fn base_robot(h: &SweepHeader, base_dir: &Path) -> Result<toml::Table, ConfigError> {
    let (base_file, base_text) = match &h.robot {
        Some(p) => {
            let path = base_dir.join(p);
            let text = crate::read(&path)?;
            (path, text)
        }
        None => (
            PathBuf::from("config/slimdog.toml"),
            crate::DEFAULT_ROBOT_TOML.to_string(),
        ),
    };
    RobotConfig::from_toml_str(&base_file, &base_text)?;
    crate::parse(&base_file, &base_text)
}

/// `[scheduler]`: what a cluster's scheduler can be asked.
fn validate_scheduler(check: &Check, s: &SchedulerSettings) -> Result<(), ConfigError> {
    check.within_int(
        "scheduler.cpus_per_task",
        u64::from(s.cpus_per_task),
        1,
        1024,
    )?;
    check.within_int("scheduler.memory_mb", u64::from(s.memory_mb), 64, 1 << 24)?;
    check.positive("scheduler.wall_s_per_simulated_s", s.wall_s_per_simulated_s)?;
    check.within("scheduler.time_margin", s.time_margin, 1.0, 100.0)?;
    check.non_negative("scheduler.overhead_s", s.overhead_s)?;
    if let Some(p) = s.parallelism
        && p == 0
    {
        return Err(check.fail("scheduler.parallelism", p, "must be >= 1"));
    }
    for (key, v) in [
        ("scheduler.partition", &s.partition),
        ("scheduler.image", &s.image),
        ("scheduler.results_claim", &s.results_claim),
    ] {
        if let Some(v) = v
            && (v.is_empty()
                || v.chars()
                    .any(|c| c.is_whitespace() || c == '\'' || c == '"'))
        {
            return Err(check.fail(key, format!("{v:?}"), "must be one word without quotes"));
        }
    }
    Ok(())
}

/// What every experiment of a sweep is read with.
struct ExperimentLoader<'a> {
    check: &'a Check,
    /// Where relative experiment files start.
    base_dir: &'a Path,
    run: &'a RunOptions,
    variants: &'a [RobotVariant],
}

impl ExperimentLoader<'_> {
    /// `sweep.experiments[i]`, `given`, with the run options, validated against every variant
    /// and checked against the `earlier` experiments (`None`: the sweep has no variant).
    fn load(
        &self,
        i: usize,
        given: &str,
        earlier: &[SweepExperiment],
    ) -> Result<Option<SweepExperiment>, ConfigError> {
        let check = self.check;
        let run = self.run;
        let key = format!("sweep.experiments[{i}]");
        let (exp_file, text) = self.source(&key, given)?;
        let text = self.with_run_options(&key, given, &exp_file, text)?;
        let mut config = None;
        for v in self.variants {
            let c = ExperimentConfig::from_toml_str(&exp_file, &text, &v.robot)?;
            if let Some(t) = run.trials
                && t > c.trial_count()
            {
                return Err(check.fail(
                    "run.trials",
                    t,
                    format!(
                        "must be <= the {} trials of experiment {}",
                        c.trial_count(),
                        c.name
                    ),
                ));
            }
            config = Some(c);
        }
        let Some(config) = config else {
            return Ok(None);
        };
        if !name_ok(&config.name) {
            return Err(check.fail(
                &key,
                format!("{:?}", config.name),
                "the experiment's name must be letters, digits, '-', '_' or '.' (it names run directories)",
            ));
        }
        if earlier.iter().any(|e| e.name == config.name) {
            return Err(check.fail(
                &key,
                format!("{given:?}"),
                format!(
                    "is experiment {} a second time (its seeds are in sweep.seeds)",
                    config.name
                ),
            ));
        }
        Ok(Some(SweepExperiment {
            name: config.name.clone(),
            text,
            config,
        }))
    }

    /// The experiment file and its text: a shipped experiment by name, or a file relative to
    /// the sweep file.
    fn source(&self, key: &str, given: &str) -> Result<(PathBuf, String), ConfigError> {
        let check = self.check;
        let source = if let Some(t) = crate::embedded_experiment_text(given) {
            (
                PathBuf::from(format!("config/experiments/{given}.toml")),
                t.to_string(),
            )
        } else {
            let path = self.base_dir.join(given);
            match std::fs::read_to_string(&path) {
                Ok(t) => (path, t),
                Err(e) => {
                    return Err(check.fail(
                        key,
                        format!("{given:?}"),
                        format!(
                            "is neither a shipped experiment (minimum-support, reducing-support, no-support) nor a readable file ({}: {e})",
                            path.display()
                        ),
                    ));
                }
            }
        };
        Ok(source)
    }

    /// The experiment's text with `run.re_stand` and `run.replays` written into its `[timing]`
    /// and `[evaluation]` tables (unchanged when neither is given).
    fn with_run_options(
        &self,
        key: &str,
        given: &str,
        exp_file: &Path,
        text: String,
    ) -> Result<String, ConfigError> {
        let check = self.check;
        let run = self.run;
        let text = match (run.re_stand, run.replays) {
            (None, None) => text,
            (re_stand, replays) => {
                let mut table: toml::Table = crate::parse(exp_file, &text)?;
                if let Some(re_stand) = re_stand {
                    let Some(timing) = table.get_mut("timing").and_then(toml::Value::as_table_mut)
                    else {
                        return Err(check.fail(
                            key,
                            format!("{given:?}"),
                            "has no [timing] table for run.re_stand to change",
                        ));
                    };
                    timing.insert("re_stand".into(), toml::Value::Boolean(re_stand));
                }
                if let Some(replays) = replays {
                    let Some(evaluation) = table
                        .get_mut("evaluation")
                        .and_then(toml::Value::as_table_mut)
                    else {
                        return Err(check.fail(
                            key,
                            format!("{given:?}"),
                            "has no [evaluation] table for run.replays to change",
                        ));
                    };
                    evaluation.insert("replays".into(), toml::Value::Integer(i64::from(replays)));
                }
                toml::to_string(&table).map_err(|e| {
                    check.fail(key, format!("{given:?}"), format!("cannot be written: {e}"))
                })?
            }
        };
        Ok(text)
    }
}
