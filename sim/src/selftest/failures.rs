//! Self-tests where failure happens (issue 23, item 4): at the final support (32.5 cm), the
//! robot made to fail on purpose, and what the rope and the ground truth do then. The scripts
//! are public so that the controller's fall watch can be run over the very sensor frames they
//! produce (`rt-controller/tests/scripted_falls.rs`): its detection time against the truth's.
//!
//! - **Nose-dive**: standing, servos powered, the front knees are commanded to fold fully (their
//!   servos drive at stall torque towards the stop): the front drops onto its knees.
//! - **Roll**: standing, servos powered, hands turn the body about its long axis to 90° (on its
//!   side), let go, and the servos hold the standing pose.
//! - **Turned over**: limp, hands turn the body over to 175°, let go: does it right itself, or is
//!   there an inverted equilibrium on the rope?

use serde::Serialize;
use slimdog_config::{Joint, RobotConfig};
use slimdog_protocol::wire::Frame;
use slimdog_robot::{Geometry, ServoMap, joint_at};

use super::{Driver, Heights};
use crate::device::DeviceError;
use crate::model::World;
use crate::physics::{Physics, Probes};

/// How fast the hands turn the body, rad/s (a quarter turn in a second: a deliberate push
/// over, not a throw).
pub const TURN_RATE_RAD_S: f64 = std::f64::consts::FRAC_PI_2;

/// The most torque the hands apply, N·m: about 25 N at each end of the 0.485 m body, a firm
/// two-handed twist.
pub const TURN_TORQUE_MAX_NM: f64 = 12.0;

/// The grip's natural frequency, Hz, and the roll inertia it is tuned for, kg·m² (the body
/// and its legs about the long axis, about 0.02 kg·m²): critically damped.
const GRIP_HZ: f64 = 3.0;
const GRIP_INERTIA_KG_M2: f64 = 0.02;

/// Standing before a script starts, s.
const SETTLE_S: f64 = 1.0;

/// Which failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Script {
    /// Front knees folded at stall torque, 10 s.
    NoseDive,
    /// Turned to 90° of roll, servos holding the stance, then 5 s.
    Roll,
    /// Limp, turned over to 175°, then 10 s.
    TurnedOver,
}

impl Script {
    /// Every script.
    pub const ALL: [Script; 3] = [Script::NoseDive, Script::Roll, Script::TurnedOver];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Script::NoseDive => "nose-dive",
            Script::Roll => "roll",
            Script::TurnedOver => "turned-over",
        }
    }

    /// The target roll of the hands, rad (None: no hands).
    fn roll_target_rad(self) -> Option<f64> {
        match self {
            Script::NoseDive => None,
            Script::Roll => Some(std::f64::consts::FRAC_PI_2),
            Script::TurnedOver => Some(175f64.to_radians()),
        }
    }

    /// Seconds after the hands let go (or the fold is commanded).
    fn after_s(self) -> f64 {
        match self {
            Script::Roll => 5.0,
            Script::NoseDive | Script::TurnedOver => 10.0,
        }
    }
}

/// One control period of a script, as its observers see it.
#[derive(Debug)]
pub struct Period<'a, P = World> {
    /// Seconds since the failure began (the fold commanded, the hands took hold).
    pub t_s: f64,
    /// The world after the period.
    pub world: &'a P,
    /// The device's answer to the period's command (its sensor frame).
    pub answer: Option<Frame>,
    /// Whether the hands were on the body.
    pub held: bool,
}

/// The body's roll about its own long axis, rad, over the full circle: the angle of its y axis
/// above the horizon against its z axis' (`atan2`).
pub fn roll_rad<P: Physics>(world: &P) -> f64 {
    let [x, y, z, w] = world.body_state().orientation_xyzw;
    // World z of the body's y and z axes.
    let yz = 2.0 * (y * z + w * x);
    let zz = 1.0 - 2.0 * (x * x + y * y);
    yz.atan2(zz)
}

/// Run `script` on `robot` at the final support on rapier, calling `each` after every control
/// period from the failure's start.
pub fn run_script(
    robot: &RobotConfig,
    seed: u64,
    script: Script,
    each: &mut dyn FnMut(&Period<'_>),
) -> Result<(), DeviceError> {
    run_script_on::<World>(robot, seed, script, each)
}

/// Run `script` on `robot` at the final support on the engine `P`, calling `each` after every
/// control period from the failure's start.
pub fn run_script_on<P: Probes>(
    robot: &RobotConfig,
    seed: u64,
    script: Script,
    each: &mut dyn FnMut(&Period<'_, P>),
) -> Result<(), DeviceError> {
    let period = robot.controller.period_s();
    let geometry = Geometry::new(robot);
    let map = ServoMap::new(robot)?;
    let stand_q = geometry.standing_pose(robot.controller.stance_height_m);
    let stand = map.pulses_for(&stand_q);
    let final_support = Heights::shipped(robot)?.final_m();
    let powered = script != Script::TurnedOver;
    let mut d = Driver::<P>::on(robot, seed)?;
    d.setup(Some(final_support), powered)?;
    d.run(stand, SETTLE_S, period, &mut |_, _| {})?;

    let pulses = match script {
        Script::NoseDive => {
            // The front knees (FL, FR) to the stop on the side they bend standing.
            let mut q = stand_q;
            for leg in [0usize, 1] {
                let j = joint_at(leg, Joint::Knee.index());
                let cal = &map.joints[j];
                q[j] = if stand_q[j] >= 0.0 {
                    cal.max_rad
                } else {
                    cal.min_rad
                };
            }
            map.pulses_for(&q)
        }
        Script::Roll | Script::TurnedOver => stand,
    };
    let omega = std::f64::consts::TAU * GRIP_HZ;
    let (k, c) = (
        GRIP_INERTIA_KG_M2 * omega * omega,
        2.0 * GRIP_INERTIA_KG_M2 * omega,
    );
    let mut released_at: Option<f64> = if script.roll_target_rad().is_none() {
        Some(0.0)
    } else {
        None
    };
    let mut periods = 0u64;
    loop {
        let t = periods as f64 * period;
        if let Some(r) = released_at
            && t >= r + script.after_s()
        {
            break;
        }
        let mut held = false;
        if let (Some(goal), None) = (script.roll_target_rad(), released_at) {
            let w = d.device.world();
            let roll = roll_rad(w);
            let target = (TURN_RATE_RAD_S * t).min(goal);
            // Let go once there (or after twice the time it should take).
            if roll >= goal - 0.02 || t > 2.0 * goal / TURN_RATE_RAD_S + 2.0 {
                released_at = Some(t);
            } else {
                let rate = w.body_state().angular_velocity[0];
                let torque = (k * (target - roll) + c * (TURN_RATE_RAD_S - rate))
                    .clamp(-TURN_TORQUE_MAX_NM, TURN_TORQUE_MAX_NM);
                d.device.world_mut().twist_body([torque, 0.0, 0.0]);
                held = true;
            }
        }
        let answer = d.command(pulses)?;
        periods += 1;
        each(&Period {
            t_s: t,
            world: d.device.world(),
            answer,
            held,
        });
    }
    Ok(())
}

/// The figures of the failure self-tests (flattened into `slimdog-sim selftest --json`).
#[derive(Debug, Clone, Serialize)]
pub struct FailureTests {
    /// Nose-dive: how deep any rope line ran inside a part of the robot, mm.
    pub nose_dive_line_penetration_mm: f64,
    /// Nose-dive: the lowest world z of the body's up axis.
    pub nose_dive_up_z_min: f64,
    /// Nose-dive: when the ground truth calls the robot fallen (tilted past `[wear]
    /// fall_tilt_deg` or any part but the feet on the floor), s after the fold (None: never).
    pub nose_dive_truth_fall_s: Option<f64>,
    /// Roll: how deep any rope line ran inside a part of the robot, mm (the line over the
    /// body's top edge).
    pub roll_line_penetration_mm: f64,
    /// Roll: the roll the hands reached, degrees.
    pub roll_reached_deg: f64,
    /// Roll: the world z of the up axis 5 s after the hands let go.
    pub roll_up_z_after: f64,
    /// Turned over: how deep any rope line ran inside a part of the robot, mm.
    pub turned_over_line_penetration_mm: f64,
    /// Turned over: the roll the hands reached, degrees.
    pub turned_over_reached_deg: f64,
    /// Turned over: the world z of the up axis 10 s after the hands let go.
    pub turned_over_up_z_after: f64,
    /// Turned over: the body's centre height then, m.
    pub turned_over_body_height_m: f64,
    /// Whether the limp robot stayed upside down (up axis below the horizon 10 s after it was
    /// let go): an inverted equilibrium on the rope exists.
    pub inverted_equilibrium: bool,
}

/// Run the three scripts on the engine `P`.
pub fn run<P: Probes>(robot: &RobotConfig, seed: u64) -> Result<FailureTests, DeviceError> {
    let fall_up_z = robot.wear.fall_up_z();
    let mut pen = [0.0f64; 3];
    let mut reached = [f64::NEG_INFINITY; 3];
    let mut up_min = f64::INFINITY;
    let mut truth_fall: Option<f64> = None;
    let mut last = [(0.0f64, 0.0f64); 3];
    for (i, script) in Script::ALL.into_iter().enumerate() {
        run_script_on::<P>(robot, seed, script, &mut |p| {
            let w = p.world;
            pen[i] = pen[i].max(w.rope_line_penetration_m());
            reached[i] = reached[i].max(roll_rad(w).to_degrees());
            let up = super::up_z(w);
            if script == Script::NoseDive {
                up_min = up_min.min(up);
                if truth_fall.is_none() && (up < fall_up_z || w.body_or_link_on_ground()) {
                    truth_fall = Some(p.t_s);
                }
            }
            last[i] = (up, w.body_state().position[2]);
        })?;
    }
    Ok(FailureTests {
        nose_dive_line_penetration_mm: pen[0] * 1000.0,
        nose_dive_up_z_min: up_min,
        nose_dive_truth_fall_s: truth_fall,
        roll_line_penetration_mm: pen[1] * 1000.0,
        roll_reached_deg: reached[1],
        roll_up_z_after: last[1].0,
        turned_over_line_penetration_mm: pen[2] * 1000.0,
        turned_over_reached_deg: reached[2],
        turned_over_up_z_after: last[2].0,
        turned_over_body_height_m: last[2].1,
        inverted_equilibrium: last[2].0 < 0.0,
    })
}
