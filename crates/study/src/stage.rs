//! The pipeline's stages, in the order they run.

/// The pipeline's stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Gaits,
    Collect,
    Train,
    Compress,
    Evaluate,
    Conditioning,
    Report,
}

impl Stage {
    /// How many there are.
    pub const COUNT: usize = 7;

    /// Every stage, in the order they run.
    pub const ALL: [Stage; 7] = [
        Stage::Gaits,
        Stage::Collect,
        Stage::Train,
        Stage::Compress,
        Stage::Evaluate,
        Stage::Conditioning,
        Stage::Report,
    ];

    /// The stage called `name` (`gaits`, `collect`, ...).
    pub fn named(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Its name, as `--stage` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Gaits => "gaits",
            Stage::Collect => "collect",
            Stage::Train => "train",
            Stage::Compress => "compress",
            Stage::Evaluate => "evaluate",
            Stage::Conditioning => "conditioning",
            Stage::Report => "report",
        }
    }

    /// 1-based position, for `[n/7]`.
    pub fn number(self) -> usize {
        self as usize + 1
    }
}
