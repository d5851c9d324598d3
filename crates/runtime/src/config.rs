//! The model configuration a blob describes itself with.

/// The MLP's activation function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `max(0, x)` (the paper's and the reference implementation's choice). Code 0.
    Relu,
    /// GPT-2's tanh approximation of GELU (`gelu_new` in transformers). Code 1.
    GeluNew,
    /// Exact GELU, `0.5·x·(1 + erf(x/√2))`. Code 2.
    Gelu,
}

impl Activation {
    /// The code stored in the blob.
    pub fn code(self) -> u8 {
        match self {
            Activation::Relu => 0,
            Activation::GeluNew => 1,
            Activation::Gelu => 2,
        }
    }

    /// The activation a stored code names.
    pub fn from_code(code: u8) -> Option<Activation> {
        match code {
            0 => Some(Activation::Relu),
            1 => Some(Activation::GeluNew),
            2 => Some(Activation::Gelu),
            _ => None,
        }
    }

    /// Applies the activation (through `libm`, so every target computes the same).
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::GeluNew => {
                const C: f32 = 0.797_884_6; // sqrt(2/pi)
                0.5 * x * (1.0 + libm::tanhf(C * (x + 0.044_715 * x * x * x)))
            }
            Activation::Gelu => 0.5 * x * (1.0 + libm::erff(x * core::f32::consts::FRAC_1_SQRT_2)),
        }
    }
}

/// The shape of the model: what the blob's config block holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// Observation size (17 for Bittle).
    pub state_dim: usize,
    /// Action size (8 for Bittle).
    pub act_dim: usize,
    /// Context length K in timesteps (the model sees up to 3K − 1 tokens).
    pub context: usize,
    /// Hidden size.
    pub hidden: usize,
    /// Transformer blocks.
    pub n_layer: usize,
    /// Size of one attention head (hidden / heads before any head pruning).
    pub head_dim: usize,
    /// Rows of the timestep embedding: timesteps must be below this.
    pub max_ep_len: usize,
    /// MLP activation.
    pub activation: Activation,
    /// Whether the action head ends in tanh.
    pub action_tanh: bool,
    /// LayerNorm epsilon (1e-5 in GPT-2).
    pub ln_eps: f32,
    /// Return tokens are divided by this before embedding. With a horizon, also the largest
    /// reward rate a window asks for (the token is clamped to `[0, return_scale]`).
    pub return_scale: f32,
    /// What the return token measures. 0: the classic return-to-go, the sum of rewards to the
    /// episode's end. H > 0: the mean reward per step over the next H steps (the model was
    /// trained on that); a [`crate::Window`] then feeds the rate the rest of the target
    /// needs, `(target − earned) / (max_ep_len − t)`, clamped to `[0, return_scale]`.
    pub return_horizon: usize,
}

impl Config {
    /// [`default_target`] of this model.
    pub fn default_target(&self) -> f32 {
        default_target(self.return_scale, self.return_horizon, self.max_ep_len)
    }
}

/// The target return a policy is conditioned on when none is given, for episodes of
/// `max_ep_len` steps: the return scale (training sets it to the best demonstration return)
/// without a horizon; with one, the most the token asks for (`return_scale`) held for the
/// whole episode.
pub fn default_target(return_scale: f32, return_horizon: usize, max_ep_len: usize) -> f32 {
    if return_horizon == 0 {
        return_scale
    } else {
        return_scale * max_ep_len as f32
    }
}

/// The return token a window holds at timestep `step` with `remaining` of the target return
/// still to earn (see [`Config::return_horizon`]): `remaining` itself without a horizon, the rate
/// `remaining / (max_ep_len − step)` (at least one step left) clamped to `[0, scale]` with one.
pub fn return_token(
    remaining: f32,
    step: u32,
    horizon: usize,
    max_ep_len: usize,
    scale: f32,
) -> f32 {
    if horizon == 0 {
        return remaining;
    }
    let left = (max_ep_len as f32 - step as f32).max(1.0);
    (remaining / left).clamp(0.0, scale)
}

/// Per-block sizes (structured pruning makes them differ between blocks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerShape {
    /// Attention heads kept in this block.
    pub n_head: usize,
    /// MLP width (neurons) kept in this block.
    pub mlp: usize,
}

/// Largest values the parser accepts (anything larger is refused as absurd).
pub mod limits {
    /// Largest observation size.
    pub const STATE_DIM: usize = 1024;
    /// Largest action size.
    pub const ACT_DIM: usize = 256;
    /// Longest context (timesteps).
    pub const CONTEXT: usize = 1024;
    /// Largest hidden size.
    pub const HIDDEN: usize = 4096;
    /// Most blocks.
    pub const LAYERS: usize = 64;
    /// Largest maximum episode length.
    pub const MAX_EP_LEN: usize = 1 << 20;
    /// Largest MLP width as a multiple of the hidden size.
    pub const MLP_RATIO: usize = 16;
}
