//! Loading run directories for the report: each run's trials, best parameters, experiment,
//! robot and wear ledger, and its replays of P1, P2 and P3 (made when they are not there yet).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use slimdog_config::{ExperimentConfig, Physics, RobotConfig, Support};
use slimdog_rundir::summary::Summary;
use slimdog_rundir::sweep_entry::SweepEntryRecord;
use slimdog_rundir::trials::TrialRow;
use slimdog_rundir::{BestFile, Merit, RunDir};

use super::replay::{Want, ensure_replay, find_replay, read_replay, replay_seeds, run_experiment};
use super::{AcrossEngines, Replay, Replayed, RunData};
use crate::run::RunArgs;
use crate::wear::WearRow;

/// The run directories that could not be read, each with why.
pub(super) type Skipped = Vec<(PathBuf, String)>;

/// The runs in `runs` that could be read, and the others with why not (said on stderr too).
/// An error when none could be read. Replays on the other engine are made where it is in
/// `engines`.
pub(super) fn load_runs(
    runs: &[PathBuf],
    replays: Option<u32>,
    engines: &[Physics],
) -> anyhow::Result<(Vec<RunData>, Skipped)> {
    let mut data: Vec<RunData> = Vec::new();
    let mut skipped: Skipped = Vec::new();
    for d in runs {
        match load_run(d, replays, engines) {
            Ok(r) => data.push(r),
            Err(e) => {
                eprintln!("slimdog report: skipping {}: {e:#}", d.display());
                skipped.push((d.clone(), format!("{e:#}")));
            }
        }
    }
    if data.is_empty() {
        bail!(
            "slimdog report: none of the {} run directories could be read (see above)",
            runs.len()
        );
    }
    Ok((data, skipped))
}

/// The robot the run was made with: its copy in the directory (wherever the directory was
/// moved), else the path run.json names, else (None) the shipped one.
fn run_robot_path(dir: &Path) -> Option<PathBuf> {
    let copy = RunDir::new(dir).robot();
    if copy.exists() {
        Some(std::path::absolute(&copy).unwrap_or(copy))
    } else {
        RunArgs::load(dir).ok().and_then(|a| a.robot)
    }
}

/// The number of search trials that are "trials 1-50": the experiment's `p2_trials`, scaled as
/// the optimizer scales it for a shorter run.
fn early_trials(records: &[TrialRow], experiment: &ExperimentConfig) -> u32 {
    let search = records.iter().filter(|r| r.kind == "search").count() as u32;
    let all = experiment.trial_count();
    if search == all || all == 0 {
        experiment.evaluation.p2_trials
    } else {
        ((u64::from(experiment.evaluation.p2_trials) * u64::from(search)).div_ceil(u64::from(all)))
            as u32
    }
}

/// The run's wear ledger: empty without one; a damaged ledger is said and left out (the run's
/// fitness claims still count).
fn load_wear(dir: &Path) -> Vec<WearRow> {
    if RunDir::new(dir).wear().exists() {
        WearRow::load(dir).unwrap_or_else(|e| {
            eprintln!(
                "slimdog report: {}: the wear ledger is left out: {e:#}",
                dir.display()
            );
            Vec::new()
        })
    } else {
        Vec::new()
    }
}

/// How a run's replays are made: at its final support for its trot time, with its robot, on
/// the engine it learnt on.
struct Replayer<'a> {
    dir: &'a Path,
    seconds: f64,
    fall_up_z: f64,
    robot: Option<&'a Path>,
    physics: Physics,
}

impl Replayer<'_> {
    fn want<'m>(&self, which: &'m str, merit: &'m Merit, seed: u64, physics: Physics) -> Want<'m> {
        Want {
            which,
            merit,
            seconds: self.seconds,
            seed,
            physics,
        }
    }

    /// `which` with parameters `merit`, replayed once per seed of `seeds`.
    fn replay_set(&self, which: &str, merit: &Merit, seeds: &[u64]) -> anyhow::Result<Replayed> {
        let replays = seeds
            .iter()
            .map(|&s| {
                let want = self.want(which, merit, s, self.physics);
                let out = ensure_replay(self.dir, &want, self.robot)?;
                read_replay(&out, s, self.fall_up_z)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Replayed {
            merit: merit.clone(),
            replays,
        })
    }

    /// `own` (the set's replay on the run's engine with `seed`) and the same on the other
    /// engine: found, or made when `engines` has it, or why not.
    fn across(
        &self,
        which: &'static str,
        merit: &Merit,
        own: &Replay,
        engines: &[Physics],
    ) -> AcrossEngines {
        let other = match self.physics {
            Physics::Rapier => Physics::Mujoco,
            Physics::Mujoco => Physics::Rapier,
        };
        let want = self.want(which, merit, own.seed, other);
        let replay = match find_replay(self.dir, &want) {
            Some(out) => read_replay(&out, own.seed, self.fall_up_z).map_err(|e| format!("{e:#}")),
            None if engines.contains(&other) => ensure_replay(self.dir, &want, self.robot)
                .and_then(|out| read_replay(&out, own.seed, self.fall_up_z))
                .map_err(|e| format!("{e:#}")),
            None if engines.is_empty() => Err("not made (--no-across-engines)".to_string()),
            None => Err(format!(
                "not made: this slimdog-sim has no {} (build it with `--features slimdog-sim/mujoco`, after `pip install mujoco==3.17.0` and scripts/mujoco-lib.sh)",
                other.name()
            )),
        };
        let own = Ok(own.clone());
        let (rapier, mujoco) = match self.physics {
            Physics::Rapier => (own, replay),
            Physics::Mujoco => (replay, own),
        };
        AcrossEngines {
            which,
            rapier,
            mujoco,
        }
    }
}

fn load_run(dir: &Path, replays: Option<u32>, engines: &[Physics]) -> anyhow::Result<RunData> {
    let robot_path = run_robot_path(dir);
    let robot = &RobotConfig::load_or_default(robot_path.as_deref())?;
    let best = BestFile::load(&RunDir::new(dir).best())
        .with_context(|| format!("{} is not a finished run", dir.display()))?;
    let summary = Summary::load(dir).ok();
    let seed = summary.as_ref().map_or(best.seed, |s| s.seed);
    let (_, experiment) = run_experiment(dir, &best.experiment, robot)?;
    let final_support = match experiment.final_support() {
        Some(Support::Height(cm)) => format!("{cm} cm"),
        _ => "none".to_string(),
    };
    let records = TrialRow::load(dir)?;
    if records.is_empty() {
        bail!("{}: its trials.csv holds no trial", dir.display());
    }
    let early_trials = early_trials(&records, &experiment);
    let seconds = experiment.timing.trot_s;
    let seeds = replay_seeds(seed, replays.unwrap_or(experiment.evaluation.replays));
    let replayer = Replayer {
        dir,
        seconds,
        fall_up_z: experiment.evaluation.fall_up_z,
        robot: robot_path.as_deref(),
        physics: RunArgs::load(dir).map(|a| a.physics).unwrap_or_default(),
    };
    let p1 = replayer.replay_set("p1", &best.p1, &seeds)?;
    // P2 is replayed once, for report.rrd only (no claim is judged on it).
    let p2 = replayer.replay_set("p2", &best.p2, &seeds[..seeds.len().min(1)])?;
    let p3 = best
        .p3
        .as_ref()
        .map(|m| replayer.replay_set("p3", m, &seeds))
        .transpose()?;
    // Each set on both engines, with the first seed (its own-engine replay is the one above).
    let mut across = Vec::with_capacity(3);
    for (which, merit, set) in [("p1", &best.p1, Some(&p1)), ("p2", &best.p2, Some(&p2))]
        .into_iter()
        .chain(best.p3.as_ref().map(|m| ("p3", m, p3.as_ref())))
    {
        if let Some(own) = set.and_then(|s| s.replays.first()) {
            across.push(replayer.across(which, merit, own, engines));
        }
    }
    let b = &experiment.bounds;
    Ok(RunData {
        dir: dir.to_path_buf(),
        physics: replayer.physics,
        across,
        name: best.experiment.clone(),
        variant: SweepEntryRecord::load(dir).map(|e| e.variant),
        seed,
        fall_policy: robot.falls.policy,
        records,
        bounds: b.as_array(),
        best,
        early_trials,
        final_support,
        p1,
        p2,
        p3,
        wear: load_wear(dir),
        trot_s: seconds,
    })
}
