//! The DLE-PVT transformer in burn (the paper's section 3, "the original formulation"):
//! token embedding (constellation and relative-satellite tables, linear projections of the
//! relative time, the ENU velocity, [sin el, cos el, sin az, cos az] and the five multipath
//! indicators, all summed), post-LayerNorm encoder blocks (self-attention, feed-forward),
//! post-LayerNorm decoder blocks (self-attention, cross-attention over the encoder's last
//! output, feed-forward) fed with the same token embedding, and an MLP head. Padding is masked
//! out of every attention as keys.

use crate::attention_softmax::attention_weights;
use crate::config::ModelConfig;
use crate::dropout;
use burn::module::{Initializer, Param};
use burn::nn::{Dropout, DropoutConfig, Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, Relu};
use burn::prelude::*;
use burn::tensor::{Bool, Int};
use shared_model::learned::tokens::MP_INDICATORS;
use shared_model::learned::window::WINDOW;

/// Constellations in the constellation table.
pub const CONSTELLATION_ROWS: usize = 4;

fn xavier(d_in: usize, d_out: usize, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out).with_initializer(Initializer::XavierUniform { gain: 1.0 }).init(device)
}

/// The model's input for a batch of windows (`[batch, WINDOW]` positions).
#[derive(Debug, Clone)]
pub struct Inputs {
    /// Constellation index.
    pub constellation: Tensor<2, Int>,
    /// Relative satellite index.
    pub satellite: Tensor<2, Int>,
    /// Standardized relative time, `[batch, WINDOW, 1]`.
    pub time: Tensor<3>,
    /// Standardized velocity, `[batch, WINDOW, 3]`.
    pub velocity: Tensor<3>,
    /// sin el, cos el, sin az, cos az, `[batch, WINDOW, 4]`.
    pub angles: Tensor<3>,
    /// Standardized multipath indicators, `[batch, WINDOW, 5]`.
    pub mp: Tensor<3>,
    /// Real tokens (`false` = padding).
    pub valid: Tensor<2, Bool>,
}

/// Multi-head scaled dot-product attention with a key padding mask.
#[derive(Module, Debug)]
pub struct Attention {
    query: Linear,
    key: Linear,
    value: Linear,
    output: Linear,
    heads: usize,
}

impl Attention {
    fn new(d: usize, heads: usize, device: &Device) -> Self {
        Attention { query: xavier(d, d, device), key: xavier(d, d, device), value: xavier(d, d, device), output: xavier(d, d, device), heads }
    }

    /// Attention of `x` (`[b, n, d]`) over `memory` (`[b, m, d]`), keys where `key_valid` is false
    /// ignored. Returns the output and the attention weights `[b, heads, n, m]`.
    pub fn forward(&self, x: Tensor<3>, memory: Tensor<3>, key_valid: Tensor<2, Bool>) -> (Tensor<3>, Tensor<4>) {
        let [b, n, d] = x.dims();
        let m = memory.dims()[1];
        let (h, dh) = (self.heads, d / self.heads);
        let split = |t: Tensor<3>, len: usize| t.reshape([b, len, h, dh]).swap_dims(1, 2);
        let q = split(self.query.forward(x), n);
        let k = split(self.key.forward(memory.clone()), m);
        let v = split(self.value.forward(memory), m);
        let weights = attention_weights(q.matmul(k.swap_dims(2, 3)), key_valid.float(), (dh as f32).sqrt());
        let out = weights.clone().matmul(v).swap_dims(1, 2).reshape([b, n, d]);
        (self.output.forward(out), weights)
    }
}

/// Position-wise feed-forward: Linear → ReLU → dropout → Linear.
#[derive(Module, Debug)]
pub struct FeedForward {
    inner: Linear,
    outer: Linear,
    dropout: Dropout,
    relu: Relu,
}

impl FeedForward {
    fn new(d: usize, d_ff: usize, dropout: f64, device: &Device) -> Self {
        FeedForward { inner: xavier(d, d_ff, device), outer: xavier(d_ff, d, device), dropout: DropoutConfig::new(dropout).init(), relu: Relu::new() }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.outer.forward(dropout::apply(&self.dropout, self.relu.forward(self.inner.forward(x))))
    }
}

/// Encoder block: `x = LN(x + SA(x))`, `x = LN(x + FF(x))`.
#[derive(Module, Debug)]
pub struct EncoderBlock {
    attention: Attention,
    norm_attention: LayerNorm,
    feed_forward: FeedForward,
    norm_feed_forward: LayerNorm,
    dropout: Dropout,
}

impl EncoderBlock {
    fn new(c: &ModelConfig, dropout: f64, device: &Device) -> Self {
        EncoderBlock {
            attention: Attention::new(c.d_model, c.heads, device),
            norm_attention: LayerNormConfig::new(c.d_model).init(device),
            feed_forward: FeedForward::new(c.d_model, c.d_ff, dropout, device),
            norm_feed_forward: LayerNormConfig::new(c.d_model).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    fn forward(&self, x: Tensor<3>, valid: Tensor<2, Bool>) -> (Tensor<3>, Tensor<4>) {
        let (a, weights) = self.attention.forward(x.clone(), x.clone(), valid);
        let x = self.norm_attention.forward(x + dropout::apply(&self.dropout, a));
        let f = self.feed_forward.forward(x.clone());
        (self.norm_feed_forward.forward(x + dropout::apply(&self.dropout, f)), weights)
    }
}

/// Decoder block: self-attention, cross-attention over the encoder output, feed-forward,
/// each followed by residual + LayerNorm.
#[derive(Module, Debug)]
pub struct DecoderBlock {
    self_attention: Attention,
    norm_self: LayerNorm,
    cross_attention: Attention,
    norm_cross: LayerNorm,
    feed_forward: FeedForward,
    norm_feed_forward: LayerNorm,
    dropout: Dropout,
}

impl DecoderBlock {
    fn new(c: &ModelConfig, dropout: f64, device: &Device) -> Self {
        DecoderBlock {
            self_attention: Attention::new(c.d_model, c.heads, device),
            norm_self: LayerNormConfig::new(c.d_model).init(device),
            cross_attention: Attention::new(c.d_model, c.heads, device),
            norm_cross: LayerNormConfig::new(c.d_model).init(device),
            feed_forward: FeedForward::new(c.d_model, c.d_ff, dropout, device),
            norm_feed_forward: LayerNormConfig::new(c.d_model).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    fn forward(&self, x: Tensor<3>, memory: Tensor<3>, valid: Tensor<2, Bool>) -> (Tensor<3>, [Tensor<4>; 2]) {
        let (a, self_weights) = self.self_attention.forward(x.clone(), x.clone(), valid.clone());
        let x = self.norm_self.forward(x + dropout::apply(&self.dropout, a));
        let (c, cross_weights) = self.cross_attention.forward(x.clone(), memory, valid);
        let x = self.norm_cross.forward(x + dropout::apply(&self.dropout, c));
        let f = self.feed_forward.forward(x.clone());
        (self.norm_feed_forward.forward(x + dropout::apply(&self.dropout, f)), [self_weights, cross_weights])
    }
}

/// The token embedding.
#[derive(Module, Debug)]
pub struct TokenEmbedding {
    constellation_embedding: Embedding,
    satellite_embedding: Embedding,
    time: Linear,
    velocity: Linear,
    angles: Linear,
    mp: Linear,
    /// Replaces the MP-indicator projection of masked tokens (SSL prediction branch).
    mask_embedding: Param<Tensor<1>>,
}

impl TokenEmbedding {
    fn new(d: usize, device: &Device) -> Self {
        TokenEmbedding {
            constellation_embedding: EmbeddingConfig::new(CONSTELLATION_ROWS, d).init(device),
            satellite_embedding: EmbeddingConfig::new(WINDOW, d).init(device),
            time: xavier(1, d, device),
            velocity: xavier(3, d, device),
            angles: xavier(4, d, device),
            mp: xavier(MP_INDICATORS, d, device),
            mask_embedding: Initializer::Normal { mean: 0.0, std: 1.0 }.init([d], device),
        }
    }

    /// Embedding `[b, n, d]`; where `masked` is true the MP projection is the MASK embedding.
    pub fn forward(&self, input: &Inputs, masked: Option<Tensor<2, Bool>>) -> Tensor<3> {
        let position = self.constellation_embedding.forward(input.constellation.clone())
            + self.satellite_embedding.forward(input.satellite.clone())
            + self.time.forward(input.time.clone())
            + self.velocity.forward(input.velocity.clone())
            + self.angles.forward(input.angles.clone());
        let mut mp = self.mp.forward(input.mp.clone());
        if let Some(mask) = masked {
            let [b, n, d] = mp.dims();
            let fill = self.mask_embedding.val().reshape([1, 1, d]).expand([b, n, d]);
            mp = mp.mask_where(mask.reshape([b, n, 1]).expand([b, n, d]), fill);
        }
        position + mp
    }
}

/// MLP head: d → hidden → ReLU → out.
#[derive(Module, Debug)]
pub struct Head {
    hidden: Linear,
    output: Linear,
    relu: Relu,
}

impl Head {
    /// A head with `out` outputs (2 supervised, d_model in SSL).
    pub fn new(c: &ModelConfig, out: usize, device: &Device) -> Self {
        Head { hidden: xavier(c.d_model, c.head_hidden, device), output: xavier(c.head_hidden, out, device), relu: Relu::new() }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.output.forward(self.relu.forward(self.hidden.forward(x)))
    }
}

/// The encoder side: token embedding and encoder blocks (what SSL pretrains and FNT freezes).
#[derive(Module, Debug)]
pub struct Encoder {
    /// Token embedding.
    pub embedding: TokenEmbedding,
    /// Encoder blocks.
    pub blocks: Vec<EncoderBlock>,
}

impl Encoder {
    /// A new encoder.
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        Encoder {
            embedding: TokenEmbedding::new(c.d_model, device),
            blocks: (0..c.encoder_blocks).map(|_| EncoderBlock::new(c, c.encoder_dropout, device)).collect(),
        }
    }

    /// Token embedding and the encoder's last output (both `[b, n, d]`), and the attention
    /// weights of every block.
    pub fn forward(&self, input: &Inputs, masked: Option<Tensor<2, Bool>>) -> (Tensor<3>, Tensor<3>, Vec<Tensor<4>>) {
        let embedded = self.embedding.forward(input, masked);
        let mut x = embedded.clone();
        let mut weights = Vec::with_capacity(self.blocks.len());
        for block in &self.blocks {
            let (y, w) = block.forward(x, input.valid.clone());
            x = y;
            weights.push(w);
        }
        (embedded, x, weights)
    }
}

/// The decoder side: decoder blocks and the head (re-initialized for finetuning).
#[derive(Module, Debug)]
pub struct Decoder {
    /// Decoder blocks.
    pub blocks: Vec<DecoderBlock>,
    /// Prediction head.
    pub head: Head,
}

impl Decoder {
    /// A new decoder with `out` outputs and the given dropout.
    pub fn new(c: &ModelConfig, out: usize, dropout: f64, device: &Device) -> Self {
        Decoder { blocks: (0..c.decoder_blocks).map(|_| DecoderBlock::new(c, dropout, device)).collect(), head: Head::new(c, out, device) }
    }

    /// Head output `[b, n, out]` from the token embedding and the encoder output, and the
    /// attention weights (self, cross) of every block.
    pub fn forward(&self, embedded: Tensor<3>, memory: Tensor<3>, valid: Tensor<2, Bool>) -> (Tensor<3>, Vec<[Tensor<4>; 2]>) {
        let mut x = embedded;
        let mut weights = Vec::with_capacity(self.blocks.len());
        for block in &self.blocks {
            let (y, w) = block.forward(x, memory.clone(), valid.clone());
            x = y;
            weights.push(w);
        }
        (self.head.forward(x), weights)
    }
}

/// The whole network.
#[derive(Module, Debug)]
pub struct DleModel {
    /// Embedding + encoder.
    pub encoder: Encoder,
    /// Decoder + head.
    pub decoder: Decoder,
}

/// What a forward pass returns.
pub struct Outputs {
    /// Encoder representations `[b, n, d]`.
    pub encoded: Tensor<3>,
    /// Head output `[b, n, out]`.
    pub output: Tensor<3>,
}

impl DleModel {
    /// A supervised model (head out = 2: correction, log-sigma).
    pub fn supervised(c: &ModelConfig, device: &Device) -> Self {
        DleModel { encoder: Encoder::new(c, device), decoder: Decoder::new(c, 2, c.decoder_dropout_finetune, device) }
    }

    /// An SSL model (head out = d_model, decoder dropout of the SSL stage).
    pub fn self_supervised(c: &ModelConfig, device: &Device) -> Self {
        DleModel { encoder: Encoder::new(c, device), decoder: Decoder::new(c, c.d_model, c.decoder_dropout_ssl, device) }
    }

    /// Forward pass; `masked` selects tokens whose MP projection is replaced by MASK.
    pub fn forward(&self, input: &Inputs, masked: Option<Tensor<2, Bool>>) -> Outputs {
        let (embedded, encoded, _) = self.encoder.forward(input, masked);
        let (output, _) = self.decoder.forward(embedded, encoded.clone(), input.valid.clone());
        Outputs { encoded, output }
    }
}

/// Every float parameter of a module, flattened in visiting order (for comparisons and export).
pub fn parameter_values<M: Module>(module: &M) -> Vec<f32> {
    struct Collect(Vec<f32>);
    impl burn::module::ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.extend(param.val().into_data().try_to_vec::<f32>().unwrap_or_default());
        }
    }
    let mut c = Collect(Vec::new());
    module.visit(&mut c);
    c.0
}
