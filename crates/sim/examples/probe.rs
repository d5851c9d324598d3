use dt_sim::*;
use std::sync::Arc;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let servo = ServoConfig::preset(&args[1]).unwrap();
    let random = args[2] == "rand";
    let trot = Trot {
        period: args[3].parse().unwrap(),
        shoulder_amplitude: args[4].parse().unwrap(),
        knee_lift: args[5].parse().unwrap(),
    };
    let it: usize = args.get(6).map(|s| s.parse().unwrap()).unwrap_or(2);
    let mut cfg = if random {
        EnvConfig::default()
    } else {
        EnvConfig::deterministic()
    };
    cfg.servo = servo;
    cfg.physics.solver_iterations = it;
    cfg.physics.pgs_iterations = args.get(7).map(|s| s.parse().unwrap()).unwrap_or(2);
    let model = Arc::new(RobotModel::bittle());
    let t = std::time::Instant::now();
    let res = evaluate(
        &model,
        &cfg,
        EvalConfig {
            episodes: 20,
            seed: 1,
            threads: 2,
        },
        |_| trot,
        &|_| {},
    )
    .unwrap();
    let s = EvalSummary::of(&res);
    println!(
        "return {:.1}±{:.1} speed {:.3} fall {:.2} len {:.0}  ({:.1}s)",
        s.reward.mean,
        s.reward.std,
        s.forward_speed.mean,
        s.fall_rate,
        s.length.mean,
        t.elapsed().as_secs_f32()
    );
}
