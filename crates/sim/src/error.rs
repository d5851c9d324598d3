//! Errors of the simulator.

use thiserror::Error;

/// Why a URDF cannot be used. Each message names the element at fault.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum UrdfError {
    /// The file could not be read.
    #[error("cannot read the URDF: {0}")]
    Io(String),
    /// Not well-formed URDF XML.
    #[error("not a valid URDF document: {0}")]
    Parse(String),
    /// The robot has no `<link>`.
    #[error("the robot has no links")]
    NoLinks,
    /// Two links share a name.
    #[error("link '{0}' is defined twice")]
    DuplicateLink(String),
    /// Two joints share a name.
    #[error("joint '{0}' is defined twice")]
    DuplicateJoint(String),
    /// An inertia tensor no rigid body can have.
    #[error("link '{0}' has an impossible inertia (a negative moment, or one larger than the other two together)")]
    BadInertia(String),
    /// A joint names a link that does not exist.
    #[error("joint '{joint}' refers to link '{link}', which does not exist")]
    MissingLink { joint: String, link: String },
    /// A link is the child of two joints.
    #[error("link '{link}' is the child of two joints ('{first}' and '{second}'): the links must form a tree")]
    TwoParents {
        link: String,
        first: String,
        second: String,
    },
    /// The joints form a loop (no root, or links unreachable from the root).
    #[error("the joints form a cycle through link '{0}': the links must form a tree")]
    Cycle(String),
    /// More than one link has no parent.
    #[error("links '{0}' and '{1}' both have no parent: the links must form one tree")]
    SeveralRoots(String, String),
    /// A joint type the loader does not handle.
    #[error("joint '{joint}' is of type '{kind}', which is not supported (use revolute, continuous, prismatic or fixed)")]
    UnsupportedJoint { joint: String, kind: String },
    /// NaN or infinity where a finite number is required.
    #[error("{element} contains a non-finite number")]
    NonFinite { element: String },
    /// A body (after merging fixed links) has no mass.
    #[error("body '{0}' has zero mass: give the link (or a link fixed to it) an <inertial> with a positive mass")]
    ZeroMass(String),
    /// A negative mass.
    #[error("link '{0}' has a negative mass")]
    NegativeMass(String),
    /// A joint axis of zero length.
    #[error("joint '{0}' has a zero-length axis")]
    ZeroAxis(String),
    /// lower > upper.
    #[error("joint '{0}' has a lower limit above its upper limit")]
    BadLimits(String),
    /// A shape with a zero or negative size.
    #[error("link '{0}' has a collision shape with a zero or negative size")]
    BadGeometry(String),
    /// Mesh collision geometry.
    #[error("link '{link}' uses mesh '{file}' for collision; only box, sphere, cylinder and capsule are supported")]
    MeshCollision { link: String, file: String },
}

/// Why an environment cannot be built or stepped.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SimError {
    /// The URDF is unusable.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// The robot lacks a joint the environment drives.
    #[error("the robot has no movable joint named '{0}' (the environment drives the 8 Bittle leg joints by name)")]
    MissingJoint(String),
    /// The robot lacks a link the environment reads.
    #[error("the robot has no link named '{0}'")]
    MissingFootLink(String),
    /// The foot link has no sphere to stand on.
    #[error("link '{0}' has no sphere collision shape to use as its toe")]
    NoToe(String),
    /// An action with NaN or infinity.
    #[error("action {index} is not finite ({value})")]
    NonFiniteAction { index: usize, value: f32 },
    /// The physics produced NaN: stop at once rather than carry it on.
    #[error("the physics state became non-finite at t = {time:.3} s (seed {seed})")]
    NonFiniteState { time: f32, seed: u64 },
    /// `step` after the episode ended.
    #[error("step called after the episode ended; call reset first")]
    EpisodeOver,
    /// A configuration value out of its range.
    #[error("invalid configuration: {0}")]
    Config(String),
}
