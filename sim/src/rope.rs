//! The rig's rope lines as taut frictionless strings that meet the robot (issue 23, item 3).
//!
//! A line runs from its eyelet on the body to the gauge's hook. Where the straight line would
//! pass through the robot it wraps around it instead: its path is the shortest one from the
//! eyelet to the hook that stays out of a set of oriented boxes fixed to the robot's bodies (the
//! body's frame, and a box around each hip bracket and upper leg that encloses its capsule
//! collider). On boxes a taut string touches edges: the path is a polyline eyelet → contact on an
//! edge → … → hook, each contact the point of its edge that makes the path shortest given its
//! neighbours (Gauss–Seidel over the contacts), contacts added where a segment still passes
//! through a box and dropped once the straight segment past them is clear.
//!
//! A frictionless string carries one tension along its whole path: it pulls its eyelet along its
//! first segment and presses each contact with `T (u_out − u_in)`; on a rigid robot the sum is
//! the tension along the free segment, acting at the last contact. The stretch is the path's
//! length past the rest length; its rate, for damping, is the power of the contacts' motion.
//!
//! Pure geometry in f64: the world hands in the boxes' poses and applies the forces.

/// Most contacts one line's path may have: a line that wraps its box's two top edges and a hip
/// bracket is three; a fourth is spare.
pub const MAX_LINE_CONTACTS: usize = slimdog_protocol::MAX_LINE_CONTACTS;

/// A segment counts as clear of a box when it runs less than this deep inside it, m.
const CLEAR_M: f64 = 2e-4;

/// Rounds of optimise / drop / add per step (a path changes little in one physics step).
const ROUNDS: usize = 6;

/// Golden-section iterations along an edge (0.618^40 of a 0.5 m edge is below 1 nm).
const EDGE_ITERATIONS: usize = 40;

/// Ternary-search iterations for a segment's depth in a box ((2/3)^60 of 1.5 m: 4 nm).
const DEPTH_ITERATIONS: usize = 60;

/// A rigid frame in the world: `world = rot · local + pos`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Rotation matrix, rows.
    pub rot: [[f64; 3]; 3],
    /// Origin in the world, m.
    pub pos: [f64; 3],
}

impl Frame {
    /// The frame of a pose: unit quaternion x, y, z, w and a translation, m.
    pub fn from_pose(q: [f64; 4], t: [f64; 3]) -> Self {
        let [x, y, z, w] = q;
        let rot = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        Self { rot, pos: t }
    }

    /// A local point in the world.
    pub fn to_world(&self, l: [f64; 3]) -> [f64; 3] {
        let r = &self.rot;
        [0, 1, 2].map(|i| r[i][0] * l[0] + r[i][1] * l[1] + r[i][2] * l[2] + self.pos[i])
    }

    /// A world point in the frame.
    pub fn to_local(&self, p: [f64; 3]) -> [f64; 3] {
        let d = sub(p, self.pos);
        let r = &self.rot;
        [0, 1, 2].map(|i| r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2])
    }
}

/// An oriented box a line cannot pass through, where it is now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedBox {
    /// The box's own frame (its centre at the origin, its edges along the axes).
    pub frame: Frame,
    /// Half extents, m.
    pub half: [f64; 3],
}

impl PlacedBox {
    /// How deep `p` is inside the box, m: the distance to the nearest face inside, negative
    /// outside (not the distance outside, but concave along any straight line).
    pub fn depth(&self, p: [f64; 3]) -> f64 {
        let l = self.frame.to_local(p);
        (0..3)
            .map(|i| self.half[i] - l[i].abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// The largest depth of the segment `a`–`b` inside the box, m (≤ 0: it clears it).
    pub fn segment_depth(&self, a: [f64; 3], b: [f64; 3]) -> f64 {
        let d = sub(b, a);
        let length = norm(d);
        // No point of the segment comes within the box's circumradius of its centre: clear.
        let radius = norm(self.half);
        let to_centre = sub(self.frame.pos, a);
        let s = if length > 0.0 {
            (dot(to_centre, d) / (length * length)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        if norm(sub(lerp(a, b, s), self.frame.pos)) > radius {
            return -1.0;
        }
        let at = |s: f64| self.depth(lerp(a, b, s));
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..DEPTH_ITERATIONS {
            let m1 = lo + (hi - lo) / 3.0;
            let m2 = hi - (hi - lo) / 3.0;
            if at(m1) < at(m2) {
                lo = m1;
            } else {
                hi = m2;
            }
        }
        at(0.5 * (lo + hi)).max(at(0.0)).max(at(1.0))
    }

    /// Edge `k` (0..12) in the world: its two ends.
    fn edge(&self, k: usize) -> ([f64; 3], [f64; 3]) {
        let axis = k / 4;
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let su = if k & 1 == 0 { 1.0 } else { -1.0 };
        let sv = if k & 2 == 0 { 1.0 } else { -1.0 };
        let mut a = [0.0; 3];
        a[u] = su * self.half[u];
        a[v] = sv * self.half[v];
        let mut b = a;
        a[axis] = -self.half[axis];
        b[axis] = self.half[axis];
        (self.frame.to_world(a), self.frame.to_world(b))
    }
}

/// One contact of a path: on box `obstacle`, edge `edge`, at `s` (0..1) along it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Index of the box in the world's obstacle list.
    pub obstacle: usize,
    /// The edge.
    pub edge: usize,
    /// Where along the edge, 0..1.
    pub s: f64,
}

/// A line's path, kept from step to step (its contacts).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinePath {
    contacts: Vec<Contact>,
}

/// A solved path at one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Solved {
    /// Its length, m.
    pub length_m: f64,
    /// The contact points in order from the eyelet, world, m, each with its box.
    pub contacts: Vec<(usize, [f64; 3])>,
    /// How deep any segment of the path runs inside any box, m (0: clear).
    pub penetration_m: f64,
}

impl LinePath {
    /// The contacts now.
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// Forget the contacts (the line was re-rigged).
    pub fn clear(&mut self) {
        self.contacts.clear();
    }

    /// Solve the path from `start` (the eyelet) to `end` (the hook) around `boxes`, starting
    /// from the previous step's contacts.
    pub fn solve(&mut self, start: [f64; 3], end: [f64; 3], boxes: &[PlacedBox]) -> Solved {
        self.contacts.retain(|c| c.obstacle < boxes.len());
        for _ in 0..ROUNDS {
            // Each contact slides along its edge to the point that makes the path shortest given
            // its neighbours, and on round a corner of its box when it reaches one: a string
            // keeps the side of the box it lies on (a line over the body's top edge stays over it
            // past 90°, though the way under the body's bottom is shorter by then).
            for i in 0..self.contacts.len() {
                let (a, b) = self.neighbours(i, start, end, boxes);
                self.contacts[i] = slide(self.contacts[i], a, b, boxes);
            }
            // Drop the contacts the string has left: the straight segment past them is clear.
            let mut i = 0;
            while i < self.contacts.len() {
                let (a, b) = self.neighbours(i, start, end, boxes);
                if deepest(a, b, boxes).0 <= CLEAR_M {
                    self.contacts.remove(i);
                } else {
                    i += 1;
                }
            }
            // Add a contact where a segment still passes through a box.
            let points = self.points(start, end, boxes);
            let mut added = false;
            if self.contacts.len() < MAX_LINE_CONTACTS {
                for j in 0..points.len() - 1 {
                    let (depth, o) = deepest(points[j], points[j + 1], boxes);
                    if depth > CLEAR_M
                        && let Some(c) = first_contact(o, points[j], points[j + 1], boxes)
                    {
                        self.contacts.insert(j, c);
                        added = true;
                        break;
                    }
                }
            }
            if !added {
                break;
            }
        }
        let points = self.points(start, end, boxes);
        let length_m = points.windows(2).map(|w| norm(sub(w[1], w[0]))).sum();
        let penetration_m = points
            .windows(2)
            .map(|w| deepest(w[0], w[1], boxes).0)
            .fold(0.0f64, f64::max);
        let contacts = self
            .contacts
            .iter()
            .zip(&points[1..])
            .map(|(c, p)| (c.obstacle, *p))
            .collect();
        Solved {
            length_m,
            contacts,
            penetration_m,
        }
    }

    /// The path's points: eyelet, contacts, hook.
    fn points(&self, start: [f64; 3], end: [f64; 3], boxes: &[PlacedBox]) -> Vec<[f64; 3]> {
        let mut p = Vec::with_capacity(self.contacts.len() + 2);
        p.push(start);
        p.extend(self.contacts.iter().map(|c| contact_point(c, boxes)));
        p.push(end);
        p
    }

    /// The points before and after contact `i`.
    fn neighbours(
        &self,
        i: usize,
        start: [f64; 3],
        end: [f64; 3],
        boxes: &[PlacedBox],
    ) -> ([f64; 3], [f64; 3]) {
        let a = if i == 0 {
            start
        } else {
            contact_point(&self.contacts[i - 1], boxes)
        };
        let b = self
            .contacts
            .get(i + 1)
            .map_or(end, |c| contact_point(c, boxes));
        (a, b)
    }
}

/// Where a contact is in the world.
fn contact_point(c: &Contact, boxes: &[PlacedBox]) -> [f64; 3] {
    let (a, b) = boxes[c.obstacle].edge(c.edge);
    lerp(a, b, c.s)
}

/// The deepest any box holds the segment `a`–`b`: the depth, m, and which box.
fn deepest(a: [f64; 3], b: [f64; 3], boxes: &[PlacedBox]) -> (f64, usize) {
    boxes
        .iter()
        .enumerate()
        .map(|(k, o)| (o.segment_depth(a, b), k))
        .fold((f64::NEG_INFINITY, 0), |m, d| if d.0 > m.0 { d } else { m })
}

/// A new contact on box `o` for a segment `a`–`b` that has just begun to pass through it: the
/// point of the box's edges that makes `a` → point → `b` shortest while both segments clear every
/// box (a segment enters a box a little at a time, so the shortest detour is the near side); if
/// no edge clears them all, the one that passes least deep (a wrap that needs more contacts gets
/// them next).
fn first_contact(o: usize, a: [f64; 3], b: [f64; 3], boxes: &[PlacedBox]) -> Option<Contact> {
    boxes.get(o)?;
    let candidates: Vec<Contact> = (0..12)
        .map(|edge| Contact {
            obstacle: o,
            edge,
            s: 0.5,
        })
        .collect();
    Some(best_of(&candidates, a, b, boxes))
}

/// Contact `c` slid along its edge to its best point between `a` and `b`, and, when that is a
/// corner of the box, onto whichever edge of that corner is better.
fn slide(c: Contact, a: [f64; 3], b: [f64; 3], boxes: &[PlacedBox]) -> Contact {
    let Some(placed) = boxes.get(c.obstacle) else {
        return c;
    };
    let (e0, e1) = placed.edge(c.edge);
    let (s, _) = shortest_along(a, b, e0, e1);
    let here = Contact { s, ..c };
    if s > 1e-9 && s < 1.0 - 1e-9 {
        return here;
    }
    // At a corner: its three edges.
    let axis = c.edge / 4;
    let mut signs = [0.0f64; 3];
    signs[(axis + 1) % 3] = if c.edge & 1 == 0 { 1.0 } else { -1.0 };
    signs[(axis + 2) % 3] = if c.edge & 2 == 0 { 1.0 } else { -1.0 };
    signs[axis] = if s >= 0.5 { 1.0 } else { -1.0 };
    let mut candidates = vec![here];
    for other in 0..3 {
        if other == axis {
            continue;
        }
        let (u, v) = ((other + 1) % 3, (other + 2) % 3);
        let edge = 4 * other + usize::from(signs[u] < 0.0) + 2 * usize::from(signs[v] < 0.0);
        candidates.push(Contact {
            obstacle: c.obstacle,
            edge,
            s: 0.5,
        });
    }
    best_of(&candidates, a, b, boxes)
}

/// Of `candidates` (each optimised along its own edge), the one that makes `a` → point → `b`
/// shortest while both segments clear every box, or, if none does, the one that passes least
/// deep. The first candidate wins ties.
fn best_of(candidates: &[Contact], a: [f64; 3], b: [f64; 3], boxes: &[PlacedBox]) -> Contact {
    let mut clear: Option<(f64, Contact)> = None;
    let mut least: Option<(f64, Contact)> = None;
    for c in candidates {
        let (e0, e1) = boxes[c.obstacle].edge(c.edge);
        let (s, length) = shortest_along(a, b, e0, e1);
        let c = Contact { s, ..*c };
        let p = contact_point(&c, boxes);
        let depth = deepest(a, p, boxes).0.max(deepest(p, b, boxes).0);
        if depth <= CLEAR_M {
            if clear.is_none_or(|(l, _)| length < l - 1e-12) {
                clear = Some((length, c));
            }
        } else {
            let score = depth + 1e-3 * length;
            if least.is_none_or(|(l, _)| score < l) {
                least = Some((score, c));
            }
        }
    }
    clear.or(least).map_or(candidates[0], |(_, c)| c)
}

/// The point of the edge `e0`–`e1` that makes `|a − p| + |p − b|` least (convex along the edge:
/// golden-section search): its place along the edge, 0..1, and the length.
fn shortest_along(a: [f64; 3], b: [f64; 3], e0: [f64; 3], e1: [f64; 3]) -> (f64, f64) {
    let f = |s: f64| {
        let p = lerp(e0, e1, s);
        norm(sub(p, a)) + norm(sub(b, p))
    };
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let mut x1 = hi - g * (hi - lo);
    let mut x2 = lo + g * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..EDGE_ITERATIONS {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = f(x2);
        }
    }
    let s = 0.5 * (lo + hi);
    let ends = [(0.0, f(0.0)), (1.0, f(1.0)), (s, f(s))];
    ends.into_iter()
        .fold((s, f64::INFINITY), |m, e| if e.1 < m.1 { e } else { m })
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn lerp(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * s)
}

/// The unit vector from `a` towards `b` (0 if they meet).
pub(crate) fn unit(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let d = sub(b, a);
    let n = norm(d);
    if n > 1e-12 {
        d.map(|c| c / n)
    } else {
        [0.0; 3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The body's box of Slimdog (48.5 x 26 x 6 cm), level at the origin.
    fn body_at(roll_rad: f64) -> PlacedBox {
        let (s, c) = (0.5 * roll_rad).sin_cos();
        PlacedBox {
            frame: Frame::from_pose([s, 0.0, 0.0, c], [0.0, 0.0, 0.0]),
            half: [0.2425, 0.13, 0.03],
        }
    }

    #[test]
    fn a_clear_line_is_straight() {
        let boxes = [body_at(0.0)];
        let mut path = LinePath::default();
        let start = [0.12, 0.155, -0.03];
        let end = [0.0, 0.0, 1.5];
        let s = path.solve(start, end, &boxes);
        assert!(s.contacts.is_empty());
        assert!((s.length_m - norm(sub(end, start))).abs() < 1e-12);
        assert_eq!(s.penetration_m, 0.0);
    }

    /// Rolled so the hook is across the body from the eyelet (in the y–z section), the line
    /// wraps the body's top long edge on the eyelet's side: one contact there, the path as
    /// long as the two straight pieces, and nowhere inside the box.
    #[test]
    fn a_rolled_body_is_wrapped_over_its_top_edge() {
        // Rolled right side down (negative about x), the hook is towards -y in the body's frame,
        // across the body from the left eyelet.
        let roll = -60f64.to_radians();
        let body = body_at(roll);
        let boxes = [body];
        let start = body.frame.to_world([0.0, 0.155, -0.03]);
        let end = [0.0, 0.0, 1.5];
        assert!(
            body.segment_depth(start, end) > 0.01,
            "the straight line cuts the body"
        );
        let mut path = LinePath::default();
        let s = path.solve(start, end, &boxes);
        assert_eq!(s.contacts.len(), 1, "{s:?}");
        let corner = body.frame.to_world([0.0, 0.13, 0.03]);
        assert!(norm(sub(s.contacts[0].1, corner)) < 1e-6, "{s:?}");
        let expected = norm(sub(corner, start)) + norm(sub(end, corner));
        assert!((s.length_m - expected).abs() < 1e-6);
        assert!(s.penetration_m <= CLEAR_M, "{s:?}");
    }

    /// Turned past 90° the line wraps both top edges and stays over the top (the way under the
    /// bottom is shorter by then, but the string cannot get there); rolling back it lets go of
    /// them again.
    #[test]
    fn a_body_rolled_past_its_side_takes_two_contacts_and_lets_go_rolling_back() {
        let mut path = LinePath::default();
        let end = [0.0, 0.0, 1.5];
        let mut most = 0;
        for deg in (0..=150).chain((0..150).rev()) {
            let body = body_at(-f64::from(deg).to_radians());
            let start = body.frame.to_world([0.0, 0.155, -0.03]);
            let s = path.solve(start, end, &[body]);
            assert!(s.penetration_m <= CLEAR_M, "{deg}°: {s:?}");
            most = most.max(s.contacts.len());
            if deg > 95 {
                let over_top = s
                    .contacts
                    .iter()
                    .all(|(_, p)| body.frame.to_local(*p)[2] > 0.029);
                assert!(s.contacts.len() == 2 && over_top, "{deg}°: {s:?}");
            }
            if deg < 15 {
                assert!(s.contacts.is_empty(), "{deg}°: {s:?}");
            }
        }
        assert_eq!(most, 2);
    }

    #[test]
    fn frames_round_trip() {
        let f = Frame::from_pose([0.1, -0.3, 0.2, (1.0f64 - 0.14).sqrt()], [0.5, -1.0, 2.0]);
        let p = [0.3, 0.2, -0.7];
        let back = f.to_local(f.to_world(p));
        assert!(norm(sub(back, p)) < 1e-12);
    }
}
