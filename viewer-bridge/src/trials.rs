//! The trials in the recording: what is being watched (`trial/info`, a text document on
//! `device_time`), each trial's gait on a timeline of its own (`trial_time`: seconds from the
//! start of its trot) so that any two trials can be laid over each other as in the paper's
//! Fig. 3 and 4, and the falls as events where they happened.
//!
//! A trial's trace is the front-left hip pitch and knee angles (rad) and the CoG height (m) of
//! the ground truth at the series rate, kept until the trial's summary says when its trot began
//! and ended, then logged to `trials/<trial>/hip_knee_rad` and `trials/<trial>/cog_height_m`
//! on both `trial_time` and `device_time`.

use std::collections::{BTreeMap, VecDeque};

use rerun::{RecordingStream, TimeColumn};
use slimdog_protocol::PARAM_NAMES;
use slimdog_protocol::shm::{EpisodeSummary, PlanKind, TrialEnd, TrialPlan};

use crate::error::{BridgeError, rr};

/// Joint indices of the paper's Fig. 3 (3 * leg + joint; leg 0 front-left).
pub const FL_HIP_PITCH: usize = 1;
/// The front-left knee.
pub const FL_KNEE: usize = 2;

/// The entity of trial `k`'s hip and knee trace.
pub fn hip_knee_entity(trial: u32) -> String {
    format!("trials/{trial:03}/hip_knee_rad")
}

/// The entity of trial `k`'s CoG trace.
pub fn cog_entity(trial: u32) -> String {
    format!("trials/{trial:03}/cog_height_m")
}

/// The ground truth falls (the wear ledger's) on the CoG plot.
pub const TRUTH_FALL_ENTITY: &str = "events/fall/truth";
/// The controller's own fall calls on the CoG plot.
pub const CONTROLLER_FALL_ENTITY: &str = "events/fall/controller";

/// One sample of a trace.
#[derive(Debug, Clone, Copy)]
struct TraceSample {
    device_time_us: u64,
    hip_rad: f64,
    knee_rad: f64,
    cog_m: f64,
}

/// Most trace samples kept (two minutes at 200 Hz): a summary that never comes does not grow
/// the bridge without bound.
const TRACE_CAP: usize = 24_000;

/// What the bridge knows of the trials.
#[derive(Debug, Default)]
pub(crate) struct Trials {
    trace: VecDeque<TraceSample>,
    /// The plans of trials not yet summarised, by trial.
    plans: BTreeMap<u32, TrialPlan>,
    /// The best completed search trial so far: (trial, fitness %).
    best: Option<(u32, f64)>,
    /// The first search trial.
    first_search: Option<u32>,
}

fn ns(us: u64) -> i64 {
    us as i64 * 1000
}

impl Trials {
    /// A ground-truth sample due at the series rate.
    pub(crate) fn push(&mut self, device_time_us: u64, joints_rad: &[f32], cog_m: f64) {
        // Device time going back is a new simulator: what was kept belongs to no trial of it.
        if self
            .trace
            .back()
            .is_some_and(|s| s.device_time_us > device_time_us)
        {
            self.trace.clear();
        }
        if self.trace.len() >= TRACE_CAP {
            self.trace.pop_front();
        }
        self.trace.push_back(TraceSample {
            device_time_us,
            hip_rad: f64::from(joints_rad[FL_HIP_PITCH]),
            knee_rad: f64::from(joints_rad[FL_KNEE]),
            cog_m,
        });
    }

    /// The best trial and the first search trial, to lay over each other.
    pub(crate) fn compared(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .first_search
            .into_iter()
            .chain(self.best.map(|(k, _)| k))
            .collect();
        v.dedup();
        v
    }

    /// The best fitness so far, %.
    pub(crate) fn best_fitness(&self) -> Option<f64> {
        self.best.map(|(_, f)| f)
    }

    /// A plan: remembered for the trial's text, which is logged now at `now_us` (the latest
    /// device time seen; the trial starts about then).
    pub(crate) fn on_plan(
        &mut self,
        rec: &RecordingStream,
        p: &TrialPlan,
        now_us: u64,
    ) -> Result<(), BridgeError> {
        if PlanKind::from_code(p.kind) == Some(PlanKind::Done) {
            return Ok(());
        }
        if PlanKind::from_code(p.kind) == Some(PlanKind::Search) && self.first_search.is_none() {
            self.first_search = Some(p.trial);
        }
        // Plans of trials that never ended (a resumed run) do not pile up.
        while self.plans.len() >= 8 {
            self.plans.pop_first();
        }
        self.plans.insert(p.trial, *p);
        set_time(rec, now_us, Some(p.trial));
        rec.log("trial/info", &info(p, None, self.best_fitness()))
            .map_err(rr)
    }

    /// A summary: the trial's text again with its fitness (at its start, so it shows the whole
    /// trial), its trace on `trial_time`, and the controller's fall call as an event.
    pub(crate) fn on_summary(
        &mut self,
        rec: &RecordingStream,
        s: &EpisodeSummary,
    ) -> Result<(), BridgeError> {
        if s.completed == 1
            && PlanKind::from_code(s.kind) == Some(PlanKind::Search)
            && self.best.is_none_or(|(_, f)| s.fitness_pct > f)
        {
            self.best = Some((s.trial, s.fitness_pct));
        }
        let [start_us, end_us] = s.trial_device_time_us;
        let [trot0_us, _] = s.trot_device_time_us;
        if let Some(p) = self.plans.remove(&s.trial)
            && end_us > 0
        {
            set_time(rec, start_us, Some(s.trial));
            rec.log("trial/info", &info(&p, Some(s), self.best_fitness()))
                .map_err(rr)?;
        }
        if end_us > start_us && trot0_us > 0 {
            self.log_trace(rec, s.trial, start_us, end_us, trot0_us)?;
        }
        let end = TrialEnd::from_code(s.end_reason);
        if end.is_some_and(TrialEnd::fall) && s.fall_trot_s >= 0.0 && trot0_us > 0 {
            let at_us = trot0_us + (s.fall_trot_s * 1e6) as u64;
            let cog = self
                .trace
                .iter()
                .find(|t| t.device_time_us >= at_us)
                .map_or(f64::NAN, |t| t.cog_m);
            set_time(rec, at_us, Some(s.trial));
            rec.log(CONTROLLER_FALL_ENTITY, &rerun::Scalars::new([cog]))
                .map_err(rr)?;
            rec.log(
                "log/falls",
                &rerun::TextLog::new(format!(
                    "trial {}: the controller calls a fall ({}) {:.2} s into the trot",
                    s.trial,
                    end.map_or("?", TrialEnd::name),
                    s.fall_trot_s
                ))
                .with_level("WARN"),
            )
            .map_err(rr)?;
        }
        // What is older than this trial's end is no other trial's.
        while self
            .trace
            .front()
            .is_some_and(|t| t.device_time_us <= end_us)
        {
            self.trace.pop_front();
        }
        Ok(())
    }

    fn log_trace(
        &self,
        rec: &RecordingStream,
        trial: u32,
        start_us: u64,
        end_us: u64,
        trot0_us: u64,
    ) -> Result<(), BridgeError> {
        let rows: Vec<&TraceSample> = self
            .trace
            .iter()
            .filter(|t| (start_us..=end_us).contains(&t.device_time_us))
            .collect();
        if rows.is_empty() {
            return Ok(());
        }
        let times = || {
            [
                TimeColumn::new_duration_nanos(
                    "trial_time",
                    rows.iter().map(|t| ns(t.device_time_us) - ns(trot0_us)),
                ),
                TimeColumn::new_duration_nanos(
                    "device_time",
                    rows.iter().map(|t| ns(t.device_time_us)),
                ),
            ]
        };
        let hip_knee = hip_knee_entity(trial);
        rec.log_static(
            hip_knee.as_str(),
            &rerun::SeriesLines::new().with_names([
                format!("trial {trial} FL hip pitch"),
                format!("trial {trial} FL knee"),
            ]),
        )
        .map_err(rr)?;
        rec.send_columns(
            hip_knee.as_str(),
            times(),
            rerun::Scalars::update_fields()
                .with_scalars(rows.iter().flat_map(|t| [t.hip_rad, t.knee_rad]))
                .columns(std::iter::repeat_n(2, rows.len()))
                .map_err(rr)?,
        )
        .map_err(rr)?;
        let cog = cog_entity(trial);
        rec.log_static(
            cog.as_str(),
            &rerun::SeriesLines::new().with_names([format!("trial {trial} CoG height")]),
        )
        .map_err(rr)?;
        rec.send_columns(
            cog.as_str(),
            times(),
            rerun::Scalars::update_fields()
                .with_scalars(rows.iter().map(|t| t.cog_m))
                .columns(std::iter::repeat_n(1, rows.len()))
                .map_err(rr)?,
        )
        .map_err(rr)?;
        Ok(())
    }
}

/// Set the time of the next log calls to `device_time_us` (and the trial, when given).
pub(crate) fn set_time(rec: &RecordingStream, device_time_us: u64, trial: Option<u32>) {
    rec.reset_time();
    rec.set_time(
        "device_time",
        rerun::TimeCell::from_duration_nanos(ns(device_time_us)),
    );
    if let Some(k) = trial {
        rec.set_time("trial", rerun::TimeCell::from_sequence(i64::from(k)));
    }
}

/// The text beside the 3-D view: the trial, its support, its parameters and (once known) its
/// fitness and how it ended.
fn info(p: &TrialPlan, s: Option<&EpisodeSummary>, best: Option<f64>) -> rerun::TextDocument {
    let kind = PlanKind::from_code(p.kind).map_or_else(|| "?".to_string(), |k| format!("{k:?}"));
    let support = if p.has_support == 1 {
        format!("{:.1} cm", p.support_height_m * 100.0)
    } else {
        "none".to_string()
    };
    let outcome = match s {
        None => "running".to_string(),
        Some(s) => {
            let end = TrialEnd::from_code(s.end_reason).map_or("?", TrialEnd::name);
            if s.fall_trot_s >= 0.0 {
                format!(
                    "**{:.1} %** ({end}, {:.2} s into the trot)",
                    s.fitness_pct, s.fall_trot_s
                )
            } else {
                format!("**{:.1} %** ({end})", s.fitness_pct)
            }
        }
    };
    let best = best.map_or_else(|| "-".to_string(), |b| format!("{b:.1} %"));
    // One line, not a table: the viewer's markdown draws no tables.
    let params: Vec<String> = PARAM_NAMES
        .iter()
        .zip(p.params)
        .map(|(name, v)| format!("{name} **{v:.3}**"))
        .collect();
    rerun::TextDocument::from_markdown(format!(
        "## Trial {} ({kind})\n\nSupport **{support}** · fitness {outcome} · best so far {best}\n\n{}\n",
        p.trial,
        params.join(" · ")
    ))
}
