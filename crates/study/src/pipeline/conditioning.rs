//! Stage 6: the target-return sweep and the return token's probe.

use dt_sim::EvalConfig;

use super::run::{note, *};
use crate::catalogue::swept;
use crate::records::write_json;
use crate::records::ConditioningRecord;

/// Stage 6: fp32 and Q4 across target returns, and the return-token probe on the held-out
/// demonstrations (`eval/conditioning.json`).
pub(super) fn sweep_conditioning(r: &Run) -> crate::Result<ConditioningRecord> {
    use dt_eval::conditioning::{measure, DemoReturns, Measurement, RobotEnv};
    let demos = DemoReturns::read(&r.demos())?;
    let n = r.cfg.sweep_targets;
    let config = EvalConfig {
        threads: r.threads(r.cfg.sweep_episodes),
        batch: dt_eval::DEFAULT_BATCH,
        ..EvalConfig::new(r.cfg.sweep_episodes, eval_seed(r.cfg.seed))
    };
    let heldout = dt_eval::load::load_trajectories(&r.heldout())?;
    let mut policies = Vec::new();
    for name in swept(&r.cfg) {
        let what = dt_eval::PolicySpec::blob(r.models().join(format!("{name}.tdt"))).run();
        let bar = r.progress.counter(
            (demos.targets(n).len() * config.episodes) as u64,
            &format!("episodes ({name}, all targets)"),
        );
        let robot = RobotEnv {
            model: &r.robot.model,
            env: &r.robot.env,
        };
        let measurement = Measurement {
            what: &what,
            name,
            demos: &demos,
            targets: n,
            probe_on: Some((heldout.clone(), r.cfg.seed)),
        };
        let c = measure(&robot, config, measurement, &|| bar.inc(1));
        bar.finish();
        let c = c?;
        note!(
            r,
            "      {name}: Spearman {}, mean |achieved − target| {:.2} of the range, best {:.1}",
            c.spearman_label(),
            c.error_fraction,
            c.best.0
        );
        policies.push(c);
    }
    let record = ConditioningRecord { demos, policies };
    write_json(&r.eval_dir().join("conditioning.json"), &record)?;
    Ok(record)
}
