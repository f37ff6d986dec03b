//! A fall during the trot (`crate::falls`): under `[falls] policy = "fallen-carries-nothing"`
//! the trot ends at once, the rest of its window is scored as the rope carrying the whole
//! weight, and the robot is brought to its safe pose: limp when it is upside down (the next
//! plan arms it again through the soft start, once it has been righted), the stand ramp
//! otherwise. Under `"paper-literal"` the fall is told and the trot goes on.

use slimdog_config::FallPolicy;
use slimdog_protocol::shm::TrialPhase;

use super::{Arming, Controller, Event, Request};
use crate::falls::{Fall, FallInputs};

impl Controller {
    /// This tick's readings to the fall watch, during the trot; a fall acted on.
    pub(super) fn watch_falls(&mut self) {
        let Some(t) = &self.trial else {
            return;
        };
        if t.phase() != TrialPhase::Trot || t.fall_told {
            return;
        }
        let k = t.ticks - t.settle_ticks;
        let period_s = self.cfg.period_us as f64 / 1e6;
        let trot_s = k as f64 * period_s;
        let inputs = FallInputs {
            up_z: self.estimator.up_z(),
            rope_n: self.gauge_force_n,
            corrections_saturated: self.law_saturated,
        };
        let Some(fall) = self.falls.update(trot_s, &inputs) else {
            return;
        };
        let remaining_s = t.trot_ticks.saturating_sub(k + 1) as f64 * period_s;
        let trial = t.plan.trial;
        let acted = self.cfg.fall_policy == FallPolicy::FallenCarriesNothing;
        self.out.event(Event::Fell {
            trial,
            end: fall.end(),
            trot_s,
            acted,
        });
        if let Some(t) = &mut self.trial {
            t.fall_trot_s = Some(trot_s);
            t.fall_told = true;
        }
        if !acted {
            return;
        }
        let samples = (remaining_s / self.cfg.gauge_period_s).round() as u32;
        self.meter.fill_fallen(samples);
        if let Some(t) = &mut self.trial {
            t.trot_end_us = self.device_time_us;
        }
        self.finish_trial(fall.end());
        if fall == Fall::Inverted {
            // Upside down, a powered leg only fights the rope and the floor: limp, until the
            // next plan re-arms it from the rest pose.
            self.out.send(Request::Disable);
            self.enabled_mask = 0;
            self.arming = Arming::Limp;
        }
    }
}
