//! How long work tells its caller how far it is: the CLI draws progress bars and prints the
//! stage lines on stderr; a program can log them, or pass [`Quiet`].

/// One piece of work's counter (episodes, training steps, ...).
pub trait Counter: Send + Sync {
    /// `n` more items are done.
    fn inc(&self, n: u64);
    /// `pos` items are done.
    fn set_position(&self, pos: u64);
    /// A short note beside the count (the loss so far, say).
    fn set_message(&self, message: String);
    /// The work is over; the counter can go.
    fn finish(&self);
}

/// Where a run reports its progress.
pub trait Progress: Sync {
    /// A counter of `len` items named `unit` ("episodes", "fine-tuning steps").
    fn counter(&self, len: u64, unit: &str) -> Box<dyn Counter>;
    /// Counters for work running side by side (the board's students), labelled `label`
    /// each, shown together.
    fn counters(&self, lens: &[(u64, String)]) -> Vec<Box<dyn Counter>>;
    /// A line about the run: a stage starting or done, a choice made, a result picked up.
    fn note(&self, line: &str);
}

/// Progress that goes nowhere.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;

impl Counter for Quiet {
    fn inc(&self, _: u64) {}
    fn set_position(&self, _: u64) {}
    fn set_message(&self, _: String) {}
    fn finish(&self) {}
}

impl Progress for Quiet {
    fn counter(&self, _: u64, _: &str) -> Box<dyn Counter> {
        Box::new(Quiet)
    }

    fn counters(&self, lens: &[(u64, String)]) -> Vec<Box<dyn Counter>> {
        lens.iter()
            .map(|_| Box::new(Quiet) as Box<dyn Counter>)
            .collect()
    }

    fn note(&self, _: &str) {}
}
