//! `[sim]` and `[wear]`: the physics simulation and the wear ledger's thresholds.

use serde::{Deserialize, Serialize};

/// The physics simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Physics time step, s.
    pub physics_dt_s: f64,
    /// Solver iterations (rapier's substeps) per step.
    pub solver_iterations: u32,
    /// Projected Gauss-Seidel iterations inside each solver iteration.
    pub internal_pgs_iterations: u32,
    /// Coulomb friction coefficient between the rubber feet and the ground.
    pub ground_friction: f64,
    /// Coulomb friction coefficient between any other part (carbon, ABS, servo cases) and the
    /// ground or another part.
    pub link_friction: f64,
    /// Restitution of every contact (0: no bounce).
    pub restitution: f64,
    /// MuJoCo's contact time constant (the first number of every geom's `solref`, critically
    /// damped), s: how soft its contacts are; at least two physics steps (MuJoCo's stability
    /// rule). rapier's contacts are rigid and do not read it.
    pub mujoco_contact_time_s: f64,
    /// The device goes limp when no command has arrived for this long, ms.
    pub watchdog_ms: f64,
}

/// The thresholds of the wear ledger (what counts as a fall, an impact, a joint-limit hit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WearConfig {
    /// The body counts as fallen when its up axis is tilted more than this from the vertical,
    /// degrees (or when any part but the feet touches the ground).
    pub fall_tilt_deg: f64,
    /// A fall is over once the robot has not been fallen for this long, s (a robot rocking on
    /// its side is one fall).
    pub fall_recovery_s: f64,
    /// A foot impact: the ground's vertical force on the feet above the quasi-static load
    /// (weight minus the rope's pull) by more than this, N.
    pub impact_threshold_n: f64,
    /// A joint-limit hit: a joint entering this band of a mechanical stop, rad.
    pub joint_limit_band_rad: f64,
}

impl WearConfig {
    /// The world z of the up axis below which the body counts as fallen: cos(fall_tilt_deg).
    pub fn fall_up_z(&self) -> f64 {
        self.fall_tilt_deg.to_radians().cos()
    }
}
