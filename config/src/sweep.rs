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
//! ```
//!
//! A variant's keys are those of the robot description, dotted as in its error messages
//! (`rig.ropes[0].stiffness_n_per_m`; `[*]` is every element). A key must already be in the
//! description and keep its type. Masses stay consistent: the body and segment masses must sum to
//! `robot.total_mass_kg`, so a variant that changes only the total scales every part by the same
//! factor (the same build, heavier or lighter, its mass distribution kept), and one that changes a
//! part without the total is refused. The resulting description is validated whole, like any
//! robot file, and every experiment is validated against every variant.
//!
//! The expansion is variant-major, then experiment, then seed, in the order the file gives them;
//! entry `i` is the same run on every machine and in every invocation.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::validate::Check;
use crate::{ConfigError, ExperimentConfig, RobotConfig};

/// The body's and the legs' masses, which must sum to the total (`RobotConfig::validate`).
const MASS_PARTS: [&str; 4] = [
    "robot.body_mass_kg",
    "geometry.hip_mass_kg",
    "geometry.upper_leg_mass_kg",
    "geometry.lower_leg_mass_kg",
];
/// The robot's total mass, kg.
const MASS_TOTAL: &str = "robot.total_mass_kg";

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
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct VariantFile {
    name: String,
    #[serde(default)]
    description: String,
    /// key -> new value.
    #[serde(default)]
    set: toml::Table,
    /// key -> factor.
    #[serde(default)]
    scale: toml::Table,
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

/// A segment of a key path: a table key, optionally indexed.
#[derive(Debug, Clone, PartialEq)]
enum Index {
    None,
    At(usize),
    All,
}

fn parse_key(key: &str) -> Option<Vec<(String, Index)>> {
    key.split('.')
        .map(|seg| {
            if let Some((name, rest)) = seg.split_once('[') {
                let inner = rest.strip_suffix(']')?;
                let idx = if inner == "*" {
                    Index::All
                } else {
                    Index::At(inner.parse().ok()?)
                };
                (!name.is_empty()).then(|| (name.to_string(), idx))
            } else {
                (!seg.is_empty()).then(|| (seg.to_string(), Index::None))
            }
        })
        .collect()
}

/// A TOML table of overrides, nested tables flattened to dotted keys (so `robot.total_mass_kg =
/// 2.52` and `"robot.total_mass_kg" = 2.52` are the same).
fn flatten(prefix: &str, table: &toml::Table, out: &mut BTreeMap<String, toml::Value>) {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&key, t, out),
            other => {
                out.insert(key, other.clone());
            }
        }
    }
}

/// The concrete keys (indices expanded) that `path` names in `root`, with their current values;
/// an error text when a segment does not exist.
fn resolve(
    root: &toml::Table,
    path: &[(String, Index)],
) -> Result<Vec<(String, toml::Value)>, String> {
    fn walk(
        value: &toml::Value,
        at: String,
        path: &[(String, Index)],
        out: &mut Vec<(String, toml::Value)>,
    ) -> Result<(), String> {
        let Some(((name, index), rest)) = path.split_first() else {
            out.push((at, value.clone()));
            return Ok(());
        };
        let table = value
            .as_table()
            .ok_or_else(|| format!("{at} is not a table of the robot description"))?;
        let key = if at.is_empty() {
            name.clone()
        } else {
            format!("{at}.{name}")
        };
        let child = table
            .get(name)
            .ok_or_else(|| format!("the robot description has no key {key}"))?;
        match index {
            Index::None => walk(child, key, rest, out),
            Index::At(i) => {
                let array = child
                    .as_array()
                    .ok_or_else(|| format!("{key} is not an array"))?;
                let item = array
                    .get(*i)
                    .ok_or_else(|| format!("{key} has {} elements, no [{i}]", array.len()))?;
                walk(item, format!("{key}[{i}]"), rest, out)
            }
            Index::All => {
                let array = child
                    .as_array()
                    .ok_or_else(|| format!("{key} is not an array"))?;
                for (i, item) in array.iter().enumerate() {
                    walk(item, format!("{key}[{i}]"), rest, out)?;
                }
                Ok(())
            }
        }
    }
    let mut out = Vec::new();
    walk(
        &toml::Value::Table(root.clone()),
        String::new(),
        path,
        &mut out,
    )?;
    Ok(out)
}

/// Replace the value at the concrete key `key` (as produced by [`resolve`]).
fn store(root: &mut toml::Table, key: &str, new: toml::Value) {
    let Some(path) = parse_key(key) else { return };
    let mut table = root;
    let last = path.len() - 1;
    for (n, (name, index)) in path.into_iter().enumerate() {
        let Some(child) = table.get_mut(&name) else {
            return;
        };
        let child = match (index, child) {
            (Index::At(i), toml::Value::Array(a)) => match a.get_mut(i) {
                Some(c) => c,
                None => return,
            },
            (Index::None, c) => c,
            _ => return,
        };
        if n == last {
            *child = new;
            return;
        }
        match child {
            toml::Value::Table(t) => table = t,
            _ => return,
        }
    }
}

/// `new` in the type of `old`: an integer is accepted for a float; anything else must match.
fn same_type(old: &toml::Value, new: &toml::Value) -> Option<toml::Value> {
    match (old, new) {
        (toml::Value::Float(_), toml::Value::Integer(i)) => Some(toml::Value::Float(*i as f64)),
        (a, b) if std::mem::discriminant(a) == std::mem::discriminant(b) => Some(b.clone()),
        _ => None,
    }
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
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
        let run = raw.run.clone();
        if let Some(t) = run.trials
            && t == 0
        {
            return Err(check.fail("run.trials", t, "must be >= 1"));
        }
        if let Some(t) = run.trot_seconds {
            check.positive("run.trot_seconds", t)?;
        }
        if let Some(s) = &raw.scheduler {
            validate_scheduler(&check, s)?;
        }

        // The base robot.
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
        let base: toml::Table = crate::parse(&base_file, &base_text)?;

        let variants_raw = if raw.variants.is_empty() {
            vec![VariantFile {
                name: "base".into(),
                description: "the robot as described".into(),
                set: toml::Table::new(),
                scale: toml::Table::new(),
            }]
        } else {
            raw.variants.clone()
        };
        let mut names = BTreeSet::new();
        let mut variants = Vec::new();
        for (i, v) in variants_raw.iter().enumerate() {
            if !name_ok(&v.name) {
                return Err(check.fail(
                    &format!("variants[{i}].name"),
                    format!("{:?}", v.name),
                    "must be letters, digits, '-', '_' or '.' (it names run directories)",
                ));
            }
            if !names.insert(v.name.clone()) {
                return Err(check.fail(
                    &format!("variants[{i}].name"),
                    format!("{:?}", v.name),
                    "is the name of an earlier variant",
                ));
            }
            variants.push(apply_variant(file, &check, i, v, &base)?);
        }

        let mut experiments: Vec<SweepExperiment> = Vec::new();
        for (i, given) in h.experiments.iter().enumerate() {
            let key = format!("sweep.experiments[{i}]");
            let (exp_file, text) = if let Some(t) = crate::embedded_experiment_text(given) {
                (
                    PathBuf::from(format!("config/experiments/{given}.toml")),
                    t.to_string(),
                )
            } else {
                let path = base_dir.join(given);
                match std::fs::read_to_string(&path) {
                    Ok(t) => (path, t),
                    Err(e) => {
                        return Err(check.fail(
                            &key,
                            format!("{given:?}"),
                            format!(
                                "is neither a shipped experiment (minimum-support, reducing-support, no-support) nor a readable file ({}: {e})",
                                path.display()
                            ),
                        ));
                    }
                }
            };
            let text = match (run.re_stand, run.replays) {
                (None, None) => text,
                (re_stand, replays) => {
                    let mut table: toml::Table = crate::parse(&exp_file, &text)?;
                    if let Some(re_stand) = re_stand {
                        let Some(timing) =
                            table.get_mut("timing").and_then(toml::Value::as_table_mut)
                        else {
                            return Err(check.fail(
                                &key,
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
                                &key,
                                format!("{given:?}"),
                                "has no [evaluation] table for run.replays to change",
                            ));
                        };
                        evaluation
                            .insert("replays".into(), toml::Value::Integer(i64::from(replays)));
                    }
                    toml::to_string(&table).map_err(|e| {
                        check.fail(
                            &key,
                            format!("{given:?}"),
                            format!("cannot be written: {e}"),
                        )
                    })?
                }
            };
            let mut config = None;
            for v in &variants {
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
                continue;
            };
            if !name_ok(&config.name) {
                return Err(check.fail(
                    &key,
                    format!("{:?}", config.name),
                    "the experiment's name must be letters, digits, '-', '_' or '.' (it names run directories)",
                ));
            }
            if experiments.iter().any(|e| e.name == config.name) {
                return Err(check.fail(
                    &key,
                    format!("{given:?}"),
                    format!(
                        "is experiment {} a second time (its seeds are in sweep.seeds)",
                        config.name
                    ),
                ));
            }
            experiments.push(SweepExperiment {
                name: config.name.clone(),
                text,
                config,
            });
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

/// The base robot with variant `i`'s overrides, validated.
fn apply_variant(
    file: &Path,
    check: &Check,
    i: usize,
    v: &VariantFile,
    base: &toml::Table,
) -> Result<RobotVariant, ConfigError> {
    let mut set = BTreeMap::new();
    flatten("", &v.set, &mut set);
    let mut scale = BTreeMap::new();
    flatten("", &v.scale, &mut scale);
    let mut robot = base.clone();
    let mut overrides = Vec::new();
    // Concrete keys changed, and their values before.
    let mut touched: BTreeMap<String, toml::Value> = BTreeMap::new();
    for (op, map) in [("set", &set), ("scale", &scale)] {
        for (key, value) in map {
            let at = format!("variants[{i}].{op}.\"{key}\"");
            if op == "scale" && set.contains_key(key) {
                return Err(check.fail(&at, value, "the key is also in set: give one of the two"));
            }
            let path = parse_key(key).ok_or_else(|| {
                check.fail(
                    &at,
                    value,
                    "is not a key of the form a.b[0].c (indices as [N] or [*])",
                )
            })?;
            let targets = resolve(&robot, &path).map_err(|why| check.fail(&at, value, why))?;
            for (concrete, old) in targets {
                let new = match op {
                    "set" => same_type(&old, value).ok_or_else(|| {
                        check.fail(
                            &at,
                            value,
                            format!(
                                "{concrete} is a {}, not a {}",
                                old.type_str(),
                                value.type_str()
                            ),
                        )
                    })?,
                    _ => {
                        let factor = number(value)
                            .filter(|f| f.is_finite() && *f > 0.0)
                            .ok_or_else(|| {
                                check.fail(&at, value, "a factor must be a number > 0")
                            })?;
                        let toml::Value::Float(x) = old else {
                            return Err(check.fail(
                                &at,
                                value,
                                format!(
                                    "{concrete} is a {}: only a float can be scaled",
                                    old.type_str()
                                ),
                            ));
                        };
                        toml::Value::Float(x * factor)
                    }
                };
                store(&mut robot, &concrete, new);
                touched.insert(concrete, old);
            }
            overrides.push(RobotOverride {
                key: key.clone(),
                op: if op == "set" {
                    OverrideOp::Set(value.clone())
                } else {
                    OverrideOp::Scale(number(value).unwrap_or(f64::NAN))
                },
            });
        }
    }
    // Masses: the parts must sum to the total.
    let part_touched = MASS_PARTS.iter().find(|k| touched.contains_key(**k));
    match (touched.get(MASS_TOTAL), part_touched) {
        (Some(old_total), None) => {
            let old = number(old_total).unwrap_or(f64::NAN);
            let new = resolve(&robot, &parse_key(MASS_TOTAL).unwrap_or_default())
                .ok()
                .and_then(|t| t.first().and_then(|(_, v)| number(v)))
                .unwrap_or(f64::NAN);
            let factor = new / old;
            if !(factor.is_finite() && factor > 0.0) {
                return Err(check.fail(
                    &format!("variants[{i}] ({})", v.name),
                    new,
                    "robot.total_mass_kg must stay > 0",
                ));
            }
            for part in MASS_PARTS {
                let path = parse_key(part).unwrap_or_default();
                if let Ok(found) = resolve(&robot, &path) {
                    for (concrete, value) in found {
                        if let Some(x) = number(&value) {
                            store(&mut robot, &concrete, toml::Value::Float(x * factor));
                        }
                    }
                }
            }
        }
        (None, Some(part)) => {
            return Err(check.fail(
                &format!("variants[{i}] ({})", v.name),
                part,
                "changes a part's mass but not robot.total_mass_kg: change the total (the parts then scale with it) or give both, summing to it",
            ));
        }
        _ => {}
    }
    let robot_toml = toml::to_string(&robot).map_err(|e| {
        check.fail(
            &format!("variants[{i}]"),
            &v.name,
            format!("the robot description cannot be written: {e}"),
        )
    })?;
    let label = PathBuf::from(format!("{} variants[{i}] ({})", file.display(), v.name));
    let parsed = RobotConfig::from_toml_str(&label, &robot_toml)?;
    Ok(RobotVariant {
        name: v.name.clone(),
        description: v.description.clone(),
        overrides,
        robot_toml,
        robot: parsed,
    })
}
