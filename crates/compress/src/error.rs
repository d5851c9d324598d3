//! Errors of the compression crate.

/// Options that do not make sense, one variant each, so a front end can name its own flag.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BadOption {
    /// A pruning fraction outside [0, 1].
    #[error("the {which} pruning fraction {value} must be in [0, 1]")]
    PruneFraction {
        /// `unstructured`, `structured` or `head`.
        which: &'static str,
        /// The value given.
        value: f32,
    },
    /// A bit width outside 1–8.
    #[error("{0} bits: must be 1 to 8")]
    Bits(u8),
    /// A group of zero values.
    #[error("the quantization group size must be at least 1")]
    GroupSize,
    /// Quantization-aware fine-tuning without a bit width.
    #[error("quantization-aware fine-tuning needs a bit width to quantize to")]
    QatNeedsBits,
    /// Quantization-aware fine-tuning of zero steps.
    #[error("quantization-aware fine-tuning needs fine-tuning steps (and demonstrations)")]
    QatNeedsSteps,
    /// Quantizing before pruning without a bit width.
    #[error("quantizing before pruning needs a bit width (there is nothing to quantize first)")]
    OrderNeedsBits,
    /// Fine-tuning without demonstrations.
    #[error("fine-tuning needs the demonstrations")]
    FinetuneNeedsData,
}

/// What can go wrong compressing or exporting a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CompressError {
    /// The options do not make sense.
    #[error("{0}")]
    Options(#[from] BadOption),
    /// A pruning mask does not fit its tensor.
    #[error("the mask of `{name}` has {mask} values, the tensor {tensor}")]
    MaskSize {
        /// The tensor.
        name: String,
        /// Values in the mask.
        mask: usize,
        /// Values in the tensor.
        tensor: usize,
    },
    /// The model cannot be exported as it is (the text says why).
    #[error("cannot export: {0}")]
    Unsupported(String),
    /// The model crate failed.
    #[error(transparent)]
    Model(#[from] dt_model::ModelError),
    /// The runtime refused to encode or parse.
    #[error("blob: {0}")]
    Blob(#[from] dt_runtime::Error),
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, CompressError>;
