//! The robot file as an MJCF model for MuJoCo (`slimdog-sim mjcf`): the same bodies, masses,
//! inertias, joints, servo figures, contacts and rig as the rapier world of `crate::model`,
//! written for anyone to open in MuJoCo's own viewer or tools, and for a second engine to be
//! checked against the first.
//!
//! What it is, element by element (the numbers all from the robot file, none here):
//! - the body a box with a free joint, the four legs each a hip bracket, an upper and a lower
//!   leg as capsules on hinge joints (hip roll about x, hip pitch and knee about y) with the
//!   calibrated ranges, each joint with the servo's reflected rotor inertia (`armature`), its
//!   gear train's dry friction (`frictionloss`) and its limp drag (`damping`; a powered servo's
//!   back-EMF is the servo model's, set by the engine that drives it), the foot a sphere;
//! - contacts as in rapier: the ground meets everything, a leg's own links never meet each
//!   other, the hip brackets not the body; each part's own friction (the parts outrank the
//!   ground, whose friction is the largest);
//! - a position servo on every joint (`kp` the servo model's gain, its force limited to the
//!   stall torque), so that the model stands up in MuJoCo's viewer; the dead band, the
//!   torque-speed line and the 50 Hz latch are the servo model's and not in the file (or, for
//!   an engine that runs the servo model itself, a torque motor on every joint:
//!   [`Drive::TorqueMotors`]);
//! - the rope lines as spatial tendons from the hook to each eyelet that pull only when taut
//!   (a spring with a dead band: `springlength="0 rest"`, the rest length the line's length
//!   with the body level, its bottom at the support height), wrapping the body's long sides and
//!   ends (half-round cylinders of the frame's thickness) where the straight line would pass
//!   through it; a sliding rope is one tendon through a pulley, its lines in series (stiffness
//!   and damping over the number of lines, as in the rapier rig).
//!
//! Where it differs from the rapier world (said here, not hidden): MuJoCo's tendon damping
//! acts slack too (rapier's only while taut; 1.25 N·s/m, a few tenths of a newton at a
//! trot's speeds); the lines wrap the body's rounded sides but not the legs' brackets, and each
//! line one side only (a spatial tendon wraps one geom between two sites), so a robot rolled
//! onto its side has a line through the frame where rapier's wraps two edges (measured by the
//! self-test: 30 mm); contacts are MuJoCo's soft ones, every geom's `solref` time constant
//! `sim.mujoco_contact_time_s` (in the self-test's trot its deepest link sinks 8.9 mm into the
//! floor and its deepest foot 0.4 mm; rapier's under 1 mm).

use std::fmt::Write;

use slimdog_config::{Joint, Leg, RobotConfig};
use slimdog_robot::{Geometry, ServoMap, ServoMapError, joint_at};

/// Why the model could not be written.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    /// The servo calibration is incomplete.
    #[error("slimdog-sim mjcf: {0}")]
    ServoMap(#[from] ServoMapError),
}

/// The support height written into the file when none is asked for: no rope (the lines'
/// dead band longer than any line can be).
pub(crate) const NO_SUPPORT_REST_M: f64 = 1.0e3;

/// A number as MJCF takes it (fixed digits: the same robot file gives the same text).
fn n(x: f64) -> String {
    let s = format!("{x:.6}");
    if s == "-0.000000" {
        "0.000000".to_string()
    } else {
        s
    }
}

fn v(x: [f64; 3]) -> String {
    format!("{} {} {}", n(x[0]), n(x[1]), n(x[2]))
}

/// The joint's name in the file: `FL_hip_roll`, ...
pub fn joint_name(leg: usize, joint: usize) -> String {
    format!("{:?}_{}", Leg::ALL[leg], Joint::ALL[joint].name())
}

/// Contact bits: the ground, the body, then one per leg.
const GROUND_BIT: u32 = 1;
const BODY_BIT: u32 = 2;
fn leg_bit(leg: usize) -> u32 {
    4 << leg
}
fn all_legs() -> u32 {
    (0..4).fold(0, |m, l| m | leg_bit(l))
}

/// What drives the joints in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drive {
    /// Position servos (`kp` the servo model's gain, force limited to the stall torque; the
    /// control is the target angle, rad): the model stands in MuJoCo's own viewer.
    PositionServos,
    /// Torque motors (the control is the joint torque, N·m, within the stall torque): for an
    /// engine that runs the servo model itself (`crate::mujoco`).
    TorqueMotors,
}

/// The robot and its rig as MJCF, with the rope at `support_m` (the body's bottom height at
/// which the lines go taut; None: no rope), its joints driven by `drive`, standing in its
/// configured pose (the keyframe `stand`).
pub fn mjcf(
    robot: &RobotConfig,
    support_m: Option<f64>,
    drive: Drive,
) -> Result<String, MjcfError> {
    let servo_map = ServoMap::new(robot)?;
    let geometry = Geometry::new(robot);
    let stance = robot.controller.stance_height_m;
    let q0 = geometry.standing_pose(stance);
    let mut out = String::new();
    let sim = &robot.sim;
    let model = &robot.servo_model;
    // (Writing into a String cannot fail.)
    let _ = writeln!(out, "<mujoco model=\"slimdog\">");
    let _ = writeln!(
        out,
        "  <!-- written by slimdog-sim mjcf from the robot description; see sim/src/mjcf.rs -->"
    );
    let _ = writeln!(out, "  <compiler angle=\"radian\" autolimits=\"true\"/>");
    let _ = writeln!(
        out,
        "  <option timestep=\"{}\" gravity=\"0 0 {}\" integrator=\"implicitfast\"/>",
        n(sim.physics_dt_s),
        n(-slimdog_config::GRAVITY_M_S2)
    );
    // Every contact as stiff as the time step allows (config: sim.mujoco_contact_time_s).
    let _ = writeln!(
        out,
        "  <default>\n    <geom solref=\"{} 1\"/>\n  </default>",
        n(sim.mujoco_contact_time_s)
    );
    let _ = writeln!(out, "  <worldbody>");
    let _ = writeln!(
        out,
        "    <geom name=\"ground\" type=\"plane\" size=\"20 20 0.1\" friction=\"{} 0.005 0.0001\" contype=\"{GROUND_BIT}\" conaffinity=\"{}\"/>",
        n(sim.ground_friction.max(sim.link_friction)),
        BODY_BIT | all_legs()
    );
    for (i, (_, line)) in robot.rig.lines().enumerate() {
        let _ = writeln!(
            out,
            "    <site name=\"anchor{i}\" pos=\"{}\" size=\"0.01\"/>",
            v(robot.rig.anchor_world_m(line))
        );
    }
    write_body(&mut out, robot, &geometry, &servo_map);
    let _ = writeln!(out, "  </worldbody>");
    let _ = writeln!(out, "  <contact>");
    for leg in Leg::ALL {
        let _ = writeln!(out, "    <exclude body1=\"body\" body2=\"{leg:?}_hip\"/>");
    }
    let _ = writeln!(out, "  </contact>");
    write_tendons(&mut out, robot, support_m);
    let _ = writeln!(out, "  <actuator>");
    for leg in 0..4 {
        for k in 0..3 {
            let cal = &servo_map.joints[joint_at(leg, k)];
            let stall = model.stall_torque_nm;
            let _ = match drive {
                Drive::PositionServos => writeln!(
                    out,
                    "    <position name=\"{0}\" joint=\"{0}\" kp=\"{1}\" ctrlrange=\"{2} {3}\" forcerange=\"{4} {5}\"/>",
                    joint_name(leg, k),
                    n(model.position_gain_nm_per_rad),
                    n(cal.min_rad),
                    n(cal.max_rad),
                    n(-stall),
                    n(stall)
                ),
                Drive::TorqueMotors => writeln!(
                    out,
                    "    <motor name=\"{0}\" joint=\"{0}\" gear=\"1\" ctrlrange=\"{1} {2}\"/>",
                    joint_name(leg, k),
                    n(-stall),
                    n(stall)
                ),
            };
        }
    }
    let _ = writeln!(out, "  </actuator>");
    let mut qpos = format!("0 0 {} 1 0 0 0", n(stance));
    let mut ctrl = String::new();
    for q in q0 {
        let _ = write!(qpos, " {}", n(q));
        let c = match drive {
            Drive::PositionServos => q,
            Drive::TorqueMotors => 0.0,
        };
        let _ = write!(ctrl, "{} ", n(c));
    }
    // What the file's elements cannot say, for an engine that drives the servos as the servo
    // model does: a powered servo's back-EMF as joint damping, N·m·s/rad.
    let _ = writeln!(out, "  <custom>");
    let _ = writeln!(
        out,
        "    <numeric name=\"servo_powered_damping\" data=\"{}\"/>",
        n(model.stall_torque_nm / model.no_load_speed_rad_s)
    );
    let _ = writeln!(out, "  </custom>");
    let _ = writeln!(out, "  <keyframe>");
    let _ = writeln!(
        out,
        "    <key name=\"stand\" qpos=\"{qpos}\" ctrl=\"{}\"/>",
        ctrl.trim_end()
    );
    let _ = writeln!(out, "  </keyframe>");
    let _ = writeln!(out, "</mujoco>");
    Ok(out)
}

/// The body with its free joint, its wrapping sides, the eyelets and the four legs.
fn write_body(out: &mut String, robot: &RobotConfig, geometry: &Geometry, servo_map: &ServoMap) {
    let r = &robot.robot;
    let g = &robot.geometry;
    let size = [r.body_length_m, 2.0 * g.hip_y_m, r.body_thickness_m];
    let half = size.map(|s| s / 2.0);
    let [a, b, c] = size;
    let m = r.body_mass_kg;
    let inertia = [
        m * (b * b + c * c) / 12.0,
        m * (a * a + c * c) / 12.0,
        m * (a * a + b * b) / 12.0,
    ];
    // The model's zero pose has the legs straight down: the body as high as that puts the feet
    // on the ground (the keyframe `stand` is the configured stance).
    let straight = g.upper_leg_m + g.lower_leg_m + g.foot_radius_m;
    let _ = writeln!(out, "    <body name=\"body\" pos=\"0 0 {}\">", n(straight));
    let _ = writeln!(out, "      <freejoint name=\"root\"/>");
    let _ = writeln!(
        out,
        "      <inertial pos=\"0 0 0\" mass=\"{}\" diaginertia=\"{}\"/>",
        n(m),
        v(inertia)
    );
    let _ = writeln!(
        out,
        "      <geom name=\"frame\" type=\"box\" size=\"{}\" friction=\"{} 0.005 0.0001\" priority=\"1\" contype=\"{BODY_BIT}\" conaffinity=\"{}\"/>",
        v(half),
        n(robot.sim.link_friction),
        GROUND_BIT | all_legs()
    );
    // What the lines wrap: the frame's long sides and its ends as half-round cylinders of its
    // thickness (no contact, no mass), and a side site outside each, so a line goes round the
    // outside.
    let rad = half[2];
    for (name, centre, axis_half, out_dir) in [
        (
            "side_left",
            [0.0, half[1] - rad, 0.0],
            [half[0], 0.0, 0.0],
            [0.0, 1.0, 0.0],
        ),
        (
            "side_right",
            [0.0, -(half[1] - rad), 0.0],
            [half[0], 0.0, 0.0],
            [0.0, -1.0, 0.0],
        ),
        (
            "end_front",
            [half[0] - rad, 0.0, 0.0],
            [0.0, half[1], 0.0],
            [1.0, 0.0, 0.0],
        ),
        (
            "end_back",
            [-(half[0] - rad), 0.0, 0.0],
            [0.0, half[1], 0.0],
            [-1.0, 0.0, 0.0],
        ),
    ] {
        let from = [0, 1, 2].map(|i| centre[i] - axis_half[i]);
        let to = [0, 1, 2].map(|i| centre[i] + axis_half[i]);
        let _ = writeln!(
            out,
            "      <geom name=\"{name}\" type=\"cylinder\" fromto=\"{} {}\" size=\"{}\" contype=\"0\" conaffinity=\"0\" group=\"3\" rgba=\"0.5 0.5 0.5 0.2\"/>",
            v(from),
            v(to),
            n(rad)
        );
        let side = [0, 1, 2].map(|i| centre[i] + out_dir[i] * 2.0 * rad + [0.0, 0.0, rad][i]);
        let _ = writeln!(
            out,
            "      <site name=\"{name}_out\" pos=\"{}\" size=\"0.005\" group=\"3\"/>",
            v(side)
        );
    }
    for (i, (_, line)) in robot.rig.lines().enumerate() {
        let _ = writeln!(
            out,
            "      <site name=\"eyelet{i}\" pos=\"{}\" size=\"0.008\"/>",
            v(line.attach_m)
        );
    }
    for leg in 0..4 {
        write_leg(out, robot, geometry, servo_map, leg);
    }
    let _ = writeln!(out, "    </body>");
}

/// One leg: hip bracket, upper leg, lower leg and foot, nested on their joints.
fn write_leg(
    out: &mut String,
    robot: &RobotConfig,
    geometry: &Geometry,
    servo_map: &ServoMap,
    leg: usize,
) {
    let g = &robot.geometry;
    let model = &robot.servo_model;
    let s = geometry.side[leg];
    let name = format!("{:?}", Leg::ALL[leg]);
    let masses = [g.hip_mass_kg, g.upper_leg_mass_kg, g.lower_leg_mass_kg];
    let lengths = [g.hip_offset_m, g.upper_leg_m, g.lower_leg_m];
    let radii = [g.link_radius_m, g.link_radius_m, g.shank_radius_m];
    let coms = [
        [0.0, s * g.hip_offset_m / 2.0, 0.0],
        [0.0, 0.0, -g.upper_leg_m * g.upper_leg_com_ratio],
        [0.0, 0.0, -g.lower_leg_m * g.lower_leg_com_ratio],
    ];
    let ends = [
        [0.0, s * g.hip_offset_m, 0.0],
        [0.0, 0.0, -g.upper_leg_m],
        [0.0, 0.0, -g.lower_leg_m],
    ];
    let origins = [geometry.hip[leg], ends[0], ends[1]];
    let axes = ["1 0 0", "0 1 0", "0 1 0"];
    let parts = ["hip", "thigh", "shank"];
    let others = all_legs() & !leg_bit(leg);
    for k in 0..3 {
        let indent = "  ".repeat(3 + k);
        let cal = &servo_map.joints[joint_at(leg, k)];
        // Solid cylinders of the link's radius along the link.
        let (mass, rad, len) = (masses[k], radii[k], lengths[k]);
        let across = mass * (3.0 * rad * rad + len * len) / 12.0;
        let along = mass * rad * rad / 2.0;
        let inertia = if k == 0 {
            [across, along, across]
        } else {
            [across, across, along]
        };
        let body_name = if k == 0 {
            format!("{name}_hip")
        } else {
            format!("{name}_{}", parts[k])
        };
        let _ = writeln!(
            out,
            "{indent}<body name=\"{body_name}\" pos=\"{}\">",
            v(origins[k])
        );
        let _ = writeln!(
            out,
            "{indent}  <joint name=\"{}\" type=\"hinge\" axis=\"{}\" range=\"{} {}\" armature=\"{}\" frictionloss=\"{}\" damping=\"{}\"/>",
            joint_name(leg, k),
            axes[k],
            n(cal.min_rad),
            n(cal.max_rad),
            n(model.armature_kg_m2),
            n(model.friction_nm),
            n(model.limp_damping_nm_s_per_rad)
        );
        let _ = writeln!(
            out,
            "{indent}  <inertial pos=\"{}\" mass=\"{}\" diaginertia=\"{}\"/>",
            v(coms[k]),
            n(mass),
            v(inertia)
        );
        // The hip bracket meets the ground and the other legs; the upper and lower legs also
        // the body.
        let affinity = if k == 0 {
            GROUND_BIT | others
        } else {
            GROUND_BIT | BODY_BIT | others
        };
        let _ = writeln!(
            out,
            "{indent}  <geom name=\"{body_name}\" type=\"capsule\" fromto=\"0 0 0 {}\" size=\"{}\" friction=\"{} 0.005 0.0001\" priority=\"1\" contype=\"{}\" conaffinity=\"{affinity}\"/>",
            v(ends[k]),
            n(rad),
            n(robot.sim.link_friction),
            leg_bit(leg)
        );
        if k == 2 {
            let _ = writeln!(
                out,
                "{indent}  <geom name=\"{name}_foot\" type=\"sphere\" pos=\"{}\" size=\"{}\" friction=\"{} 0.005 0.0001\" priority=\"1\" contype=\"{}\" conaffinity=\"{}\"/>",
                v(ends[2]),
                n(g.foot_radius_m),
                n(robot.sim.ground_friction),
                leg_bit(leg),
                GROUND_BIT | BODY_BIT | others
            );
        }
    }
    for k in (0..3).rev() {
        let _ = writeln!(out, "{}</body>", "  ".repeat(3 + k));
    }
}

/// The wrapping side of the frame a line from `attach` (body frame) runs past, if it is outside
/// the frame's plan; None for an eyelet under the plan (a line through a hole in the frame).
pub(crate) fn wrap_side(robot: &RobotConfig, attach: [f64; 3]) -> Option<&'static str> {
    let half_x = robot.robot.body_length_m / 2.0;
    let half_y = robot.geometry.hip_y_m;
    let out_x = attach[0].abs() - half_x;
    let out_y = attach[1].abs() - half_y;
    if out_x < 0.0 && out_y < 0.0 {
        return None;
    }
    Some(if out_y >= out_x {
        if attach[1] > 0.0 {
            "side_left"
        } else {
            "side_right"
        }
    } else if attach[0] > 0.0 {
        "end_front"
    } else {
        "end_back"
    })
}

/// The length of a line from its anchor to its eyelet with the body level at the rig's centre,
/// its bottom at `support_m`: its rest length (straight: the shipped rigs' lines clear the
/// level frame).
pub(crate) fn rest_length_m(
    robot: &RobotConfig,
    anchor: [f64; 3],
    attach: [f64; 3],
    support_m: f64,
) -> f64 {
    let centre_z = support_m + robot.robot.body_thickness_m / 2.0;
    let eyelet = [attach[0], attach[1], centre_z + attach[2]];
    (0..3)
        .map(|i| (anchor[i] - eyelet[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// One line's path: hook, the side it wraps, eyelet.
fn write_path(out: &mut String, robot: &RobotConfig, i: usize, attach: [f64; 3]) {
    let _ = writeln!(out, "      <site site=\"anchor{i}\"/>");
    if let Some(side) = wrap_side(robot, attach) {
        let _ = writeln!(out, "      <geom geom=\"{side}\" sidesite=\"{side}_out\"/>");
    }
    let _ = writeln!(out, "      <site site=\"eyelet{i}\"/>");
}

/// The rope lines as spatial tendons (tied lines one each, a sliding rope one through a
/// pulley).
fn write_tendons(out: &mut String, robot: &RobotConfig, support_m: Option<f64>) {
    let _ = writeln!(out, "  <tendon>");
    let mut i = 0;
    for rope in &robot.rig.ropes {
        let rests: Vec<f64> = rope
            .lines
            .iter()
            .map(|l| match support_m {
                Some(h) => rest_length_m(robot, robot.rig.anchor_world_m(l), l.attach_m, h),
                None => NO_SUPPORT_REST_M,
            })
            .collect();
        if rope.sliding {
            let lines = rope.lines.len() as f64;
            let _ = writeln!(
                out,
                "    <spatial name=\"{}\" stiffness=\"{}\" damping=\"{}\" springlength=\"0 {}\" width=\"0.003\">",
                rope.name,
                n(rope.stiffness_n_per_m / lines),
                n(rope.damping_n_s_per_m / lines),
                n(rests.iter().sum())
            );
            for (k, line) in rope.lines.iter().enumerate() {
                if k > 0 {
                    let _ = writeln!(out, "      <pulley divisor=\"1\"/>");
                }
                write_path(out, robot, i, line.attach_m);
                i += 1;
            }
            let _ = writeln!(out, "    </spatial>");
        } else {
            for (k, line) in rope.lines.iter().enumerate() {
                let _ = writeln!(
                    out,
                    "    <spatial name=\"{}_{k}\" stiffness=\"{}\" damping=\"{}\" springlength=\"0 {}\" width=\"0.003\">",
                    rope.name,
                    n(rope.stiffness_n_per_m),
                    n(rope.damping_n_s_per_m),
                    n(rests[k])
                );
                write_path(out, robot, i, line.attach_m);
                let _ = writeln!(out, "    </spatial>");
                i += 1;
            }
        }
    }
    let _ = writeln!(out, "  </tendon>");
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use slimdog_config::SERVO_COUNT;

    fn shipped() -> RobotConfig {
        RobotConfig::embedded_default().unwrap()
    }

    #[test]
    fn the_model_has_every_joint_with_its_calibrated_range_and_one_tendon_a_line() {
        let robot = shipped();
        let text = mjcf(&robot, Some(0.39), Drive::PositionServos).unwrap();
        let map = ServoMap::new(&robot).unwrap();
        for leg in 0..4 {
            for k in 0..3 {
                let cal = &map.joints[joint_at(leg, k)];
                let joint = format!(
                    "<joint name=\"{}\" type=\"hinge\" axis=\"{}\" range=\"{} {}\"",
                    joint_name(leg, k),
                    ["1 0 0", "0 1 0", "0 1 0"][k],
                    n(cal.min_rad),
                    n(cal.max_rad)
                );
                assert_eq!(text.matches(&joint).count(), 1, "{joint}");
            }
        }
        assert_eq!(text.matches("<spatial ").count(), robot.rig.line_count());
        assert_eq!(text.matches("<position ").count(), SERVO_COUNT);
        let motors = mjcf(&robot, Some(0.39), Drive::TorqueMotors).unwrap();
        assert_eq!(motors.matches("<motor ").count(), SERVO_COUNT);
        assert_eq!(motors.matches("<position ").count(), 0);
        assert_eq!(
            text,
            mjcf(&robot, Some(0.39), Drive::PositionServos).unwrap(),
            "deterministic"
        );
    }

    #[test]
    fn a_lines_rest_length_is_its_length_with_the_level_body_at_the_support_height() {
        let robot = shipped();
        let (_, line) = robot.rig.lines().next().unwrap();
        let anchor = robot.rig.anchor_world_m(line);
        let low = rest_length_m(&robot, anchor, line.attach_m, 0.30);
        let high = rest_length_m(&robot, anchor, line.attach_m, 0.40);
        // Raising the support by 10 cm shortens a nearly vertical line by nearly 10 cm.
        assert!((low - high - 0.1).abs() < 0.005, "{low} {high}");
        let text = mjcf(&robot, None, Drive::PositionServos).unwrap();
        assert!(text.contains(&format!("springlength=\"0 {}\"", n(NO_SUPPORT_REST_M))));
    }

    #[test]
    fn a_sliding_rope_is_one_tendon_through_pulleys_with_its_lines_in_series() {
        let robot = shipped().with_rig("two-sliding-slings").unwrap();
        let text = mjcf(&robot, Some(0.39), Drive::PositionServos).unwrap();
        let ropes = robot.rig.ropes.len();
        assert_eq!(text.matches("<spatial ").count(), ropes);
        let pulleys: usize = robot.rig.ropes.iter().map(|r| r.lines.len() - 1).sum();
        assert_eq!(text.matches("<pulley ").count(), pulleys);
        let rope = &robot.rig.ropes[0];
        let k = rope.stiffness_n_per_m / rope.lines.len() as f64;
        assert!(text.contains(&format!("stiffness=\"{}\"", n(k))));
    }
}
