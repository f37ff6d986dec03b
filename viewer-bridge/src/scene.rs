//! The 3-D scene: the rig, the ground and the robot drawn as its parts.
//!
//! The robot is a tree of entities whose transforms are its joints, as a robot description
//! loaded into Rerun would be: `robot/body` carries the body's pose in the world, each leg's
//! `robot/body/<leg>` its hip-roll joint, `…/thigh` the hip pitch and `…/thigh/shank` the
//! knee (a `Transform3D` each, translation and rotation about the joint's axis). The parts'
//! shapes are logged once, statically, in their own frames, with the radii of the robot
//! description: the body a box, the hip bracket and the upper leg capsules of `link_radius_m`,
//! the shank a capsule of `shank_radius_m`, the foot a sphere of `foot_radius_m` coloured by its
//! contact. So each scene frame costs one pose and twelve angles, not the parts' points.

use rerun::RecordingStream;
use rerun::components::FillMode;
use slimdog_config::{Leg, RobotConfig, SERVO_COUNT};
use slimdog_protocol::shm::{GroundTruth, LEG_COUNT};
use slimdog_robot::Geometry;

use crate::error::{BridgeError, rr};

const BODY_RGB: [u8; 3] = [90, 140, 220];
const LINK_RGB: [u8; 3] = [225, 225, 225];
const SHANK_RGB: [u8; 3] = [60, 60, 60];
const FOOT_CONTACT_RGB: [u8; 3] = [40, 220, 80];
const FOOT_FREE_RGB: [u8; 3] = [170, 170, 170];
const GROUND_RGB: [u8; 3] = [70, 100, 70];
const PLATFORM_RGB: [u8; 3] = [120, 120, 120];

fn rgb(c: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(c[0], c[1], c[2])
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// Rotate `v` by the unit quaternion `q` (x, y, z, w).
pub(crate) fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q;
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let c = cross(u, t);
    [
        v[0] + w * t[0] + c[0],
        v[1] + w * t[1] + c[1],
        v[2] + w * t[2] + c[2],
    ]
}

/// Quaternion of roll about x then pitch about y (x, y, z, w).
pub(crate) fn roll_pitch_quat(roll: f64, pitch: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    // q = q_pitch(y) * q_roll(x)
    [cp * sr, sp * cr, -sp * sr, cp * cr]
}

/// The entity of leg `leg`'s joint `joint` (0 hip roll, 1 hip pitch, 2 knee).
pub fn joint_entity(leg: usize, joint: usize) -> String {
    let name = format!("{:?}", Leg::ALL[leg]);
    match joint {
        0 => format!("robot/body/{name}"),
        1 => format!("robot/body/{name}/thigh"),
        _ => format!("robot/body/{name}/thigh/shank"),
    }
}

/// The entity of leg `leg`'s foot.
pub fn foot_entity(leg: usize) -> String {
    format!("{}/foot", joint_entity(leg, 2))
}

/// A joint's angle is logged again only once it moved this far from the angle last logged, rad
/// (0.1°: 0.5 mm at the end of a 0.29 m link, under a pixel of the 3-D view framing the robot;
/// a joint holding still, as the hip rolls mostly do in a trot in place, costs nothing).
pub const JOINT_DEADBAND_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// Each rope line: its eyelet on the body (body frame, m), its anchor (world, m).
#[derive(Debug, Clone)]
struct RopeLine {
    attach_m: [f64; 3],
    anchor_m: [f64; 3],
}

/// What the scene logs and remembers between frames.
#[derive(Debug)]
pub(crate) struct Scene {
    geometry: Geometry,
    /// Each joint's fixed translation in its parent's frame, m (3 * leg + joint).
    joint_origin_m: [[f64; 3]; SERVO_COUNT],
    rope_lines: Vec<RopeLine>,
    weight_n: f64,
    /// Each foot's contact as last coloured.
    feet: [Option<u8>; LEG_COUNT],
    /// Each joint's angle as last logged, rad.
    joints_logged_rad: [Option<f64>; SERVO_COUNT],
    /// (has_support, support height in m) as last logged.
    support: Option<(u8, f64)>,
}

impl Scene {
    pub(crate) fn new(robot: &RobotConfig) -> Self {
        let geometry = Geometry::new(robot);
        let joint_origin_m = std::array::from_fn(|j| {
            let leg = j / 3;
            match j % 3 {
                0 => geometry.hip[leg],
                // The leg's plane is `hip_offset` outwards of the hip-roll axis.
                1 => [0.0, geometry.side[leg] * geometry.hip_offset, 0.0],
                _ => [0.0, 0.0, -geometry.upper],
            }
        });
        Self {
            geometry,
            joint_origin_m,
            rope_lines: robot
                .rig
                .ropes
                .iter()
                .flat_map(|rope| {
                    rope.lines.iter().map(|l| RopeLine {
                        attach_m: l.attach_m,
                        anchor_m: robot.rig.anchor_world_m(l),
                    })
                })
                .collect(),
            weight_n: robot.weight_n(),
            feet: [None; LEG_COUNT],
            joints_logged_rad: [None; SERVO_COUNT],
            support: None,
        }
    }

    /// What never changes: the axes, the rig's platform, the ground, every part's shape.
    pub(crate) fn log_static(
        &self,
        rec: &RecordingStream,
        robot: &RobotConfig,
    ) -> Result<(), BridgeError> {
        rec.log_static("/", &rerun::ViewCoordinates::FLU())
            .map_err(rr)?;
        log_platform_and_ground(rec, robot)?;
        log_body(rec, robot)?;
        let link_r = robot.geometry.link_radius_m as f32;
        let shank_r = robot.geometry.shank_radius_m as f32;
        for leg in 0..LEG_COUNT {
            self.log_leg(rec, leg, link_r, shank_r)?;
        }
        rec.log_static(
            "rig/support_height",
            &rerun::Boxes3D::update_fields()
                .with_colors([rerun::Color::from_unmultiplied_rgba(200, 200, 80, 60)]),
        )
        .map_err(rr)?;
        Ok(())
    }

    /// One leg's shapes: its hip bracket, upper leg and shank (capsules of radius `link_r`
    /// and `shank_r`) and its foot.
    fn log_leg(
        &self,
        rec: &RecordingStream,
        leg: usize,
        link_r: f32,
        shank_r: f32,
    ) -> Result<(), BridgeError> {
        let g = &self.geometry;
        let s = g.side[leg];
        // The hip bracket from the hip-roll axis out to the leg's plane: a capsule along z
        // turned onto ±y.
        rec.log_static(
            format!("{}/bracket", joint_entity(leg, 0)),
            &rerun::Capsules3D::from_lengths_and_radii([g.hip_offset as f32], [link_r])
                .with_rotation_axis_angles([rerun::RotationAxisAngle::new(
                    [1.0, 0.0, 0.0],
                    rerun::Angle::from_degrees((-s * 90.0) as f32),
                )])
                .with_colors([rgb(LINK_RGB)])
                .with_fill_mode(FillMode::Solid),
        )
        .map_err(rr)?;
        // The upper leg and the shank hang along -z of their joints' frames.
        for (joint, length, radius, colour) in [
            (1, g.upper, link_r, LINK_RGB),
            (2, g.lower, shank_r, SHANK_RGB),
        ] {
            rec.log_static(
                format!("{}/link", joint_entity(leg, joint)),
                &rerun::Capsules3D::from_lengths_and_radii([length as f32], [radius])
                    .with_translations([[0.0, 0.0, -length as f32]])
                    .with_colors([rgb(colour)])
                    .with_fill_mode(FillMode::Solid),
            )
            .map_err(rr)?;
        }
        rec.log_static(
            foot_entity(leg),
            &rerun::Ellipsoids3D::from_centers_and_radii(
                [[0.0, 0.0, -g.lower as f32]],
                [g.foot_radius as f32],
            )
            .with_fill_mode(FillMode::Solid),
        )
        .map_err(rr)?;
        Ok(())
    }

    /// The robot at one instant (at the time set on `rec`): the body's pose in the world, the
    /// twelve joints, and each foot's colour when its contact changed (`feet`: none for a real
    /// robot, whose contacts nothing measures).
    pub(crate) fn log_robot(
        &mut self,
        rec: &RecordingStream,
        position_m: [f64; 3],
        orientation_xyzw: [f64; 4],
        joints_rad: &[f64; SERVO_COUNT],
        feet: Option<[u8; LEG_COUNT]>,
    ) -> Result<(), BridgeError> {
        let q = orientation_xyzw.map(|c| c as f32);
        rec.log(
            "robot/body",
            &rerun::Transform3D::from_translation_rotation(
                f32x3(position_m),
                rerun::Quaternion::from_xyzw(q),
            ),
        )
        .map_err(rr)?;
        for (j, &angle) in joints_rad.iter().enumerate() {
            if self.joints_logged_rad[j].is_some_and(|a| (a - angle).abs() < JOINT_DEADBAND_RAD) {
                continue;
            }
            self.joints_logged_rad[j] = Some(angle);
            // Hip roll about the body's x; the hip pitch and the knee about the leg's y.
            let axis = if j % 3 == 0 {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 1.0, 0.0]
            };
            rec.log(
                joint_entity(j / 3, j % 3),
                &rerun::Transform3D::update_fields()
                    .with_translation(f32x3(self.joint_origin_m[j]))
                    .with_rotation_axis_angle(rerun::RotationAxisAngle::new(
                        axis,
                        rerun::Angle::from_radians(angle as f32),
                    )),
            )
            .map_err(rr)?;
        }
        if let Some(feet) = feet {
            for (leg, &contact) in feet.iter().enumerate() {
                if self.feet[leg] == Some(contact) {
                    continue;
                }
                self.feet[leg] = Some(contact);
                let colour = if contact == 1 {
                    FOOT_CONTACT_RGB
                } else {
                    FOOT_FREE_RGB
                };
                rec.log(
                    foot_entity(leg),
                    &rerun::Ellipsoids3D::update_fields().with_colors([rgb(colour)]),
                )
                .map_err(rr)?;
            }
        }
        Ok(())
    }

    /// The rig at one ground-truth sample: each rope line from its anchor round where it wraps
    /// the robot to its eyelet, green when slack, red as it carries its share of the whole
    /// weight; the support height when it changed; both cleared when the robot is let go.
    pub(crate) fn log_rig(
        &mut self,
        rec: &RecordingStream,
        g: &GroundTruth,
    ) -> Result<(), BridgeError> {
        let support = (g.has_support, g.support_height_m);
        let support_changed = self.support != Some(support);
        self.support = Some(support);
        if g.has_support != 1 {
            if support_changed {
                for entity in ["rig/rope", "rig/support_height"] {
                    rec.log(entity, &rerun::Clear::flat()).map_err(rr)?;
                }
            }
            return Ok(());
        }
        let n = (g.rope_line_count as usize).min(self.rope_lines.len());
        let mut strips = Vec::with_capacity(n);
        let mut colors = Vec::with_capacity(n);
        for (k, line) in self.rope_lines.iter().take(n).enumerate() {
            let a = rotate(g.body_orientation_xyzw, line.attach_m);
            let eyelet = [0, 1, 2].map(|i| g.body_position_m[i] + a[i]);
            let tension = f64::from(g.rope_line_tension_n[k]);
            let share = (tension * n as f64 / self.weight_n).clamp(0.0, 1.0);
            // Anchor, then where the line wraps the robot (last contact first), then the eyelet.
            let wraps =
                usize::from(g.rope_line_contact_count[k]).min(slimdog_protocol::MAX_LINE_CONTACTS);
            let mut strip = Vec::with_capacity(wraps + 2);
            strip.push(f32x3(line.anchor_m));
            strip.extend(g.rope_line_contacts_m[k][..wraps].iter().rev().copied());
            strip.push(f32x3(eyelet));
            strips.push(strip);
            colors.push(rerun::Color::from_rgb(
                (80.0 + 175.0 * share) as u8,
                (200.0 * (1.0 - share)) as u8,
                60,
            ));
        }
        if n > 0 {
            rec.log(
                "rig/rope",
                &rerun::LineStrips3D::new(strips)
                    .with_colors(colors)
                    .with_radii([rerun::Radius::new_scene_units(0.004)]),
            )
            .map_err(rr)?;
        }
        if support_changed {
            let h = g.support_height_m as f32;
            rec.log(
                "rig/support_height",
                &rerun::Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, h]], [[0.3, 0.3, 0.001]]),
            )
            .map_err(rr)?;
        }
        Ok(())
    }
}

/// The rig's platform and a patch of ground under the robot.
fn log_platform_and_ground(rec: &RecordingStream, robot: &RobotConfig) -> Result<(), BridgeError> {
    let p = robot.rig.platform_height_m as f32;
    rec.log_static(
        "rig/platform",
        &rerun::Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, p + 0.02]], [[0.15, 0.15, 0.02]])
            .with_colors([rgb(PLATFORM_RGB)])
            .with_fill_mode(FillMode::Solid),
    )
    .map_err(rr)?;
    // A patch of floor about the robot's footprint: a larger one would only push the
    // viewer's default camera away from the robot.
    let r = &robot.robot;
    let half = [
        (r.body_length_m * 0.9) as f32,
        (r.body_width_m * 0.9) as f32,
        0.005,
    ];
    rec.log_static(
        "ground",
        &rerun::Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, -0.005]], [half])
            .with_colors([rgb(GROUND_RGB)])
            .with_fill_mode(FillMode::Solid),
    )
    .map_err(rr)?;
    Ok(())
}

/// The body's box.
fn log_body(rec: &RecordingStream, robot: &RobotConfig) -> Result<(), BridgeError> {
    let r = &robot.robot;
    rec.log_static(
        "robot/body/box",
        &rerun::Boxes3D::from_half_sizes([[
            (r.body_length_m / 2.0) as f32,
            robot.geometry.hip_y_m as f32,
            (r.body_thickness_m / 2.0) as f32,
        ]])
        .with_colors([rgb(BODY_RGB)])
        .with_fill_mode(FillMode::Solid),
    )
    .map_err(rr)?;
    Ok(())
}
