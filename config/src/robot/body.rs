//! `[robot]` and `[geometry]`: the robot's masses, outer dimensions and leg geometry.

use serde::{Deserialize, Serialize};

/// Masses and outer dimensions of the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotBody {
    /// A name for logs and reports.
    pub name: String,
    /// Total mass, body and legs, in kg (Slimdog: 2.1).
    pub total_mass_kg: f64,
    /// Mass of the body alone (frame, battery, electronics), kg.
    pub body_mass_kg: f64,
    /// Body length along x, m (Slimdog: 0.485).
    pub body_length_m: f64,
    /// Overall width along y, m (Slimdog: 0.42).
    pub body_width_m: f64,
    /// Thickness of the body box along z, m.
    pub body_thickness_m: f64,
    /// Height of the body's top with the legs fully extended, m (Slimdog: 0.63).
    pub extended_height_m: f64,
}

/// Geometry of one leg (all four are alike, mirrored left/right and front/rear).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegGeometry {
    /// Distance of the hip axes from the body centre along x, m (front +, rear -).
    pub hip_x_m: f64,
    /// Distance of the hip-roll axes from the body centre along y, m (left +, right -).
    pub hip_y_m: f64,
    /// Lateral offset from the hip-roll axis to the plane of the leg, m (outwards).
    pub hip_offset_m: f64,
    /// Upper leg, hip pitch axis to knee axis, m.
    pub upper_leg_m: f64,
    /// Lower leg, knee axis to foot centre, m.
    pub lower_leg_m: f64,
    /// Radius of the round foot, m.
    pub foot_radius_m: f64,
    /// Radius of the hip bracket and the upper leg (a servo and its bracket), m: their colliders
    /// (capsules) and their inertia about their own long axis (solid cylinders).
    pub link_radius_m: f64,
    /// Radius of the lower leg (a carbon tube with printed clamps), m: its collider and inertia.
    pub shank_radius_m: f64,
    /// Where the upper leg's centre of mass lies along it, from the hip-pitch axis, as a share
    /// of its length (0.5: the knee servo at the knee balances the hip end's horn and bracket).
    pub upper_leg_com_ratio: f64,
    /// Where the lower leg's centre of mass lies along it, from the knee axis, as a share of its
    /// length (the rubber foot and its clamp sit at the far end).
    pub lower_leg_com_ratio: f64,
    /// Mass of the hip bracket (hip-roll to hip-pitch), kg.
    pub hip_mass_kg: f64,
    /// Mass of the upper leg including the knee servo, kg.
    pub upper_leg_mass_kg: f64,
    /// Mass of the lower leg and foot, kg.
    pub lower_leg_mass_kg: f64,
}
