//! Building the world: the ground, the body and the four legs as rapier bodies and capsule
//! colliders, the legs' revolute joints as one multibody posed in the starting pose with each
//! joint's servo figures, and the rig's lines; each step below adds its parts to rapier in the
//! order the world has always been built in (the simulation is deterministic, and its handles
//! and contact order follow that order).

use rapier3d::prelude::*;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::{Geometry, LegAngles, ServoMap, joint_at, leg_joints};

use super::support::{Obstacle, Rope, rig_lines};
use super::{JOINT_AXES, LegParts, ServoState, World, servo, v3, vec};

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

/// The four legs' collision groups together.
fn all_legs() -> Group {
    LEG_GROUPS.iter().fold(Group::NONE, |acc, g| acc | *g)
}

/// Friction and restitution: each part carries its own coefficient and a contact takes
/// the smaller (the ground's is the largest of them, so a part on the ground gets its own).
fn material(b: ColliderBuilder, friction: f64, robot: &RobotConfig) -> ColliderBuilder {
    b.friction(friction as f32)
        .friction_combine_rule(CoefficientCombineRule::Min)
        .restitution(robot.sim.restitution as f32)
        .density(0.0)
}

/// An empty physics world with the robot's gravity, time step and solver settings.
fn physics_world(robot: &RobotConfig) -> PhysicsWorld {
    let mut physics = PhysicsWorld::new();
    physics.gravity = Vector::new(0.0, 0.0, -slimdog_config::GRAVITY_M_S2 as f32);
    let ip = &mut physics.integration_parameters;
    ip.dt = robot.sim.physics_dt_s as f32;
    ip.num_solver_iterations = robot.sim.solver_iterations as usize;
    ip.num_internal_pgs_iterations = robot.sim.internal_pgs_iterations as usize;
    ip.warmstart_joints = true;
    physics
}

/// Ground: a large fixed slab whose top face is z = 0.
fn add_ground(physics: &mut PhysicsWorld, robot: &RobotConfig) -> ColliderHandle {
    let sim = &robot.sim;
    let ground_body = physics
        .bodies
        .insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.5)));
    let ground_collider = material(
        ColliderBuilder::cuboid(20.0, 20.0, 0.5),
        sim.ground_friction.max(sim.link_friction),
        robot,
    )
    .collision_groups(groups(GROUND_GROUP, BODY_GROUP | all_legs()));
    physics
        .colliders
        .insert_with_parent(ground_collider, ground_body, &mut physics.bodies)
}

/// Body: the frame between the hip-roll axes, its full length, its thickness, its centre at
/// `base`. Returns its rigid body, its collider and its size, m.
fn add_body(
    physics: &mut PhysicsWorld,
    robot: &RobotConfig,
    base: [f64; 3],
) -> (RigidBodyHandle, ColliderHandle, [f64; 3]) {
    let r = &robot.robot;
    let g = &robot.geometry;
    let body_size = [r.body_length_m, 2.0 * g.hip_y_m, r.body_thickness_m];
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
        robot.sim.link_friction,
        robot,
    )
    .collision_groups(groups(BODY_GROUP, GROUND_GROUP | all_legs()));
    let body_collider =
        physics
            .colliders
            .insert_with_parent(body_collider, body, &mut physics.bodies);
    (body, body_collider, body_size)
}

/// One leg's three links (hip bracket, upper leg, lower leg) as laid out at its starting joint
/// angles, the body's centre at `base`.
struct LegLayout {
    leg: usize,
    /// Each link's rotation.
    rots: [Rotation; 3],
    /// The hip in the body frame, m.
    hip: [f64; 3],
    /// Each link's origin relative to the body's centre, m.
    origins: [[f64; 3]; 3],
    /// The body's centre, world, m.
    base: [f64; 3],
    masses: [f64; 3],
    lengths: [f64; 3],
    radii: [f64; 3],
    /// Centres of mass in each link's own frame.
    coms: [[f64; 3]; 3],
    /// Each link's far end in its own frame.
    ends: [Vector; 3],
}

impl LegLayout {
    fn new(
        robot: &RobotConfig,
        geometry: &Geometry,
        leg: usize,
        q0: &[f64; SERVO_COUNT],
        base: [f64; 3],
    ) -> Self {
        let g = &robot.geometry;
        let s = geometry.side[leg];
        let q: LegAngles = std::array::from_fn(|k| q0[joint_at(leg, k)]);
        let rots = link_rotations(q);
        let points = geometry.leg_points(leg, q);
        let hip = geometry.hip[leg];
        Self {
            leg,
            rots,
            hip,
            origins: [hip, points[0], points[1]],
            base,
            masses: [g.hip_mass_kg, g.upper_leg_mass_kg, g.lower_leg_mass_kg],
            lengths: [g.hip_offset_m, g.upper_leg_m, g.lower_leg_m],
            radii: [g.link_radius_m, g.link_radius_m, g.shank_radius_m],
            // Centres of mass in each link's own frame.
            coms: [
                [0.0, s * g.hip_offset_m / 2.0, 0.0],
                [0.0, 0.0, -g.upper_leg_m * g.upper_leg_com_ratio],
                [0.0, 0.0, -g.lower_leg_m * g.lower_leg_com_ratio],
            ],
            // Each link's far end in its own frame: the hip bracket runs outwards along y, the
            // legs down along -z.
            ends: [
                Vector::new(0.0, (s * g.hip_offset_m) as f32, 0.0),
                Vector::new(0.0, 0.0, -g.upper_leg_m as f32),
                Vector::new(0.0, 0.0, -g.lower_leg_m as f32),
            ],
        }
    }

    /// Link `k`'s rigid body, at its place with its mass.
    fn link_body(&self, k: usize) -> RigidBodyBuilder {
        // Solid cylinders of the link's radius along the link.
        let (across, along) = cylinder_inertia(self.masses[k], self.radii[k], self.lengths[k]);
        let inertia = if k == 0 {
            Vector::new(across, along, across)
        } else {
            Vector::new(across, across, along)
        };
        let (base, origins) = (self.base, self.origins);
        let origin = [
            base[0] + origins[k][0],
            base[1] + origins[k][1],
            base[2] + origins[k][2],
        ];
        RigidBodyBuilder::dynamic()
            .pose(Pose::from_parts(vec(origin), self.rots[k]))
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(
                vec(self.coms[k]),
                self.masses[k] as f32,
                inertia,
            ))
    }
}

/// Add one leg's links with their capsules, then its foot, to `physics`; the boxes around the
/// hip bracket's and the upper leg's capsules go to `obstacles`.
fn add_leg(
    physics: &mut PhysicsWorld,
    robot: &RobotConfig,
    layout: &LegLayout,
    obstacles: &mut Vec<Obstacle>,
) -> LegParts {
    let (leg, ends, radii) = (layout.leg, layout.ends, layout.radii);
    let others = all_legs() & !LEG_GROUPS[leg];
    let mut links = [RigidBodyHandle::invalid(); 3];
    let mut colliders = [ColliderHandle::invalid(); 3];
    for k in 0..3 {
        links[k] = physics.bodies.insert(layout.link_body(k));
        // The hip bracket sits against the body at the hip: it meets only the ground and
        // the other legs; the upper and lower legs also meet the body.
        let filter = if k == 0 {
            GROUND_GROUP | others
        } else {
            GROUND_GROUP | BODY_GROUP | others
        };
        let shape = ColliderBuilder::capsule_from_endpoints(Vector::ZERO, ends[k], radii[k] as f32);
        let collider = material(shape, robot.sim.link_friction, robot)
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
        ColliderBuilder::ball(robot.geometry.foot_radius_m as f32).translation(ends[2]),
        robot.sim.ground_friction,
        robot,
    )
    .collision_groups(groups(LEG_GROUPS[leg], GROUND_GROUP | BODY_GROUP | others));
    let foot = physics
        .colliders
        .insert_with_parent(foot_collider, links[2], &mut physics.bodies);
    LegParts {
        links,
        colliders,
        foot,
    }
}

/// Joint one leg's links to the body and to each other (hip roll, hip pitch, knee) within their
/// calibrated limits. Returns the leg's first joint.
fn join_leg(
    physics: &mut PhysicsWorld,
    servo_map: &ServoMap,
    body: RigidBodyHandle,
    parts: &LegParts,
    layout: &LegLayout,
) -> Result<MultibodyJointHandle, ModelError> {
    let (leg, links, ends) = (layout.leg, parts.links, layout.ends);
    let anchors = [
        (body, links[0], vec(layout.hip)),
        (links[0], links[1], ends[0]),
        (links[1], links[2], ends[1]),
    ];
    let mut first = None;
    for (k, (parent, child, anchor)) in anchors.into_iter().enumerate() {
        let cal = &servo_map.joints[joint_at(leg, k)];
        let joint = RevoluteJointBuilder::new(JOINT_AXES[k])
            .local_anchor1(anchor)
            .local_anchor2(Vector::ZERO)
            .limits([cal.min_rad as f32, cal.max_rad as f32])
            .contacts_enabled(false);
        let handle = physics
            .multibody_joints
            .insert(parent, child, joint, true)
            .ok_or(ModelError::Joint { leg, link: k })?;
        first.get_or_insert(handle);
    }
    first.ok_or(ModelError::Joint { leg, link: 0 })
}

/// The multibody's generalized coordinates start at zero (root at the origin, legs straight):
/// move them to the pose built above (the body's centre at `base`, joint angles `q0`), and set
/// each joint's servo figures. Returns each joint's degree of freedom in the multibody.
fn pose_multibody(
    physics: &mut PhysicsWorld,
    multibody: MultibodyJointHandle,
    legs: &[LegParts],
    base: [f64; 3],
    q0: &[f64; SERVO_COUNT],
    robot: &RobotConfig,
) -> Result<[usize; SERVO_COUNT], ModelError> {
    let model = &robot.servo_model;
    let mut dof = [0usize; SERVO_COUNT];
    let (mb, _) = physics
        .multibody_joints
        .get_mut_internal(multibody)
        .ok_or(ModelError::Joint { leg: 0, link: 0 })?;
    mb.forward_kinematics(&physics.bodies, false);
    let mut disp = vec![0.0f32; mb.ndofs()];
    disp[0] = base[0] as f32;
    disp[1] = base[1] as f32;
    disp[2] = base[2] as f32;
    for (leg, parts) in legs.iter().enumerate() {
        for k in 0..3 {
            let j = joint_at(leg, k);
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
    Ok(dof)
}

/// The rapier side of a world as built, before the world takes it.
struct Parts {
    physics: PhysicsWorld,
    ground: ColliderHandle,
    body: RigidBodyHandle,
    body_collider: ColliderHandle,
    /// The body's size, m.
    body_size: [f64; 3],
    legs: Vec<LegParts>,
    multibody: MultibodyJointHandle,
    dof: [usize; SERVO_COUNT],
    obstacles: Vec<Obstacle>,
}

/// Build the ground, the body with its centre `hip_height_m` above the ground at the rig's
/// centre, and the four legs jointed to it at joint angles `q0`, posed.
fn build_parts(
    robot: &RobotConfig,
    geometry: &Geometry,
    servo_map: &ServoMap,
    q0: &[f64; SERVO_COUNT],
    hip_height_m: f64,
) -> Result<Parts, ModelError> {
    let mut physics = physics_world(robot);
    let ground = add_ground(&mut physics, robot);
    let base = [0.0, 0.0, hip_height_m];
    let (body, body_collider, body_size) = add_body(&mut physics, robot, base);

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
        let layout = LegLayout::new(robot, geometry, leg, q0, base);
        let leg_parts = add_leg(&mut physics, robot, &layout, &mut obstacles);
        let first = join_leg(&mut physics, servo_map, body, &leg_parts, &layout)?;
        multibody.get_or_insert(first);
        legs.push(leg_parts);
    }
    let multibody = multibody.ok_or(ModelError::Joint { leg: 0, link: 0 })?;
    let dof = pose_multibody(&mut physics, multibody, &legs, base, q0, robot)?;
    Ok(Parts {
        physics,
        ground,
        body,
        body_collider,
        body_size,
        legs,
        multibody,
        dof,
        obstacles,
    })
}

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
        let parts = build_parts(robot, &geometry, &servo_map, q0, hip_height_m)?;
        let mut world = Self::assemble(robot, geometry, servo_map, parts);
        world.set_servo_targets(&[None; SERVO_COUNT]);
        Ok(world)
    }

    /// The world around its built parts: the servos' figures, the rig's lines, the clock, the
    /// wear meter, nothing pending.
    fn assemble(
        robot: &RobotConfig,
        geometry: Geometry,
        servo_map: ServoMap,
        parts: Parts,
    ) -> Self {
        let (body, body_size) = (parts.body, parts.body_size);
        let deadband_rad = servo::deadbands(robot, &servo_map);
        let limits = servo::limits(&servo_map);
        let (lines, ropes) = rig_lines(robot, body_size);
        let line_count = lines.len();
        let mut all_bodies = [body; 1 + SERVO_COUNT];
        for (leg, leg_parts) in parts.legs.iter().enumerate() {
            // The trunk at 0, then each leg's links at its joints' indices plus one.
            let links = leg_joints(leg);
            all_bodies[1 + links.start..1 + links.end].copy_from_slice(&leg_parts.links);
        }

        let model = &robot.servo_model;
        Self {
            physics: parts.physics,
            body,
            ground: parts.ground,
            body_collider: parts.body_collider,
            legs: parts.legs,
            multibody: parts.multibody,
            dof: parts.dof,
            geometry,
            servo_map,
            servos: [ServoState { target_rad: None }; SERVO_COUNT],
            servo_gain: model.position_gain_nm_per_rad,
            stall_torque: model.stall_torque_nm,
            back_emf_damping: model.stall_torque_nm / model.no_load_speed_rad_s,
            limp_damping: model.limp_damping_nm_s_per_rad,
            deadband_rad,
            rope: Rope::none(line_count),
            paths: vec![crate::rope::LinePath::default(); line_count],
            lines,
            obstacles: parts.obstacles,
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
            body_plan_m: [robot.robot.body_length_m, robot.robot.body_width_m],
            weight_n: robot.weight_n(),
            drive_nm: [0.0; SERVO_COUNT],
            drive_saturated: [false; SERVO_COUNT],
            powered: [false; SERVO_COUNT],
            wear: crate::wear::WearMeter::new(&robot.wear, limits),
        }
    }
}
