//! The in-place trot and the paper's stance law, as pure functions of time and state.
//!
//! The diagonal pairs (FL + RR, FR + RL) alternate stance and swing over the gait period with
//! the configured duty factor. A swinging foot lifts on `h (1 - cos 2πs) / 2` over its swing
//! progress `s`, peaking at the hopping height `h = x0` midway (smooth at lift-off and
//! touch-down). During stance the stance legs rotate about the hip pitch and hip roll axes by
//! the paper's attitude law
//!
//! ```text
//! theta_pitch = -kp1 (phi_P - phi_Pd) - kv1 dphi_y
//! theta_roll  = -kp2 (phi_R - phi_Rd) - kv2 dphi_x        with phi_Pd = phi_Rd = 0
//! ```
//!
//! added to the hip-pitch and hip-roll angles that inverse kinematics gives for the nominal foot.

use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::LEG_COUNT;
use slimdog_robot::Geometry;

use crate::estimator::Attitude;

/// The five parameters of Table 1 in control units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Params {
    /// x0: hopping height, m.
    pub h_m: f64,
    /// x1: pitch position gain, rad/rad.
    pub kp1: f64,
    /// x2: pitch rate gain, rad/(rad/s).
    pub kv1: f64,
    /// x3: roll position gain, rad/rad.
    pub kp2: f64,
    /// x4: roll rate gain, rad/(rad/s).
    pub kv2: f64,
}

impl Params {
    /// From the plan's `[h_mm, kp1, kv1, kp2, kv2]`.
    pub fn from_plan(x: &[f64; slimdog_protocol::PARAM_COUNT]) -> Self {
        Self {
            h_m: x[0] / 1000.0,
            kp1: x[1],
            kv1: x[2],
            kp2: x[3],
            kv2: x[4],
        }
    }
}

/// What the law commands for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// Joint angles, rad, joint index order.
    pub joints_rad: [f64; SERVO_COUNT],
    /// Bit i set: leg i in stance.
    pub stance_mask: u8,
    /// Position in the gait cycle, 0..1.
    pub gait_phase: f64,
    /// Whether a stance correction (pitch or roll) was at its bound
    /// (`controller.max_attitude_correction_rad`).
    pub corrections_saturated: bool,
}

/// The order the soft start enables the legs in: one diagonal pair, then the other (FL, RR,
/// FR, RL), so the body is never left on one side's legs alone.
pub const ENABLE_ORDER: [usize; LEG_COUNT] = [0, 3, 1, 2];

/// Leg pairs: pair A = FL (0) + RR (3), pair B = FR (1) + RL (2).
const PAIR_OF_LEG: [usize; 4] = [0, 1, 1, 0];

/// The trot generator and stance law.
#[derive(Debug, Clone)]
pub struct TrotLaw {
    geometry: Geometry,
    stance_height_m: f64,
    gait_period_s: f64,
    duty_factor: f64,
    max_correction_rad: f64,
    standing: [f64; SERVO_COUNT],
}

impl TrotLaw {
    /// The law for `robot`.
    pub fn new(robot: &RobotConfig) -> Self {
        let geometry = Geometry::new(robot);
        let stance_height_m = robot.controller.stance_height_m;
        let standing = geometry.standing_pose(stance_height_m);
        Self {
            geometry,
            stance_height_m,
            gait_period_s: robot.controller.gait_period_s,
            duty_factor: robot.controller.duty_factor,
            max_correction_rad: robot.controller.max_attitude_correction_rad,
            standing,
        }
    }

    /// The standing pose, rad.
    pub fn standing(&self) -> [f64; SERVO_COUNT] {
        self.standing
    }

    /// The joint angles `t_s` seconds into the trot with parameters `p` and attitude `a`.
    pub fn step(&self, t_s: f64, p: &Params, a: &Attitude) -> LawOutput {
        let t = if t_s.is_finite() { t_s.max(0.0) } else { 0.0 };
        let phase = (t / self.gait_period_s).fract();
        let h = if p.h_m.is_finite() {
            p.h_m.max(0.0)
        } else {
            0.0
        };
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        // Bounded: a tipped estimate (or a rate spike) times a gain must not throw the feet.
        let bound = self.max_correction_rad;
        let raw_pitch =
            -finite(p.kp1) * finite(a.pitch_rad) - finite(p.kv1) * finite(a.pitch_rate_rad_s);
        let raw_roll =
            -finite(p.kp2) * finite(a.roll_rad) - finite(p.kv2) * finite(a.roll_rate_rad_s);
        let corrections_saturated = raw_pitch.abs() >= bound || raw_roll.abs() >= bound;
        let theta_pitch = raw_pitch.clamp(-bound, bound);
        let theta_roll = raw_roll.clamp(-bound, bound);
        let mut joints = self.standing;
        let mut stance_mask = 0u8;
        for (leg, pair) in PAIR_OF_LEG.iter().enumerate() {
            // Pair A's stance starts at phase 0, pair B's half a cycle later.
            let start = if *pair == 0 { 0.0 } else { 0.5 };
            let local = (phase - start).rem_euclid(1.0);
            let mut foot = self.geometry.standing_foot(leg, self.stance_height_m);
            let in_stance = local < self.duty_factor;
            if !in_stance {
                let s = (local - self.duty_factor) / (1.0 - self.duty_factor);
                foot[2] += h * (1.0 - (std::f64::consts::TAU * s).cos()) / 2.0;
            }
            let sol = self.geometry.inverse(leg, foot);
            let mut q = sol.angles;
            if in_stance {
                stance_mask |= 1 << leg;
                q[0] += theta_roll;
                q[1] += theta_pitch;
            }
            joints[3 * leg..3 * leg + 3].copy_from_slice(&q);
        }
        LawOutput {
            joints_rad: joints,
            stance_mask,
            gait_phase: phase,
            corrections_saturated,
        }
    }
}

/// Limits how fast the commanded angles may move: at most `max_step` rad a tick.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    last: [f64; SERVO_COUNT],
    max_step: f64,
}

impl RateLimiter {
    /// Start at `initial` with at most `max_speed_rad_s * period_s` a tick.
    pub fn new(initial: [f64; SERVO_COUNT], max_speed_rad_s: f64, period_s: f64) -> Self {
        Self {
            last: initial,
            max_step: max_speed_rad_s * period_s,
        }
    }

    /// Move towards `target` by at most the step; a NaN target holds the last angle.
    pub fn apply(&mut self, target: &[f64; SERVO_COUNT]) -> [f64; SERVO_COUNT] {
        for (last, t) in self.last.iter_mut().zip(target) {
            if t.is_finite() {
                *last += (t - *last).clamp(-self.max_step, self.max_step);
            }
        }
        self.last
    }

    /// The last output.
    pub fn last(&self) -> [f64; SERVO_COUNT] {
        self.last
    }
}

/// The soft start's joint targets: the rest pose held for `hold_ticks`, then a straight line in
/// joint space to the standing pose over `ramp_ticks` (a pure function of the tick since the
/// servos were enabled).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoftStart {
    /// The rest pose, rad.
    pub rest: [f64; SERVO_COUNT],
    /// The standing pose, rad.
    pub standing: [f64; SERVO_COUNT],
    /// Ticks the rest pose is held after the last leg is enabled.
    pub hold_ticks: u64,
    /// Ticks of the ramp to standing.
    pub ramp_ticks: u64,
    /// Ticks between one leg's servos being enabled and the next's.
    pub leg_interval_ticks: u64,
    /// Each leg's servo channels (bit i: channel i), leg order (enabled in [`ENABLE_ORDER`]).
    pub leg_masks: [u16; LEG_COUNT],
}

impl SoftStart {
    /// For `robot`: the rest pose is the standing IK at `controller.rest_height_m`.
    pub fn new(robot: &RobotConfig) -> Self {
        let c = &robot.controller;
        let geometry = Geometry::new(robot);
        let ticks = |s: f64| (s * c.rate_hz).round() as u64;
        let mut leg_masks = [0u16; LEG_COUNT];
        for s in &robot.servos {
            leg_masks[s.leg.index()] |= 1 << s.channel;
        }
        Self {
            rest: geometry.standing_pose(c.rest_height_m),
            standing: geometry.standing_pose(c.stance_height_m),
            hold_ticks: ticks(c.soft_start_hold_s),
            ramp_ticks: ticks(c.soft_start_ramp_s).max(1),
            leg_interval_ticks: ticks(c.soft_start_leg_interval_s),
            leg_masks,
        }
    }

    /// The servos enabled `tick` ticks after the first leg was: one more leg every
    /// `leg_interval_ticks`.
    pub fn mask(&self, tick: u64) -> u16 {
        let legs = match self.leg_interval_ticks {
            0 => LEG_COUNT,
            n => ((tick / n) as usize + 1).min(LEG_COUNT),
        };
        ENABLE_ORDER[..legs]
            .iter()
            .fold(0, |m, leg| m | self.leg_masks[*leg])
    }

    /// Ticks from the first leg's enabling to the last's.
    fn all_legs_ticks(&self) -> u64 {
        (LEG_COUNT as u64 - 1) * self.leg_interval_ticks
    }

    /// The target `tick` ticks after the first leg was enabled, and whether the soft start is
    /// over: the rest pose until every leg is on and held, then the ramp.
    pub fn target(&self, tick: u64) -> ([f64; SERVO_COUNT], bool) {
        let hold = self.all_legs_ticks() + self.hold_ticks;
        let k = tick.saturating_sub(hold);
        let a = (k as f64 / self.ramp_ticks as f64).min(1.0);
        let mut q = self.rest;
        for (q, s) in q.iter_mut().zip(&self.standing) {
            *q += a * (s - *q);
        }
        (q, tick >= hold + self.ramp_ticks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> (TrotLaw, RobotConfig) {
        let r = RobotConfig::embedded_default().unwrap();
        (TrotLaw::new(&r), r)
    }

    #[test]
    fn diagonal_pairs_alternate_and_the_swing_peaks_at_h() {
        let (law, r) = law();
        let p = Params {
            h_m: 0.08,
            ..Default::default()
        };
        let a = Attitude::default();
        let geo = Geometry::new(&r);
        let period = r.controller.gait_period_s;
        let out = law.step(0.1 * period, &p, &a);
        assert_eq!(out.stance_mask, 0b1001, "FL and RR in stance first");
        let out = law.step(0.6 * period, &p, &a);
        assert_eq!(out.stance_mask, 0b0110, "then FR and RL");
        // Pair B swings over phase 0..0.5 and peaks at 0.25.
        let out = law.step(0.25 * period, &p, &a);
        let q = [out.joints_rad[3], out.joints_rad[4], out.joints_rad[5]];
        let foot = geo.foot_position(1, q);
        let stand = geo.standing_foot(1, r.controller.stance_height_m);
        assert!(
            (foot[2] - stand[2] - 0.08).abs() < 1e-9,
            "peak lift {}",
            foot[2] - stand[2]
        );
    }

    #[test]
    fn stance_law_has_the_papers_signs() {
        let (law, _) = law();
        let p = Params {
            h_m: 0.06,
            kp1: 0.5,
            kv1: 0.1,
            kp2: -0.3,
            kv2: 0.2,
        };
        let a = Attitude {
            roll_rad: 0.1,
            pitch_rad: -0.2,
            roll_rate_rad_s: 1.0,
            pitch_rate_rad_s: 2.0,
        };
        let level = law.step(0.0, &p, &Attitude::default());
        let tilted = law.step(0.0, &p, &a);
        // FL (leg 0) is in stance at phase 0.
        let d_roll = tilted.joints_rad[0] - level.joints_rad[0];
        let d_pitch = tilted.joints_rad[1] - level.joints_rad[1];
        assert!((d_pitch - (-0.5 * -0.2 - 0.1 * 2.0)).abs() < 1e-12);
        assert!((d_roll - (0.3 * 0.1 - 0.2 * 1.0)).abs() < 1e-12);
        // FR (leg 1) swings: no attitude term.
        assert!((tilted.joints_rad[4] - level.joints_rad[4]).abs() < 1e-12);
    }

    #[test]
    fn the_attitude_corrections_are_bounded() {
        let (law, r) = law();
        let bound = r.controller.max_attitude_correction_rad;
        let p = Params {
            h_m: 0.06,
            kp1: 1.0,
            kv1: 1.0,
            kp2: 1.0,
            kv2: 1.0,
        };
        // A tipped estimate with a rate spike: unbounded, -1 * 0.5 - 1 * 3 = -3.5 rad.
        let a = Attitude {
            roll_rad: 0.5,
            pitch_rad: 0.5,
            roll_rate_rad_s: 3.0,
            pitch_rate_rad_s: 3.0,
        };
        let level = law.step(0.0, &p, &Attitude::default());
        let tipped = law.step(0.0, &p, &a);
        let d_roll = tipped.joints_rad[0] - level.joints_rad[0];
        let d_pitch = tipped.joints_rad[1] - level.joints_rad[1];
        assert!((d_roll + bound).abs() < 1e-12, "{d_roll}");
        assert!((d_pitch + bound).abs() < 1e-12, "{d_pitch}");
    }

    #[test]
    fn rate_limiter_caps_the_step() {
        let mut l = RateLimiter::new([0.0; SERVO_COUNT], 2.0, 0.005);
        let mut target = [1.0; SERVO_COUNT];
        target[3] = f64::NAN;
        let out = l.apply(&target);
        assert!((out[0] - 0.01).abs() < 1e-12);
        assert_eq!(out[3], 0.0);
    }
}
