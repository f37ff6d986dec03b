//! The operator's hands on the calibration bench (`slimdog-sim --operator-stdin`), what
//! `slimdog calibrate` asks a person to do with a real robot: hold it level in the air with its
//! legs hanging free (`hold`, `release`), and hang a known mass on the gauge's hook (`hang KG`).
//! The grip is a spring-damper on the body towards a level pose at `bench.hold_height_m`,
//! critically damped at `bench.hold_natural_hz`, carrying the robot's weight: a leg that moves
//! pushes the body by a millimetre, as a firm hand's would.

use slimdog_config::{BenchConfig, GRAVITY_M_S2};

/// One thing the operator does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OperatorAction {
    /// Hold the body level in the air, the legs free.
    Hold,
    /// Let go of it.
    Release,
    /// Hang this mass on the gauge's hook, kg (0: take it off).
    Hang(f64),
}

impl OperatorAction {
    /// Read one line of the operator's input: `hold`, `release`, `hang KG`.
    pub fn parse(line: &str) -> Result<Self, String> {
        let mut words = line.split_whitespace();
        let what = words.next().unwrap_or_default();
        let action = match what {
            "hold" => Self::Hold,
            "release" => Self::Release,
            "hang" => {
                let kg: f64 = words
                    .next()
                    .ok_or("hang: give the mass in kg (hang 2.0; hang 0 takes it off)")?
                    .parse()
                    .map_err(|e| format!("hang: the mass is not a number ({e})"))?;
                if !(kg.is_finite() && (0.0..=50.0).contains(&kg)) {
                    return Err(format!("hang: {kg} kg is not between 0 and 50 kg"));
                }
                Self::Hang(kg)
            }
            _ => {
                return Err(format!(
                    "{what:?} is not an operator action: hold, release or hang KG"
                ));
            }
        };
        match words.next() {
            Some(extra) => Err(format!("{what}: {extra:?} is one word too many")),
            None => Ok(action),
        }
    }
}

/// The grip: where it holds the body and how firmly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// When it took hold, s.
    start_s: f64,
    /// Where the body's centre was then, m.
    from_m: [f64; 3],
    /// The height it lifts the centre to, m.
    height_m: f64,
    /// How long the lift takes, s.
    rise_s: f64,
    /// The body's heading then, rad (kept; roll and pitch are brought to 0).
    yaw_rad: f64,
    /// The robot's mass, kg.
    mass_kg: f64,
    /// Natural angular frequency, rad/s.
    omega: f64,
    /// Moment of inertia the angular grip is tuned for, kg·m².
    inertia_kg_m2: f64,
}

impl Hold {
    /// Take hold now (`t_s`) of a body at `position_m` with heading `yaw_rad`, of a robot of
    /// `mass_kg` whose body is `length_m` by `width_m`.
    pub fn new(
        bench: &BenchConfig,
        t_s: f64,
        position_m: [f64; 3],
        yaw_rad: f64,
        mass_kg: f64,
        length_m: f64,
        width_m: f64,
    ) -> Self {
        Self {
            start_s: t_s,
            from_m: position_m,
            height_m: bench.hold_height_m,
            rise_s: bench.hold_rise_s,
            yaw_rad,
            mass_kg,
            omega: 2.0 * std::f64::consts::PI * bench.hold_natural_hz,
            // The whole robot's mass spread over the body's plan (a plate's yaw inertia); the
            // legs add to roll and pitch, which only makes the grip there more damped.
            inertia_kg_m2: mass_kg * (length_m * length_m + width_m * width_m) / 12.0,
        }
    }

    /// The heading kept, rad.
    pub fn yaw_rad(&self) -> f64 {
        self.yaw_rad
    }

    /// Where the grip wants the body's centre at `t_s`, m.
    pub fn target_m(&self, t_s: f64) -> [f64; 3] {
        let a = if self.rise_s > 0.0 {
            ((t_s - self.start_s) / self.rise_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let [x, y, z] = self.from_m;
        [x, y, z + a * (self.height_m - z)]
    }

    /// The force (world, N, at the centre of mass) and torque (world, N·m) of the grip on a
    /// body at `position_m` moving at `velocity_m_s`, its attitude `error_rad` (the rotation
    /// vector that takes it to the held attitude, world) and turning at `omega_rad_s`.
    pub fn wrench(
        &self,
        t_s: f64,
        position_m: [f64; 3],
        velocity_m_s: [f64; 3],
        error_rad: [f64; 3],
        omega_rad_s: [f64; 3],
    ) -> ([f64; 3], [f64; 3]) {
        let target = self.target_m(t_s);
        let (k, c) = (
            self.mass_kg * self.omega * self.omega,
            2.0 * self.mass_kg * self.omega,
        );
        let (kr, cr) = (
            self.inertia_kg_m2 * self.omega * self.omega,
            2.0 * self.inertia_kg_m2 * self.omega,
        );
        let mut force = [0.0; 3];
        let mut torque = [0.0; 3];
        for i in 0..3 {
            force[i] = k * (target[i] - position_m[i]) - c * velocity_m_s[i];
            torque[i] = kr * error_rad[i] - cr * omega_rad_s[i];
        }
        force[2] += self.mass_kg * GRAVITY_M_S2;
        (force, torque)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bench() -> BenchConfig {
        slimdog_config::RobotConfig::embedded_default()
            .expect("the shipped robot")
            .bench
    }

    #[test]
    fn actions_parse_and_bad_ones_are_named() {
        assert_eq!(OperatorAction::parse("hold"), Ok(OperatorAction::Hold));
        assert_eq!(
            OperatorAction::parse(" release "),
            Ok(OperatorAction::Release)
        );
        assert_eq!(
            OperatorAction::parse("hang 2.5"),
            Ok(OperatorAction::Hang(2.5))
        );
        assert!(OperatorAction::parse("hang").unwrap_err().contains("kg"));
        assert!(OperatorAction::parse("hang -1").unwrap_err().contains("-1"));
        assert!(
            OperatorAction::parse("hang x")
                .unwrap_err()
                .contains("number")
        );
        assert!(
            OperatorAction::parse("jump")
                .unwrap_err()
                .contains("\"jump\"")
        );
        assert!(
            OperatorAction::parse("hold on")
                .unwrap_err()
                .contains("\"on\"")
        );
    }

    #[test]
    fn the_grip_lifts_over_its_rise_and_carries_the_weight_at_rest() {
        let b = bench();
        let h = Hold::new(&b, 10.0, [0.1, 0.0, 0.3], 0.2, 2.1, 0.485, 0.42);
        assert_eq!(h.target_m(10.0), [0.1, 0.0, 0.3]);
        let mid = h.target_m(10.0 + b.hold_rise_s / 2.0);
        assert!((mid[2] - (0.3 + b.hold_height_m) / 2.0).abs() < 1e-12);
        assert_eq!(h.target_m(100.0)[2], b.hold_height_m);
        // At the target, at rest, level: the grip carries the weight and nothing else.
        let (f, t) = h.wrench(100.0, h.target_m(100.0), [0.0; 3], [0.0; 3], [0.0; 3]);
        assert!((f[2] - 2.1 * GRAVITY_M_S2).abs() < 1e-9);
        assert_eq!([f[0], f[1]], [0.0, 0.0]);
        assert_eq!(t, [0.0; 3]);
        // 1 mm low: the spring adds mass x omega^2 x 1 mm.
        let omega = 2.0 * std::f64::consts::PI * b.hold_natural_hz;
        let mut p = h.target_m(100.0);
        p[2] -= 0.001;
        let (f, _) = h.wrench(100.0, p, [0.0; 3], [0.0; 3], [0.0; 3]);
        assert!((f[2] - 2.1 * GRAVITY_M_S2 - 2.1 * omega * omega * 0.001).abs() < 1e-9);
    }
}
