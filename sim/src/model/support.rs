//! The rig's side of the world: the rope lines tied to the body (their eyelets, their anchors
//! above, their rest lengths at the support height), the boxes of the robot they wrap, and each
//! step's pulls of the lines on the body and the legs and on the gauge's hook. The lines' paths
//! around the robot are solved by the crate's `rope` module; this is how the world uses them.

use rapier3d::prelude::*;
use slimdog_config::{MAX_ROPE_LINES, RobotConfig};
use slimdog_protocol::MAX_LINE_CONTACTS;

use super::{World, v3, vec};

/// The rig's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rope {
    /// Height of the body's bottom at which the lines go taut (body level, at the rig's
    /// centre), m; None: no rope.
    pub support_height_m: Option<f64>,
    /// What the gauge feels during the last physics step, N: the vertical sum of the lines'
    /// pulls on the hook.
    pub tension_n: f64,
    /// Each line's tension during the last step, N (rig order; `line_count` are used).
    pub line_tension_n: [f64; MAX_ROPE_LINES],
    /// Number of lines.
    pub line_count: usize,
    /// Each line's contacts with the robot during the last step, from its eyelet towards the
    /// hook, world, m (`line_contact_count` of each are used): where it wraps the body.
    pub line_contacts_m: [[[f64; 3]; MAX_LINE_CONTACTS]; MAX_ROPE_LINES],
    /// How many contacts each line has.
    pub line_contact_count: [u8; MAX_ROPE_LINES],
    /// How deep any line's path ran inside any part it wraps during the last step, m (0: the
    /// lines clear the robot; within the wrap's 0.2 mm tolerance, more where it found no clear
    /// path within its contacts, as when a thigh's box swings over an eyelet).
    pub line_penetration_m: f64,
}

impl Rope {
    /// The rig with `line_count` lines and no rope on the robot (nothing pulls).
    pub(super) fn none(line_count: usize) -> Self {
        Self {
            support_height_m: None,
            tension_n: 0.0,
            line_tension_n: [0.0; MAX_ROPE_LINES],
            line_count,
            line_contacts_m: [[[0.0; 3]; MAX_LINE_CONTACTS]; MAX_ROPE_LINES],
            line_contact_count: [0; MAX_ROPE_LINES],
            line_penetration_m: 0.0,
        }
    }
}

/// One rope line as the world uses it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Line {
    /// Attachment on the body, body frame, m.
    attach: Vector,
    /// Anchor, world, m.
    anchor: [f64; 3],
    /// Rest length at the current support height, m.
    rest_m: f64,
    /// Whether the eyelet is under the body's plan (a line tied at the belly's centre): it
    /// runs up through a hole in the frame, so it wraps the legs but not the body.
    through_body: bool,
}

/// A box a rope line wraps instead of passing through it, fixed to one of the robot's bodies:
/// the body's frame, or the box around a hip bracket's or an upper leg's capsule.
#[derive(Debug, Clone, Copy)]
pub(super) struct Obstacle {
    /// The rigid body it belongs to.
    pub(super) body: RigidBodyHandle,
    /// Its centre in that body's frame, m (its edges along the body's axes).
    pub(super) centre: [f64; 3],
    /// Half extents, m.
    pub(super) half: [f64; 3],
}

/// One line during a step: its path's points (the eyelet, then each contact, with the index of
/// the obstacle each is on: the eyelet's is the body's, 0), its stretch and the stretch's rate.
struct LineNow {
    points: Vec<(usize, [f64; 3])>,
    stretch_m: f64,
    rate_m_s: f64,
}

/// One rope: its lines (a range of `World::lines`) and how they share their load.
#[derive(Debug, Clone)]
pub(super) struct RopeParts {
    lines: std::ops::Range<usize>,
    stiffness: f64,
    damping: f64,
    sliding: bool,
}

/// The rig's lines and ropes as the world uses them (rest lengths 0 until a support height is
/// set); `body_size` is the body's (m), whose plan tells which eyelets are under it.
pub(super) fn rig_lines(robot: &RobotConfig, body_size: [f64; 3]) -> (Vec<Line>, Vec<RopeParts>) {
    let mut lines = Vec::with_capacity(robot.rig.line_count());
    let mut ropes = Vec::with_capacity(robot.rig.ropes.len());
    for rope in &robot.rig.ropes {
        let start = lines.len();
        for line in &rope.lines {
            lines.push(Line {
                attach: vec(line.attach_m),
                anchor: robot.rig.anchor_world_m(line),
                rest_m: 0.0,
                through_body: line.attach_m[0].abs() < body_size[0] / 2.0
                    && line.attach_m[1].abs() < body_size[1] / 2.0,
            });
        }
        ropes.push(RopeParts {
            lines: start..lines.len(),
            stiffness: rope.stiffness_n_per_m,
            damping: rope.damping_n_s_per_m,
            sliding: rope.sliding,
        });
    }
    (lines, ropes)
}

impl World {
    /// Set the support height (m: the height of the body's bottom at which the lines go taut,
    /// the body level at the rig's centre), or remove the rope (None).
    pub fn set_support(&mut self, height_m: Option<f64>) {
        self.rope.support_height_m = height_m;
        if let Some(h) = height_m {
            // The body's centre when its bottom is at the support height.
            // Each line's rest length is its path's length there (straight, unless a layout
            // ties a line where it has to wrap the body when level).
            let centre_z = h + self.body_half_extents[2];
            let level = crate::rope::PlacedBox {
                frame: crate::rope::Frame::from_pose([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, centre_z]),
                half: self.body_half_extents,
            };
            for line in &mut self.lines {
                let a = v3(line.attach);
                let p = [a[0], a[1], centre_z + a[2]];
                let wrapped: &[crate::rope::PlacedBox] = if line.through_body {
                    &[]
                } else {
                    std::slice::from_ref(&level)
                };
                line.rest_m = crate::rope::LinePath::default()
                    .solve(p, line.anchor, wrapped)
                    .length_m;
            }
        }
        for path in &mut self.paths {
            path.clear();
        }
    }

    /// The rig.
    pub fn rope(&self) -> Rope {
        self.rope
    }

    /// Each rope line's attachment point and anchor in the world now, m (rig order).
    pub fn rope_lines_world(&self) -> impl Iterator<Item = ([f64; 3], [f64; 3])> + '_ {
        let pose = self.physics.bodies.get(self.body).map(|b| *b.position());
        self.lines.iter().filter_map(move |l| {
            let pose = pose?;
            Some((v3(pose.transform_point(l.attach)), l.anchor))
        })
    }

    /// How deep any rope line's path ran inside any part it wraps (the body, a hip bracket, an
    /// upper leg) in the last step, m (0: every line clears them).
    pub fn rope_line_penetration_m(&self) -> f64 {
        self.rope.line_penetration_m
    }

    /// The boxes the lines wrap, where they are now.
    fn placed_obstacles(&self) -> Vec<crate::rope::PlacedBox> {
        self.obstacles
            .iter()
            .filter_map(|o| {
                let b = self.physics.bodies.get(o.body)?;
                let q = b.rotation();
                let q = [q.x, q.y, q.z, q.w].map(f64::from);
                let body = crate::rope::Frame::from_pose(q, v3(b.translation()));
                let centre = body.to_world(o.centre);
                Some(crate::rope::PlacedBox {
                    frame: crate::rope::Frame {
                        rot: body.rot,
                        pos: centre,
                    },
                    half: o.half,
                })
            })
            .collect()
    }

    /// Apply the rope lines' forces for this step: spring-dampers that pull only while taut,
    /// each line on its own, or one tension for all the lines of a sliding rope (set by the
    /// rope's total stretch, its lines in series). Each line's path wraps the robot where the
    /// straight line would pass through it ([`crate::rope`]): its stretch is the path's length
    /// past its rest length, its rate the contacts' motion along the path; it pulls its eyelet
    /// along its first segment and presses each contact with `T (u_out − u_in)`, on the body or
    /// the leg link that contact is on; the hook feels it along the last segment.
    pub(super) fn apply_rope(&mut self) {
        let mut tensions = [0.0f64; MAX_ROPE_LINES];
        self.rope.line_contact_count = [0; MAX_ROPE_LINES];
        self.rope.line_penetration_m = 0.0;
        if self.rope.support_height_m.is_none() {
            self.rope.tension_n = self.hook_load_n;
            self.rope.line_tension_n = tensions;
            return;
        }
        let Some(paths) = self.line_paths() else {
            return;
        };
        self.rope_tensions(&paths, &mut tensions);
        let gauge = self.press_lines(&paths, &tensions);
        self.rope.tension_n = gauge + self.hook_load_n;
        self.rope.line_tension_n = tensions;
    }

    /// Per line: its points (the eyelet's body, by obstacle index, and where), its stretch and
    /// the stretch's rate; each line's contacts and the deepest penetration go to the rig's
    /// state. None without the body.
    fn line_paths(&mut self) -> Option<Vec<LineNow>> {
        let boxes = self.placed_obstacles();
        let body = self.physics.bodies.get(self.body)?;
        let mut paths: Vec<LineNow> = Vec::with_capacity(self.lines.len());
        for (i, line) in self.lines.iter().enumerate() {
            let eyelet = v3(body.position().transform_point(line.attach));
            // A line through the body's hole wraps only the legs (the boxes after the body's).
            let skip = usize::from(line.through_body).min(boxes.len());
            let mut solved = self.paths[i].solve(eyelet, line.anchor, &boxes[skip..]);
            for c in &mut solved.contacts {
                c.0 += skip;
            }
            self.rope.line_penetration_m = self.rope.line_penetration_m.max(solved.penetration_m);
            let count = solved.contacts.len().min(MAX_LINE_CONTACTS);
            self.rope.line_contact_count[i] = count as u8;
            for (k, (_, p)) in solved.contacts.iter().take(count).enumerate() {
                self.rope.line_contacts_m[i][k] = *p;
            }
            // Obstacle 0 is the body: the eyelet moves with it.
            let mut points = Vec::with_capacity(solved.contacts.len() + 1);
            points.push((0usize, eyelet));
            points.extend(solved.contacts.iter().copied());
            let rate = self.path_rate(&points, line.anchor);
            paths.push(LineNow {
                points,
                stretch_m: solved.length_m - line.rest_m,
                rate_m_s: rate,
            });
        }
        Some(paths)
    }

    /// How fast a line's path through `points` to `anchor` lengthens, m/s.
    fn path_rate(&self, points: &[(usize, [f64; 3])], anchor: [f64; 3]) -> f64 {
        use crate::rope::{dot, sub as vsub, unit};
        // dL/dt = −u₁·v(eyelet) + Σ (u_k − u_{k+1})·v(contact k), u_k along segment k.
        let mut rate = 0.0;
        for (k, (o, p)) in points.iter().enumerate() {
            let before = (k > 0).then(|| unit(points[k - 1].1, *p));
            let after = unit(*p, points.get(k + 1).map_or(anchor, |q| q.1));
            let v = self
                .obstacles
                .get(*o)
                .and_then(|ob| self.physics.bodies.get(ob.body))
                .map_or([0.0; 3], |b| v3(b.velocity_at_point(vec(*p))));
            let pull = match before {
                Some(u) => vsub(u, after),
                None => after.map(|c| -c),
            };
            rate += dot(pull, v);
        }
        rate
    }

    /// Each line's tension from its stretch and its rate, N: on its own, or shared by all the
    /// lines of a sliding rope; 0 while slack.
    fn rope_tensions(&self, paths: &[LineNow], tensions: &mut [f64; MAX_ROPE_LINES]) {
        for rope in &self.ropes {
            if rope.sliding {
                let n = rope.lines.len() as f64;
                let stretch: f64 = paths[rope.lines.clone()].iter().map(|g| g.stretch_m).sum();
                let rate: f64 = paths[rope.lines.clone()].iter().map(|g| g.rate_m_s).sum();
                if stretch > 0.0 {
                    let t = (rope.stiffness / n * stretch + rope.damping / n * rate).max(0.0);
                    for i in rope.lines.clone() {
                        tensions[i] = t;
                    }
                }
            } else {
                for i in rope.lines.clone() {
                    let (stretch, rate) = (paths[i].stretch_m, paths[i].rate_m_s);
                    if stretch > 0.0 {
                        tensions[i] = (rope.stiffness * stretch + rope.damping * rate).max(0.0);
                    }
                }
            }
        }
    }

    /// Press each taut line on what it touches: its eyelet along its first segment, each
    /// contact with `T (u_out − u_in)`. Returns what the gauge feels of the lines, N (the
    /// vertical pull of their last segments on the hook).
    fn press_lines(&mut self, paths: &[LineNow], tensions: &[f64; MAX_ROPE_LINES]) -> f64 {
        use crate::rope::{sub as vsub, unit};
        let mut gauge = 0.0;
        for (i, LineNow { points, .. }) in paths.iter().enumerate() {
            let t = tensions[i];
            if t <= 0.0 {
                continue;
            }
            let anchor = self.lines[i].anchor;
            for (k, (o, p)) in points.iter().enumerate() {
                let before = (k > 0).then(|| unit(points[k - 1].1, *p));
                let after = unit(*p, points.get(k + 1).map_or(anchor, |q| q.1));
                let push = match before {
                    Some(u) => vsub(after, u),
                    None => after,
                };
                if let Some(b) = self
                    .obstacles
                    .get(*o)
                    .and_then(|ob| self.physics.bodies.get_mut(ob.body))
                {
                    b.add_force_at_point(vec(push.map(|c| c * t)), vec(*p), false);
                }
            }
            if let Some((_, last)) = points.last() {
                gauge += t * unit(*last, anchor)[2];
            }
        }
        gauge
    }
}
