//! Slimdog on its rig as a rapier3d world: a body and four 3-joint legs as one multibody
//! (reduced coordinates: exact joint limits, the servos' reflected rotor inertia and gear-train
//! friction per joint), driven like geared hobby position servos; capsule colliders on every link
//! against the ground and against each other; elastic rope lines from the gauge's hook to the
//! body that wrap the robot where a straight line would pass through it (`crate::rope`).
//!
//! World frame: z up, ground at z = 0, the rig's centre at x = y = 0, the robot facing +x. The
//! body frame and joint conventions are those of `slimdog_robot` (all link frames line up with
//! the body when every joint angle is 0, legs straight down).

use rapier3d::prelude::*;
use slimdog_config::{MAX_ROPE_LINES, RobotConfig, SERVO_COUNT};
use slimdog_protocol::MAX_LINE_CONTACTS;
use slimdog_robot::{Geometry, LegAngles, ServoMap};

use crate::operator::{Hold, OperatorAction};

/// Collision group of the ground.
const GROUND_GROUP: Group = Group::GROUP_1;
/// Collision group of the body.
const BODY_GROUP: Group = Group::GROUP_2;
/// Collision groups of the four legs (FL, FR, RL, RR): a leg's own links never collide with
/// each other (neighbours are jointed; the hip bracket and the shank cannot meet).
const LEG_GROUPS: [Group; 4] = [
    Group::GROUP_3,
    Group::GROUP_4,
    Group::GROUP_5,
    Group::GROUP_6,
];

/// Why the world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// rapier refused a joint of the leg tree (a bug: the tree is built root first).
    #[error("slimdog-sim: rapier refused the multibody joint of leg {leg}, link {link}")]
    Joint {
        /// Leg index.
        leg: usize,
        /// Link index within the leg.
        link: usize,
    },
}

/// The servo drive of one joint, as the device last set it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoState {
    /// The target angle latched at the last pulse refresh, rad (None: no pulse, limp).
    pub target_rad: Option<f64>,
}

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

/// Figures of the world after a step (for the sensors and the ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyState {
    /// Body centre in the world, m.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w.
    pub orientation_xyzw: [f64; 4],
    /// Linear velocity, world, m/s.
    pub velocity: [f64; 3],
    /// Angular velocity, world, rad/s.
    pub angular_velocity: [f64; 3],
    /// Linear acceleration of the body centre over the last step, world, m/s².
    pub acceleration: [f64; 3],
}

/// One leg's bodies and colliders.
#[derive(Debug, Clone)]
struct LegParts {
    links: [RigidBodyHandle; 3],
    colliders: [ColliderHandle; 3],
    foot: ColliderHandle,
}

/// One rope line as the world uses it.
#[derive(Debug, Clone, Copy)]
struct Line {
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
struct Obstacle {
    /// The rigid body it belongs to.
    body: RigidBodyHandle,
    /// Its centre in that body's frame, m (its edges along the body's axes).
    centre: [f64; 3],
    /// Half extents, m.
    half: [f64; 3],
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
struct RopeParts {
    lines: std::ops::Range<usize>,
    stiffness: f64,
    damping: f64,
    sliding: bool,
}

/// The simulated robot and rig.
pub struct World {
    physics: PhysicsWorld,
    body: RigidBodyHandle,
    ground: ColliderHandle,
    body_collider: ColliderHandle,
    legs: Vec<LegParts>,
    /// Any joint of the multibody (they all share it).
    multibody: MultibodyJointHandle,
    /// Index of each joint's degree of freedom in the multibody (joint index order).
    dof: [usize; SERVO_COUNT],
    geometry: Geometry,
    servo_map: ServoMap,
    servos: [ServoState; SERVO_COUNT],
    servo_gain: f64,
    stall_torque: f64,
    back_emf_damping: f64,
    limp_damping: f64,
    deadband_rad: [f64; SERVO_COUNT],
    rope: Rope,
    lines: Vec<Line>,
    /// Each line's path around the robot, kept from step to step.
    paths: Vec<crate::rope::LinePath>,
    /// What the lines wrap.
    obstacles: Vec<Obstacle>,
    ropes: Vec<RopeParts>,
    body_half_extents: [f64; 3],
    dt: f64,
    time_s: f64,
    steps: u64,
    last_velocity: [f64; 3],
    last_acceleration: [f64; 3],
    prev_angular_velocity: [f64; 3],
    prev_orientation: Rotation,
    /// The body and the twelve links.
    all_bodies: [RigidBodyHandle; 1 + SERVO_COUNT],
    /// A push for the next step: force (world, N) at a point (body frame, m).
    pending_push: Option<([f64; 3], [f64; 3])>,
    /// A torque on the body for the next step, world, N·m (a self-test's hands turning it).
    pending_twist: Option<[f64; 3]>,
    /// The operator's grip on the body (the calibration bench), while they hold it.
    hold: Option<Hold>,
    /// A test mass hanging on the gauge's hook, its weight, N (the calibration's known load).
    hook_load_n: f64,
    /// The bench the operator works on.
    bench: slimdog_config::BenchConfig,
    /// The body's length and width, m (the grip's inertia).
    body_plan_m: [f64; 2],
    /// The robot's weight, N.
    weight_n: f64,
    /// Each servo's drive torque in the last step, N·m (0 in the dead band and unpowered).
    drive_nm: [f64; SERVO_COUNT],
    /// Whether each servo's drive was at its limit in the last step.
    drive_saturated: [bool; SERVO_COUNT],
    /// Whether each servo was powered (had a target) in the last step.
    powered: [bool; SERVO_COUNT],
    /// The wear meter.
    wear: crate::wear::WearMeter,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("time_s", &self.time_s)
            .field("steps", &self.steps)
            .field("rope", &self.rope)
            .finish_non_exhaustive()
    }
}

fn v3(v: Vector) -> [f64; 3] {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

fn vec(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

/// Mass properties of a solid box of `mass` kg with edge lengths `size` m, centred.
fn cuboid_mass(mass: f64, size: [f64; 3]) -> MassProperties {
    let [a, b, c] = size;
    let inertia = [
        mass * (b * b + c * c) / 12.0,
        mass * (a * a + c * c) / 12.0,
        mass * (a * a + b * b) / 12.0,
    ];
    MassProperties::new(Vector::ZERO, mass as f32, vec(inertia))
}

/// Principal inertia of a solid cylinder of `mass` kg, `radius` and `length` m, about its centre:
/// (across, along).
fn cylinder_inertia(mass: f64, radius: f64, length: f64) -> (f32, f32) {
    let across = mass * (3.0 * radius * radius + length * length) / 12.0;
    let along = mass * radius * radius / 2.0;
    (across as f32, along as f32)
}

/// A collider that belongs to `member` and meets `filter`.
fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// Rotation of a link with joint angles: hip link Rx(a), upper Rx(a)Ry(b), lower Rx(a)Ry(b+c).
fn link_rotations(q: LegAngles) -> [Rotation; 3] {
    let rx = Rotation::from_axis_angle(Vector::X, q[0] as f32);
    let ry1 = Rotation::from_axis_angle(Vector::Y, q[1] as f32);
    let ry2 = Rotation::from_axis_angle(Vector::Y, (q[1] + q[2]) as f32);
    [rx, rx * ry1, rx * ry2]
}

/// The joint axes of a leg in the parent link's frame: hip roll about x, hip pitch and knee
/// about y.
const JOINT_AXES: [Vector; 3] = [Vector::X, Vector::Y, Vector::Y];

impl World {
    /// Build the world for `robot`, standing with joint angles `q0` (rad, joint index order) and
    /// the hips `hip_height_m` above the ground, at the rig's centre, with no rope.
    pub fn new(
        robot: &RobotConfig,
        servo_map: ServoMap,
        q0: &[f64; SERVO_COUNT],
        hip_height_m: f64,
    ) -> Result<Self, ModelError> {
        let geometry = Geometry::new(robot);
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -slimdog_config::GRAVITY_M_S2 as f32);
        let ip = &mut physics.integration_parameters;
        ip.dt = robot.sim.physics_dt_s as f32;
        ip.num_solver_iterations = robot.sim.solver_iterations as usize;
        ip.num_internal_pgs_iterations = robot.sim.internal_pgs_iterations as usize;
        ip.warmstart_joints = true;

        let sim = &robot.sim;
        let all_legs = LEG_GROUPS.iter().fold(Group::NONE, |acc, g| acc | *g);
        // Friction and restitution: each part carries its own coefficient and a contact takes
        // the smaller (the ground's is the largest of them, so a part on the ground gets its own).
        let material = |b: ColliderBuilder, friction: f64| {
            b.friction(friction as f32)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .restitution(sim.restitution as f32)
                .density(0.0)
        };

        // Ground: a large fixed slab whose top face is z = 0.
        let ground_body = physics
            .bodies
            .insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.5)));
        let ground_collider = material(
            ColliderBuilder::cuboid(20.0, 20.0, 0.5),
            sim.ground_friction.max(sim.link_friction),
        )
        .collision_groups(groups(GROUND_GROUP, BODY_GROUP | all_legs));
        let ground =
            physics
                .colliders
                .insert_with_parent(ground_collider, ground_body, &mut physics.bodies);

        // Body: the frame between the hip-roll axes, its full length, its thickness.
        let r = &robot.robot;
        let g = &robot.geometry;
        let body_size = [r.body_length_m, 2.0 * g.hip_y_m, r.body_thickness_m];
        let base = [0.0, 0.0, hip_height_m];
        let body = physics.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(vec(base))
                .can_sleep(false)
                .additional_mass_properties(cuboid_mass(r.body_mass_kg, body_size)),
        );
        let body_collider = material(
            ColliderBuilder::cuboid(
                (body_size[0] / 2.0) as f32,
                (body_size[1] / 2.0) as f32,
                (body_size[2] / 2.0) as f32,
            ),
            sim.link_friction,
        )
        .collision_groups(groups(BODY_GROUP, GROUND_GROUP | all_legs));
        let body_collider =
            physics
                .colliders
                .insert_with_parent(body_collider, body, &mut physics.bodies);

        let mut legs = Vec::with_capacity(4);
        let mut multibody = None;
        // What the rope lines wrap: the body, and each leg's hip bracket and upper leg as the
        // boxes around their capsules (a servo and its bracket are boxes). The 1 cm shanks
        // below the knees are left out: a line may pass through one, and that is not counted
        // in the penetration either.
        let mut obstacles = vec![Obstacle {
            body,
            centre: [0.0; 3],
            half: body_size.map(|v| v / 2.0),
        }];
        for leg in 0..4 {
            let s = geometry.side[leg];
            let q: LegAngles = [q0[3 * leg], q0[3 * leg + 1], q0[3 * leg + 2]];
            let rots = link_rotations(q);
            let points = geometry.leg_points(leg, q);
            let hip = geometry.hip[leg];
            let origins = [hip, points[0], points[1]];
            let masses = [g.hip_mass_kg, g.upper_leg_mass_kg, g.lower_leg_mass_kg];
            let lengths = [g.hip_offset_m, g.upper_leg_m, g.lower_leg_m];
            let radii = [g.link_radius_m, g.link_radius_m, g.shank_radius_m];
            // Centres of mass in each link's own frame.
            let coms = [
                [0.0, s * g.hip_offset_m / 2.0, 0.0],
                [0.0, 0.0, -g.upper_leg_m * g.upper_leg_com_ratio],
                [0.0, 0.0, -g.lower_leg_m * g.lower_leg_com_ratio],
            ];
            // Each link's far end in its own frame: the hip bracket runs outwards along y, the
            // legs down along -z.
            let ends = [
                Vector::new(0.0, (s * g.hip_offset_m) as f32, 0.0),
                Vector::new(0.0, 0.0, -g.upper_leg_m as f32),
                Vector::new(0.0, 0.0, -g.lower_leg_m as f32),
            ];
            let others = all_legs & !LEG_GROUPS[leg];
            let mut links = [body; 3];
            let mut colliders = [ground; 3];
            for k in 0..3 {
                // Solid cylinders of the link's radius along the link.
                let (across, along) = cylinder_inertia(masses[k], radii[k], lengths[k]);
                let inertia = if k == 0 {
                    Vector::new(across, along, across)
                } else {
                    Vector::new(across, across, along)
                };
                let origin = [
                    base[0] + origins[k][0],
                    base[1] + origins[k][1],
                    base[2] + origins[k][2],
                ];
                links[k] = physics.bodies.insert(
                    RigidBodyBuilder::dynamic()
                        .pose(Pose::from_parts(vec(origin), rots[k]))
                        .can_sleep(false)
                        .additional_mass_properties(MassProperties::new(
                            vec(coms[k]),
                            masses[k] as f32,
                            inertia,
                        )),
                );
                // The hip bracket sits against the body at the hip: it meets only the ground and
                // the other legs; the upper and lower legs also meet the body.
                let filter = if k == 0 {
                    GROUND_GROUP | others
                } else {
                    GROUND_GROUP | BODY_GROUP | others
                };
                let shape =
                    ColliderBuilder::capsule_from_endpoints(Vector::ZERO, ends[k], radii[k] as f32);
                let collider = material(shape, sim.link_friction)
                    .collision_groups(groups(LEG_GROUPS[leg], filter));
                colliders[k] =
                    physics
                        .colliders
                        .insert_with_parent(collider, links[k], &mut physics.bodies);
                if k < 2 {
                    let end = v3(ends[k]);
                    obstacles.push(Obstacle {
                        body: links[k],
                        centre: end.map(|c| c / 2.0),
                        half: end.map(|c| c.abs() / 2.0 + radii[k]),
                    });
                }
            }
            let foot_collider = material(
                ColliderBuilder::ball(g.foot_radius_m as f32).translation(ends[2]),
                sim.ground_friction,
            )
            .collision_groups(groups(LEG_GROUPS[leg], GROUND_GROUP | BODY_GROUP | others));
            let foot =
                physics
                    .colliders
                    .insert_with_parent(foot_collider, links[2], &mut physics.bodies);

            let anchors = [
                (body, links[0], vec(hip)),
                (links[0], links[1], ends[0]),
                (links[1], links[2], ends[1]),
            ];
            for (k, (parent, child, anchor)) in anchors.into_iter().enumerate() {
                let cal = &servo_map.joints[3 * leg + k];
                let joint = RevoluteJointBuilder::new(JOINT_AXES[k])
                    .local_anchor1(anchor)
                    .local_anchor2(Vector::ZERO)
                    .limits([cal.min_rad as f32, cal.max_rad as f32])
                    .contacts_enabled(false);
                let handle = physics
                    .multibody_joints
                    .insert(parent, child, joint, true)
                    .ok_or(ModelError::Joint { leg, link: k })?;
                multibody.get_or_insert(handle);
            }
            legs.push(LegParts {
                links,
                colliders,
                foot,
            });
        }
        let multibody = multibody.ok_or(ModelError::Joint { leg: 0, link: 0 })?;

        // The multibody's generalized coordinates start at zero (root at the origin, legs
        // straight): move them to the pose built above, and set each joint's servo figures.
        let model = &robot.servo_model;
        let mut dof = [0usize; SERVO_COUNT];
        {
            let links = &legs;
            let (mb, _) = physics
                .multibody_joints
                .get_mut_internal(multibody)
                .ok_or(ModelError::Joint { leg: 0, link: 0 })?;
            mb.forward_kinematics(&physics.bodies, false);
            let mut disp = vec![0.0f32; mb.ndofs()];
            disp[0] = base[0] as f32;
            disp[1] = base[1] as f32;
            disp[2] = base[2] as f32;
            for (leg, parts) in links.iter().enumerate() {
                for k in 0..3 {
                    let j = 3 * leg + k;
                    let link = mb
                        .links()
                        .find(|l| l.rigid_body_handle() == parts.links[k])
                        .ok_or(ModelError::Joint { leg, link: k })?;
                    dof[j] = link.assembly_id();
                }
            }
            for j in 0..SERVO_COUNT {
                disp[dof[j]] = q0[j] as f32;
                mb.armature_mut()[dof[j]] = model.armature_kg_m2 as f32;
                mb.frictions_mut()[dof[j]] = model.friction_nm as f32;
                mb.damping_mut()[dof[j]] = model.limp_damping_nm_s_per_rad as f32;
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(&physics.bodies, false);
            mb.update_rigid_bodies(&mut physics.bodies, true);
        }

        let mut deadband_rad = [0.0; SERVO_COUNT];
        for (j, d) in deadband_rad.iter_mut().enumerate() {
            *d = model.deadband_us / servo_map.joints[j].us_per_rad;
        }
        let limits: [(f64, f64); SERVO_COUNT] =
            std::array::from_fn(|j| (servo_map.joints[j].min_rad, servo_map.joints[j].max_rad));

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
        let line_count = lines.len();
        let mut all_bodies = [body; 1 + SERVO_COUNT];
        for (leg, parts) in legs.iter().enumerate() {
            all_bodies[1 + 3 * leg..4 + 3 * leg].copy_from_slice(&parts.links);
        }

        let mut world = Self {
            physics,
            body,
            ground,
            body_collider,
            legs,
            multibody,
            dof,
            geometry,
            servo_map,
            servos: [ServoState { target_rad: None }; SERVO_COUNT],
            servo_gain: model.position_gain_nm_per_rad,
            stall_torque: model.stall_torque_nm,
            back_emf_damping: model.stall_torque_nm / model.no_load_speed_rad_s,
            limp_damping: model.limp_damping_nm_s_per_rad,
            deadband_rad,
            rope: Rope {
                support_height_m: None,
                tension_n: 0.0,
                line_tension_n: [0.0; MAX_ROPE_LINES],
                line_count,
                line_contacts_m: [[[0.0; 3]; MAX_LINE_CONTACTS]; MAX_ROPE_LINES],
                line_contact_count: [0; MAX_ROPE_LINES],
                line_penetration_m: 0.0,
            },
            paths: vec![crate::rope::LinePath::default(); line_count],
            lines,
            obstacles,
            ropes,
            body_half_extents: body_size.map(|v| v / 2.0),
            dt: robot.sim.physics_dt_s,
            time_s: 0.0,
            steps: 0,
            last_velocity: [0.0; 3],
            last_acceleration: [0.0; 3],
            prev_angular_velocity: [0.0; 3],
            prev_orientation: Rotation::IDENTITY,
            all_bodies,
            pending_push: None,
            pending_twist: None,
            hold: None,
            hook_load_n: 0.0,
            bench: robot.bench.clone(),
            body_plan_m: [r.body_length_m, r.body_width_m],
            weight_n: robot.weight_n(),
            drive_nm: [0.0; SERVO_COUNT],
            drive_saturated: [false; SERVO_COUNT],
            powered: [false; SERVO_COUNT],
            wear: crate::wear::WearMeter::new(&robot.wear, limits),
        };
        world.set_servo_targets(&[None; SERVO_COUNT]);
        Ok(world)
    }

    /// The servo map in use.
    pub fn servo_map(&self) -> &ServoMap {
        &self.servo_map
    }

    /// The robot's geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Physics steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The physics time step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Go on from another world's clock (a re-stood robot keeps the device time running).
    pub fn continue_clock(&mut self, time_s: f64, steps: u64) {
        self.time_s = time_s;
        self.steps = steps;
    }

    /// Go on from `old` (a re-stand builds a new world): its clock and its wear counters.
    pub fn continue_from(&mut self, old: &World) {
        self.continue_clock(old.time_s, old.steps);
        self.wear = old.wear.clone();
        self.hold = old.hold;
        self.hook_load_n = old.hook_load_n;
    }

    /// A support command arrived (a trial starts), or the servos went off: the wear meter marks
    /// a new segment.
    pub fn mark_wear_segment(&mut self) {
        self.wear.mark_segment();
    }

    /// The wear counters now.
    pub fn wear(&self) -> slimdog_protocol::shm::WearCounters {
        self.wear.counters()
    }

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

    /// Set the servo targets: Some(angle) per joint drives it, None makes it limp. A servo's
    /// motor brakes by its back-EMF while powered; unpowered (motor open), only the gear train
    /// drags.
    pub fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]) {
        let powered_before = self.servos.map(|s| s.target_rad.is_some());
        for (s, t) in self.servos.iter_mut().zip(targets) {
            s.target_rad = *t;
        }
        let powered = self.servos.map(|s| s.target_rad.is_some());
        if powered == powered_before && self.steps > 0 {
            return;
        }
        let (emf, limp) = (self.back_emf_damping as f32, self.limp_damping as f32);
        if let Some((mb, _)) = self
            .physics
            .multibody_joints
            .get_mut_internal(self.multibody)
        {
            for (j, on) in powered.iter().enumerate() {
                mb.damping_mut()[self.dof[j]] = if *on { emf } else { limp };
            }
        }
    }

    /// The current servo targets.
    pub fn servo_targets(&self) -> [Option<f64>; SERVO_COUNT] {
        self.servos.map(|s| s.target_rad)
    }

    /// Angle and rate of each joint, rad and rad/s (joint index order).
    pub fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]) {
        let mut angles = [0.0; SERVO_COUNT];
        let mut rates = [0.0; SERVO_COUNT];
        let bodies = &self.physics.bodies;
        for (leg, parts) in self.legs.iter().enumerate() {
            let chain = [self.body, parts.links[0], parts.links[1], parts.links[2]];
            for k in 0..3 {
                let (Some(parent), Some(child)) = (bodies.get(chain[k]), bodies.get(chain[k + 1]))
                else {
                    continue;
                };
                let rel = parent.rotation().inverse() * *child.rotation();
                let axial = JOINT_AXES[k].dot(Vector::new(rel.x, rel.y, rel.z));
                let angle = 2.0 * f64::from(axial).atan2(f64::from(rel.w));
                let wrapped = if angle > std::f64::consts::PI {
                    angle - std::f64::consts::TAU
                } else if angle < -std::f64::consts::PI {
                    angle + std::f64::consts::TAU
                } else {
                    angle
                };
                let axis_world = *parent.rotation() * JOINT_AXES[k];
                let rate = (child.angvel() - parent.angvel()).dot(axis_world);
                angles[3 * leg + k] = wrapped;
                rates[3 * leg + k] = f64::from(rate);
            }
        }
        (angles, rates)
    }

    /// The servos' drive torques for this step: `gain × error`, saturated at the stall torque,
    /// off inside the dead band and when unpowered. The back-EMF (`stall / no-load speed` per
    /// rad/s, applied implicitly by the multibody's joint damping) completes the torque-speed
    /// line: at speed ω the drive nets `stall − b·ω` forwards and up to `stall + b·ω` braking.
    /// Each torque acts on the child link and, opposite, on its parent.
    fn apply_servos(&mut self) {
        let (angles, _) = self.joint_states();
        self.drive_nm = [0.0; SERVO_COUNT];
        self.drive_saturated = [false; SERVO_COUNT];
        self.powered = self.servos.map(|s| s.target_rad.is_some());
        for (leg, parts) in self.legs.iter().enumerate() {
            let chain = [self.body, parts.links[0], parts.links[1], parts.links[2]];
            for k in 0..3 {
                let j = 3 * leg + k;
                let Some(target) = self.servos[j].target_rad else {
                    continue;
                };
                let target = self.servo_map.clamp_angle(j, target);
                let error = target - angles[j];
                if error.abs() <= self.deadband_rad[j] {
                    continue;
                }
                let drive = self.servo_gain * error;
                let torque = drive.clamp(-self.stall_torque, self.stall_torque);
                self.drive_nm[j] = torque;
                self.drive_saturated[j] = drive.abs() >= self.stall_torque;
                let Some(parent) = self.physics.bodies.get(chain[k]) else {
                    continue;
                };
                let axis = (*parent.rotation() * JOINT_AXES[k]) * torque as f32;
                if let Some(p) = self.physics.bodies.get_mut(chain[k]) {
                    p.add_torque(-axis, false);
                }
                if let Some(c) = self.physics.bodies.get_mut(chain[k + 1]) {
                    c.add_torque(axis, false);
                }
            }
        }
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
    fn apply_rope(&mut self) {
        use crate::rope::{dot, sub as vsub, unit};
        let mut tensions = [0.0f64; MAX_ROPE_LINES];
        let mut gauge = 0.0;
        self.rope.line_contact_count = [0; MAX_ROPE_LINES];
        self.rope.line_penetration_m = 0.0;
        if self.rope.support_height_m.is_none() {
            self.rope.tension_n = self.hook_load_n;
            self.rope.line_tension_n = tensions;
            return;
        }
        let boxes = self.placed_obstacles();
        let Some(body) = self.physics.bodies.get(self.body) else {
            return;
        };
        // Per line: its points (the eyelet's body, by obstacle index, and where), its stretch
        // and the stretch's rate.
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
            // dL/dt = −u₁·v(eyelet) + Σ (u_k − u_{k+1})·v(contact k), u_k along segment k.
            let mut rate = 0.0;
            for (k, (o, p)) in points.iter().enumerate() {
                let before = (k > 0).then(|| unit(points[k - 1].1, *p));
                let after = unit(*p, points.get(k + 1).map_or(line.anchor, |q| q.1));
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
            paths.push(LineNow {
                points,
                stretch_m: solved.length_m - line.rest_m,
                rate_m_s: rate,
            });
        }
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
        self.rope.tension_n = gauge + self.hook_load_n;
        self.rope.line_tension_n = tensions;
    }

    /// Advance the world by one physics step.
    pub fn step(&mut self) {
        for h in self.all_bodies {
            if let Some(b) = self.physics.bodies.get_mut(h) {
                b.reset_forces(false);
                b.reset_torques(false);
            }
        }
        if let Some(body) = self.physics.bodies.get(self.body) {
            self.prev_angular_velocity = v3(body.angvel());
            self.prev_orientation = *body.rotation();
        }
        self.apply_servos();
        self.apply_rope();
        self.apply_hold();
        if let Some(torque) = self.pending_twist.take()
            && let Some(body) = self.physics.bodies.get_mut(self.body)
        {
            body.add_torque(vec(torque), false);
        }
        if let Some((force, point)) = self.pending_push.take()
            && let Some(body) = self.physics.bodies.get_mut(self.body)
        {
            let p = body.position().transform_point(vec(point));
            body.add_force_at_point(vec(force), p, false);
        }
        self.physics.step();
        self.steps += 1;
        self.time_s = self.steps as f64 * self.dt;
        let loads = self.step_loads();
        self.wear.step(&loads);
        if let Some(body) = self.physics.bodies.get(self.body) {
            let v = v3(body.linvel());
            for ((a, new), old) in self
                .last_acceleration
                .iter_mut()
                .zip(v)
                .zip(self.last_velocity)
            {
                *a = (new - old) / self.dt;
            }
            self.last_velocity = v;
        }
    }

    /// The body's state.
    pub fn body_state(&self) -> BodyState {
        let Some(body) = self.physics.bodies.get(self.body) else {
            return BodyState::default();
        };
        let q = body.rotation();
        BodyState {
            position: v3(body.translation()),
            orientation_xyzw: [
                f64::from(q.x),
                f64::from(q.y),
                f64::from(q.z),
                f64::from(q.w),
            ],
            velocity: v3(body.linvel()),
            angular_velocity: v3(body.angvel()),
            acceleration: self.last_acceleration,
        }
    }

    /// What a body-mounted IMU measures at a fraction `frac` (0..=1) of the last step: specific
    /// force (the step's acceleration minus gravity) and angular velocity (interpolated), both
    /// in the body frame at the interpolated orientation, m/s² and rad/s.
    pub fn imu_at(&self, frac: f64) -> ([f64; 3], [f64; 3]) {
        let Some(body) = self.physics.bodies.get(self.body) else {
            return ([0.0; 3], [0.0; 3]);
        };
        let f = frac.clamp(0.0, 1.0);
        let rot = self
            .prev_orientation
            .slerp(*body.rotation(), f as f32)
            .inverse();
        let w1 = v3(body.angvel());
        let w0 = self.prev_angular_velocity;
        let omega = [0, 1, 2].map(|i| w0[i] + (w1[i] - w0[i]) * f);
        let a = self.last_acceleration;
        let specific = [a[0], a[1], a[2] + slimdog_config::GRAVITY_M_S2];
        (v3(rot * vec(specific)), v3(rot * vec(omega)))
    }

    /// Rotate a world vector into the body frame.
    pub fn to_body_frame(&self, v: [f64; 3]) -> [f64; 3] {
        match self.physics.bodies.get(self.body) {
            Some(body) => v3(body.rotation().inverse() * vec(v)),
            None => v,
        }
    }

    /// The height of the whole robot's centre of gravity above the ground, m.
    pub fn cog_height_m(&self) -> f64 {
        self.cog_m()[2]
    }

    /// The whole robot's centre of gravity in the world, m.
    pub fn cog_m(&self) -> [f64; 3] {
        let mut mass = 0.0;
        let mut moment = [0.0; 3];
        for h in self.all_bodies {
            if let Some(b) = self.physics.bodies.get(h) {
                let m = f64::from(b.mass());
                mass += m;
                let c = v3(b.center_of_mass());
                for i in 0..3 {
                    moment[i] += m * c[i];
                }
            }
        }
        if mass > 0.0 {
            moment.map(|v| v / mass)
        } else {
            [0.0; 3]
        }
    }

    /// Whether each foot touches the ground.
    pub fn foot_contacts(&self) -> [bool; 4] {
        let mut out = [false; 4];
        for (o, leg) in out.iter_mut().zip(&self.legs) {
            *o = self
                .physics
                .narrow_phase
                .contact_pair(leg.foot, self.ground)
                .is_some_and(|p| p.has_any_active_contact());
        }
        out
    }

    /// The vertical force the ground pushes up on the feet over the last step, N (from the
    /// contact impulses the solver applied).
    pub fn foot_vertical_force_n(&self) -> f64 {
        self.foot_vertical_impulse_n_s() / self.dt
    }

    /// The ground's vertical impulse on the four feet over the last step, N·s.
    fn foot_vertical_impulse_n_s(&self) -> f64 {
        self.legs
            .iter()
            .filter_map(|leg| {
                self.physics
                    .narrow_phase
                    .contact_pair(leg.foot, self.ground)
            })
            .map(|pair| f64::from(pair.total_impulse().z).abs())
            .sum()
    }

    /// What the last step did to the robot, for the wear meter.
    fn step_loads(&self) -> crate::wear::StepLoads {
        let (angles, rates) = self.joint_states();
        let foot = self.foot_vertical_impulse_n_s();
        let (on_ground, link) = self.link_ground_impulse();
        // The motor's torque: the drive (duty x stall) less the back-EMF, which flows in the
        // dead band too (the motor braking); none unpowered (the motor open).
        let motor_torque_nm = std::array::from_fn(|j| {
            if self.powered[j] {
                self.drive_nm[j] - self.back_emf_damping * rates[j]
            } else {
                0.0
            }
        });
        crate::wear::StepLoads {
            dt_s: self.dt,
            foot_vertical_impulse_n_s: foot,
            static_load_n: (self.weight_n - self.rope.tension_n).max(0.0),
            link_impulse_n_s: link,
            link_on_ground: on_ground,
            motor_torque_nm,
            rate_rad_s: rates,
            saturated: self.drive_saturated,
            angle_rad: angles,
            target_rad: std::array::from_fn(|j| {
                self.servos[j]
                    .target_rad
                    .map(|t| self.servo_map.clamp_angle(j, t))
            }),
            rope_force_n: self.rope.tension_n,
        }
    }

    /// Whether any part of the robot but the feet touches the ground (a fall).
    pub fn body_or_link_on_ground(&self) -> bool {
        self.link_ground_impulse().0
    }

    /// Whether any part but the feet touched the ground in the last step, and the impulse of
    /// those touches, N·s. A touch is a contact the solver pushed on (its speculative contacts
    /// within the prediction distance are "active" without touching).
    fn link_ground_impulse(&self) -> (bool, f64) {
        let mut link = 0.0;
        let mut on_ground = false;
        let colliders =
            std::iter::once(self.body_collider).chain(self.legs.iter().flat_map(|l| l.colliders));
        for c in colliders {
            if let Some(pair) = self.physics.narrow_phase.contact_pair(c, self.ground) {
                let j = f64::from(pair.total_impulse().length());
                if j > 1e-9 {
                    on_ground = true;
                    link += j;
                }
            }
        }
        (on_ground, link)
    }

    /// The deepest penetration of any contact of the robot's colliders (with the ground or with
    /// each other) in the last step, m (0 when nothing overlaps).
    pub fn max_penetration_m(&self) -> f64 {
        let mut deepest = 0.0f64;
        let colliders = std::iter::once(self.body_collider).chain(
            self.legs
                .iter()
                .flat_map(|l| l.colliders.into_iter().chain(std::iter::once(l.foot))),
        );
        for c in colliders {
            for pair in self.physics.narrow_phase.contact_pairs_with(c) {
                if let PairContacts::Rigid(rigid) = &pair.contacts {
                    for m in &rigid.manifolds {
                        for p in &m.points {
                            deepest = deepest.max(-f64::from(p.dist));
                        }
                    }
                }
            }
        }
        deepest
    }

    /// How far each foot sinks into the ground, m (0 when above it).
    pub fn foot_penetrations_m(&self) -> [f64; 4] {
        let mut out = [0.0; 4];
        let radius = self.geometry.foot_radius;
        for (o, leg) in out.iter_mut().zip(&self.legs) {
            if let Some(c) = self.physics.colliders.get(leg.foot) {
                let z = f64::from(c.position().translation.z);
                *o = (radius - z).max(0.0);
            }
        }
        out
    }

    /// How deep any rope line's path ran inside any part it wraps (the body, a hip bracket, an
    /// upper leg) in the last step, m (0: every line clears them).
    pub fn rope_line_penetration_m(&self) -> f64 {
        self.rope.line_penetration_m
    }

    /// Total mass of the robot's bodies, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.all_bodies
            .iter()
            .filter_map(|h| self.physics.bodies.get(*h))
            .map(|b| f64::from(b.mass()))
            .sum()
    }

    /// The operator acts on the bench: holds the body level in the air, lets go, or hangs a
    /// mass on the gauge's hook.
    pub fn operate(&mut self, action: OperatorAction) {
        match action {
            OperatorAction::Hold => {
                let Some(body) = self.physics.bodies.get(self.body) else {
                    return;
                };
                let q = body.rotation();
                let (w, x, y, z) = (
                    f64::from(q.w),
                    f64::from(q.x),
                    f64::from(q.y),
                    f64::from(q.z),
                );
                let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
                self.hold = Some(Hold::new(
                    &self.bench,
                    self.time_s,
                    v3(body.translation()),
                    yaw,
                    self.weight_n / slimdog_config::GRAVITY_M_S2,
                    self.body_plan_m[0],
                    self.body_plan_m[1],
                ));
            }
            OperatorAction::Release => self.hold = None,
            OperatorAction::Hang(kg) => self.hook_load_n = kg * slimdog_config::GRAVITY_M_S2,
        }
    }

    /// Whether each servo was powered (had a target) in the last step, joint order.
    pub fn powered(&self) -> [bool; SERVO_COUNT] {
        self.powered
    }

    /// Whether the operator holds the body.
    pub fn held(&self) -> bool {
        self.hold.is_some()
    }

    /// The operator's grip for this step.
    fn apply_hold(&mut self) {
        let Some(hold) = self.hold else {
            return;
        };
        let Some(body) = self.physics.bodies.get_mut(self.body) else {
            return;
        };
        let target = Rotation::from_rotation_z(hold.yaw_rad() as f32);
        let mut error = target * body.rotation().inverse();
        if error.w < 0.0 {
            error = -error;
        }
        let (force, torque) = hold.wrench(
            self.time_s,
            v3(body.translation()),
            v3(body.linvel()),
            v3(error.to_scaled_axis()),
            v3(body.angvel()),
        );
        body.add_force(vec(force), false);
        body.add_torque(vec(torque), false);
    }

    /// Push the body: an impulse (world, N·s) at a point of its own frame (m), delivered as a
    /// force over the next physics step (the multibody takes forces, not velocity changes).
    pub fn push_body(&mut self, impulse_world: [f64; 3], point_body: [f64; 3]) {
        self.pending_push = Some((impulse_world.map(|j| j / self.dt), point_body));
    }

    /// Turn the body: a torque (world, N·m) over the next physics step.
    pub fn twist_body(&mut self, torque_world_nm: [f64; 3]) {
        self.pending_twist = Some(torque_world_nm);
    }

    /// rapier's own timing counters (enable with [`World::enable_counters`]).
    pub fn counters(&self) -> &rapier3d::counters::Counters {
        &self.physics.physics_pipeline.counters
    }

    /// Switch rapier's profiler counters on.
    pub fn enable_counters(&mut self) {
        self.physics.physics_pipeline.counters.enable();
    }
}
