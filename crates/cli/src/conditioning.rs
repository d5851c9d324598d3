//! `--target-sweep`'s table (the measurement itself is dt-eval's).

use dt_eval::{Conditioning, DemoReturns};

/// The sweep as a table, then one line of statistics.
pub fn table(c: &Conditioning, demos: &DemoReturns) -> String {
    let mut out = format!(
        "{:>10} {:>10} {:>8} {:>12} {:>7}\n",
        "target", "achieved", "std", "forward m/s", "falls"
    );
    for p in &c.points {
        out.push_str(&format!(
            "{:>10.1} {:>10.1} {:>8.1} {:>12.3} {:>6.0}%{}\n",
            p.target,
            p.achieved,
            p.achieved_std,
            p.forward_speed,
            100.0 * p.fall_rate,
            if p.in_range {
                ""
            } else {
                "  (outside p10–p90)"
            }
        ));
    }
    out.push_str(&format!(
        "Spearman {} over the demonstrations' p10–p90 ({:.0}–{:.0}); mean |achieved − target| {:.1} = {:.2} of that range; best {:.1} at target {:.0}\n",
        c.spearman_label(), demos.p10, demos.p90, c.mean_abs_error, c.error_fraction, c.best.0, c.best.1
    ));
    if let Some(p) = &c.probe {
        out.push_str(&format!(
            "return token on {} held-out windows: {:.4} rad of action per unit of normalised token; action loss {:.5} rad², {:.5} with tokens shuffled (×{:.2})\n",
            p.windows,
            p.sensitivity,
            p.loss,
            p.loss_shuffled,
            p.loss_shuffled / p.loss.max(1e-12)
        ));
    }
    out
}
