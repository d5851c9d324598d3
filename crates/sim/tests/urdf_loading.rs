//! The URDF loader: real simple robots load and simulate; malformed files give their error.

use dt_sim::{Friction, Physics, PhysicsConfig, RobotModel, UrdfError};
use rapier3d::math::Pose;

fn load(text: &str) -> Result<RobotModel, UrdfError> {
    RobotModel::from_urdf_str(text)
}

/// A minimal valid robot with `extra` spliced in before `</robot>`.
fn robot(extra: &str) -> String {
    format!(
        r#"<robot name="t">
          <link name="base"><inertial><mass value="1"/>
            <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
          {extra}
        </robot>"#
    )
}

/// The world of `model` with every joint passive, started at `q0`.
fn passive(model: &RobotModel, q0: &[f32]) -> Physics {
    let servos = vec![None; model.joints.len()];
    Physics::new(
        model,
        &PhysicsConfig::default(),
        Friction::default(),
        &servos,
        Pose::IDENTITY,
        q0,
    )
}

const LEG: &str = r#"<link name="leg"><inertial><mass value="0.1"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>"#;

#[test]
fn rrbot_loads_with_a_fixed_base_and_its_pendulum_swings_down_without_gaining_energy() {
    let model = load(include_str!("fixtures/rrbot.urdf")).unwrap();
    assert!(model.fixed_base);
    assert_eq!(model.joints.len(), 2);
    assert_eq!(model.bodies.len(), 3, "world and link1 merge into one body");
    let mut physics = passive(&model, &[1.0, 0.0]);
    let mut q = [0.0; 2];
    let mut lowest = f32::INFINITY;
    for _ in 0..2000 {
        physics.step();
        physics.joint_positions(&mut q);
        assert!(physics.is_finite());
        // Released 1 rad from straight up, a damped arm cannot swing over the top (0 or 2π):
        // that would take energy it never had.
        assert!(q[0] > 0.0 && q[0] < std::f32::consts::TAU, "{q:?}");
        lowest = lowest.min((q[0] - std::f32::consts::PI).abs());
    }
    assert!(lowest < 0.5, "the arm fell towards hanging down: {lowest}");
    // The fixed base did not move.
    assert!(physics.body_pose(0).translation.length() < 1e-6);
}

#[test]
fn cartpole_with_a_prismatic_joint_respects_its_limits() {
    let model = load(include_str!("fixtures/cartpole.urdf")).unwrap();
    assert!(!model.fixed_base);
    assert_eq!(model.joints[0].kind, dt_sim::JointKind::Prismatic);
    let mut physics = passive(&model, &[0.0, 0.3]);
    let mut q = [0.0; 2];
    for _ in 0..1000 {
        physics.step();
        physics.joint_positions(&mut q);
        assert!(physics.is_finite());
        assert!(q[1] > -1.55 && q[1] < 1.55, "hinge past its limit: {q:?}");
    }
    assert!(q[1] > 1.3, "the pole fell onto its limit: {q:?}");
}

#[test]
fn a_missing_link_is_named() {
    let err = load(&robot(
        r#"<joint name="j" type="revolute"><parent link="base"/><child link="ghost"/>
           <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#,
    ))
    .unwrap_err();
    assert_eq!(
        err,
        UrdfError::MissingLink {
            joint: "j".into(),
            link: "ghost".into()
        }
    );
}

#[test]
fn a_cycle_is_reported() {
    let err = load(&robot(&format!(
        r#"{LEG}
        <joint name="a" type="fixed"><parent link="base"/><child link="leg"/></joint>
        <joint name="b" type="fixed"><parent link="leg"/><child link="base"/></joint>"#
    )))
    .unwrap_err();
    assert!(matches!(err, UrdfError::Cycle(_)), "{err}");
}

#[test]
fn a_link_with_two_parents_is_reported() {
    let err = load(&robot(&format!(
        r#"{LEG}<link name="other"/>
        <joint name="a" type="fixed"><parent link="base"/><child link="leg"/></joint>
        <joint name="b" type="fixed"><parent link="other"/><child link="leg"/></joint>"#
    )))
    .unwrap_err();
    assert!(matches!(err, UrdfError::TwoParents { .. }), "{err}");
}

#[test]
fn unsupported_joints_are_named() {
    for kind in ["floating", "planar"] {
        let err = load(&robot(&format!(
            r#"{LEG}<joint name="j" type="{kind}"><parent link="base"/><child link="leg"/></joint>"#
        )))
        .unwrap_err();
        assert_eq!(
            err,
            UrdfError::UnsupportedJoint {
                joint: "j".into(),
                kind: kind.into()
            }
        );
    }
}

#[test]
fn non_finite_numbers_are_refused() {
    let err = load(&robot(&format!(
        r#"{LEG}<joint name="j" type="revolute"><parent link="base"/><child link="leg"/>
           <origin xyz="0 NaN 0" rpy="0 0 0"/>
           <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#
    )))
    .unwrap_err();
    assert!(matches!(err, UrdfError::NonFinite { .. }), "{err}");
    let err = load(
        r#"<robot name="t"><link name="base"><inertial><mass value="inf"/>
          <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"#,
    )
    .unwrap_err();
    assert!(matches!(err, UrdfError::NonFinite { .. }), "{err}");
}

#[test]
fn a_massless_moving_body_is_refused() {
    let err = load(&robot(
        r#"<link name="leg"/>
        <joint name="j" type="revolute"><parent link="base"/><child link="leg"/>
           <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#,
    ))
    .unwrap_err();
    assert_eq!(err, UrdfError::ZeroMass("leg".into()));
}

#[test]
fn mesh_collisions_and_broken_xml_are_refused() {
    let err = load(&robot(
        r#"<link name="leg"><inertial><mass value="0.1"/>
          <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
          <collision><geometry><mesh filename="package://x/leg.stl"/></geometry></collision></link>
        <joint name="j" type="fixed"><parent link="base"/><child link="leg"/></joint>"#,
    ))
    .unwrap_err();
    assert!(matches!(err, UrdfError::MeshCollision { .. }), "{err}");
    assert!(matches!(
        load("<robot name='x'><link"),
        Err(UrdfError::Parse(_))
    ));
    assert!(matches!(load("not xml at all"), Err(UrdfError::Parse(_))));
}

#[test]
fn several_roots_are_reported() {
    let err = load(&robot(LEG)).unwrap_err();
    assert!(matches!(err, UrdfError::SeveralRoots(..)), "{err}");
}

#[test]
fn duplicate_joints_and_impossible_inertias_are_refused() {
    let err = load(&robot(&format!(
        r#"{LEG}<link name="arm"><inertial><mass value="0.1"/>
          <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
        <joint name="j" type="fixed"><parent link="base"/><child link="leg"/></joint>
        <joint name="j" type="fixed"><parent link="base"/><child link="arm"/></joint>"#
    )))
    .unwrap_err();
    assert_eq!(err, UrdfError::DuplicateJoint("j".into()));
    let err = load(
        r#"<robot name="t"><link name="base"><inertial><mass value="1"/>
          <inertia ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"#,
    )
    .unwrap_err();
    assert_eq!(err, UrdfError::BadInertia("base".into()));
    let err = load(
        r#"<robot name="t"><link name="base"><inertial><mass value="1"/>
          <inertia ixx="1" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"#,
    )
    .unwrap_err();
    assert_eq!(err, UrdfError::BadInertia("base".into()));
}
