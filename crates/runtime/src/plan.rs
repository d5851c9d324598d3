//! How a forward pass runs ([`Plan`]).

use crate::kernels::Kernel;

/// How a forward pass runs: which kernel, how many contexts at once, and whether the
/// activations are quantized to int8 (ggml `Q8_0` style) before the integer products.
///
/// The scratch a pass needs depends on all three: ask [`crate::Model::scratch_len_for`] and
/// [`crate::Model::qscratch_len_for`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// The kernel of the matrix products.
    pub kernel: Kernel,
    /// Contexts served by one pass (1 or more).
    pub batch: usize,
    /// Int8 activations for the products whose weights allow it (see [`crate::Model::infer_q8`]).
    pub int8: bool,
}

impl Plan {
    /// One context at a time in f32 with `kernel`.
    pub const fn new(kernel: Kernel) -> Plan {
        Plan {
            kernel,
            batch: 1,
            int8: false,
        }
    }

    /// The same plan serving `batch` contexts at once.
    pub const fn with_batch(self, batch: usize) -> Plan {
        Plan { batch, ..self }
    }

    /// The same plan with int8 activations (`true`) or f32 ones.
    pub const fn with_int8(self, int8: bool) -> Plan {
        Plan { int8, ..self }
    }
}
