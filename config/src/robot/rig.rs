//! `[rig]`: the support rig's platform, ropes and lines, and the load it carries while the robot
//! stands.

use serde::{Deserialize, Serialize};

use super::RobotConfig;

/// Most rope lines a rig may have (the ground truth carries one tension per line).
pub use slimdog_protocol::MAX_ROPE_LINES;

/// The support rig: the strain gauge hangs below a fixed platform, and elastic ropes run from
/// its hook (or from points around it) to the robot. The gauge is a load cell in line with the
/// hook: it measures the force along its axis, the vertical, i.e. the vertical sum of the lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Height of the gauge's hook above the ground, m (directly above the rig's centre).
    pub platform_height_m: f64,
    /// The ropes.
    pub ropes: Vec<RopeConfig>,
}

/// One rope of the rig: one or more straight lines, each from its anchor to its attachment
/// point on the body. The support height sets every line's rest length: a line is just taut
/// when the body is level at the rig's centre with its bottom at the support height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RopeConfig {
    /// A name for logs and the recording.
    pub name: String,
    /// Stiffness of each line of this rope once taut, N/m.
    pub stiffness_n_per_m: f64,
    /// Damping of each line while taut, N·s/m.
    pub damping_n_s_per_m: f64,
    /// true: the rope slides freely over the hook (or under the body), so all its lines carry
    /// one tension, set by the rope's total stretch; false: each line is tied at both ends.
    pub sliding: bool,
    /// The rope's lines.
    pub lines: Vec<RopeLine>,
}

/// One straight line of a rope.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RopeLine {
    /// Where the line pulls on the body, body frame (origin at the body centre), m.
    #[serde(deserialize_with = "point")]
    pub attach_m: [f64; 3],
    /// Where the line is anchored, relative to the gauge's hook, m (`[0, 0, 0]`: on the hook).
    #[serde(deserialize_with = "point")]
    pub anchor_m: [f64; 3],
}

/// Read an `[x, y, z]` point, refusing any other count (serde's fixed arrays would silently drop
/// extra elements).
fn point<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<[f64; 3], D::Error> {
    crate::validate::fixed_numbers(deserializer, "a point of three numbers [x, y, z]")
}

impl RigConfig {
    /// Every line of every rope, in order, with its rope's index.
    pub fn lines(&self) -> impl Iterator<Item = (usize, &RopeLine)> {
        self.ropes
            .iter()
            .enumerate()
            .flat_map(|(i, r)| r.lines.iter().map(move |l| (i, l)))
    }

    /// Number of lines in all.
    pub fn line_count(&self) -> usize {
        self.ropes.iter().map(|r| r.lines.len()).sum()
    }

    /// The world position of a line's anchor, m.
    pub fn anchor_world_m(&self, line: &RopeLine) -> [f64; 3] {
        let [x, y, z] = line.anchor_m;
        [x, y, self.platform_height_m + z]
    }
}

/// The load the rig carries, N, while the robot stands level at the rig's centre: every line is
/// just taut with its attachment point at the support height, so standing lower by d stretches a
/// tied line by about d (the lines hang nearly vertically from the hook above). A plain value
/// (no allocation), for the controller's loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandingRopeLoad {
    /// Per line: its effective stiffness, N/m, and its attachment point's height standing, m.
    lines: [(f64, f64); MAX_ROPE_LINES],
    count: usize,
    weight_n: f64,
}

impl StandingRopeLoad {
    /// The load, N, with the support at `support_m` (at most the robot's weight: then it hangs;
    /// 0 when standing leaves every line slack).
    pub fn at(&self, support_m: f64) -> f64 {
        let load: f64 = self.lines[..self.count]
            .iter()
            .map(|&(k, z)| k * (support_m - z).max(0.0))
            .sum();
        load.min(self.weight_n)
    }
}

impl RobotConfig {
    /// The load the rig carries while the robot stands level at the rig's centre, as a function
    /// of the support height ([`StandingRopeLoad::at`]).
    pub fn standing_rope_load(&self) -> StandingRopeLoad {
        let mut lines = [(0.0, 0.0); MAX_ROPE_LINES];
        let mut count = 0;
        for rope in &self.rig.ropes {
            let n = rope.lines.len() as f64;
            for line in &rope.lines {
                if count < MAX_ROPE_LINES {
                    // A sliding rope of n lines stretches by n·d when the body drops by d, and
                    // each of its lines pulls with that one tension.
                    let k = if rope.sliding {
                        n * rope.stiffness_n_per_m
                    } else {
                        rope.stiffness_n_per_m
                    };
                    lines[count] = (k, self.controller.stance_height_m + line.attach_m[2]);
                    count += 1;
                }
            }
        }
        StandingRopeLoad {
            lines,
            count,
            weight_n: self.weight_n(),
        }
    }
}
