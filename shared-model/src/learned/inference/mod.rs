//! The DLE-PVT transformer on a [`crate::learned::window::WindowTensors`], without allocation: the
//! weights blob read in place ([`blob`]), the f32 reference kernels and forward pass
//! ([`kernels`], [`reference`]), and the integer path ([`requant`], [`integer`]).
//!
//! The network is statically sized ([`D_MODEL`], [`HEADS`], ...): a blob of other dimensions
//! is refused. The default sizes are the firmware's (about 100k parameters); the feature
//! `wide-network` builds the data-diversity experiment's 500k variant instead
//! (`config/train-500k.toml`), for the host tools only. Both forward passes return the head's
//! raw outputs per window position (standardized correction, log-sigma);
//! [`Prediction::from_head`] turns them into metres.

pub mod blob;
pub mod integer;
pub mod kernels;
pub mod reference;
pub mod requant;

use crate::learned::window::{MeanStd, WINDOW};

/// The widths this build is sized for: `(D_MODEL, D_FF, HEAD_HIDDEN)`.
#[cfg(not(feature = "wide-network"))]
const WIDTHS: (usize, usize, usize) = (32, 128, 64);
#[cfg(feature = "wide-network")]
const WIDTHS: (usize, usize, usize) = (76, 304, 152);

/// Embedding dimension.
pub const D_MODEL: usize = WIDTHS.0;
/// Attention heads.
pub const HEADS: usize = 4;
/// Dimension of one head.
pub const HEAD_DIM: usize = D_MODEL / HEADS;
/// Feed-forward hidden dimension.
pub const D_FF: usize = WIDTHS.1;
/// Encoder blocks.
pub const ENCODER_BLOCKS: usize = 4;
/// Decoder blocks.
pub const DECODER_BLOCKS: usize = 2;
/// Hidden width of the MLP head.
pub const HEAD_HIDDEN: usize = WIDTHS.2;
/// Head outputs: standardized correction and log-sigma.
pub const OUTPUTS: usize = 2;
/// Rows of the constellation embedding table.
pub const CONSTELLATIONS: usize = 4;
/// LayerNorm epsilon (burn's default).
pub const LAYER_NORM_EPSILON: f32 = 1e-5;

/// One row of activations.
pub type Row = [f32; D_MODEL];
/// Activations of a whole window.
pub type Activations = [Row; WINDOW];
/// Head outputs of a whole window: `[standardized correction, log-sigma]` per position.
pub type HeadOutputs = [[f32; OUTPUTS]; WINDOW];

/// What the network says about one token, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// Pseudorange multipath correction (m), to subtract from the code observable.
    pub correction_m: f32,
    /// Its one-sigma uncertainty (m).
    pub sigma_m: f32,
}

impl Prediction {
    /// De-standardizes a head output with the training split's correction statistics:
    /// correction = out₀·std + mean, sigma = exp(out₁)·std.
    pub fn from_head(out: [f32; OUTPUTS], correction: &MeanStd) -> Prediction {
        let [c, log_sigma] = out;
        Prediction { correction_m: c * correction.std + correction.mean, sigma_m: libm::expf(log_sigma) * correction.std }
    }
}
