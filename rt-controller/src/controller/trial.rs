//! Plans in, summaries out: a trial's phases (settle, trot, rest), its checks, its summary.

use slimdog_protocol::shm::{EpisodeSummary, PlanKind, TrialEnd, TrialPhase, TrialPlan};
use slimdog_protocol::wire::NO_SUPPORT_MM;

use super::{Controller, Event, Output, PlanRefusal, Request, StopOrder};
use crate::clock::Micros;
use crate::episode::Percentiles;
use crate::law::Params;

#[derive(Debug, Clone)]
pub(super) struct Trial {
    pub(super) plan: TrialPlan,
    pub(super) params: Params,
    pub(super) ticks: u64,
    pub(super) settle_ticks: u64,
    pub(super) trot_ticks: u64,
    pub(super) rest_ticks: u64,
    start_stale: u64,
    start_overruns: u64,
    start_rejected: u64,
    start_safe_stops: u64,
    pub(super) trot_start_us: Micros,
    pub(super) trot_end_us: Micros,
    /// Device time when the trial started, µs.
    start_us: Micros,
    /// When the robot fell, s into the trot.
    pub(super) fall_trot_s: Option<f64>,
    /// The fall has been told (the paper-literal policy trots on).
    pub(super) fall_told: bool,
}

impl Trial {
    pub(super) fn phase(&self) -> TrialPhase {
        if self.ticks < self.settle_ticks {
            TrialPhase::Settle
        } else if self.ticks < self.settle_ticks + self.trot_ticks {
            TrialPhase::Trot
        } else {
            TrialPhase::Rest
        }
    }

    pub(super) fn done(&self) -> bool {
        self.ticks >= self.settle_ticks + self.trot_ticks + self.rest_ticks
    }
}

impl Controller {
    /// A plan has arrived: `Done` ends the run (ramp, hold, servos off), a refused plan too
    /// (with its reason), a repeated one is answered with its summary, any other starts a trial
    /// (limp, a plan that moves the robot first stands it up: the soft start).
    pub fn take_plan(&mut self, plan: TrialPlan) -> Option<StopOrder> {
        let checked = self.check_plan(&plan);
        if matches!(checked, Ok(Some(k)) if k != PlanKind::Done) && self.arm_for(plan) {
            return None;
        }
        match checked {
            Ok(Some(PlanKind::Done)) => Some(StopOrder::Done),
            // Nothing runs: already standing.
            Ok(Some(PlanKind::Stand)) => None,
            Ok(Some(_)) => {
                self.start_trial(plan);
                None
            }
            Ok(None) => None,
            Err(why) => Some(self.refuse(plan.trial, why)),
        }
    }

    /// A refused plan: counted and told; the stop that follows.
    fn refuse(&mut self, trial: u32, why: PlanRefusal) -> StopOrder {
        self.stats.rejected_plans += 1;
        self.out.event(Event::PlanRefused { trial, why });
        StopOrder::Refused { trial, why }
    }

    /// A plan that came during a trial: the operator's change to the running drive trial (new
    /// parameters in place, or a stand) is applied now. Whether it was (else it waits for the
    /// trial's end). A change outside the bounds is refused like any plan.
    pub(super) fn live_change(&mut self, plan: TrialPlan) -> Result<bool, StopOrder> {
        let Some(t) = &self.trial else {
            return Ok(false);
        };
        let driving = t.plan.kind == PlanKind::Drive as u32 && plan.run_id == t.plan.run_id;
        match PlanKind::from_code(plan.kind) {
            Some(PlanKind::Stand) if driving => {
                self.finish_trial(TrialEnd::Terminated);
                Ok(true)
            }
            Some(PlanKind::Drive) if driving && plan.trial == t.plan.trial => {
                if let Err(why) = self.check_plan(&plan) {
                    return Err(self.refuse(plan.trial, why));
                }
                if let Some(t) = &mut self.trial {
                    t.params = Params::from_plan(&plan.params);
                    t.plan.params = plan.params;
                }
                self.out.event(Event::ParamsChanged {
                    trial: plan.trial,
                    params: plan.params,
                });
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    /// The plan's kind if it is to be run (or `Done`); `None` for a repeated plan (answered).
    fn check_plan(&mut self, plan: &TrialPlan) -> Result<Option<PlanKind>, PlanRefusal> {
        let kind = PlanKind::from_code(plan.kind).ok_or(PlanRefusal::UnknownKind(plan.kind))?;
        if matches!(kind, PlanKind::Done | PlanKind::Stand) {
            return Ok(Some(kind));
        }
        if let Some(last) = self.last_summary
            && last.run_id == plan.run_id
            && last.trial == plan.trial
            && last.kind == plan.kind
            && last.params == plan.params
        {
            // Already run: the optimizer lost the answer (it restarted). Answer again, do not
            // run the trial twice.
            self.stats.repeated_summaries += 1;
            self.out.push(Output::Summary(last));
            self.out.event(Event::SummaryRepeated { trial: plan.trial });
            return Ok(None);
        }
        if !self.cfg.bounds.contains(&plan.params) {
            return Err(PlanRefusal::OutOfBounds);
        }
        let max = self.cfg.plan_max_s;
        let times_ok = [plan.settle_s, plan.trot_s, plan.rest_s]
            .iter()
            .all(|t| t.is_finite() && *t >= 0.0 && *t <= max);
        if !times_ok || plan.trot_s <= 0.0 {
            return Err(PlanRefusal::BadTiming);
        }
        let support_ok = plan.has_support == 0
            || (plan.support_height_m.is_finite()
                && (0.0..=self.cfg.max_support_m).contains(&plan.support_height_m));
        if !support_ok {
            return Err(PlanRefusal::BadSupport);
        }
        Ok(Some(kind))
    }

    fn start_trial(&mut self, plan: TrialPlan) {
        let p = self.cfg.period_us as f64 / 1e6;
        let ticks = |s: f64| (s / p).round() as u64;
        let height_mm = if plan.has_support == 1 {
            (plan.support_height_m * 1000.0)
                .round()
                .clamp(0.0, f64::from(NO_SUPPORT_MM - 1)) as u16
        } else {
            NO_SUPPORT_MM
        };
        self.out.send(Request::Support {
            trial: plan.trial,
            height_mm,
        });
        self.meter.reset();
        self.proxy.reset();
        let standing_load_n = if plan.has_support == 1 {
            self.cfg.rope_load.at(plan.support_height_m)
        } else {
            0.0
        };
        self.sensors
            .start_trial(self.device_time_us, standing_load_n);
        self.falls
            .start((plan.has_support == 1).then_some(standing_load_n));
        // The robot was just stood up (the operator, the simulator's re-stand): its attitude
        // from the gravity direction again, whatever the last trial left the filter with.
        self.estimator.reacquire();
        self.sensor_fault = None;
        self.trial_lateness.reset();
        self.trial_compute.reset();
        self.trial = Some(Trial {
            params: Params::from_plan(&plan.params),
            plan,
            ticks: 0,
            settle_ticks: ticks(plan.settle_s),
            trot_ticks: ticks(plan.trot_s).max(1),
            rest_ticks: ticks(plan.rest_s),
            start_stale: self.stats.stale,
            start_overruns: self.stats.overruns,
            start_rejected: self.stats.rejected_samples,
            start_safe_stops: self.stats.safe_stops,
            trot_start_us: 0,
            trot_end_us: 0,
            start_us: self.device_time_us,
            fall_trot_s: None,
            fall_told: false,
        });
        self.out.event(Event::TrialStarted {
            trial: plan.trial,
            params: plan.params,
            support_m: (plan.has_support == 1).then_some(plan.support_height_m),
        });
    }

    /// End the trial (if one runs): its summary (scored when it ran its time or the robot fell).
    pub(super) fn finish_trial(&mut self, end: TrialEnd) {
        let Some(t) = self.trial.take() else { return };
        self.sensors.stop();
        let completed = end.scored();
        let f = self.meter.result();
        let lateness: Percentiles = self.trial_lateness.percentiles();
        let compute: Percentiles = self.trial_compute.percentiles();
        let safe_stops = (self.stats.safe_stops - t.start_safe_stops) as u32;
        let summary = EpisodeSummary {
            trial: t.plan.trial,
            kind: t.plan.kind,
            run_id: t.plan.run_id,
            params: t.plan.params,
            support_height_m: t.plan.support_height_m,
            has_support: t.plan.has_support,
            completed: u8::from(completed),
            reserved: [0; 2],
            end_reason: end as u32,
            fitness_pct: f.fitness_pct,
            inverse_force_sum: f.inverse_force_sum,
            mean_force_n: f.mean_force_n,
            peak_force_n: f.peak_force_n,
            gauge_samples: f.samples,
            ticks: t.ticks as u32,
            stale_ticks: (self.stats.stale - t.start_stale) as u32,
            overruns: (self.stats.overruns - t.start_overruns) as u32,
            safe_stops,
            rejected_samples: (self.stats.rejected_samples - t.start_rejected) as u32,
            lateness_us: lateness,
            compute_us: compute,
            trot_device_time_us: [t.trot_start_us, t.trot_end_us],
            trial_device_time_us: [t.start_us, self.device_time_us],
            proxy_wear: self.proxy.result(),
            fall_trot_s: t.fall_trot_s.unwrap_or(-1.0),
        };
        self.out.push(Output::Summary(summary));
        if completed {
            self.stats.trials += 1;
            self.last_summary = Some(summary);
        } else {
            self.stats.cut_trials += 1;
        }
        self.out.event(Event::TrialEnded {
            trial: t.plan.trial,
            end,
            fitness_pct: f.fitness_pct,
            mean_force_n: f.mean_force_n,
            samples: f.samples,
        });
    }
}
