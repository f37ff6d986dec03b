//! The self-test's hands on the MuJoCo robot (a push, a twist: one step of `xfrc_applied` on
//! the body, as the rapier world's hands apply a force for one step) and its probes: how deep
//! contacts and the feet go into the ground, and how deep a rope line's path runs into the
//! robot (MuJoCo wraps the lines round the frame's sides but lets them through the legs, so
//! this is measured, not assumed 0).

use mujoco_rs::prelude::*;

use super::{MjWorld, PULLEY};
use crate::rope::{Frame, PlacedBox};

/// Points sampled along each segment of a line's path for its depth in a leg's capsule: 1 mm
/// apart on a 0.3 m segment, well under the 8 mm radius of a link.
const SAMPLES_PER_SEGMENT: usize = 300;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A 3×3 row-major rotation applied to `v`.
fn mat_mul(m: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|r| m[3 * r] * v[0] + m[3 * r + 1] * v[1] + m[3 * r + 2] * v[2])
}

/// A row-major rotation matrix as a quaternion (x, y, z, w) (Shepperd's method).
fn mat_to_quat_xyzw(m: &[f64; 9]) -> [f64; 4] {
    let (m00, m01, m02) = (m[0], m[1], m[2]);
    let (m10, m11, m12) = (m[3], m[4], m[5]);
    let (m20, m21, m22) = (m[6], m[7], m[8]);
    let trace = m00 + m11 + m22;
    let (x, y, z, w) = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, s / 4.0)
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        (s / 4.0, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        ((m01 + m10) / s, s / 4.0, (m12 + m21) / s, (m02 - m20) / s)
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        ((m02 + m20) / s, (m12 + m21) / s, s / 4.0, (m10 - m01) / s)
    };
    [x, y, z, w]
}

/// How deep `p` is inside the capsule round the segment `a`–`b` of radius `r`, m (negative
/// outside).
fn capsule_depth(p: [f64; 3], a: [f64; 3], b: [f64; 3], r: f64) -> f64 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let s = if len2 > 0.0 {
        (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let closest = [0, 1, 2].map(|i| a[i] + s * ab[i]);
    let d = sub(p, closest);
    r - dot(d, d).sqrt()
}

impl MjWorld {
    /// Push the body: an impulse (world, N·s) at a point of its frame (m), as a force over the
    /// next step.
    pub fn push_body(&mut self, impulse_world_n_s: [f64; 3], point_body_m: [f64; 3]) {
        self.pending_push = Some((impulse_world_n_s.map(|j| j / self.dt), point_body_m));
    }

    /// Turn the body: a torque (world, N·m) over the next step.
    pub fn twist_body(&mut self, torque_world_nm: [f64; 3]) {
        self.pending_twist = Some(torque_world_nm);
    }

    /// Put the pending push and twist on the body for the coming step (MuJoCo's
    /// `xfrc_applied` acts at the body's centre of mass: a push off it adds its moment);
    /// whether there was any (the caller clears it after the step).
    pub(super) fn apply_hands(&mut self) -> bool {
        if self.pending_push.is_none() && self.pending_twist.is_none() {
            return false;
        }
        let mut wrench = [0.0; 6];
        if let Some((force, point)) = self.pending_push.take() {
            let origin = self.data.xpos()[self.body];
            let com = self.data.xipos()[self.body];
            let r = mat_mul(&self.data.xmat()[self.body], point);
            let at = [0, 1, 2].map(|i| origin[i] + r[i]);
            let moment = cross(sub(at, com), force);
            wrench[..3].copy_from_slice(&force);
            wrench[3..].copy_from_slice(&moment);
        }
        if let Some(torque) = self.pending_twist.take() {
            for i in 0..3 {
                wrench[3 + i] += torque[i];
            }
        }
        self.data.xfrc_applied_mut()[self.body] = wrench;
        true
    }

    /// The deepest penetration of any contact of the robot's geoms (with the ground or with
    /// each other) in the last step, m (0 when nothing overlaps; MuJoCo's soft contacts let
    /// geoms sink in by design).
    pub fn max_penetration_m(&self) -> f64 {
        self.data
            .contact()
            .iter()
            .filter(|c| {
                self.robot_geoms.contains(&(c.geom[0] as usize))
                    || self.robot_geoms.contains(&(c.geom[1] as usize))
            })
            .map(|c| -c.dist)
            .fold(0.0, f64::max)
    }

    /// How deep each foot is in the ground, m (0 when above it).
    pub fn foot_penetrations_m(&self) -> [f64; 4] {
        let mut out = [0.0f64; 4];
        for c in self.data.contact() {
            let pair = [c.geom[0] as usize, c.geom[1] as usize];
            if !pair.contains(&self.ground) {
                continue;
            }
            for (leg, foot) in self.feet.iter().enumerate() {
                if pair.contains(foot) {
                    out[leg] = out[leg].max(-c.dist);
                }
            }
        }
        out
    }

    /// How deep any rope line's path ran inside the frame (for the lines that wrap it) or a
    /// leg's capsule in the last step, m (≤ 0 clear; the paths are MuJoCo's wrapped tendons).
    pub fn rope_line_penetration_m(&self) -> f64 {
        let model = self.data.model();
        let frame = {
            let m = self.data.geom_xmat()[self.frame_geom];
            let size = model.geom_size()[self.frame_geom];
            PlacedBox {
                frame: Frame::from_pose(
                    mat_to_quat_xyzw(&m),
                    self.data.geom_xpos()[self.frame_geom],
                ),
                half: size,
            }
        };
        let capsules: Vec<([f64; 3], [f64; 3], f64)> = self
            .robot_geoms
            .iter()
            .filter(|g| model.geom_type()[**g] == MjtGeomBase::mjGEOM_CAPSULE)
            .map(|&g| {
                let m = self.data.geom_xmat()[g];
                let c = self.data.geom_xpos()[g];
                let [radius, half_length, _] = model.geom_size()[g];
                // A capsule's axis is its frame's z.
                let axis = [m[2], m[5], m[8]].map(|x| x * half_length);
                (sub(c, axis), [0, 1, 2].map(|i| c[i] + axis[i]), radius)
            })
            .collect();
        let adr = self.data.ten_wrapadr();
        let num = self.data.ten_wrapnum();
        let points = self.data.wrap_xpos();
        let objects = self.data.wrap_obj();
        // MuJoCo's path arrays hold two points (and their objects) a row.
        let point = |p: usize| {
            let pair = points[p / 2];
            let o = (p % 2) * 3;
            [pair[o], pair[o + 1], pair[o + 2]]
        };
        let object = |p: usize| objects[p / 2][p % 2];
        let mut deepest = 0.0f64;
        for &(t, first, _) in &self.ropes.tendons {
            let (start, end) = (adr[t] as usize, adr[t] as usize + num[t] as usize);
            let mut line = first;
            for p in start..end.saturating_sub(1) {
                if object(p) == PULLEY {
                    line += 1;
                    continue;
                }
                // Into a pulley; or the arc round a wrapped geom (its two tangent points on
                // the geom: the path follows its surface, not the chord between them).
                if object(p + 1) == PULLEY || (object(p) >= 0 && object(p) == object(p + 1)) {
                    continue;
                }
                let (a, b) = (point(p), point(p + 1));
                if !self.through_frame.get(line).copied().unwrap_or(false) {
                    deepest = deepest.max(frame.segment_depth(a, b));
                }
                for k in 0..=SAMPLES_PER_SEGMENT {
                    let s = k as f64 / SAMPLES_PER_SEGMENT as f64;
                    let q = [0, 1, 2].map(|i| a[i] + s * (b[i] - a[i]));
                    for &(c0, c1, r) in &capsules {
                        deepest = deepest.max(capsule_depth(q, c0, c1, r));
                    }
                }
            }
        }
        deepest
    }
}
