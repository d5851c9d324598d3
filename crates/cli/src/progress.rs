//! Progress bars on stderr and the thread count a command runs with.

use dt_sim::Threads;
use dt_study::{Counter, Progress};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// `--threads` for `work` items, lowered (with a note on stderr) past 4 per core or past the
/// work.
pub fn threads_for(requested: usize, work: usize) -> usize {
    let t = Threads::resolve(requested, work);
    if let Some(note) = t.lowered_note() {
        eprintln!("{note}");
    }
    t.count
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {{prefix}}[{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {unit} (eta {{eta}}) {{msg}}"
        ))
        .expect("valid template"),
    );
    bar
}

/// The study's progress as bars and lines on stderr.
#[derive(Debug, Clone, Copy, Default)]
pub struct Bars;

/// One bar of [`Bars`].
struct Bar(ProgressBar);

impl Counter for Bar {
    fn inc(&self, n: u64) {
        self.0.inc(n)
    }

    fn set_position(&self, pos: u64) {
        self.0.set_position(pos)
    }

    fn set_message(&self, message: String) {
        self.0.set_message(message)
    }

    fn finish(&self) {
        self.0.finish_and_clear()
    }
}

impl Progress for Bars {
    fn counter(&self, len: u64, unit: &str) -> Box<dyn Counter> {
        Box::new(Bar(progress(len, unit)))
    }

    fn counters(&self, lens: &[(u64, String)]) -> Vec<Box<dyn Counter>> {
        let bars = MultiProgress::new();
        lens.iter()
            .map(|(len, label)| {
                let bar = bars.add(progress(*len, "steps"));
                bar.set_prefix(format!("{label} "));
                Box::new(Bar(bar)) as Box<dyn Counter>
            })
            .collect()
    }

    fn note(&self, line: &str) {
        eprintln!("{line}");
    }
}
