//! Progress bars on stderr and the thread count a command runs with.

use dt_sim::Threads;
use indicatif::{ProgressBar, ProgressStyle};

/// `--threads` for `work` items, lowered (with a note on stderr) past 4 per core or past the
/// work.
pub fn threads_for(requested: usize, work: usize) -> usize {
    let t = Threads::resolve(requested, work);
    if let Some(asked) = t.clamped_from {
        eprintln!(
            "note: --threads {asked} lowered to {} ({} cores, {work} items of work)",
            t.count,
            dt_sim::available_cores()
        );
    }
    t.count
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {unit} (eta {{eta}})"
        ))
        .expect("valid template"),
    );
    bar
}
