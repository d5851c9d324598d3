use dt_sim::physics::*;
use dt_sim::robot::RobotModel;
use dt_sim::servo::ServoConfig;
use rapier3d::math::{Pose, Vec3};
fn main() {
    let m = RobotModel::bittle();
    let preset = std::env::args().nth(1).unwrap_or("paper".into());
    let servo = ServoConfig::preset(&preset).unwrap();
    let q0 = vec![30f32.to_radians(); 8];
    let servos = vec![Some(servo); 8];
    let mut p = Physics::new(&m, &PhysicsConfig { solver_iterations: std::env::var("IT").map(|v| v.parse().unwrap()).unwrap_or(4), ..PhysicsConfig::default() }, Friction::default(), &servos, Pose::from_translation(Vec3::new(0.0, 0.0, 0.0875)), &q0);
    let mut q = vec![0.0; 8];
    p.joint_positions(&mut q);
    println!("q0 {:?}", q);
    for i in 0..5 { let pose = p.body_pose(1 + i); println!("body {} {:?}", i+1, pose.translation); }
    let t = std::time::Instant::now();
    for s in 0..2000 {
        p.set_targets(&q0);
        p.step();
        if s % 1000 == 0 {
            p.joint_positions(&mut q);
            let pose = p.body_pose(0);
            let (v, w) = p.body_velocity(0); println!("q={:.3?} rot={:?} v={:?} w={:?}", q, pose.rotation, v, w); for l in 5..9 { println!("  toe {:?}", p.body_pose(l) * Vec3::new(0.0484, 0.0, 0.0)); }
            println!("t={:.2} z={:.4} x={:.4} y={:.4} q0={:.3} q4={:.3} feet={:?}", s as f32*0.005, pose.translation.z, pose.translation.x, pose.translation.y, q[0], q[4], (0..4).map(|l| p.touches_floor(5+l, 1)).collect::<Vec<_>>());
        }
    }
    println!("{:.0} steps/s", 4000.0 / t.elapsed().as_secs_f64());
}
