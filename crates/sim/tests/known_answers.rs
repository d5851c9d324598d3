//! Known-answer physics: small cases whose answers are known on paper, run through the same
//! [`Physics`] the robot uses (floor, contact settings, friction hook, servo law).
//! `tests/mujoco/crosscheck.py cases` runs the same cases in MuJoCo.

use dt_sim::{Friction, Physics, PhysicsConfig, RobotModel, ServoConfig};
use rapier3d::math::{Pose, Vec3};

const G: f32 = 9.81;

/// A free body with `mass` (kg), the same moment of inertia `i` (kg·m²) about every axis and
/// one collision `geometry` (URDF).
fn free_body(mass: f32, i: f32, geometry: &str) -> RobotModel {
    RobotModel::from_urdf_str(&format!(
        r#"<robot name="body"><link name="body">
          <inertial><mass value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>
          <collision><geometry>{geometry}</geometry></collision>
        </link></robot>"#
    ))
    .expect("body URDF parses")
}

/// A free box of half side `half` (m) and `mass` (kg).
fn box_model(half: f32, mass: f32) -> RobotModel {
    let side = 2.0 * half;
    let geometry = format!(r#"<box size="{side} {side} {side}"/>"#);
    free_body(mass, mass * side * side / 6.0, &geometry)
}

/// A free ball of `radius` (m) and `mass` (kg): a toe with a quarter of the robot on it.
fn ball_model(radius: f32, mass: f32) -> RobotModel {
    let geometry = format!(r#"<sphere radius="{radius}"/>"#);
    free_body(mass, 0.4 * mass * radius * radius, &geometry)
}

fn world(model: &RobotModel, friction: Friction, height: f32) -> Physics {
    Physics::new(
        model,
        &PhysicsConfig::default(),
        friction,
        &[],
        Pose::from_translation(Vec3::new(0.0, 0.0, height)),
        &[],
    )
}

fn steps(seconds: f32) -> usize {
    (seconds / PhysicsConfig::default().dt).round() as usize
}

/// Gravity for a floor sloping down along +x by `slope` (rad).
fn tilted(slope: f32) -> Vec3 {
    Vec3::new(G * slope.sin(), 0.0, -G * slope.cos())
}

/// Acceleration along the slope of a box sliding on it, fitted over `seconds` after 0.1 s.
fn slide_acceleration(slope: f32, friction: Friction, seconds: f32) -> (f32, f32) {
    let model = box_model(0.02, 0.1);
    let mut p = world(&model, friction, 0.02);
    p.set_gravity(tilted(slope));
    for _ in 0..steps(0.1) {
        p.step();
    }
    let x0 = p.body_pose(0).translation.x;
    let v0 = p.body_velocity(0).0.x;
    let n = steps(seconds);
    for _ in 0..n {
        p.step();
    }
    let t = n as f32 * PhysicsConfig::default().dt;
    let dx = p.body_pose(0).translation.x - x0;
    (2.0 * (dx - v0 * t) / (t * t), dx)
}

#[test]
fn a_box_slides_down_a_slope_at_g_sin_minus_mu_cos() {
    for (deg, mu) in [(30.0f32, 0.3f32), (20.0, 0.1)] {
        let th = deg.to_radians();
        let friction = Friction {
            static_coefficient: mu,
            dynamic_coefficient: mu,
        };
        let (a, _) = slide_acceleration(th, friction, 1.0);
        let want = G * (th.sin() - mu * th.cos());
        println!("slide {deg} deg mu {mu}: a {a:.4} want {want:.4}");
        assert!(
            (a - want).abs() < 0.05 * want,
            "{deg} deg, mu {mu}: a = {a}, want {want}"
        );
    }
}

#[test]
fn a_sliding_box_feels_the_dynamic_coefficient() {
    let th = 30f32.to_radians();
    let friction = Friction {
        static_coefficient: 0.5,
        dynamic_coefficient: 0.3,
    };
    // Static 0.5 would hold the box up to 26.6 deg: at 30 deg it slides, on the dynamic 0.3.
    let (a, _) = slide_acceleration(th, friction, 1.0);
    let want = G * (th.sin() - 0.3 * th.cos());
    println!("dynamic: a {a:.4} want {want:.4}");
    assert!((a - want).abs() < 0.05 * want, "a = {a}, want {want}");
}

#[test]
fn a_box_rests_on_a_slope_below_the_friction_angle() {
    let friction = Friction::default();
    let (_, creep) = slide_acceleration(20f32.to_radians(), friction, 2.0);
    println!("creep {creep:.6}");
    assert!(creep.abs() < 1e-4, "crept {creep} m in 2 s");
}

/// The largest height above `rest` a body reaches after it first touches the floor.
fn rebound(p: &mut Physics, rest: f32, seconds: f32) -> (f32, f32) {
    let mut touched = false;
    let mut top = f32::NEG_INFINITY;
    for _ in 0..steps(seconds) {
        p.step();
        touched |= p.body_touches_floor(0);
        if touched {
            top = top.max(p.body_pose(0).translation.z - rest);
        }
    }
    (top, p.body_pose(0).translation.z - rest)
}

#[test]
fn a_dropped_box_does_not_bounce() {
    let model = box_model(0.02, 0.1);
    let mut p = world(&model, Friction::default(), 0.02 + 0.05);
    let (top, end) = rebound(&mut p, 0.02, 0.5);
    println!("drop: top {top:.6} end {end:.6}");
    assert!(top < 0.5e-3, "rose {top} m above rest after landing");
    assert!(
        end.abs() < 0.5e-3,
        "came to rest {end} m from its resting height"
    );
}

#[test]
fn a_toe_pressed_into_the_floor_barely_sinks_and_does_not_spring_back() {
    let (radius, mass) = (0.005, 0.07);
    let model = ball_model(radius, mass);
    let mut p = world(&model, Friction::default(), radius);
    for _ in 0..steps(0.2) {
        p.step();
    }
    let resting = radius - p.body_pose(0).translation.z;
    // Pressed with four times its weight (a hard landing), then let go.
    p.set_push(Some(Vec3::new(0.0, 0.0, -4.0 * mass * G)));
    for _ in 0..steps(0.2) {
        p.step();
    }
    let pressed = radius - p.body_pose(0).translation.z;
    p.set_push(None);
    let (top, _) = rebound(&mut p, radius, 0.3);
    println!("toe: resting {resting:.6} pressed {pressed:.6} top {top:.6}");
    assert!(
        resting.abs() < 0.5e-3 && pressed.abs() < 0.5e-3,
        "sank {resting} m, pressed {pressed} m"
    );
    assert!(top < 0.5e-3, "sprang {top} m above its rest");
}

/// A fixed-base arm: one revolute joint about y driving a 42 mm shank of 16 g (Bittle's),
/// no collisions, no gravity.
fn arm() -> RobotModel {
    RobotModel::from_urdf_str(
        r#"<robot name="arm"><link name="world"/>
          <joint name="knee" type="revolute"><parent link="world"/><child link="shank"/>
            <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="10"/></joint>
          <link name="shank"><inertial><origin xyz="0.019 0 0"/><mass value="0.016"/>
            <inertia ixx="2.1867e-07" iyy="2.4853e-06" izz="2.4373e-06" ixy="0" ixz="0" iyz="0"/></inertial></link>
        </robot>"#,
    )
    .expect("arm URDF parses")
}

/// The servo law in one ODE, integrated finely: J q̈ = τ(q, q̇) − b q̇ with τ the PD torque, or
/// the torque limit less Kd q̇ when the PD torque exceeds it.
fn reference(servo: &ServoConfig, inertia: f32, target: f32, times: &[f32]) -> Vec<f32> {
    let (kp, kd, tmax, b) = (
        servo.stiffness as f64,
        servo.damping as f64,
        servo.max_torque as f64,
        servo.joint_damping as f64,
    );
    let j = (inertia + servo.armature) as f64;
    let accel = |q: f64, v: f64| {
        let wanted = kp * (target as f64 - q) - kd * v;
        let tau = if wanted.abs() <= tmax {
            wanted
        } else {
            tmax.copysign(wanted) - kd * v
        };
        (tau - b * v) / j
    };
    let h = 1e-7;
    let (mut q, mut v, mut t) = (0.0f64, 0.0f64, 0.0f64);
    let mut out = Vec::new();
    for &at in times {
        while t < at as f64 - 1e-12 {
            // RK4
            let (k1q, k1v) = (v, accel(q, v));
            let (k2q, k2v) = (
                v + 0.5 * h * k1v,
                accel(q + 0.5 * h * k1q, v + 0.5 * h * k1v),
            );
            let (k3q, k3v) = (
                v + 0.5 * h * k2v,
                accel(q + 0.5 * h * k2q, v + 0.5 * h * k2v),
            );
            let (k4q, k4v) = (v + h * k3v, accel(q + h * k3q, v + h * k3v));
            q += h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            t += h;
        }
        out.push(q as f32);
    }
    out
}

#[test]
fn a_servo_step_follows_the_second_order_response_with_its_torque_limit() {
    let model = arm();
    // The shank's inertia about the knee axis: its own plus m d².
    let inertia = 2.4853e-6 + 0.016 * 0.019 * 0.019;
    for servo in [
        ServoConfig {
            max_speed: None,
            ..ServoConfig::realistic()
        },
        ServoConfig::paper(),
    ] {
        let mut p = Physics::new(
            &model,
            &PhysicsConfig::default(),
            Friction::default(),
            &[Some(servo)],
            Pose::IDENTITY,
            &[0.0],
        );
        p.set_gravity(Vec3::ZERO);
        let target = 1.0;
        p.set_target(0, target);
        let dt = PhysicsConfig::default().dt;
        let times: Vec<f32> = (1..=60).map(|k| k as f32 * dt).collect();
        let want = reference(&servo, inertia, target, &times);
        let mut worst = 0.0f32;
        for w in &want {
            p.step();
            worst = worst.max((p.joint_position(0) - w).abs());
        }
        println!("Kp {}: largest error {worst:.5} rad", servo.stiffness);
        assert!(
            worst < 0.05 * target,
            "Kp {}: off the reference by {worst} rad",
            servo.stiffness
        );
    }
}
