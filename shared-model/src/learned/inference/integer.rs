//! The integer forward pass: every linear of the attention, feed-forward and head layers in
//! int8 × int8 → int32 (the small MLP head stays f32) with per-channel requantization
//! ([`super::requant`]); attention scores from int8 queries and keys; the softmax in
//! integers: each score's weight is the exponential of its integer distance to the row's
//! largest score, `round(32767 · e^(−d·factor))` from the tables of [`ExpTable`] (15 bits:
//! with a hundred tokens most weights are near 1 %, too fine for 8 bits), multiplied with the
//! int8 values in int32 (at most 32767 · 127 · 100 < 2³¹), and the weighted sums normalized
//! by the weights' sum once per row and head ([`normalize`]). Every integer product, the
//! weights and the requantization run on the kernels `K` ([`IntKernels`]). The token
//! embedding, residual sums and LayerNorm stay in f32, computed in a fixed order with `libm`,
//! hence deterministic across machines.
//! Memory: the f32 embedding and encoder streams plus the keys and values, int8 values kept
//! widened to int16 for the dot kernels (38 KiB).

use super::blob::{Blob, BlobError, Cursor, INT8_LINEARS};
use super::kernels::{
    layer_norm_with, linear_i8_dequantized, linear_i8_requantized, normalize, value_index, weight_normalizer, Accumulators, ExpTable, IntKernels,
    ReferenceKernels, HEAD_VALUES,
};
use super::reference::{embed, head};
use super::requant::requantize;
use super::{Activations, HeadOutputs, Row, DECODER_BLOCKS, D_FF, D_MODEL, ENCODER_BLOCKS, HEADS, HEAD_DIM};
use crate::learned::window::{WindowTensors, WINDOW};
use core::ops::Range;

/// One row of int8 values, held in int16 (as the dot kernels take them), word-aligned.
type RowI8 = Aligned<[i16; D_MODEL]>;

/// A zeroed [`RowI8`].
const ZERO_ROW: RowI8 = Aligned([0; D_MODEL]);

/// The keys of one attention block, `[head][token][dim]`, and its values per head in groups
/// of four dims and four tokens ([`value_index`]): int8 values widened to int16 (the kernels
/// multiply them in halfword pairs without unpacking), laid out as the kernels run over them
/// (a query head against every key; a probability row against a head's values), 8-byte
/// aligned (every head's block starts on a word: `HEAD_DIM` and `WINDOW` are even).
#[derive(Clone, Debug)]
#[repr(C, align(8))]
struct KeysValues {
    keys: [[[i16; HEAD_DIM]; WINDOW]; HEADS],
    values: [[i16; HEAD_VALUES]; HEADS],
}

/// A word-aligned vector (a row of int8 values, a probability row), which a target's kernel
/// may load in halfword pairs.
#[derive(Clone, Copy, Debug)]
#[repr(align(4))]
struct Aligned<T>(T);

/// Working memory of the integer forward pass.
#[derive(Clone, Debug)]
pub struct IntScratch {
    embedded: Activations,
    x: Activations,
    kv: KeysValues,
}

impl Default for IntScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl IntScratch {
    /// Zeroed scratch (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        IntScratch {
            embedded: [[0.0; D_MODEL]; WINDOW],
            x: [[0.0; D_MODEL]; WINDOW],
            kv: KeysValues { keys: [[[0; HEAD_DIM]; WINDOW]; HEADS], values: [[0; HEAD_VALUES]; HEADS] },
        }
    }
}

/// The blob's two sections, read in compute order.
struct Readers<'a, 'b> {
    blob: &'b Blob<'a>,
    floats: Cursor<'a>,
    ints: Cursor<'a>,
    linear: usize,
    attention: usize,
}

impl<'a> Readers<'a, '_> {
    fn next_linear(&mut self) -> Result<super::blob::LinearI8<'a>, BlobError> {
        let (out, inputs) = INT8_LINEARS.get(self.linear).ok_or(BlobError::Truncated { found: 0 })?.shape();
        self.linear += 1;
        // The float copy of the same layer is not used here.
        self.floats.linear(out, inputs)?;
        self.ints.linear_i8(out, inputs)
    }
}

fn attention_block<K: IntKernels>(
    r: &mut Readers<'_, '_>,
    x: &mut Activations,
    memory: Option<&Activations>,
    len: usize,
    rows: Range<usize>,
    kv: &mut KeysValues,
    exp: &mut ExpTable,
) -> Result<(), BlobError> {
    let (wq, wk, wv, wo) = (r.next_linear()?, r.next_linear()?, r.next_linear()?, r.next_linear()?);
    let norm = r.floats.norm()?;
    let (av_multiplier, av_shift) = r.blob.attention_requantization(r.attention);
    r.attention += 1;
    // The row buffers, reused row by row: each is written whole before it is read.
    let mut acc = Accumulators::new();
    let (mut q8, mut projected) = (ZERO_ROW, ZERO_ROW);
    let memory: &Activations = memory.unwrap_or(x);
    for (token, m) in memory.iter().enumerate().take(len) {
        K::quantize_row(m, wk.in_scale, &mut q8.0);
        linear_i8_requantized::<K>(&wk, &q8.0, &mut acc, &mut projected.0, false);
        for (head_keys, key) in kv.keys.iter_mut().zip(projected.0.chunks_exact(HEAD_DIM)) {
            if let Some(slot) = head_keys.get_mut(token) {
                slot.copy_from_slice(key);
            }
        }
        // Keys and values take the same input, calibrated to the same scale: quantized once.
        if wv.in_scale.to_bits() != wk.in_scale.to_bits() {
            K::quantize_row(m, wv.in_scale, &mut q8.0);
        }
        linear_i8_requantized::<K>(&wv, &q8.0, &mut acc, &mut projected.0, false);
        for (head_values, v) in kv.values.iter_mut().zip(projected.0.chunks_exact(HEAD_DIM)) {
            for (dim, v) in v.iter().enumerate() {
                if let Some(slot) = head_values.get_mut(value_index(dim, token)) {
                    *slot = *v;
                }
            }
        }
    }
    exp.fill::<K>(wq.out_scale * wk.out_scale / libm::sqrtf(HEAD_DIM as f32));
    let mut products = [0i32; WINDOW];
    let mut weights = Aligned([0i16; WINDOW]);
    let (mut x8, mut q, mut attended) = (ZERO_ROW, ZERO_ROW, ZERO_ROW);
    let mut output: Row = [0.0; D_MODEL];
    for row in x.iter_mut().take(rows.end).skip(rows.start) {
        K::quantize_row(row, wq.in_scale, &mut x8.0);
        linear_i8_requantized::<K>(&wq, &x8.0, &mut acc, &mut q.0, false);
        let heads = kv.keys.iter().zip(kv.values.iter()).zip(q.0.chunks_exact(HEAD_DIM)).zip(attended.0.chunks_exact_mut(HEAD_DIM));
        for (((head_keys, head_values), query), out) in heads {
            let (Some(products), Some(valid)) = (products.get_mut(..len), weights.0.get_mut(..len)) else {
                out.fill(0);
                continue;
            };
            // A head of the word-aligned query: HEAD_DIM is even.
            let max = K::dot_rows_wide_max(head_keys.as_flattened(), HEAD_DIM, query, products);
            let normalizer = weight_normalizer(K::attention_weights(products, max, exp, valid));
            let mut sums = [0i32; HEAD_DIM];
            // Over the whole window: the weights past `len` stay 0 (the buffer starts zeroed and
            // only its first `len` are written), so the sums are those over `len`, and a
            // window still filling takes the full window's kernel.
            K::attention_values(head_values, &weights.0, &mut sums);
            for (a, o) in sums.iter().zip(out.iter_mut()) {
                *o = i16::from(requantize(normalize(*a, normalizer), av_multiplier, av_shift));
            }
        }
        linear_i8_dequantized::<K>(&wo, &attended.0, &mut acc, &mut output);
        for (r, p) in row.iter_mut().zip(output) {
            *r += p;
        }
        layer_norm_with(&norm, row, K::sqrt);
    }
    Ok(())
}

fn feed_forward_block<K: IntKernels>(r: &mut Readers<'_, '_>, x: &mut Activations, rows: Range<usize>) -> Result<(), BlobError> {
    let (inner, outer) = (r.next_linear()?, r.next_linear()?);
    let norm = r.floats.norm()?;
    // The row buffers, reused row by row: each is written whole before it is read.
    let mut acc = Accumulators::new();
    let (mut x8, mut hidden) = (ZERO_ROW, Aligned([0i16; D_FF]));
    let mut f: Row = [0.0; D_MODEL];
    for row in x.iter_mut().take(rows.end).skip(rows.start) {
        K::quantize_row(row, inner.in_scale, &mut x8.0);
        linear_i8_requantized::<K>(&inner, &x8.0, &mut acc, &mut hidden.0, true);
        linear_i8_dequantized::<K>(&outer, &hidden.0, &mut acc, &mut f);
        for (r, v) in row.iter_mut().zip(f) {
            *r += v;
        }
        layer_norm_with(&norm, row, K::sqrt);
    }
    Ok(())
}

/// Head outputs for every position of `t` (zeros on padding), integer path.
pub fn forward(blob: &Blob<'_>, t: &WindowTensors, s: &mut IntScratch, out: &mut HeadOutputs) -> Result<(), BlobError> {
    forward_from(blob, t, 0, s, out)
}

/// Head outputs for positions `first..` only (as [`super::reference::forward_from`]).
pub fn forward_from(blob: &Blob<'_>, t: &WindowTensors, first: usize, s: &mut IntScratch, out: &mut HeadOutputs) -> Result<(), BlobError> {
    forward_from_with::<ReferenceKernels>(blob, t, first, s, out)
}

/// Layers of the integer forward pass as a [`LayerProbe`] counts them, in compute order: the
/// embedding, each encoder block's attention and feed-forward, each decoder block's
/// self-attention, cross-attention and feed-forward, the head.
pub const LAYERS: usize = 2 + 2 * ENCODER_BLOCKS + 3 * DECODER_BLOCKS;

/// Told the index (`0..LAYERS`, [`LAYERS`]' order) of each layer of the integer forward pass
/// as it finishes: the firmware's per-layer profile. `()` ignores it.
pub trait LayerProbe {
    /// Layer `layer` is done.
    fn layer_done(&mut self, layer: usize);
}

impl LayerProbe for () {
    fn layer_done(&mut self, _layer: usize) {}
}

/// [`forward_from`] on the integer kernels `K` (the same outputs for any kernels that equal
/// the reference).
pub fn forward_from_with<K: IntKernels>(blob: &Blob<'_>, t: &WindowTensors, first: usize, s: &mut IntScratch, out: &mut HeadOutputs) -> Result<(), BlobError> {
    forward_probed::<K, ()>(blob, t, first, s, out, &mut ())
}

/// [`forward_from_with`] telling `probe` each layer's end.
pub fn forward_probed<K: IntKernels, P: LayerProbe + ?Sized>(
    blob: &Blob<'_>,
    t: &WindowTensors,
    first: usize,
    s: &mut IntScratch,
    out: &mut HeadOutputs,
    probe: &mut P,
) -> Result<(), BlobError> {
    let mut r = Readers { blob, floats: blob.f32_cursor(), ints: blob.int8_cursor(), linear: 0, attention: 0 };
    let len = t.len.min(WINDOW);
    embed(&mut r.floats, t, &mut s.embedded)?;
    s.x = s.embedded;
    // The softmax's tables, refilled by each attention block (16 KiB: on the stack, which
    // the firmware's statics would otherwise carry in flash).
    let mut exp = ExpTable::ZERO;
    let mut layer = 0;
    let mut done = |probe: &mut P| {
        probe.layer_done(layer);
        layer += 1;
    };
    done(probe);
    for _ in 0..ENCODER_BLOCKS {
        attention_block::<K>(&mut r, &mut s.x, None, len, 0..len, &mut s.kv, &mut exp)?;
        done(probe);
        feed_forward_block::<K>(&mut r, &mut s.x, 0..len)?;
        done(probe);
    }
    for block in 0..DECODER_BLOCKS {
        let rows = if block + 1 == DECODER_BLOCKS { first.min(len)..len } else { 0..len };
        attention_block::<K>(&mut r, &mut s.embedded, None, len, rows.clone(), &mut s.kv, &mut exp)?;
        done(probe);
        attention_block::<K>(&mut r, &mut s.embedded, Some(&s.x), len, rows.clone(), &mut s.kv, &mut exp)?;
        done(probe);
        feed_forward_block::<K>(&mut r, &mut s.embedded, rows)?;
        done(probe);
    }
    head(&mut r.floats, &s.embedded, first.min(len)..len, out, K::linear_f32)?;
    done(probe);
    Ok(())
}
