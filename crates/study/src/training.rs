//! Training with a counter and a loss plot drawn at every checkpoint (`NAME.loss.svg`).

use dt_model::{sibling, Dataset, LossPoint, TrainOutcome, TrainRun};

use crate::error::Context;
use crate::plot::{line_chart, moving_mean, Series};
use crate::progress::Counter;

/// Trains `run` on `data`, its steps counted on `counter` (the loss every 10 steps as its
/// message), the loss plot drawn at every checkpoint and `on_save` called after each one is
/// written (with the loss log so far), to keep snapshots, say.
pub fn train(
    run: &TrainRun,
    data: &Dataset,
    counter: &dyn Counter,
    on_save: &mut dyn FnMut(&[LossPoint]) -> crate::Result<()>,
) -> crate::Result<TrainOutcome> {
    let out = dt_model::train(
        run,
        data,
        &mut |p| {
            counter.set_position(p.step as u64);
            if p.step % 10 == 0 {
                counter.set_message(format!("loss {:.5}", p.loss));
            }
        },
        &mut |log| {
            let svg = loss_plot(log);
            dt_model::write_atomic(&sibling(&run.out, "loss.svg"), svg.as_bytes())?;
            on_save(log).map_err(|e| dt_model::ModelError::Hook(Box::new(e)))
        },
    );
    counter.finish();
    out.with_context(|| format!("training {}", run.out.display()))
}

/// The loss log drawn: every batch loss and their moving mean.
fn loss_plot(log: &[LossPoint]) -> String {
    let raw: Vec<(f64, f64)> = log.iter().map(|p| (p.step as f64, p.loss as f64)).collect();
    line_chart(
        "Training loss (action MSE, normalised)",
        "step",
        "loss (log scale)",
        &[
            Series {
                label: "batch loss",
                points: raw.clone(),
                colour: "#9ecae1",
            },
            Series {
                label: "moving mean (50)",
                points: moving_mean(&raw, 50),
                colour: "#08519c",
            },
        ],
        true,
    )
}
