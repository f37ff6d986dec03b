//! Slimdog on its rope as a rapier3d world: a body and four 3-joint legs on impulse revolute
//! joints driven like hobby position servos, round feet on a ground plane, and an elastic rope
//! from a fixed platform to the belly.
//!
//! World frame: z up, ground at z = 0, the robot starts at the origin facing +x. The body frame
//! and joint conventions are those of `slimdog_robot` (all link frames line up with the body
//! when every joint angle is 0, legs straight down).

use rapier3d::prelude::*;
use slimdog_config::{RobotConfig, SERVO_COUNT};
use slimdog_robot::{Geometry, LegAngles, ServoMap};

/// Collision group of the robot's colliders.
const ROBOT_GROUP: Group = Group::GROUP_1;
/// Collision group of the ground.
const GROUND_GROUP: Group = Group::GROUP_2;

/// The servo drive of one joint, as the device last set it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoState {
    /// The target angle latched at the last pulse refresh, rad (None: no pulse, limp).
    pub target_rad: Option<f64>,
}

/// The rope between the platform and the belly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rope {
    /// Height of the belly at which the rope goes taut, m; None: no rope.
    pub support_height_m: Option<f64>,
    /// Tension during the last physics step, N.
    pub tension_n: f64,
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

/// One leg's bodies and joints.
#[derive(Debug, Clone)]
struct LegParts {
    links: [RigidBodyHandle; 3],
    joints: [ImpulseJointHandle; 3],
    foot: ColliderHandle,
}

/// The simulated robot and rig.
pub struct World {
    physics: PhysicsWorld,
    body: RigidBodyHandle,
    legs: Vec<LegParts>,
    geometry: Geometry,
    servo_map: ServoMap,
    servos: [ServoState; SERVO_COUNT],
    servo_gain: f32,
    servo_damping: f32,
    stall_torque: f64,
    no_load_speed: f64,
    deadband_rad: [f64; SERVO_COUNT],
    limp_damping: f32,
    rope: Rope,
    rope_anchor_z: f64,
    rope_stiffness: f64,
    rope_damping: f64,
    belly_offset: f64,
    foot_radius: f64,
    dt: f64,
    time_s: f64,
    steps: u64,
    last_velocity: [f64; 3],
    last_acceleration: [f64; 3],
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

/// Rotation of a link with joint angles: hip link Rx(a), upper Rx(a)Ry(b), lower Rx(a)Ry(b+c).
fn link_rotations(q: LegAngles) -> [Rotation; 3] {
    let rx = Rotation::from_axis_angle(Vector::X, q[0] as f32);
    let ry1 = Rotation::from_axis_angle(Vector::Y, q[1] as f32);
    let ry2 = Rotation::from_axis_angle(Vector::Y, (q[1] + q[2]) as f32);
    [rx, rx * ry1, rx * ry2]
}

impl World {
    /// Build the world for `robot`, standing with joint angles `q0` (rad, joint index order) and
    /// the hips `hip_height_m` above the ground, with no rope.
    pub fn new(
        robot: &RobotConfig,
        servo_map: ServoMap,
        q0: &[f64; SERVO_COUNT],
        hip_height_m: f64,
    ) -> Self {
        let geometry = Geometry::new(robot);
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -slimdog_config::GRAVITY_M_S2 as f32);
        physics.integration_parameters.dt = robot.sim.physics_dt_s as f32;
        physics.integration_parameters.num_solver_iterations = robot.sim.solver_iterations as usize;
        physics.integration_parameters.num_internal_pgs_iterations =
            robot.sim.internal_pgs_iterations as usize;

        let robot_groups =
            InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And);
        let ground_groups =
            InteractionGroups::new(GROUND_GROUP, ROBOT_GROUP, InteractionTestMode::And);

        // Ground: a large fixed slab whose top face is z = 0.
        let ground = physics
            .bodies
            .insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.5)));
        let ground_collider = ColliderBuilder::cuboid(20.0, 20.0, 0.5)
            .friction(robot.sim.ground_friction as f32)
            .collision_groups(ground_groups);
        physics
            .colliders
            .insert_with_parent(ground_collider, ground, &mut physics.bodies);

        // Body.
        let r = &robot.robot;
        let base = [0.0, 0.0, hip_height_m];
        let body = physics.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(vec(base))
                .can_sleep(false)
                .additional_mass_properties(cuboid_mass(
                    r.body_mass_kg,
                    [
                        r.body_length_m,
                        r.body_width_m - 2.0 * robot.geometry.hip_offset_m,
                        r.body_thickness_m,
                    ],
                )),
        );
        let body_collider = ColliderBuilder::cuboid(
            (r.body_length_m / 2.0) as f32,
            (2.0 * robot.geometry.hip_y_m / 2.0) as f32,
            (r.body_thickness_m / 2.0) as f32,
        )
        .density(0.0)
        .friction(robot.sim.ground_friction as f32)
        .collision_groups(robot_groups);
        physics
            .colliders
            .insert_with_parent(body_collider, body, &mut physics.bodies);

        let g = &robot.geometry;
        let mut legs = Vec::with_capacity(4);
        for leg in 0..4 {
            let s = geometry.side[leg];
            let q: LegAngles = [q0[3 * leg], q0[3 * leg + 1], q0[3 * leg + 2]];
            let rots = link_rotations(q);
            let points = geometry.leg_points(leg, q);
            let hip = geometry.hip[leg];
            let origins = [hip, points[0], points[1]];
            let masses = [g.hip_mass_kg, g.upper_leg_mass_kg, g.lower_leg_mass_kg];
            // Centres of mass in each link's own frame.
            let coms = [
                [0.0, s * g.hip_offset_m / 2.0, 0.0],
                [0.0, 0.0, -g.upper_leg_m / 2.0],
                [0.0, 0.0, -g.lower_leg_m * 0.6],
            ];
            let lengths = [g.hip_offset_m.max(0.02), g.upper_leg_m, g.lower_leg_m];
            let mut links = [body; 3];
            for k in 0..3 {
                let m = masses[k];
                let l = lengths[k];
                // A rod: m l²/12 across, a solid cylinder of the link radius along.
                let across = (m * l * l / 12.0) as f32;
                let along = (m * g.link_radius_m * g.link_radius_m / 2.0) as f32;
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
                            m as f32,
                            inertia,
                        )),
                );
            }
            let foot_collider = ColliderBuilder::ball(g.foot_radius_m as f32)
                .translation(Vector::new(0.0, 0.0, -g.lower_leg_m as f32))
                .density(0.0)
                .friction(robot.sim.ground_friction as f32)
                .collision_groups(robot_groups);
            let foot =
                physics
                    .colliders
                    .insert_with_parent(foot_collider, links[2], &mut physics.bodies);

            let anchors = [
                (body, links[0], vec(hip), Vector::X),
                (
                    links[0],
                    links[1],
                    Vector::new(0.0, (s * g.hip_offset_m) as f32, 0.0),
                    Vector::Y,
                ),
                (
                    links[1],
                    links[2],
                    Vector::new(0.0, 0.0, -g.upper_leg_m as f32),
                    Vector::Y,
                ),
            ];
            let mut joints = [ImpulseJointHandle::invalid(); 3];
            for (k, (parent, child, anchor, axis)) in anchors.into_iter().enumerate() {
                let cal = &servo_map.joints[3 * leg + k];
                let joint = RevoluteJointBuilder::new(axis)
                    .local_anchor1(anchor)
                    .local_anchor2(Vector::ZERO)
                    .limits([cal.min_rad as f32, cal.max_rad as f32])
                    .motor_model(MotorModel::ForceBased)
                    .contacts_enabled(false);
                joints[k] = physics.impulse_joints.insert(parent, child, joint, true);
            }
            legs.push(LegParts {
                links,
                joints,
                foot,
            });
        }

        let model = &robot.servo_model;
        let mut deadband_rad = [0.0; SERVO_COUNT];
        for (j, d) in deadband_rad.iter_mut().enumerate() {
            *d = model.deadband_us / servo_map.joints[j].us_per_rad;
        }
        let mut world = Self {
            physics,
            body,
            legs,
            geometry,
            servo_map,
            servos: [ServoState { target_rad: None }; SERVO_COUNT],
            servo_gain: model.position_gain_nm_per_rad as f32,
            servo_damping: model.damping_nm_s_per_rad as f32,
            stall_torque: model.stall_torque_nm,
            no_load_speed: model.no_load_speed_rad_s,
            deadband_rad,
            limp_damping: model.limp_damping_nm_s_per_rad as f32,
            rope: Rope {
                support_height_m: None,
                tension_n: 0.0,
            },
            rope_anchor_z: robot.rig.platform_height_m,
            rope_stiffness: robot.rig.rope_stiffness_n_per_m,
            rope_damping: robot.rig.rope_damping_n_s_per_m,
            belly_offset: r.body_thickness_m / 2.0,
            foot_radius: g.foot_radius_m,
            dt: robot.sim.physics_dt_s,
            time_s: 0.0,
            steps: 0,
            last_velocity: [0.0; 3],
            last_acceleration: [0.0; 3],
        };
        world.apply_servos();
        world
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

    /// Set the support height (m), or remove the rope (None).
    pub fn set_support(&mut self, height_m: Option<f64>) {
        self.rope.support_height_m = height_m;
    }

    /// The rope.
    pub fn rope(&self) -> Rope {
        self.rope
    }

    /// Set the servo targets: Some(angle) per joint drives it, None makes it limp.
    pub fn set_servo_targets(&mut self, targets: &[Option<f64>; SERVO_COUNT]) {
        for (s, t) in self.servos.iter_mut().zip(targets) {
            s.target_rad = *t;
        }
    }

    /// The current servo targets.
    pub fn servo_targets(&self) -> [Option<f64>; SERVO_COUNT] {
        let mut out = [None; SERVO_COUNT];
        for (o, s) in out.iter_mut().zip(&self.servos) {
            *o = s.target_rad;
        }
        out
    }

    /// Angle and rate of each joint, rad and rad/s (joint index order).
    pub fn joint_states(&self) -> ([f64; SERVO_COUNT], [f64; SERVO_COUNT]) {
        let mut angles = [0.0; SERVO_COUNT];
        let mut rates = [0.0; SERVO_COUNT];
        let bodies = &self.physics.bodies;
        for (leg, parts) in self.legs.iter().enumerate() {
            let chain = [self.body, parts.links[0], parts.links[1], parts.links[2]];
            let axes = [Vector::X, Vector::Y, Vector::Y];
            for k in 0..3 {
                let (Some(parent), Some(child)) = (bodies.get(chain[k]), bodies.get(chain[k + 1]))
                else {
                    continue;
                };
                let rel = parent.rotation().inverse() * *child.rotation();
                let axial = axes[k].dot(Vector::new(rel.x, rel.y, rel.z));
                let angle = 2.0 * f64::from(axial).atan2(f64::from(rel.w));
                let wrapped = if angle > std::f64::consts::PI {
                    angle - std::f64::consts::TAU
                } else if angle < -std::f64::consts::PI {
                    angle + std::f64::consts::TAU
                } else {
                    angle
                };
                let axis_world = *parent.rotation() * axes[k];
                let rate = (child.angvel() - parent.angvel()).dot(axis_world);
                angles[3 * leg + k] = wrapped;
                rates[3 * leg + k] = f64::from(rate);
            }
        }
        (angles, rates)
    }

    /// Set each joint motor from its servo state: a position loop whose torque limit falls
    /// linearly from the stall torque at rest to zero at the no-load speed, with a dead band;
    /// limp servos only drag.
    fn apply_servos(&mut self) {
        let (angles, rates) = self.joint_states();
        for (leg, parts) in self.legs.iter().enumerate() {
            for k in 0..3 {
                let j = 3 * leg + k;
                let Some(joint) = self.physics.impulse_joints.get_mut(parts.joints[k], false)
                else {
                    continue;
                };
                match self.servos[j].target_rad {
                    Some(target) => {
                        let target = self.servo_map.clamp_angle(j, target);
                        let goal = if (target - angles[j]).abs() <= self.deadband_rad[j] {
                            angles[j]
                        } else {
                            target
                        };
                        let available = self.stall_torque
                            * (1.0 - rates[j].abs() / self.no_load_speed).max(0.0);
                        joint.data.set_motor_position(
                            JointAxis::AngX,
                            goal as f32,
                            self.servo_gain,
                            self.servo_damping,
                        );
                        joint
                            .data
                            .set_motor_max_force(JointAxis::AngX, available as f32);
                    }
                    None => {
                        joint
                            .data
                            .set_motor_velocity(JointAxis::AngX, 0.0, self.limp_damping);
                        joint
                            .data
                            .set_motor_max_force(JointAxis::AngX, self.stall_torque as f32);
                    }
                }
            }
        }
    }

    /// The belly point (rope attachment) in the world, m, and its velocity, m/s.
    fn belly(&self) -> Option<([f64; 3], [f64; 3])> {
        let body = self.physics.bodies.get(self.body)?;
        let local = Vector::new(0.0, 0.0, -self.belly_offset as f32);
        let point = body.position().transform_point(local);
        let velocity = body.velocity_at_point(point);
        Some((v3(point), v3(velocity)))
    }

    /// Apply the rope's force for this step: a spring-damper that pulls only while taut.
    fn apply_rope(&mut self) {
        let mut tension = 0.0;
        if let (Some(support), Some((belly, belly_vel))) =
            (self.rope.support_height_m, self.belly())
        {
            let anchor = [0.0, 0.0, self.rope_anchor_z];
            let d = [
                anchor[0] - belly[0],
                anchor[1] - belly[1],
                anchor[2] - belly[2],
            ];
            let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let rest = self.rope_anchor_z - support;
            if length > rest && length > 1e-9 {
                let u = [d[0] / length, d[1] / length, d[2] / length];
                let stretch_rate =
                    -(u[0] * belly_vel[0] + u[1] * belly_vel[1] + u[2] * belly_vel[2]);
                tension = (self.rope_stiffness * (length - rest)
                    + self.rope_damping * stretch_rate)
                    .max(0.0);
                let force = vec([u[0] * tension, u[1] * tension, u[2] * tension]);
                if let Some(body) = self.physics.bodies.get_mut(self.body) {
                    body.add_force_at_point(force, vec(belly), true);
                }
            }
        }
        self.rope.tension_n = tension;
    }

    /// Advance the world by one physics step.
    pub fn step(&mut self) {
        if let Some(body) = self.physics.bodies.get_mut(self.body) {
            body.reset_forces(false);
            body.reset_torques(false);
        }
        self.apply_servos();
        self.apply_rope();
        self.physics.step();
        self.steps += 1;
        self.time_s = self.steps as f64 * self.dt;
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

    /// Rotate a world vector into the body frame.
    pub fn to_body_frame(&self, v: [f64; 3]) -> [f64; 3] {
        match self.physics.bodies.get(self.body) {
            Some(body) => v3(body.rotation().inverse() * vec(v)),
            None => v,
        }
    }

    /// The height of the whole robot's centre of gravity above the ground, m.
    pub fn cog_height_m(&self) -> f64 {
        let mut mass = 0.0;
        let mut moment = 0.0;
        let handles = std::iter::once(self.body).chain(self.legs.iter().flat_map(|l| l.links));
        for h in handles {
            if let Some(b) = self.physics.bodies.get(h) {
                let m = f64::from(b.mass());
                mass += m;
                moment += m * f64::from(b.center_of_mass().z);
            }
        }
        if mass > 0.0 { moment / mass } else { 0.0 }
    }

    /// Whether each foot touches the ground.
    pub fn foot_contacts(&self) -> [bool; 4] {
        let mut out = [false; 4];
        for (o, leg) in out.iter_mut().zip(&self.legs) {
            *o = self
                .physics
                .narrow_phase
                .contact_pairs_with(leg.foot)
                .any(|p| p.has_any_active_contact());
        }
        out
    }

    /// The vertical force the ground pushes up on the feet over the last step, N (from the
    /// contact impulses the solver applied).
    pub fn foot_vertical_force_n(&self) -> f64 {
        let mut impulse = 0.0;
        for leg in &self.legs {
            for pair in self.physics.narrow_phase.contact_pairs_with(leg.foot) {
                impulse += f64::from(pair.total_impulse().z).abs();
            }
        }
        impulse / self.dt
    }

    /// How far each foot sinks into the ground, m (0 when above it).
    pub fn foot_penetrations_m(&self) -> [f64; 4] {
        let mut out = [0.0; 4];
        for (o, leg) in out.iter_mut().zip(&self.legs) {
            if let Some(c) = self.physics.colliders.get(leg.foot) {
                let z = f64::from(c.position().translation.z);
                *o = (self.foot_radius - z).max(0.0);
            }
        }
        out
    }

    /// Total mass of the robot's bodies, kg.
    pub fn total_mass_kg(&self) -> f64 {
        let handles = std::iter::once(self.body).chain(self.legs.iter().flat_map(|l| l.links));
        handles
            .filter_map(|h| self.physics.bodies.get(h))
            .map(|b| f64::from(b.mass()))
            .sum()
    }
}
