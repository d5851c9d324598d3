//! A robot read from URDF, validated and reduced to what the physics needs.
//!
//! [`RobotModel::from_urdf_str`] turns a URDF into a tree of rigid bodies joined by movable joints.
//! Links joined by `fixed` joints are merged into one body (their masses, inertias and collision
//! shapes carried over with the joint's origin), so the multibody has one body per group of
//! rigidly attached links. Nothing here touches rapier: this is the pure, testable half of the
//! loader; [`crate::physics`] builds the rapier multibody from it.

use std::collections::HashMap;

use rapier3d::glamx::glam;
use rapier3d::math::{Mat3, Pose, Rot3, Vec3};

use crate::error::UrdfError;

/// The Bittle URDF written for this project from Petoi's published geometry and masses
/// (`assets/bittle.urdf`), embedded so the
/// binary runs from any folder.
pub const BITTLE_URDF: &str = include_str!("../../../assets/bittle.urdf");

/// A primitive collision shape, in the frame of the body that carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box with the given half extents (m).
    Cuboid { half_extents: Vec3 },
    /// A sphere (m).
    Ball { radius: f32 },
    /// A cylinder along the shape frame's z axis, as URDF defines it (m).
    Cylinder { radius: f32, half_length: f32 },
    /// A capsule along the shape frame's z axis; `half_length` excludes the end caps (m).
    Capsule { radius: f32, half_length: f32 },
}

/// One collision shape of a body.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionShape {
    /// The URDF link it came from (a merged link keeps its own name here).
    pub link: String,
    /// The `<collision name=...>` attribute, if any.
    pub name: Option<String>,
    /// Pose of the shape in the body frame.
    pub pose: Pose,
    /// The geometry.
    pub shape: Shape,
}

/// A rigid body of the multibody: one URDF link plus every link fixed to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Name of the URDF link that defines the body frame.
    pub name: String,
    /// Every URDF link merged into this body (the first is `name`), with its pose in the body frame.
    pub links: Vec<(String, Pose)>,
    /// Mass (kg), always finite and positive.
    pub mass: f32,
    /// Centre of mass in the body frame (m).
    pub com: Vec3,
    /// Inertia tensor about the centre of mass, in the body frame's axes (kg m²).
    pub inertia: Mat3,
    /// Collision shapes.
    pub shapes: Vec<CollisionShape>,
}

/// The kinds of movable joint the loader supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis (revolute, or continuous without limits).
    Revolute,
    /// Translation along the axis.
    Prismatic,
}

/// A movable joint between two bodies.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The URDF joint name.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Index of the parent body in [`RobotModel::bodies`].
    pub parent: usize,
    /// Index of the child body in [`RobotModel::bodies`].
    pub child: usize,
    /// Pose of the joint frame (= the child body frame at joint position 0) in the parent body frame.
    pub origin: Pose,
    /// Unit axis in the joint frame.
    pub axis: Vec3,
    /// Position limits (rad or m), if the joint has any.
    pub limits: Option<[f32; 2]>,
    /// Effort limit from the URDF (N m or N), if finite and positive.
    pub effort: Option<f32>,
    /// Velocity limit from the URDF (rad/s or m/s), if finite and positive.
    pub velocity: Option<f32>,
    /// `<dynamics damping>` (N m s/rad), 0 when absent.
    pub damping: f32,
    /// `<dynamics friction>` (N m), 0 when absent.
    pub friction: f32,
}

/// A validated robot: bodies in topological order (the root first) and the movable joints.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// The `<robot name>`.
    pub name: String,
    /// Bodies; `bodies[0]` is the root. A parent always comes before its children.
    pub bodies: Vec<Body>,
    /// Movable joints in URDF document order.
    pub joints: Vec<Joint>,
    /// True when the root link is named `world`, i.e. the robot is bolted to the ground.
    pub fixed_base: bool,
}

/// Where a URDF link ended up: which body, and its pose in that body's frame.
#[derive(Debug, Clone, Copy)]
struct Placement {
    body: usize,
    pose: Pose,
}

impl RobotModel {
    /// The bundled Bittle model.
    pub fn bittle() -> Self {
        Self::from_urdf_str(BITTLE_URDF).expect("the bundled Bittle URDF is valid")
    }

    /// Parses and validates a URDF document.
    pub fn from_urdf_str(text: &str) -> Result<Self, UrdfError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse(e.to_string()))?;
        Self::from_urdf(&robot)
    }

    /// Reads, parses and validates a URDF file.
    pub fn from_urdf_file(path: &std::path::Path) -> Result<Self, UrdfError> {
        let text = std::fs::read_to_string(path).map_err(|e| UrdfError::Io(e.to_string()))?;
        Self::from_urdf_str(&text)
    }

    /// Validates an already parsed URDF.
    pub fn from_urdf(robot: &urdf_rs::Robot) -> Result<Self, UrdfError> {
        let tree = LinkTree::of(robot)?;
        let mut model = RobotModel {
            name: robot.name.clone(),
            bodies: Vec::new(),
            joints: Vec::new(),
            fixed_base: robot.links[tree.root].name == "world",
        };
        let mass_acc = model.place_links(robot, &tree)?;
        for (body, acc) in model.bodies.iter_mut().zip(mass_acc) {
            let skip_root_mass = model.fixed_base && body.name == "world";
            let (mass, com, inertia) = acc.finish();
            if !skip_root_mass && (mass <= 0.0 || !mass.is_finite()) {
                return Err(UrdfError::ZeroMass(body.name.clone()));
            }
            body.mass = mass as f32;
            body.com = com.as_vec3();
            body.inertia = inertia.as_mat3();
        }
        // Joints were pushed in breadth-first order; give them back in document order.
        let order: HashMap<&str, usize> = robot
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.as_str(), i))
            .collect();
        model.joints.sort_by_key(|j| order[j.name.as_str()]);
        Ok(model)
    }

    /// Walks the links breadth-first from the root (a parent body is always created before
    /// its children), merging links joined by fixed joints into one body and making a joint
    /// of every movable one. Returns each body's mass accumulator.
    fn place_links(
        &mut self,
        robot: &urdf_rs::Robot,
        tree: &LinkTree<'_>,
    ) -> Result<Vec<MassAccumulator>, UrdfError> {
        let mut placement: Vec<Option<Placement>> = vec![None; robot.links.len()];
        let mut mass_acc: Vec<MassAccumulator> = Vec::new();
        let mut queue = std::collections::VecDeque::from([tree.root]);
        new_body(self, &mut mass_acc, &robot.links[tree.root].name);
        placement[tree.root] = Some(Placement {
            body: 0,
            pose: Pose::IDENTITY,
        });
        let mut visited = 0usize;
        while let Some(l) = queue.pop_front() {
            visited += 1;
            let here = placement[l].expect("placed before queued");
            add_link_contents(&robot.links[l], here, self, &mut mass_acc)?;
            for &j in &tree.children[l] {
                let joint = &robot.joints[j];
                let child = tree.link_index[joint.child.link.as_str()];
                let origin = here.pose * pose_from_urdf(&joint.origin, &joint.name)?;
                let child_place = match &joint.joint_type {
                    urdf_rs::JointType::Fixed => Placement {
                        body: here.body,
                        pose: origin,
                    },
                    urdf_rs::JointType::Revolute
                    | urdf_rs::JointType::Continuous
                    | urdf_rs::JointType::Prismatic => {
                        let body = new_body(self, &mut mass_acc, &joint.child.link);
                        self.joints
                            .push(movable_joint(joint, here.body, body, origin)?);
                        Placement {
                            body,
                            pose: Pose::IDENTITY,
                        }
                    }
                    other => {
                        return Err(UrdfError::UnsupportedJoint {
                            joint: joint.name.clone(),
                            kind: format!("{other:?}").to_lowercase(),
                        })
                    }
                };
                placement[child] = Some(child_place);
                queue.push_back(child);
            }
        }
        if visited != robot.links.len() {
            let stray = (0..robot.links.len())
                .find(|&l| placement[l].is_none())
                .expect("some link was not reached");
            return Err(UrdfError::Cycle(robot.links[stray].name.clone()));
        }
        Ok(mass_acc)
    }

    /// Index of the movable joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Index of the body containing the URDF link with this name.
    pub fn body_of_link(&self, link: &str) -> Option<usize> {
        self.bodies
            .iter()
            .position(|b| b.links.iter().any(|(name, _)| name == link))
    }

    /// World poses of every body for root pose `root` and joint positions `q` (one per joint),
    /// by forward kinematics through the joint origins and axes.
    pub fn body_poses(&self, root: Pose, q: &[f32]) -> Vec<Pose> {
        let mut poses = vec![root; self.bodies.len()];
        // Bodies were numbered breadth-first, so a parent's index is below its child's.
        let mut order: Vec<usize> = (0..self.joints.len()).collect();
        order.sort_by_key(|&j| self.joints[j].child);
        for j in order {
            let joint = &self.joints[j];
            let motion = match joint.kind {
                JointKind::Revolute => Pose::from_rotation(Rot3::from_axis_angle(joint.axis, q[j])),
                JointKind::Prismatic => Pose::from_translation(joint.axis * q[j]),
            };
            poses[joint.child] = poses[joint.parent] * joint.origin * motion;
        }
        poses
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f32 {
        self.bodies.iter().map(|b| b.mass).sum()
    }
}

/// A URDF's links as a tree, checked: unique names, joints between existing links, one
/// parent a link, one root.
struct LinkTree<'a> {
    /// Link name → index in the document.
    link_index: HashMap<&'a str, usize>,
    /// The joints whose parent each link is.
    children: Vec<Vec<usize>>,
    /// The one link without a parent.
    root: usize,
}

impl<'a> LinkTree<'a> {
    fn of(robot: &'a urdf_rs::Robot) -> Result<Self, UrdfError> {
        let mut link_index = HashMap::new();
        for (i, link) in robot.links.iter().enumerate() {
            if link_index.insert(link.name.as_str(), i).is_some() {
                return Err(UrdfError::DuplicateLink(link.name.clone()));
            }
        }
        if robot.links.is_empty() {
            return Err(UrdfError::NoLinks);
        }
        let mut joint_names = std::collections::HashSet::new();
        for joint in &robot.joints {
            if !joint_names.insert(joint.name.as_str()) {
                return Err(UrdfError::DuplicateJoint(joint.name.clone()));
            }
        }
        let link = |joint: &urdf_rs::Joint, name: &str| {
            link_index
                .get(name)
                .copied()
                .ok_or_else(|| UrdfError::MissingLink {
                    joint: joint.name.clone(),
                    link: name.to_string(),
                })
        };
        let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        for (j, joint) in robot.joints.iter().enumerate() {
            let parent = link(joint, &joint.parent.link)?;
            let child = link(joint, &joint.child.link)?;
            if parent == child {
                return Err(UrdfError::Cycle(joint.child.link.clone()));
            }
            if let Some(first) = parent_of[child] {
                return Err(UrdfError::TwoParents {
                    link: joint.child.link.clone(),
                    first: robot.joints[first].name.clone(),
                    second: joint.name.clone(),
                });
            }
            parent_of[child] = Some(j);
            children[parent].push(j);
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|&l| parent_of[l].is_none())
            .collect();
        let root = match roots.as_slice() {
            [] => return Err(UrdfError::Cycle(robot.links[0].name.clone())),
            [r] => *r,
            [a, b, ..] => {
                return Err(UrdfError::SeveralRoots(
                    robot.links[*a].name.clone(),
                    robot.links[*b].name.clone(),
                ))
            }
        };
        Ok(LinkTree {
            link_index,
            children,
            root,
        })
    }
}

fn new_body(model: &mut RobotModel, acc: &mut Vec<MassAccumulator>, name: &str) -> usize {
    model.bodies.push(Body {
        name: name.to_string(),
        links: Vec::new(),
        mass: 0.0,
        com: Vec3::ZERO,
        inertia: Mat3::ZERO,
        shapes: Vec::new(),
    });
    acc.push(MassAccumulator::default());
    model.bodies.len() - 1
}

fn add_link_contents(
    link: &urdf_rs::Link,
    at: Placement,
    model: &mut RobotModel,
    acc: &mut [MassAccumulator],
) -> Result<(), UrdfError> {
    let body = &mut model.bodies[at.body];
    body.links.push((link.name.clone(), at.pose));
    let inertial = &link.inertial;
    let i = &inertial.inertia;
    let values = [
        inertial.mass.value,
        i.ixx,
        i.ixy,
        i.ixz,
        i.iyy,
        i.iyz,
        i.izz,
    ];
    if values.iter().any(|v| !v.is_finite()) {
        return Err(UrdfError::NonFinite {
            element: format!("link {} inertial", link.name),
        });
    }
    if inertial.mass.value < 0.0 {
        return Err(UrdfError::NegativeMass(link.name.clone()));
    }
    // A physical inertia has non-negative principal moments, each at most the sum of the other
    // two; on the diagonal that reads as below (a necessary check, cheap and enough to catch a
    // sign or unit slip).
    let (a, b, c) = (i.ixx, i.iyy, i.izz);
    if inertial.mass.value > 0.0
        && (a < 0.0
            || b < 0.0
            || c < 0.0
            || a > b + c + 1e-12
            || b > a + c + 1e-12
            || c > a + b + 1e-12)
    {
        return Err(UrdfError::BadInertia(link.name.clone()));
    }
    if inertial.mass.value > 0.0 {
        let origin = at.pose * pose_from_urdf(&inertial.origin, &link.name)?;
        let tensor = glam::DMat3::from_cols_array(&[
            i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
        ]);
        acc[at.body].add(inertial.mass.value, origin, tensor);
    }
    for collision in &link.collision {
        let pose = at.pose * pose_from_urdf(&collision.origin, &link.name)?;
        let shape = shape_from_urdf(&collision.geometry, &link.name)?;
        body.shapes.push(CollisionShape {
            link: link.name.clone(),
            name: collision.name.clone(),
            pose,
            shape,
        });
    }
    Ok(())
}

fn movable_joint(
    joint: &urdf_rs::Joint,
    parent: usize,
    child: usize,
    origin: Pose,
) -> Result<Joint, UrdfError> {
    let axis = joint.axis.xyz.0;
    if axis.iter().any(|v| !v.is_finite()) {
        return Err(UrdfError::NonFinite {
            element: format!("joint {} axis", joint.name),
        });
    }
    let axis = glam::DVec3::from_array(axis);
    if axis.length() < 1e-9 {
        return Err(UrdfError::ZeroAxis(joint.name.clone()));
    }
    let limit = &joint.limit;
    if [limit.lower, limit.upper, limit.effort, limit.velocity]
        .iter()
        .any(|v| v.is_nan())
    {
        return Err(UrdfError::NonFinite {
            element: format!("joint {} limit", joint.name),
        });
    }
    let limits = match joint.joint_type {
        urdf_rs::JointType::Continuous => None,
        _ if limit.lower.is_finite() && limit.upper.is_finite() => {
            if limit.lower > limit.upper {
                return Err(UrdfError::BadLimits(joint.name.clone()));
            }
            // URDF 1.0 writes an absent <limit> as 0..0: a joint that cannot move at all would be
            // written as fixed, so read that as "no limits".
            (limit.lower != limit.upper).then_some([limit.lower as f32, limit.upper as f32])
        }
        _ => None,
    };
    let positive = |v: f64| (v.is_finite() && v > 0.0).then_some(v as f32);
    let (damping, friction) = match &joint.dynamics {
        Some(d) => {
            if !d.damping.is_finite() || !d.friction.is_finite() {
                return Err(UrdfError::NonFinite {
                    element: format!("joint {} dynamics", joint.name),
                });
            }
            (d.damping.max(0.0) as f32, d.friction.max(0.0) as f32)
        }
        None => (0.0, 0.0),
    };
    Ok(Joint {
        name: joint.name.clone(),
        kind: if joint.joint_type == urdf_rs::JointType::Prismatic {
            JointKind::Prismatic
        } else {
            JointKind::Revolute
        },
        parent,
        child,
        origin,
        axis: axis.normalize().as_vec3(),
        limits,
        effort: positive(limit.effort),
        velocity: positive(limit.velocity),
        damping,
        friction,
    })
}

/// URDF `origin` (xyz, then fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)) as a pose.
pub fn pose_from_urdf(pose: &urdf_rs::Pose, owner: &str) -> Result<Pose, UrdfError> {
    let xyz = pose.xyz.0;
    let rpy = pose.rpy.0;
    if xyz.iter().chain(rpy.iter()).any(|v| !v.is_finite()) {
        return Err(UrdfError::NonFinite {
            element: format!("{owner} origin"),
        });
    }
    let rotation = glam::DQuat::from_euler(glam::EulerRot::ZYX, rpy[2], rpy[1], rpy[0]);
    Ok(Pose::from_parts(
        glam::DVec3::from_array(xyz).as_vec3(),
        rotation.as_quat(),
    ))
}

fn shape_from_urdf(geometry: &urdf_rs::Geometry, link: &str) -> Result<Shape, UrdfError> {
    let check = |values: &[f64]| -> Result<(), UrdfError> {
        if values.iter().any(|v| !v.is_finite()) {
            return Err(UrdfError::NonFinite {
                element: format!("link {link} collision geometry"),
            });
        }
        if values.iter().any(|&v| v <= 0.0) {
            return Err(UrdfError::BadGeometry(link.to_string()));
        }
        Ok(())
    };
    Ok(match geometry {
        urdf_rs::Geometry::Box { size } => {
            check(&size.0)?;
            Shape::Cuboid {
                half_extents: (glam::DVec3::from_array(size.0) * 0.5).as_vec3(),
            }
        }
        urdf_rs::Geometry::Sphere { radius } => {
            check(&[*radius])?;
            Shape::Ball {
                radius: *radius as f32,
            }
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            check(&[*radius, *length])?;
            Shape::Cylinder {
                radius: *radius as f32,
                half_length: (*length * 0.5) as f32,
            }
        }
        urdf_rs::Geometry::Capsule { radius, length } => {
            check(&[*radius, *length])?;
            Shape::Capsule {
                radius: *radius as f32,
                half_length: (*length * 0.5) as f32,
            }
        }
        urdf_rs::Geometry::Mesh { filename, .. } => {
            return Err(UrdfError::MeshCollision {
                link: link.to_string(),
                file: filename.clone(),
            })
        }
    })
}

/// Sums point masses with inertia tensors into one body's mass, centre of mass and inertia.
#[derive(Debug, Default, Clone)]
struct MassAccumulator {
    parts: Vec<(f64, glam::DVec3, glam::DMat3)>,
}

impl MassAccumulator {
    /// Adds a part of mass `m` whose inertia `tensor` (about its own centre of mass) is expressed
    /// in the axes of `frame`, the pose of that centre of mass in the body frame.
    fn add(&mut self, m: f64, frame: Pose, tensor: glam::DMat3) {
        let r = glam::DMat3::from_quat(frame.rotation.as_dquat());
        self.parts
            .push((m, frame.translation.as_dvec3(), r * tensor * r.transpose()));
    }

    /// (mass, centre of mass, inertia about the centre of mass) by the parallel-axis theorem.
    fn finish(&self) -> (f64, glam::DVec3, glam::DMat3) {
        let mass: f64 = self.parts.iter().map(|p| p.0).sum();
        if mass <= 0.0 {
            return (0.0, glam::DVec3::ZERO, glam::DMat3::ZERO);
        }
        let com = self
            .parts
            .iter()
            .fold(glam::DVec3::ZERO, |acc, p| acc + p.1 * p.0)
            / mass;
        let inertia = self.parts.iter().fold(glam::DMat3::ZERO, |acc, (m, c, i)| {
            let d = *c - com;
            let shift = glam::DMat3::from_diagonal(glam::DVec3::splat(d.length_squared()))
                - glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z);
            acc + *i + shift * *m
        });
        (mass, com, inertia)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_inertia(m: f32, size: Vec3) -> Vec3 {
        let s = size * size;
        Vec3::new(s.y + s.z, s.x + s.z, s.x + s.y) * (m / 12.0)
    }

    #[test]
    fn bittle_has_nine_bodies_and_eight_revolute_joints_in_opencat_order() {
        let m = RobotModel::bittle();
        assert_eq!(m.bodies.len(), 9);
        let names: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, crate::env::BITTLE_JOINTS);
        for j in &m.joints {
            assert_eq!(j.kind, JointKind::Revolute);
            assert_eq!(j.axis, Vec3::Y, "every leg joint turns about +y");
            assert!(j.limits.is_some());
        }
        assert!(!m.fixed_base);
        assert!((m.total_mass() - 0.273).abs() < 1e-4, "{}", m.total_mass());
    }

    #[test]
    fn bittle_inertias_match_the_drawn_boxes() {
        let m = RobotModel::bittle();
        let cases = [
            ("base_link", 0.185, Vec3::new(0.127, 0.088, 0.027)),
            ("lf_thigh", 0.006, Vec3::new(0.010, 0.006, 0.046)),
            ("rb_shank", 0.016, Vec3::new(0.042, 0.008, 0.010)),
        ];
        for (name, mass, size) in cases {
            let b = &m.bodies[m.body_of_link(name).unwrap()];
            let want = box_inertia(mass, size);
            let got = Vec3::new(b.inertia.x_axis.x, b.inertia.y_axis.y, b.inertia.z_axis.z);
            assert!(
                ((got - want) / want).abs().max_element() < 1e-3,
                "{name}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn balance_pose_puts_the_hips_at_the_documented_height() {
        let m = RobotModel::bittle();
        let q = [30f32.to_radians(); 8];
        let poses = m.body_poses(Pose::IDENTITY, &q);
        for foot in ["lf_shank", "rf_shank", "rb_shank", "lb_shank"] {
            let toe = poses[m.body_of_link(foot).unwrap()] * Vec3::new(0.0484, 0.0, 0.0);
            // Toe sphere bottom below the hip axis: 0.087 m in bittle-facts.md.
            assert!((-toe.z + 0.005 - 0.0867).abs() < 5e-4, "{foot}: {}", toe.z);
        }
    }

    #[test]
    fn positive_thigh_angle_swings_the_foot_backward_and_knee_turns_the_tip_down() {
        let m = RobotModel::bittle();
        let lf = m.body_of_link("lf_shank").unwrap();
        let toe = |q: [f32; 8]| m.body_poses(Pose::IDENTITY, &q)[lf] * Vec3::new(0.0484, 0.0, 0.0);
        let zero = toe([0.0; 8]);
        assert!((zero - Vec3::new(0.0525 + 0.0484, 0.0485, -0.046)).length() < 1e-6);
        let mut q = [0.0; 8];
        q[0] = 0.3;
        assert!(toe(q).x < zero.x);
        let mut q = [0.0; 8];
        q[4] = 0.3;
        assert!(toe(q).z < zero.z);
    }

    #[test]
    fn fixed_links_are_merged_with_parallel_axis_inertia() {
        let urdf = r#"<robot name="t">
          <link name="a"><inertial><origin xyz="0 0 0"/><mass value="1"/>
            <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
          <link name="b"><inertial><origin xyz="0 0 0"/><mass value="1"/>
            <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
            <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.1"/></geometry></collision></link>
          <joint name="fix" type="fixed"><parent link="a"/><child link="b"/>
            <origin xyz="2 0 0" rpy="0 0 1.5707963"/></joint>
        </robot>"#;
        let m = RobotModel::from_urdf_str(urdf).unwrap();
        assert_eq!(m.bodies.len(), 1);
        let b = &m.bodies[0];
        assert!((b.mass - 2.0).abs() < 1e-6);
        assert!((b.com - Vec3::new(1.0, 0.0, 0.0)).length() < 1e-6);
        // About the merged centre each point mass sits 1 m away along x.
        assert!((b.inertia.x_axis.x - 0.2).abs() < 1e-5);
        assert!((b.inertia.y_axis.y - 2.2).abs() < 1e-5);
        assert!((b.inertia.z_axis.z - 2.2).abs() < 1e-5);
        assert!((b.shapes[0].pose.translation - Vec3::new(2.0, 0.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn rpy_is_fixed_axis_roll_then_pitch_then_yaw() {
        let pose = urdf_rs::Pose {
            xyz: urdf_rs::Vec3([0.0; 3]),
            rpy: urdf_rs::Vec3([
                std::f64::consts::FRAC_PI_2,
                0.0,
                std::f64::consts::FRAC_PI_2,
            ]),
        };
        let p = pose_from_urdf(&pose, "t").unwrap();
        // Rx(90) maps y to z, then Rz(90) leaves z alone: y -> z.
        assert!((p.rotation * Vec3::Y - Vec3::Z).length() < 1e-6);
        // x is untouched by roll, then yaw turns it to y.
        assert!((p.rotation * Vec3::X - Vec3::Y).length() < 1e-6);
    }
}
