//! The simulator's wear meter: every physics step's loads (the ground's impulses on the feet
//! and on the other parts, the servos' motor torques and speeds, the joints' angles, the rope's
//! pull) summed into the cumulative [`WearCounters`] each ground-truth sample carries. The
//! per-trial figures are cut from them by `slimdog_protocol::wear::TruthLedger`.

use slimdog_config::{SERVO_COUNT, WearConfig};
use slimdog_protocol::shm::WearCounters;

/// What one physics step did to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepLoads {
    /// The step, s.
    pub dt_s: f64,
    /// The ground's vertical impulse on the four feet over the step, N·s.
    pub foot_vertical_impulse_n_s: f64,
    /// The quasi-static load of the feet: the weight minus the rope's vertical pull, N (>= 0).
    pub static_load_n: f64,
    /// The ground's impulse on every other part (body, brackets, thighs, shanks), N·s (its
    /// magnitude; the vertical part of it carries weight like the feet's).
    pub link_impulse_n_s: f64,
    /// Whether any of those parts touches the ground.
    pub link_on_ground: bool,
    /// Each servo's motor torque at the output, N·m: the drive minus the back-EMF (0 unpowered).
    pub motor_torque_nm: [f64; SERVO_COUNT],
    /// Each joint's rate, rad/s.
    pub rate_rad_s: [f64; SERVO_COUNT],
    /// Whether each servo's drive is at its torque limit.
    pub saturated: [bool; SERVO_COUNT],
    /// Each joint's angle, rad.
    pub angle_rad: [f64; SERVO_COUNT],
    /// Each servo's target, rad, clamped to the joint's range (None: unpowered).
    pub target_rad: [Option<f64>; SERVO_COUNT],
    /// The rope's pull as the gauge feels it, N.
    pub rope_force_n: f64,
}

/// Sums each step's loads.
#[derive(Debug, Clone)]
pub struct WearMeter {
    impact_threshold_n: f64,
    band_rad: f64,
    /// Each joint's stops, rad.
    limits: [(f64, f64); SERVO_COUNT],
    counters: WearCounters,
    /// The impulse of the foot impact in progress, N·s.
    foot_event: Option<f64>,
    /// The impulse of the link contact in progress, N·s.
    link_event: Option<f64>,
    /// Whether each joint is in its stop's band.
    in_band: [bool; SERVO_COUNT],
}

impl WearMeter {
    /// A meter with `cfg`'s thresholds for joints whose stops are `limits` (rad).
    pub fn new(cfg: &WearConfig, limits: [(f64, f64); SERVO_COUNT]) -> Self {
        Self {
            impact_threshold_n: cfg.impact_threshold_n,
            band_rad: cfg.joint_limit_band_rad,
            limits,
            counters: WearCounters::default(),
            foot_event: None,
            link_event: None,
            in_band: [false; SERVO_COUNT],
        }
    }

    /// Add one step. A non-finite load (a physics blow-up) adds nothing.
    pub fn step(&mut self, s: &StepLoads) {
        let fin = |x: f64| if x.is_finite() { x } else { 0.0 };
        let c = &mut self.counters;
        // The ground's impulse on the robot beyond the quasi-static load (weight minus the
        // rope's pull), in the steps where that excess force is above the threshold, shared
        // between the feet and the other parts by their impulses: a robot resting on its side
        // carries its weight on them and adds nothing; hitting the ground does. A run of steps
        // above the threshold is one impact of the feet, or of the other parts, or of both.
        let (foot, link) = (
            fin(s.foot_vertical_impulse_n_s).max(0.0),
            fin(s.link_impulse_n_s).max(0.0),
        );
        let total = foot + link;
        let excess = total - fin(s.static_load_n).max(0.0) * s.dt_s;
        let above = s.dt_s > 0.0 && total > 0.0 && excess / s.dt_s > self.impact_threshold_n;
        let (foot_x, link_x) = if above {
            (excess * foot / total, excess * link / total)
        } else {
            (0.0, 0.0)
        };
        if foot_x > 0.0 {
            c.foot_impact_n_s += foot_x;
            *self.foot_event.get_or_insert(0.0) += foot_x;
        } else if let Some(j) = self.foot_event.take() {
            c.foot_impacts += 1;
            c.foot_impact_last_n_s = j;
            c.foot_impact_peak_n_s = c.foot_impact_peak_n_s.max(j);
        }
        if link_x > 0.0 {
            c.link_impact_n_s += link_x;
            *self.link_event.get_or_insert(0.0) += link_x;
        } else if let Some(j) = self.link_event.take() {
            c.link_impacts += 1;
            c.link_impact_last_n_s = j;
            c.link_impact_peak_n_s = c.link_impact_peak_n_s.max(j);
        }
        c.link_on_ground = u8::from(s.link_on_ground);
        for j in 0..SERVO_COUNT {
            let tau = fin(s.motor_torque_nm[j]);
            c.servo_work_j += (tau * fin(s.rate_rad_s[j])).abs() * s.dt_s;
            c.servo_thermal_n2m2_s[j] += tau * tau * s.dt_s;
            if s.saturated[j] {
                c.servo_saturated_s[j] += s.dt_s;
            }
            // A hit: the joint enters a stop's band while its servo is not commanded there
            // (the controller may command up to the stop; only an outside force, or a limp
            // joint falling, drives it into the band otherwise).
            let (lo, hi) = self.limits[j];
            let near = |a: f64| a <= lo + self.band_rad || a >= hi - self.band_rad;
            let a = s.angle_rad[j];
            let in_band = a.is_finite() && near(a);
            let commanded = s.target_rad[j].is_some_and(near);
            if in_band && !self.in_band[j] && !commanded {
                c.joint_limit_hits += 1;
            }
            self.in_band[j] = in_band;
        }
        let rope = fin(s.rope_force_n).max(0.0);
        c.rope_impulse_n_s += rope * s.dt_s;
        c.rope_force_peak_n = c.rope_force_peak_n.max(rope);
    }

    /// A segment boundary (a support command: a trial's start; or the servos going off):
    /// counted, and the peaks start again.
    pub fn mark_segment(&mut self) {
        let c = &mut self.counters;
        c.segments += 1;
        c.foot_impact_peak_n_s = 0.0;
        c.link_impact_peak_n_s = 0.0;
        c.rope_force_peak_n = 0.0;
    }

    /// The counters now.
    pub fn counters(&self) -> WearCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meter() -> WearMeter {
        let cfg = WearConfig {
            fall_tilt_deg: 60.0,
            fall_recovery_s: 1.0,
            impact_threshold_n: 5.0,
            joint_limit_band_rad: 0.02,
        };
        WearMeter::new(&cfg, [(-1.0, 1.0); SERVO_COUNT])
    }

    fn still() -> StepLoads {
        StepLoads {
            dt_s: 0.005,
            foot_vertical_impulse_n_s: 20.0 * 0.005,
            static_load_n: 20.0,
            ..StepLoads::default()
        }
    }

    #[test]
    fn a_robot_standing_still_accumulates_nothing_but_its_rope() {
        let mut m = meter();
        for _ in 0..1000 {
            m.step(&StepLoads {
                rope_force_n: 2.0,
                ..still()
            });
        }
        let c = m.counters();
        assert_eq!(c.foot_impact_n_s, 0.0);
        assert_eq!(c.foot_impacts, 0);
        assert_eq!(c.link_impact_n_s, 0.0);
        assert_eq!(c.servo_work_j, 0.0);
        assert_eq!(c.joint_limit_hits, 0);
        assert!((c.rope_impulse_n_s - 2.0 * 5.0).abs() < 1e-9);
        assert_eq!(c.rope_force_peak_n, 2.0);
    }

    #[test]
    fn an_impact_is_its_excess_impulse_and_counts_once() {
        let mut m = meter();
        // Three steps of 100 N above the load (20 N), then still: one impact of 3 x 0.5 N·s.
        for _ in 0..3 {
            m.step(&StepLoads {
                foot_vertical_impulse_n_s: 120.0 * 0.005,
                ..still()
            });
        }
        // 4 N above the load is under the threshold (5 N): not an impact.
        m.step(&StepLoads {
            foot_vertical_impulse_n_s: 24.0 * 0.005,
            ..still()
        });
        m.step(&still());
        let c = m.counters();
        assert_eq!(c.foot_impacts, 1);
        assert!((c.foot_impact_n_s - 1.5).abs() < 1e-12);
        assert!((c.foot_impact_last_n_s - 1.5).abs() < 1e-12);
        assert!((c.foot_impact_peak_n_s - 1.5).abs() < 1e-12);
        m.mark_segment();
        assert_eq!(m.counters().foot_impact_peak_n_s, 0.0);
        assert_eq!(m.counters().segments, 1);
        assert!(
            (m.counters().foot_impact_n_s - 1.5).abs() < 1e-12,
            "sums go on"
        );
    }

    #[test]
    fn a_servo_held_against_a_stop_accumulates_saturation_heat_and_one_hit() {
        let mut m = meter();
        let mut s = still();
        s.saturated[4] = true;
        s.motor_torque_nm[4] = 3.0;
        s.angle_rad[4] = 0.995;
        s.target_rad[4] = Some(0.5);
        for _ in 0..200 {
            m.step(&s);
        }
        let c = m.counters();
        assert!((c.servo_saturated_s[4] - 1.0).abs() < 1e-9);
        assert_eq!(c.servo_saturated_s[3], 0.0);
        assert!((c.servo_thermal_n2m2_s[4] - 9.0).abs() < 1e-9);
        assert_eq!(c.servo_work_j, 0.0, "no motion, no work");
        assert_eq!(c.joint_limit_hits, 1, "held in the band: one hit");
        s.angle_rad[4] = 0.5;
        m.step(&s);
        s.angle_rad[4] = -0.99;
        m.step(&s);
        assert_eq!(m.counters().joint_limit_hits, 2);
        // Work: 2 N·m at -3 rad/s for 1 s is 6 J whatever the sign.
        let mut m = meter();
        let mut s = still();
        s.motor_torque_nm[0] = 2.0;
        s.rate_rad_s[0] = -3.0;
        for _ in 0..200 {
            m.step(&s);
        }
        assert!((m.counters().servo_work_j - 6.0).abs() < 1e-9);
    }

    #[test]
    fn lying_on_the_ground_adds_nothing_and_hitting_it_is_an_impact_of_the_parts() {
        let mut m = meter();
        // Lying on its side: the other parts carry the whole load (20 N).
        for _ in 0..100 {
            m.step(&StepLoads {
                link_on_ground: true,
                foot_vertical_impulse_n_s: 0.0,
                link_impulse_n_s: 20.0 * 0.005,
                ..still()
            });
        }
        let c = m.counters();
        assert_eq!(c.link_on_ground, 1);
        assert_eq!(
            c.link_impact_n_s, 0.0,
            "resting carries weight, it is no impact"
        );
        assert_eq!(c.link_impacts, 0);
        // Hitting the ground: 220 N for two steps, three quarters on the parts, a quarter on
        // the feet: 200 N above the load, 2 N·s in all.
        for _ in 0..2 {
            m.step(&StepLoads {
                link_on_ground: true,
                foot_vertical_impulse_n_s: 55.0 * 0.005,
                link_impulse_n_s: 165.0 * 0.005,
                ..still()
            });
        }
        m.step(&still());
        let c = m.counters();
        assert_eq!(c.link_impacts, 1);
        assert_eq!(c.foot_impacts, 1);
        assert!((c.link_impact_n_s - 1.5).abs() < 1e-12, "{c:?}");
        assert!((c.foot_impact_n_s - 0.5).abs() < 1e-12, "{c:?}");
        assert!((c.link_impact_peak_n_s - 1.5).abs() < 1e-12);
        assert_eq!(c.link_on_ground, 0);
    }

    #[test]
    fn a_joint_commanded_to_its_stop_is_no_hit_and_a_non_finite_load_adds_nothing() {
        let mut m = meter();
        let mut s = still();
        s.angle_rad[2] = 0.995;
        s.target_rad[2] = Some(1.0);
        s.motor_torque_nm[0] = f64::NAN;
        s.foot_vertical_impulse_n_s = f64::INFINITY;
        m.step(&s);
        let c = m.counters();
        assert_eq!(c.joint_limit_hits, 0);
        assert_eq!(c.servo_thermal_n2m2_s[0], 0.0);
        assert_eq!(c.foot_impact_n_s, 0.0);
    }
}
