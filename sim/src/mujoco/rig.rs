//! The rig in MuJoCo: the support height as each tendon's rest length, and each line's tension
//! and the gauge's pull read from the tendons after a step.

use slimdog_config::MAX_ROPE_LINES;

use super::{MjWorld, PULLEY};
use crate::model::Rope;

impl MjWorld {
    /// Set the support height (the body's bottom at which the lines go taut, body level at the
    /// rig's centre), or remove the rope (None): each tendon's dead band ends at its rest
    /// length there.
    pub fn set_support(&mut self, height_m: Option<f64>) {
        self.rope.support_height_m = height_m;
        let rest: Vec<(usize, f64)> = self
            .ropes
            .tendons
            .iter()
            .map(|&(t, first, n)| {
                let length: f64 = self.ropes.lines[first..first + n]
                    .iter()
                    .map(|&(anchor, attach)| match height_m {
                        Some(h) => crate::mjcf::rest_length_m(&self.robot, anchor, attach, h),
                        None => crate::mjcf::NO_SUPPORT_REST_M,
                    })
                    .sum();
                (t, length)
            })
            .collect();
        // SAFETY: only the tendons' spring rest lengths change; no size, index or address of
        // the model does, so the data stays valid for it.
        let model = unsafe { self.data.model_mut() };
        let springs = model.tendon_lengthspring_mut();
        for (t, length) in rest {
            springs[t] = [0.0, length];
        }
    }

    /// The rig.
    pub fn rope(&self) -> Rope {
        self.rope
    }

    /// Each line's tension and the gauge's pull after a step: a tendon pulls with its spring
    /// past its rest length and its damping (MuJoCo's passive force), never pushes; the hook
    /// feels each line along its path's first segment.
    pub(super) fn read_rope(&mut self) {
        let model = self.data.model();
        let lengths = self.data.ten_length();
        let rates = self.data.ten_velocity();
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
        let mut tensions = [0.0; MAX_ROPE_LINES];
        let mut hook = 0.0;
        for &(t, first, n) in &self.ropes.tendons {
            let rest = model.tendon_lengthspring()[t][1];
            let k = model.tendon_stiffness()[t];
            let c = model.tendon_damping()[t];
            let stretch = lengths[t] - rest;
            let tension = if stretch > 0.0 {
                (k * stretch + c * rates[t]).max(0.0)
            } else {
                0.0
            };
            tensions[first..first + n].fill(tension);
            // The path's points; a pulley (its marker in the path) starts a new branch, each
            // from its anchor on the hook: the hook feels each branch along its first segment.
            let (start, end) = (adr[t] as usize, adr[t] as usize + num[t] as usize);
            let mut branch_start = true;
            for p in start..end {
                if object(p) == PULLEY {
                    branch_start = true;
                    continue;
                }
                if branch_start && p + 1 < end && object(p + 1) != PULLEY {
                    let (a, b) = (point(p), point(p + 1));
                    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                    let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if len > 1e-12 {
                        hook += tension * (-d[2] / len);
                    }
                }
                branch_start = false;
            }
        }
        self.rope.line_tension_n = tensions;
        self.rope.tension_n = hook;
    }
}
