//! The fall watch: during a trot, the robot has fallen when what a real robot has says so for a
//! configured time (`[falls]`): the body tilted past an angle (the attitude filter's up axis),
//! turned upside down, sunk into its rope at a support where standing puts little on it (the
//! gauge), or its stance corrections pinned at their bound (the law). A pure step: given the
//! trot's time and the tick's readings, whether and how it fell.

use slimdog_config::{FallsConfig, RobotConfig};
use slimdog_protocol::shm::TrialEnd;

/// How the robot fell (each its trial's `end_reason`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fall {
    /// Tilted past `falls.tilt_deg` for `tilt_s` (a kneel, a nose-dive, on its side).
    Tilted,
    /// Its up axis below the horizon for `inverted_s`.
    Inverted,
    /// The rope holding more than `rope_share` of its weight for `rope_s` where standing would
    /// not.
    OnRope,
    /// A stance correction at its bound for `saturated_s` with the body leaning past
    /// `saturated_tilt_deg`.
    Saturated,
}

impl Fall {
    /// Its trial's end.
    pub fn end(self) -> TrialEnd {
        match self {
            Fall::Tilted => TrialEnd::FallTilted,
            Fall::Inverted => TrialEnd::FallInverted,
            Fall::OnRope => TrialEnd::FallOnRope,
            Fall::Saturated => TrialEnd::FallSaturated,
        }
    }
}

/// One tick's readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FallInputs {
    /// The body's up axis' world z (the attitude filter's).
    pub up_z: f64,
    /// The newest gauge reading, N.
    pub rope_n: f64,
    /// Whether a stance correction was at its bound this tick.
    pub corrections_saturated: bool,
}

/// The watch over one trot.
#[derive(Debug, Clone)]
pub struct FallWatch {
    cos_tilt: f64,
    tilt_s: f64,
    inverted_up_z: f64,
    inverted_s: f64,
    rope_n: f64,
    rope_s: f64,
    saturated_s: f64,
    cos_saturated_tilt: f64,
    weight_n: f64,
    rope_share: f64,
    /// Whether the rope check applies in this trial.
    rope_applies: bool,
    /// Since when each condition has held (tilt, inverted, rope, saturated), s.
    since: [Option<f64>; 4],
}

impl FallWatch {
    /// The watch of `robot`'s `[falls]`.
    pub fn new(robot: &RobotConfig) -> Self {
        let f: &FallsConfig = &robot.falls;
        let weight_n = robot.weight_n();
        Self {
            cos_tilt: f.tilt_deg.to_radians().cos(),
            tilt_s: f.tilt_s,
            inverted_up_z: f.inverted_up_z,
            inverted_s: f.inverted_s,
            rope_n: f.rope_share * weight_n,
            rope_s: f.rope_s,
            saturated_s: f.saturated_s,
            cos_saturated_tilt: f.saturated_tilt_deg.to_radians().cos(),
            weight_n,
            rope_share: f.rope_share,
            rope_applies: false,
            since: [None; 4],
        }
    }

    /// A trot starts at a support whose standing rope load is `standing_rope_n` (None: no
    /// rope): the rope check applies where that is under half of its threshold.
    pub fn start(&mut self, standing_rope_n: Option<f64>) {
        self.since = [None; 4];
        self.rope_applies =
            standing_rope_n.is_some_and(|n| n < 0.5 * self.rope_share * self.weight_n);
    }

    /// Whether the rope check applies in this trot.
    pub fn rope_applies(&self) -> bool {
        self.rope_applies
    }

    /// The readings at `t_s` into the trot: the fall, once a condition has held its time.
    pub fn update(&mut self, t_s: f64, x: &FallInputs) -> Option<Fall> {
        let held = |since: &mut Option<f64>, on: bool, limit: f64| {
            if !on {
                *since = None;
                return false;
            }
            t_s - *since.get_or_insert(t_s) >= limit
        };
        let up = if x.up_z.is_finite() { x.up_z } else { 1.0 };
        let rope = x.rope_n.is_finite() && x.rope_n > self.rope_n && self.rope_applies;
        // The worst first: upside down is also tilted.
        let inverted = held(
            &mut self.since[1],
            up < -self.inverted_up_z,
            self.inverted_s,
        );
        let tilted = held(&mut self.since[0], up < self.cos_tilt, self.tilt_s);
        let on_rope = held(&mut self.since[2], rope, self.rope_s);
        let saturated = held(
            &mut self.since[3],
            x.corrections_saturated && up < self.cos_saturated_tilt,
            self.saturated_s,
        );
        if inverted {
            Some(Fall::Inverted)
        } else if tilted {
            Some(Fall::Tilted)
        } else if on_rope {
            Some(Fall::OnRope)
        } else if saturated {
            Some(Fall::Saturated)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    fn robot() -> RobotConfig {
        RobotConfig::embedded_default().expect("the shipped robot")
    }

    fn upright() -> FallInputs {
        FallInputs {
            up_z: 1.0,
            rope_n: 0.0,
            corrections_saturated: false,
        }
    }

    /// Run `f(t)` for `secs` of trot; the first fall and its time.
    fn run(w: &mut FallWatch, secs: f64, f: impl Fn(f64) -> FallInputs) -> Option<(Fall, f64)> {
        let n = (secs / DT).round() as u64;
        (0..n).find_map(|k| {
            let t = k as f64 * DT;
            w.update(t, &f(t)).map(|fall| (fall, t))
        })
    }

    #[test]
    fn a_kneel_is_a_fall_half_a_second_after_it_passes_the_angle() {
        let r = robot();
        let mut w = FallWatch::new(&r);
        w.start(Some(0.0));
        // Pitching forward to 47 deg over 2 s from t = 4 s, then staying (the old main job's
        // kneel).
        let fall = run(&mut w, 15.0, |t| {
            let pitch = (47f64.to_radians() * ((t - 4.0) / 2.0).clamp(0.0, 1.0)).max(0.0);
            FallInputs {
                up_z: pitch.cos(),
                ..upright()
            }
        });
        let (kind, t) = fall.expect("a fall");
        assert_eq!(kind, Fall::Tilted);
        // 30 deg is passed at 4 + 2 x 30/47 s; the fall is told tilt_s later.
        let expected = 4.0 + 2.0 * 30.0 / 47.0 + r.falls.tilt_s;
        assert!((t - expected).abs() < 0.02, "at {t} s, expected {expected}");
    }

    #[test]
    fn a_trot_that_tilts_20_degrees_and_recovers_is_no_fall() {
        let mut w = FallWatch::new(&robot());
        w.start(Some(0.0));
        // Rocking at the gait's 2 Hz with 20 deg peaks, and a 1 s lean of 25 deg.
        let fall = run(&mut w, 15.0, |t| {
            let rock = 20f64.to_radians() * (std::f64::consts::TAU * 2.0 * t).sin();
            let lean = if (6.0..7.0).contains(&t) {
                25f64.to_radians()
            } else {
                0.0
            };
            FallInputs {
                up_z: (rock.abs().max(lean)).cos(),
                rope_n: 3.0,
                ..upright()
            }
        });
        assert_eq!(fall, None);
    }

    #[test]
    fn rolling_over_is_told_inverted_as_soon_as_it_is_upside_down() {
        let r = robot();
        let mut w = FallWatch::new(&r);
        w.start(Some(0.0));
        // Rolling over at 180 deg/s from t = 2 s, hanging inverted after.
        let fall = run(&mut w, 15.0, |t| {
            let roll = (std::f64::consts::PI * (t - 2.0)).clamp(0.0, std::f64::consts::PI);
            FallInputs {
                up_z: roll.cos(),
                // Hanging on its rope once over (the old replays: 18-23 N).
                rope_n: if roll > 1.5 { 20.0 } else { 2.0 },
                ..upright()
            }
        });
        let (kind, t) = fall.expect("a fall");
        // Past 30 deg at 2.17 s would be a tilt at 2.67 s; past 90 deg at 2.5 s it is
        // inverted at 2.6 s, first.
        assert_eq!(kind, Fall::Inverted);
        assert!((t - (2.5 + r.falls.inverted_s)).abs() < 0.02, "at {t}");
    }

    #[test]
    fn sinking_into_the_rope_is_a_fall_only_where_standing_leaves_it_light() {
        let r = robot();
        let weight = r.weight_n();
        // The robot level, the rope carrying 80 % of its weight from t = 3 s.
        let sunk = |t: f64| FallInputs {
            rope_n: if t > 3.0 { 0.8 * weight } else { 0.0 },
            ..upright()
        };
        let mut w = FallWatch::new(&r);
        // 39 cm: standing puts nothing on the rope.
        w.start(Some(0.0));
        assert!(w.rope_applies());
        let (kind, t) = run(&mut w, 15.0, sunk).expect("a fall");
        assert_eq!(kind, Fall::OnRope);
        assert!((t - (3.0 + r.falls.rope_s)).abs() < 0.02, "at {t}");
        // 47.5 cm: standing already hangs most of the weight on it; no rope check.
        w.start(Some(0.78 * weight));
        assert!(!w.rope_applies());
        assert_eq!(run(&mut w, 15.0, sunk), None);
        // No rope at all.
        w.start(None);
        assert_eq!(run(&mut w, 15.0, sunk), None);
    }

    #[test]
    fn corrections_pinned_on_a_leaning_body_are_a_fall_and_on_an_upright_one_not() {
        let r = robot();
        let leaning = 20f64.to_radians().cos();
        let mut w = FallWatch::new(&r);
        w.start(Some(0.0));
        let moments = run(&mut w, 15.0, |t| FallInputs {
            up_z: leaning,
            corrections_saturated: (t * 10.0).fract() < 0.5,
            ..upright()
        });
        assert_eq!(moments, None, "moments at the bound");
        w.start(Some(0.0));
        let upright_pinned = run(&mut w, 15.0, |_| FallInputs {
            corrections_saturated: true,
            ..upright()
        });
        assert_eq!(
            upright_pinned, None,
            "pinned on an upright body: large gains"
        );
        w.start(Some(0.0));
        let (kind, t) = run(&mut w, 15.0, |t| FallInputs {
            up_z: leaning,
            corrections_saturated: t > 5.0,
            ..upright()
        })
        .expect("a fall");
        assert_eq!(kind, Fall::Saturated);
        assert!((t - (5.0 + r.falls.saturated_s)).abs() < 0.02, "at {t}");
    }

    #[test]
    fn nan_readings_are_no_fall() {
        let mut w = FallWatch::new(&robot());
        w.start(Some(0.0));
        let fall = run(&mut w, 5.0, |_| FallInputs {
            up_z: f64::NAN,
            rope_n: f64::NAN,
            corrections_saturated: false,
        });
        assert_eq!(fall, None);
    }
}
