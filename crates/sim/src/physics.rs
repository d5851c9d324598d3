//! The rapier world of one robot on a flat floor.
//!
//! [`Physics::new`] builds a reduced-coordinate multibody (floating base unless the URDF roots
//! at `world`) from a [`RobotModel`]: one rigid body per merged body, carrying the URDF's mass
//! and inertia (colliders add none), joints placed at their URDF origins and axes, with limits,
//! PD servo motors, damping and armature set explicitly. Self-collisions are off, as in the
//! Isaac Gym set-up of the paper.

use rapier3d::math::{Pose, Vec3};
use rapier3d::prelude::*;

use crate::robot::{JointKind, RobotModel, Shape};
use crate::servo::ServoConfig;

/// Half the side of the square floor (m): far beyond any 20 s walk.
const FLOOR_HALF_SIZE: f32 = 100.0;

/// Distance to a joint limit (rad or m) below which the limit constraint is armed.
const LIMIT_MARGIN: f32 = 0.05;

/// Integration and contact settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PhysicsConfig {
    /// Physics time step (s). Default 0.005 (200 Hz).
    pub dt: f32,
    /// Solver iterations (rapier substeps) per step. Default 1: the servos are integrated
    /// inside the multibody dynamics, so the solver only has the toe contacts and joint limits
    /// to resolve; the trot moves at the same speed with 1, 2, 4 or 8 (BENCHMARKS.md) while
    /// every extra one recomputes the multibody mass matrix and costs about 60% of a step.
    pub solver_iterations: usize,
    /// Projected Gauss–Seidel sweeps over the contacts inside each solver iteration. Default 2.
    pub pgs_iterations: usize,
    /// Typical length of the scene (m), which scales rapier's contact tolerances (allowed
    /// penetration 0.5% of it, prediction distance 2%). Default 0.05, sized for a 5 mm toe on a
    /// 0.2 m robot; rapier's default of 1 m would let the toe sink 5 mm.
    pub length_unit: f32,
    /// Gravitational acceleration (m/s², pointing down). Default 9.81.
    pub gravity: f32,
    /// Below this tangential speed at a contact (m/s) the static friction coefficient applies,
    /// above it the dynamic one. Default 0.01.
    pub slip_speed: f32,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            dt: 0.005,
            solver_iterations: 1,
            pgs_iterations: 2,
            length_unit: 0.05,
            gravity: 9.81,
            slip_speed: 0.01,
        }
    }
}

/// Floor friction: static (sticking) and dynamic (sliding) coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Coefficient while the contact sticks. Default 1.0.
    pub static_coefficient: f32,
    /// Coefficient while it slides. Default 0.8.
    pub dynamic_coefficient: f32,
}

impl Default for Friction {
    fn default() -> Self {
        Self {
            static_coefficient: 1.0,
            dynamic_coefficient: 0.8,
        }
    }
}

/// Chooses static or dynamic floor friction per contact from the slip velocity.
struct FrictionHook {
    friction: Friction,
    slip_speed: f32,
}

impl PhysicsHooks for FrictionHook {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let bodies = context.bodies;
        let body1 = context.rigid_body1.and_then(|h| bodies.get(h));
        let body2 = context.rigid_body2.and_then(|h| bodies.get(h));
        let Some(rigid) = context.rigid_mut() else {
            return;
        };
        let normal = *rigid.normal;
        // The slip is the relative velocity of the two bodies at the contact (the floor is
        // fixed, but which of the pair it is depends on insertion order: take both).
        let velocity = |body: Option<&RigidBody>, at: Vec3| {
            body.map_or(Vec3::ZERO, |b| b.velocity_at_point(at))
        };
        let sliding = rigid.solver_contacts.iter().any(|c| {
            let v = velocity(body1, c.anchor1) - velocity(body2, c.anchor2);
            let tangential = v - normal * v.dot(normal);
            tangential.length() > self.slip_speed
        });
        *rigid.friction = if sliding {
            self.friction.dynamic_coefficient
        } else {
            self.friction.static_coefficient
        };
    }
}

/// A robot and a floor in a rapier world.
pub struct Physics {
    gravity: Vec3,
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    hook: FrictionHook,
    ground: ColliderHandle,
    body_handles: Vec<RigidBodyHandle>,
    body_colliders: Vec<Vec<ColliderHandle>>,
    /// One per model joint, in model order.
    joints: Vec<JointSlot>,
    /// Force on the root body (N, world frame) applied at every step until changed.
    push: Option<Vec3>,
}

/// What the physics keeps about one model joint.
#[derive(Debug, Clone, Copy)]
struct JointSlot {
    /// The multibody link it moves.
    link: usize,
    /// Its free axis in rapier's 6-DoF layout.
    axis: JointAxis,
    kind: JointKind,
    /// The axis in the child body frame.
    local_axis: Vec3,
    parent: usize,
    child: usize,
    servo: Option<ServoConfig>,
    /// Gear-train and URDF damping, always present (N·m·s/rad).
    passive_damping: f32,
    /// Where the servo's set point is now (after the speed limit).
    set_point: f32,
    /// Where it was commanded to go.
    target: f32,
    /// Position limits, if any.
    limits: Option<[f32; 2]>,
}

impl std::fmt::Debug for Physics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Physics")
            .field("bodies", &self.body_handles.len())
            .field("joints", &self.joints.len())
            .finish_non_exhaustive()
    }
}

/// The floor: a thick fixed slab rather than a half-space, so its bounded AABB lets the broad
/// phase drop the legs and body while they are off the floor (a half-space pairs with
/// everything).
fn insert_ground(
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
    friction: Friction,
) -> ColliderHandle {
    let ground_body = bodies.insert(RigidBodyBuilder::fixed());
    colliders.insert_with_parent(
        ColliderBuilder::cuboid(FLOOR_HALF_SIZE, FLOOR_HALF_SIZE, 0.5)
            .translation(Vec3::new(0.0, 0.0, -0.5))
            .friction(friction.static_coefficient)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution(0.0)
            .active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS),
        ground_body,
        bodies,
    )
}

/// A collision shape as a rapier collider in its body's frame (rapier's cylinders and capsules
/// run along y, URDF's along z).
fn collider(shape: &crate::robot::CollisionShape) -> ColliderBuilder {
    let builder = match shape.shape {
        Shape::Cuboid { half_extents } => {
            ColliderBuilder::cuboid(half_extents.x, half_extents.y, half_extents.z)
        }
        Shape::Ball { radius } => ColliderBuilder::ball(radius),
        Shape::Cylinder {
            radius,
            half_length,
        } => ColliderBuilder::cylinder(half_length, radius),
        Shape::Capsule {
            radius,
            half_length,
        } => ColliderBuilder::capsule_y(half_length, radius),
    };
    let pose = match shape.shape {
        Shape::Cylinder { .. } | Shape::Capsule { .. } => {
            shape.pose * Pose::from_rotation(Rot3::from_rotation_arc(Vec3::Y, Vec3::Z))
        }
        _ => shape.pose,
    };
    builder
        .position(pose)
        .density(0.0)
        .friction(1.0)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .restitution(0.0)
}

/// Every body of `model` at `root_pose` with its colliders: the body handles and, per body, its
/// collider handles.
fn insert_bodies(
    model: &RobotModel,
    root_pose: Pose,
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
) -> (Vec<RigidBodyHandle>, Vec<Vec<ColliderHandle>>) {
    let mut body_handles = Vec::with_capacity(model.bodies.len());
    let mut body_colliders = Vec::with_capacity(model.bodies.len());
    for (i, body) in model.bodies.iter().enumerate() {
        let builder = if i == 0 && model.fixed_base {
            RigidBodyBuilder::fixed()
        } else {
            RigidBodyBuilder::dynamic()
        };
        let mprops = MassProperties::with_inertia_matrix(body.com, body.mass, body.inertia);
        let handle = bodies.insert(
            builder
                .pose(root_pose)
                .additional_mass_properties(mprops)
                .can_sleep(false),
        );
        let handles = body
            .shapes
            .iter()
            .map(|shape| colliders.insert_with_parent(collider(shape), handle, bodies))
            .collect();
        body_handles.push(handle);
        body_colliders.push(handles);
    }
    (body_handles, body_colliders)
}

/// The robot's joints in rapier's multibody.
struct Inserted {
    /// Each joint's free axis.
    axes: Vec<JointAxis>,
    /// Each joint's link index (its child body's) within the multibody.
    links: Vec<usize>,
    /// The first joint, through which the (one) multibody is reached.
    first: Option<MultibodyJointHandle>,
}

/// Rapier's integration parameters for `config`.
fn integration_parameters(config: &PhysicsConfig) -> IntegrationParameters {
    let mut params = IntegrationParameters {
        dt: config.dt,
        length_unit: config.length_unit,
        num_solver_iterations: config.solver_iterations,
        num_internal_pgs_iterations: config.pgs_iterations,
        ..IntegrationParameters::default()
    };
    // No continuous collision detection. Rapier 0.36 sweeps every fast dynamic body, whatever
    // its `ccd_enabled`, and a Bittle's toes count as fast against their 5 mm size. But a
    // toe moves at most about 3 mm in a 5 ms step, and the floor is a 200 m slab: nothing
    // can tunnel. The sweeps were 4% of a step.
    params.max_ccd_substeps = 0;
    params
}

/// Each model joint's slot: its link and axis in the multibody, its servo and passive
/// damping, and its set point and target at `q0`.
fn joint_slots(
    model: &RobotModel,
    joints: &Inserted,
    servos: &[Option<ServoConfig>],
    q0: &[f32],
    passive: &[f32],
) -> Vec<JointSlot> {
    model
        .joints
        .iter()
        .enumerate()
        .map(|(j, joint)| JointSlot {
            link: joints.links[j],
            axis: joints.axes[j],
            kind: joint.kind,
            local_axis: joint.axis,
            parent: joint.parent,
            child: joint.child,
            servo: servos[j],
            passive_damping: passive[j],
            set_point: q0[j],
            target: q0[j],
            limits: joint.limits,
        })
        .collect()
}

/// Every joint of `model` in one multibody.
fn insert_joints(
    model: &RobotModel,
    body_handles: &[RigidBodyHandle],
    multibody_joints: &mut MultibodyJointSet,
) -> Inserted {
    let mut joint_axes = Vec::with_capacity(model.joints.len());
    let mut joint_handles = Vec::with_capacity(model.joints.len());
    for joint in &model.joints {
        let (locked, axis) = match joint.kind {
            JointKind::Revolute => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX),
            JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX),
        };
        let align = Pose::from_rotation(Rot3::from_rotation_arc(Vec3::X, joint.axis));
        let mut builder = GenericJointBuilder::new(locked)
            .local_frame1(joint.origin * align)
            .local_frame2(align)
            .contacts_enabled(false);
        if let Some(limits) = joint.limits {
            builder = builder.limits(axis, limits);
        }
        let handle = multibody_joints
            .insert(
                body_handles[joint.parent],
                body_handles[joint.child],
                builder.build(),
                true,
            )
            .expect("a tree of joints always forms a valid multibody");
        joint_axes.push(axis);
        joint_handles.push(handle);
    }
    let joint_links = joint_handles
        .iter()
        .map(|&h| multibody_joints.get(h).expect("joint just inserted").1)
        .collect();
    Inserted {
        axes: joint_axes,
        links: joint_links,
        first: joint_handles.first().copied(),
    }
}

/// Damping, armature and friction of every degree of freedom (rapier gives each new one a
/// damping of 0.1, the floating base's too: all are set), and the initial joint positions `q0`.
/// Returns each joint's passive damping.
fn set_up_dofs(
    model: &RobotModel,
    servos: &[Option<ServoConfig>],
    q0: &[f32],
    joints: &Inserted,
    multibody_joints: &mut MultibodyJointSet,
    bodies: &mut RigidBodySet,
) -> Vec<f32> {
    let mut passive = vec![0.0; model.joints.len()];
    let Some(first) = joints.first else {
        return passive;
    };
    let mb = multibody_joints
        .get_mut(first)
        .expect("joint just inserted")
        .0;
    mb.set_self_contacts_enabled(false);
    let mut displacement = vec![0.0; mb.ndofs()];
    mb.damping_mut().fill(0.0);
    mb.armature_mut().fill(0.0);
    for (j, &link) in joints.links.iter().enumerate() {
        let dof = mb.link(link).expect("link exists").assembly_id();
        let servo = servos[j].as_ref();
        passive[j] = servo
            .map_or(0.0, |s| s.joint_damping)
            .max(model.joints[j].damping);
        mb.damping_mut()[dof] = passive[j] + servo.map_or(0.0, |s| s.damping);
        mb.armature_mut()[dof] = servo.map_or(0.0, |s| s.armature);
        mb.frictions_mut()[dof] = model.joints[j].friction;
        displacement[dof] = q0[j];
    }
    mb.apply_displacements(&displacement);
    mb.forward_kinematics(bodies, true);
    mb.update_rigid_bodies(bodies, true);
    passive
}

impl Physics {
    /// Builds the world. `servos[j]` drives model joint `j` (`None` leaves it passive); `q0` is
    /// the initial joint position of every model joint and `root_pose` the pose of the root
    /// body, both applied before the first step.
    ///
    /// # Panics
    /// If `servos` or `q0` does not have one entry per model joint.
    pub fn new(
        model: &RobotModel,
        config: &PhysicsConfig,
        friction: Friction,
        servos: &[Option<ServoConfig>],
        root_pose: Pose,
        q0: &[f32],
    ) -> Self {
        assert_eq!(servos.len(), model.joints.len());
        assert_eq!(q0.len(), model.joints.len());
        let params = integration_parameters(config);
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut multibody_joints = MultibodyJointSet::new();
        let ground = insert_ground(&mut bodies, &mut colliders, friction);
        let (body_handles, body_colliders) =
            insert_bodies(model, root_pose, &mut bodies, &mut colliders);
        let joints = insert_joints(model, &body_handles, &mut multibody_joints);
        let passive = set_up_dofs(
            model,
            servos,
            q0,
            &joints,
            &mut multibody_joints,
            &mut bodies,
        );

        Self {
            gravity: Vec3::new(0.0, 0.0, -config.gravity),
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            // Ten colliders, all moving every step: the tree built by insertion is as good as
            // an optimised one, and re-optimising it (a binned rebuild per step) was 4% of
            // a physics step. Pairs found are the same either way.
            broad_phase: DefaultBroadPhase::with_optimization_strategy(
                BvhOptimizationStrategy::None,
            ),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders,
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints,
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            hook: FrictionHook {
                friction,
                slip_speed: config.slip_speed,
            },
            ground,
            body_handles,
            body_colliders,
            joints: joint_slots(model, &joints, servos, q0, &passive),
            push: None,
        }
    }

    /// Sets the commanded position of model joint `j`.
    pub fn set_target(&mut self, j: usize, target: f32) {
        self.joints[j].target = target;
    }

    /// Sets the gravity vector (m/s², world frame), which [`PhysicsConfig::gravity`] points
    /// straight down. Tilting it stands in for a sloped floor.
    pub fn set_gravity(&mut self, gravity: Vec3) {
        self.gravity = gravity;
    }

    /// Sets (or with `None` removes) a constant world-frame force (N) on the root body.
    pub fn set_push(&mut self, force: Option<Vec3>) {
        self.push = force;
    }

    /// Advances one physics step: servos move their set points (speed limit) and apply their
    /// PD torque, then rapier steps.
    ///
    /// The PD law is integrated implicitly, inside rapier's generalized dynamics: Kp as a joint
    /// spring whose rest position is the set point, Kd as joint damping, both on the diagonal
    /// of the multibody's mass matrix. This keeps stiff servos on 6-gram links stable at 200 Hz
    /// and costs nothing in the contact solver (a motor constraint solved by PGS beside the
    /// contacts converges so slowly that the feet slide). When the torque the PD law asks for
    /// exceeds the limit, the spring lets go and the joint gets the limit torque as an applied
    /// torque, with the Kd damping still implicit.
    pub fn step(&mut self) {
        let dt = self.params.dt;
        for &h in &self.body_handles {
            // Forces and torques are two accumulators in rapier, and both persist across
            // steps until cleared: a saturated servo's torque added every step must not pile up.
            let body = &mut self.bodies[h];
            body.reset_forces(false);
            body.reset_torques(false);
        }
        if let Some(push) = self.push {
            self.bodies[self.body_handles[0]].add_force(push, false);
        }
        self.drive_joints(dt);
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &self.hook,
            &(),
        );
    }

    /// Each joint's limit armed when it is near, and each servo's command for this step: its
    /// spring toward the slewed set point, or past its torque limit that torque on the two
    /// bodies.
    fn drive_joints(&mut self, dt: f32) {
        if let Some(link_id) = self.link_id() {
            let mb = self
                .multibody_joints
                .get_multibody_mut(link_id.multibody)
                .expect("multibody exists");
            for slot in &mut self.joints {
                let link = mb.link(slot.link).expect("link exists");
                let dof = link.assembly_id();
                let axis = slot.axis as usize;
                let q = link.joint.coords()[axis];
                let qd = mb.generalized_velocity()[dof];
                if let Some([lo, hi]) = slot.limits {
                    // Rapier builds every limit constraint every step (a solve with the
                    // multibody's mass matrix each) though it only acts past the limit: arm it
                    // only when the joint could reach its limit within a few steps.
                    let reach = LIMIT_MARGIN + 4.0 * dt * qd.abs();
                    let near = q < lo + reach || q > hi - reach;
                    let mask = JointAxesMask::from_bits_truncate(1 << axis);
                    let link = mb.link_mut(slot.link).expect("link exists");
                    link.joint.data.limit_axes.set(mask, near);
                }
                let Some(servo) = slot.servo else { continue };
                slot.set_point = servo.slew(slot.set_point, slot.target, dt);
                let wanted =
                    servo.stiffness * (slot.set_point - (q + dt * qd)) - servo.damping * qd;
                let link = mb.link_mut(slot.link).expect("link exists");
                if wanted.abs() <= servo.max_torque {
                    link.joint.set_spring(axis, servo.stiffness, slot.set_point);
                    mb.damping_mut()[dof] = slot.passive_damping + servo.damping;
                    continue;
                }
                // Saturated: the limit torque, less Kd times the speed (the torque-speed line
                // of a DC motor, which is also what keeps a 5 N·m motor on a 6 g link from
                // reaching absurd speeds within one step).
                link.joint.set_spring(axis, 0.0, slot.set_point);
                mb.damping_mut()[dof] = slot.passive_damping + servo.damping;
                let effort = servo.max_torque.copysign(wanted);
                let child = self.body_handles[slot.child];
                let parent = self.body_handles[slot.parent];
                let child_pose = *self.bodies[child].position();
                let world_axis = child_pose.rotation * slot.local_axis * effort;
                match slot.kind {
                    JointKind::Revolute => {
                        self.bodies[child].add_torque(world_axis, false);
                        self.bodies[parent].add_torque(-world_axis, false);
                    }
                    JointKind::Prismatic => {
                        let at = child_pose.translation;
                        self.bodies[child].add_force_at_point(world_axis, at, false);
                        self.bodies[parent].add_force_at_point(-world_axis, at, false);
                    }
                }
            }
        }
    }

    /// Position of every model joint (rad or m).
    pub fn joint_positions(&self, out: &mut [f32]) {
        let Some(mb) = self.multibody() else { return };
        for (slot, out) in self.joints.iter().zip(out) {
            *out = mb.link(slot.link).expect("link exists").joint.coords()[slot.axis as usize];
        }
    }

    /// Position of model joint `j` (rad or m).
    pub fn joint_position(&self, j: usize) -> f32 {
        let slot = &self.joints[j];
        self.multibody().map_or(0.0, |mb| {
            mb.link(slot.link).expect("link exists").joint.coords()[slot.axis as usize]
        })
    }

    /// Velocity of model joint `j` (rad/s or m/s).
    pub fn joint_velocity(&self, j: usize) -> f32 {
        let slot = &self.joints[j];
        self.multibody().map_or(0.0, |mb| {
            mb.joint_velocity(mb.link(slot.link).expect("link exists"))[0]
        })
    }

    /// Velocity of every model joint (rad/s or m/s).
    pub fn joint_velocities(&self, out: &mut [f32]) {
        let Some(mb) = self.multibody() else { return };
        for (slot, out) in self.joints.iter().zip(out) {
            *out = mb.joint_velocity(mb.link(slot.link).expect("link exists"))[0];
        }
    }

    /// Pose of model body `i` in the world.
    pub fn body_pose(&self, i: usize) -> Pose {
        *self.bodies[self.body_handles[i]].position()
    }

    /// World-frame linear velocity of the point of body `i` at its frame origin, and its
    /// angular velocity.
    pub fn body_velocity(&self, i: usize) -> (Vec3, Vec3) {
        let rb = &self.bodies[self.body_handles[i]];
        (rb.velocity_at_point(rb.position().translation), rb.angvel())
    }

    /// True if collider `shape` of body `i` touches the floor.
    pub fn touches_floor(&self, i: usize, shape: usize) -> bool {
        self.narrow_phase
            .contact_pair(self.body_colliders[i][shape], self.ground)
            .is_some_and(|p| p.has_any_active_contact())
    }

    /// True if any collider of body `i` touches the floor.
    pub fn body_touches_floor(&self, i: usize) -> bool {
        (0..self.body_colliders[i].len()).any(|s| self.touches_floor(i, s))
    }

    /// True if every body pose and velocity is finite.
    pub fn is_finite(&self) -> bool {
        self.body_handles.iter().all(|&h| {
            let rb = &self.bodies[h];
            rb.position().is_finite() && rb.linvel().is_finite() && rb.angvel().is_finite()
        })
    }

    fn link_id(&self) -> Option<MultibodyLinkId> {
        let first = *self.body_handles.get(1)?;
        self.multibody_joints.rigid_body_link(first).copied()
    }

    fn multibody(&self) -> Option<&Multibody> {
        self.multibody_joints
            .get_multibody(self.link_id()?.multibody)
    }
}
