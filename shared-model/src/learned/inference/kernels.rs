//! The reference kernels: float and integer building blocks of both forward passes, written
//! for clarity (sequential sums in index order, `libm` transcendental functions) so that host
//! and MCU give bit-identical results.

use super::blob::{I32s, LinearF32, LinearI8, NormF32};
use super::requant::{quantize, requantize};
use super::{D_FF, D_MODEL, HEAD_DIM, LAYER_NORM_EPSILON};
use crate::learned::window::WINDOW;

/// `y = W x + b`; `y.len()` outputs (at most the layer's: the ones past it are left as they
/// are), `x` of the layer's input width. Each output is its bias plus the products in input
/// order.
pub fn linear(l: &LinearF32<'_>, x: &[f32], y: &mut [f32]) {
    for (out, (row, bias)) in y.iter_mut().zip(linear_rows(l)) {
        *out = row_output(row, bias, x);
    }
}

/// The weight rows of `l` (little-endian words) with their biases, output by output.
pub fn linear_rows<'a>(l: &LinearF32<'a>) -> impl Iterator<Item = (&'a [[u8; 4]], f32)> + 'a {
    l.weight.rows(l.inputs).zip(l.bias.iter())
}

/// One output of a float linear: `bias` plus the products of `row` and `x` in input order.
#[inline]
pub fn row_output(row: &[[u8; 4]], bias: f32, x: &[f32]) -> f32 {
    row.iter().zip(x).fold(bias, |acc, (w, v)| acc + f32::from_le_bytes(*w) * v)
}

/// LayerNorm over one row: `(x − mean) / sqrt(var + ε) · γ + β`, biased variance.
pub fn layer_norm(n: &NormF32<'_>, x: &mut [f32; D_MODEL]) {
    layer_norm_with(n, x, libm::sqrtf);
}

/// [`layer_norm`] with the square root `sqrt`, which must be the correctly rounded one
/// (IEEE 754's, as `libm::sqrtf` computes it) for the same bits.
#[inline]
pub fn layer_norm_with(n: &NormF32<'_>, x: &mut [f32; D_MODEL], sqrt: fn(f32) -> f32) {
    let mean = x.iter().sum::<f32>() / D_MODEL as f32;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / D_MODEL as f32;
    let inv = 1.0 / sqrt(var + LAYER_NORM_EPSILON);
    for ((v, gamma), beta) in x.iter_mut().zip(n.gamma.iter()).zip(n.beta.iter()) {
        *v = (*v - mean) * inv * gamma + beta;
    }
}

/// Softmax in place (max subtracted first); an empty slice stays empty.
pub fn softmax(scores: &mut [f32]) {
    let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for s in scores.iter_mut() {
        *s = libm::expf(*s - max);
        sum += *s;
    }
    for s in scores.iter_mut() {
        *s /= sum;
    }
}

/// `e^x` for `x ≤ 0` in f32 arithmetic alone (relative error below 2·10⁻⁶ + 10⁻⁷·|x|, the
/// second term from rounding `x·log₂e`; 0 below −87 and for NaN; positive `x` is taken as 0): `2^(x·log₂e)` split into an
/// exponent `2^k` set in the float's bits and `2^f`, `f ∈ [0, 1)`, from the degree-7 Taylor
/// series of `e^(f·ln 2)`. Only additions and multiplications in a fixed order: the same bits
/// on every IEEE-754 machine, and a fraction of `libm::expf`'s cost on the MCU.
pub fn exp_nonpositive(x: f32) -> f32 {
    if x.is_nan() || x <= -87.0 {
        return 0.0;
    }
    // min(x, 0) as libm's fminf gives it (0 for −0), without its call on the MCU.
    let t = (if x < 0.0 { x } else { 0.0 }) * core::f32::consts::LOG2_E;
    let truncated = t as i32;
    let k = if truncated as f32 > t { truncated - 1 } else { truncated };
    let y = (t - k as f32) * core::f32::consts::LN_2;
    let series = 1.0 + y * (1.0 + y * (0.5 + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y * (1.0 / 120.0 + y * (1.0 / 720.0 + y * (1.0 / 5040.0)))))));
    // k ∈ [−126, 0]: a normal power of two.
    series * f32::from_bits(((k + 127) as u32) << 23)
}

/// Entries of the fine table of [`ExpTable`].
pub const EXP_FINE: usize = 64;
/// Entries of the coarse table.
pub const EXP_COARSE: usize = 128;
/// Entries of the far table.
pub const EXP_FAR: usize = 64;
/// Distances the fine and coarse tables cover (`EXP_FINE · EXP_COARSE`); the far table
/// multiplies the distances past them.
pub const EXP_NEAR: u32 = (EXP_FINE * EXP_COARSE) as u32;
/// Entries of [`ExpTable`]'s near table: the [`EXP_NEAR`] near weights and two zeros past
/// them, so that a kernel may load any near weight as the low half of a word.
pub const NEAR_ENTRIES: usize = EXP_NEAR as usize + 2;

/// Weight of the row's largest score in [`attention_weights`] (a probability of 1 in
/// the attention's normalized sums, [`normalize`]).
pub const WEIGHT_ONE: i32 = 32767;

/// One in the coarse and far tables (Q15).
const Q15_ONE: f32 = 32768.0;

/// The fine and coarse tables of an [`ExpTable`]'s exponential, stored scaled for
/// [`near_weight`]: `fine[j]` is `round(32767 · e^(−j·factor))` times 2¹⁶, `coarse[j]` is
/// `round(32768 · e^(−64·j·factor))` times 2, each rounded from [`exp_nonpositive`].
#[derive(Clone, Debug)]
pub struct NearFactors {
    /// The fine table, `EXP_FINE` entries.
    pub fine: [u32; EXP_FINE],
    /// The coarse table, `EXP_COARSE` entries.
    pub coarse: [u32; EXP_COARSE],
}

/// The attention's integer exponential `round(32767 · e^(−d·factor))` for integer `d ≥ 0`,
/// from three tables of the same exponential in fixed point: `fine[d mod 64]` in units of
/// 1/32767, `coarse[⌊d/64⌋ mod 128]` and `far[⌊d/8192⌋]` in units of 2⁻¹⁵, each entry
/// rounded from [`exp_nonpositive`], each product rounded half up to the fine and then the
/// near weight's units ([`ExpTable::weight`]). The first product, the near weight of
/// `d mod 8192` ([`near_weight`] of [`NearFactors`]' entries), is kept for all 8192 residues
/// in the near table (16 KiB), so that a distance below 8192 costs one load, and one past it
/// one load and the far entry's product. Within 2 of `32767 · e^(−d·factor)`; 0 from
/// `d = 64 · 8192` on, which is below one half for any factor above 2.2·10⁻⁵ (a query and a
/// key scale of 0.008 or more). `far[0]` is one, so distances below 8192 need only the near
/// weight. Laid out in C order with the far table right after the near one, so that a
/// kernel may address both from one pointer.
#[derive(Clone, Debug)]
#[repr(C)]
pub struct ExpTable {
    near: [u16; NEAR_ENTRIES],
    far: [u32; EXP_FAR],
}

impl NearFactors {
    /// The fine and coarse tables of `factor`.
    pub fn new(factor: f32) -> Self {
        NearFactors {
            coarse: core::array::from_fn(|j| exp_entry(Q15_ONE, j * EXP_FINE, factor) << COARSE_SCALE_BITS),
            fine: core::array::from_fn(|j| exp_entry(WEIGHT_ONE as f32, j, factor) << FINE_SCALE_BITS),
        }
    }
}

/// `round(one · e^(−steps·factor))` from [`exp_nonpositive`] (0 for a factor that is not a
/// positive number's).
fn exp_entry(one: f32, steps: usize, factor: f32) -> u32 {
    (one * exp_nonpositive(-(steps as f32) * factor) + 0.5) as u32
}

/// The near weights of `factors` in `near`: `near[64·c + f] = near_weight(fine[f], coarse[c])`
/// over the first [`EXP_NEAR`] entries (the rest are left as they are).
pub fn near_weights(factors: &NearFactors, near: &mut [u16]) {
    for (block, coarse) in near.chunks_exact_mut(EXP_FINE).zip(factors.coarse.iter()) {
        for (n, fine) in block.iter_mut().zip(factors.fine.iter()) {
            *n = near_weight(*fine, *coarse) as u16;
        }
    }
}

impl ExpTable {
    /// A table of zeros (every weight 0), to be filled by [`Self::fill`].
    pub const ZERO: ExpTable = ExpTable { near: [0; NEAR_ENTRIES], far: [0; EXP_FAR] };

    /// The tables of `factor` (positive; any other gives weights of 0), filled by the
    /// reference kernels.
    pub fn new(factor: f32) -> Self {
        let mut table = Self::ZERO;
        table.fill::<ReferenceKernels>(factor);
        table
    }

    /// The tables of `factor` in place, the near weights by `K` ([`IntKernels::near_weights`]).
    pub fn fill<K: IntKernels>(&mut self, factor: f32) {
        self.far = core::array::from_fn(|j| exp_entry(Q15_ONE, j * EXP_NEAR as usize, factor));
        K::near_weights(&NearFactors::new(factor), &mut self.near);
    }

    /// The near weights (the first [`EXP_NEAR`] entries; two zeros after them) and the far
    /// table: for a kernel that computes [`Self::weight`] its own way.
    pub fn tables(&self) -> (&[u16; NEAR_ENTRIES], &[u32; EXP_FAR]) {
        (&self.near, &self.far)
    }

    /// `round(32767 · e^(−d·factor))` as the tables give it, at most 32767.
    #[inline]
    pub fn weight(&self, d: u32) -> u32 {
        let d = d as usize;
        // The index is reduced modulo the near weights' count: always inside.
        let near = u32::from(self.near.get(d % EXP_NEAR as usize).copied().unwrap_or(0));
        if d < EXP_NEAR as usize {
            return near;
        }
        self.far.get(d / EXP_NEAR as usize).map_or(0, |far| q15_product(*far, near))
    }
}

/// Bits the fine entries of [`ExpTable`] are shifted by.
pub const FINE_SCALE_BITS: u32 = 16;
/// Bits the coarse entries are shifted by.
pub const COARSE_SCALE_BITS: u32 = 1;

/// The near weight of a stored fine entry `fine` (`f · 2¹⁶`) and coarse entry `coarse`
/// (`c · 2`): the high word of their 64-bit product rounded half up,
/// `(f · c · 2¹⁷ + 2³¹) >> 32`, which is [`q15_product`]`(c, f)` of the unscaled entries.
#[inline]
pub fn near_weight(fine: u32, coarse: u32) -> u32 {
    ((u64::from(fine) * u64::from(coarse) + (1 << 31)) >> 32) as u32
}

/// `a · b / 2¹⁵` rounded half up (`a ≤ 2¹⁵`, `b < 2¹⁶`: no overflow).
#[inline]
pub fn q15_product(a: u32, b: u32) -> u32 {
    (a * b + (1 << 14)) >> 15
}

/// The attention's unnormalized weights: `out[i] = table.weight(max − products[i])` (the
/// integer exponential of the distance to the row's largest product `max`, which the score
/// kernel returns, [`IntKernels::dot_rows_wide_max`]; `max − products[i]` taken as unsigned),
/// over the shorter of the two; returns their sum (at most 32767 per weight: no overflow for
/// rows shorter than 65 538). The normalization waits for the weighted sums ([`normalize`]):
/// one division per row, none per weight.
pub fn attention_weights(products: &[i32], max: i32, table: &ExpTable, out: &mut [i16]) -> u32 {
    let mut sum = 0u32;
    for (w, p) in out.iter_mut().zip(products) {
        let weight = table.weight(max.wrapping_sub(*p) as u32);
        *w = weight as i16;
        sum += weight;
    }
    sum
}

/// The factor [`normalize`] takes for weights summing to `sum`: `32767 · 2³⁰ / sum` in f32
/// (one IEEE division, the same on every machine: the numerator and any sum below 2²⁴ are
/// exact f32 values), truncated; relative error below 2⁻²⁴ plus one unit. At most 2³⁰ for a
/// sum of at least 32767 (a row's, whose largest weight is 32767); 0 for a sum of 0 (whose
/// weighted sums are 0 too).
pub fn weight_normalizer(sum: u32) -> i32 {
    const NUMERATOR: f32 = (WEIGHT_ONE as f32) * (1u32 << 30) as f32;
    if sum == 0 {
        return 0;
    }
    // Saturating: a sum below 16 384 gives i32::MAX.
    (NUMERATOR / sum as f32) as i32
}

/// A weighted sum `Σ weight · value` normalized to the probabilities' units (a weight of 1 is
/// 32767): `acc · normalizer / 2³⁰` rounded half up, in 64-bit arithmetic. With weights
/// summing to at least 32767 (the row's largest is 32767) the normalizer is at most 2³⁰, and
/// the result is at most `|acc|`.
#[inline]
pub fn normalize(acc: i32, normalizer: i32) -> i32 {
    ((i64::from(acc) * i64::from(normalizer) + (1 << 29)) >> 30) as i32
}

/// ReLU in place.
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// Every element of `x` quantized with `scale`: int8 values, held in int16 as the dot kernels
/// take them.
pub fn quantize_row(x: &[f32], scale: f32, q: &mut [i16]) {
    for (out, v) in q.iter_mut().zip(x) {
        *out = i16::from(quantize(*v, scale));
    }
}

/// The kernels the integer network runs on, each with a reference here that a target may
/// replace by a faster one (the firmware's DSP dot kernel, the host's SIMD kernels) returning
/// the reference's values bit for bit on every input:
/// - the linears' int8 rows × int16 vector products, weights times int8 activations held in
///   int16 ([`dot_rows_reference`]; integer sums wrap the same in any order, so this is a testable
///   equality, not an approximation). The linears pass their weight matrix whole as `rows`
///   (stride = its input width = `x.len()`) and a word-aligned `x`;
/// - the attention's int16 rows × int16 vector products ([`dot_rows_wide_reference`]): keys
///   (int8 values, kept widened) times a query head in the scores, 8 values a row at stride 8;
///   rows and `x` start on a word; and a head's values times the quantized probabilities
///   ([`attention_values_reference`], the values in [`value_index`]'s layout);
/// - the attention's integer exponential: its table's near weights ([`near_weights`]) and
///   the weights ([`attention_weights`]), integer arithmetic;
/// - the linears' per-channel requantization ([`requantize_channels`], integer arithmetic);
/// - the activations' quantization ([`quantize_row`]: one IEEE division and a truncation a
///   value, then integers);
/// - the f32 parts around them: the head's linears ([`linear`], products and sums in input
///   order) and the LayerNorm's square root (IEEE 754's, correctly rounded).
pub trait IntKernels {
    /// [`dot_rows_reference`].
    fn dot_rows(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]);

    /// [`dot_rows_wide_reference`]: the attention's keys and values, stored widened.
    fn dot_rows_wide(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) {
        dot_rows_wide_reference(rows, stride, x, out);
    }

    /// [`Self::dot_rows_wide`] and the largest value of `out` (`i32::MIN` for an empty `out`):
    /// the attention scores with the maximum their softmax starts from.
    fn dot_rows_wide_max(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) -> i32 {
        Self::dot_rows_wide(rows, stride, x, out);
        out.iter().copied().max().unwrap_or(i32::MIN)
    }

    /// [`near_weights`]: an [`ExpTable`]'s near weights.
    fn near_weights(factors: &NearFactors, near: &mut [u16]) {
        near_weights(factors, near);
    }

    /// [`attention_values_reference`]: a head's weighted sums.
    fn attention_values(values: &[i16], weights: &[i16], sums: &mut [i32]) {
        attention_values_reference(values, weights, sums);
    }

    /// [`attention_weights`].
    fn attention_weights(products: &[i32], max: i32, table: &ExpTable, out: &mut [i16]) -> u32 {
        attention_weights(products, max, table, out)
    }

    /// [`quantize_row`].
    fn quantize_row(x: &[f32], scale: f32, q: &mut [i16]) {
        quantize_row(x, scale, q);
    }

    /// [`linear_i8_requantized`]: [`products_requantized`], which a target may fuse.
    fn linear_requantized(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [i16], relu: bool)
    where
        Self: Sized,
    {
        products_requantized::<Self>(l, x, acc, y, relu);
    }

    /// [`linear_i8_dequantized`]: [`products_dequantized`], which a target may fuse.
    fn linear_dequantized(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [f32])
    where
        Self: Sized,
    {
        products_dequantized::<Self>(l, x, acc, y);
    }

    /// [`linear`]: the head's f32 linears.
    fn linear_f32(l: &LinearF32<'_>, x: &[f32], y: &mut [f32]) {
        linear(l, x, y);
    }

    /// The correctly rounded f32 square root (`libm::sqrtf`), for [`layer_norm_with`].
    fn sqrt(x: f32) -> f32 {
        libm::sqrtf(x)
    }

    /// [`requantize_channels`].
    fn requantize_channels(acc: &[i32], bias: I32s<'_>, multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
        requantize_channels(acc, bias, multiplier, shift, relu, out);
    }
}

/// Per output channel `c`: `out[c] = requantize(acc[c] + bias[c], multiplier[c], shift[c])`
/// (the sum wrapping), clamped at 0 when `relu` is set (over the shortest of the five): int8
/// values, held in int16.
pub fn requantize_channels(acc: &[i32], bias: I32s<'_>, multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
    let outputs = out.iter_mut().zip(acc.iter().zip(bias.iter())).zip(multiplier.iter().zip(shift.iter()));
    if relu {
        for ((out, (a, b)), (m, s)) in outputs {
            *out = i16::from(requantize(a.wrapping_add(b), m, s).max(0));
        }
    } else {
        for ((out, (a, b)), (m, s)) in outputs {
            *out = i16::from(requantize(a.wrapping_add(b), m, s));
        }
    }
}

/// For each `r < out.len()`: `out[r] = Σⱼ rows[r·stride + j] · x[j]` over `j < x.len()`, the
/// bytes read as int8, wrapping on overflow; 0 where row `r` does not lie whole in `rows` or
/// `stride < x.len()`.
pub fn dot_rows_reference(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]) {
    let n = x.len();
    for (r, o) in out.iter_mut().enumerate() {
        let row = if stride >= n { rows.get(r * stride..r * stride + n) } else { None };
        *o = row.map_or(0, |row| dot_reference(row, x));
    }
}

/// `Σⱼ row[j] · x[j]` over the common length, the bytes read as int8, wrapping on overflow.
#[inline]
pub fn dot_reference(row: &[u8], x: &[i16]) -> i32 {
    row.iter().zip(x).fold(0i32, |acc, (&w, &v)| acc.wrapping_add(i32::from(w as i8) * i32::from(v)))
}

/// Values a head's block holds ([`value_index`]): its dims padded to a multiple of four, for
/// every window position.
pub const HEAD_VALUES: usize = HEAD_DIM.next_multiple_of(4) * WINDOW;

/// Where dim `dim` of token `token` lies in an attention head's values: in groups of four
/// dims (the last padded), each group's tokens four at a time, each dim's four tokens in
/// turn, `(dim/4)·4·WINDOW + (token/4)·16 + (dim%4)·4 + token%4`, below [`HEAD_VALUES`] for
/// `dim < HEAD_DIM` and `token < WINDOW` (the layout of the linears' widened weights, so that
/// a kernel loads four dims of four tokens in one sweep).
pub const fn value_index(dim: usize, token: usize) -> usize {
    (dim / 4) * 4 * WINDOW + (token / 4) * 16 + (dim % 4) * 4 + token % 4
}

/// The attention's weighted sums of one head: `sums[d] = Σₜ weights[t] · values[value_index(d,
/// t)]` over `t < weights.len()` (at most `WINDOW`), wrapping; a value past `values` is 0.
pub fn attention_values_reference(values: &[i16], weights: &[i16], sums: &mut [i32]) {
    for (d, s) in sums.iter_mut().enumerate() {
        *s = weights
            .iter()
            .take(WINDOW)
            .enumerate()
            .fold(0i32, |acc, (t, w)| acc.wrapping_add(i32::from(*w) * i32::from(values.get(value_index(d, t)).copied().unwrap_or(0))));
    }
}

/// [`dot_rows_reference`] over int16 rows: for each `r < out.len()`, `out[r] = Σⱼ rows[r·stride
/// + j] · x[j]` over `j < x.len()`, wrapping on overflow; 0 where row `r` does not lie whole in
/// `rows` or `stride < x.len()`.
pub fn dot_rows_wide_reference(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) {
    let n = x.len();
    for (r, o) in out.iter_mut().enumerate() {
        let row = if stride >= n { rows.get(r * stride..r * stride + n) } else { None };
        *o = row.map_or(0, |row| dot_wide_reference(row, x));
    }
}

/// `Σⱼ row[j] · x[j]` over the common length of two int16 slices, wrapping on overflow.
#[inline]
pub fn dot_wide_reference(row: &[i16], x: &[i16]) -> i32 {
    row.iter().zip(x).fold(0i32, |acc, (&w, &v)| acc.wrapping_add(i32::from(w) * i32::from(v)))
}

/// The reference kernel, [`dot_rows_reference`].
#[derive(Clone, Copy, Debug, Default)]
pub struct ReferenceKernels;

impl IntKernels for ReferenceKernels {
    fn dot_rows(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]) {
        dot_rows_reference(rows, stride, x, out);
    }
}

/// A word-aligned value: the linears' widened input, which a target's kernel may load in
/// 32-bit halfword pairs.
#[repr(align(4))]
struct WordAligned<T>(T);

/// Widest layer input of the network (the feed-forward's hidden width).
const MAX_INPUTS: usize = if D_FF > D_MODEL { D_FF } else { D_MODEL };

/// The accumulators of the integer linears: one buffer as wide as the widest layer, which the
/// caller keeps from call to call. Every call writes the entries it reads (the dot kernels
/// write every output), so it is never zeroed, which would cost on the MCU.
#[derive(Clone, Debug)]
pub struct Accumulators([i32; MAX_INPUTS]);

impl Default for Accumulators {
    fn default() -> Self {
        Self::new()
    }
}

impl Accumulators {
    /// A zeroed buffer (`const`).
    pub const fn new() -> Self {
        Accumulators([0; MAX_INPUTS])
    }
}

/// The dot products of the first `outputs` weight rows of `l` with `x` (cut to the layer's
/// input width, or copied zero-padded to it) in `acc`, without the bias, which the caller's
/// epilogue adds; empty for a layer wider than the buffers, which the blob never holds.
fn products<'b, K: IntKernels>(l: &LinearI8<'_>, x: &[i16], acc: &'b mut Accumulators, outputs: usize) -> &'b [i32] {
    let Some(acc) = acc.0.get_mut(..outputs) else { return &[] };
    if let Some(x) = x.get(..l.inputs) {
        K::dot_rows(l.weight, l.inputs, x, acc);
    } else {
        let mut padded = WordAligned([0i16; MAX_INPUTS]);
        let Some(wide) = padded.0.get_mut(..l.inputs) else { return &[] };
        for (w, v) in wide.iter_mut().zip(x) {
            *w = *v;
        }
        K::dot_rows(l.weight, l.inputs, wide, acc);
    }
    acc
}

/// Integer linear of int8 inputs (held in int16, word-aligned for a target's kernel) with an
/// int8 output (held in int16): the dot products plus the bias requantized per channel, then
/// ReLU (clamped at 0) when `relu` is set.
pub fn linear_i8_requantized<K: IntKernels>(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [i16], relu: bool) {
    K::linear_requantized(l, x, acc, y, relu);
}

/// [`linear_i8_requantized`] in its two steps on the kernels `K`: the products
/// ([`IntKernels::dot_rows`]), then their requantization ([`IntKernels::requantize_channels`]).
pub fn products_requantized<K: IntKernels>(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [i16], relu: bool) {
    let acc = products::<K>(l, x, acc, y.len());
    K::requantize_channels(acc, l.bias, l.multiplier, l.shift, relu, y);
}

/// Integer linear of int8 inputs (held in int16, as [`linear_i8_requantized`]) with an f32
/// output: the dot products plus the bias (wrapping) times the per-channel dequantization
/// factor.
pub fn linear_i8_dequantized<K: IntKernels>(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [f32]) {
    K::linear_dequantized(l, x, acc, y);
}

/// [`linear_i8_dequantized`] in its two steps on the kernels `K`: the products
/// ([`IntKernels::dot_rows`]), then each plus its bias converted and scaled.
pub fn products_dequantized<K: IntKernels>(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [f32]) {
    let acc = products::<K>(l, x, acc, y.len());
    for (((out, a), b), d) in y.iter_mut().zip(acc).zip(l.bias.iter()).zip(l.dequant.iter()) {
        *out = a.wrapping_add(b) as f32 * d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::inference::blob::{F32s, I32s};
    use crate::learned::inference::requant::{multiplier_and_shift, quantize};
    use proptest::prelude::*;

    fn bytes_f32(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }
    fn bytes_i32(v: &[i32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    proptest! {
        /// The integer linear against the f32 reference kernel: within the bound that the
        /// rounding of weights, inputs and bias allows, for both output kinds.
        #[test]
        fn integer_linear_follows_the_reference(
            (inputs, outputs, w, b, x) in (1usize..40, 1usize..8).prop_flat_map(|(i, o)| (
                Just(i), Just(o),
                proptest::collection::vec(-2.0f32..2.0, i * o),
                proptest::collection::vec(-1.0f32..1.0, o),
                proptest::collection::vec(-4.0f32..4.0, i),
            ))
        ) {
            let (wb, bb) = (bytes_f32(&w), bytes_f32(&b));
            let reference_layer = LinearF32 { weight: F32s::new(&wb), bias: F32s::new(&bb), inputs };
            let mut expected = vec![0.0f32; outputs];
            linear(&reference_layer, &x, &mut expected);
            let s_x = x.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3) / 127.0;
            let s_w: Vec<f32> = w.chunks(inputs).map(|r| r.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3) / 127.0).collect();
            let qw: Vec<u8> = w.chunks(inputs).zip(&s_w).flat_map(|(r, s)| r.iter().map(move |v| quantize(*v, *s) as u8)).collect();
            let acc_scale: Vec<f32> = s_w.iter().map(|s| s * s_x).collect();
            let qb: Vec<i32> = b.iter().zip(&acc_scale).map(|(v, a)| libm::roundf(v / a) as i32).collect();
            let s_out = 8.0 / 127.0;
            let requant: Vec<(i32, i32)> = acc_scale.iter().map(|a| multiplier_and_shift(f64::from(*a) / f64::from(s_out)).unwrap()).collect();
            let (mb, sb) = (bytes_i32(&requant.iter().map(|r| r.0).collect::<Vec<_>>()), bytes_i32(&requant.iter().map(|r| r.1).collect::<Vec<_>>()));
            let (qbb, db) = (bytes_i32(&qb), bytes_f32(&acc_scale));
            let layer = LinearI8 { in_scale: s_x, out_scale: s_out, weight: &qw, bias: I32s::new(&qbb), multiplier: I32s::new(&mb), shift: I32s::new(&sb), dequant: F32s::new(&db), inputs };
            let mut xq = vec![0i16; inputs];
            quantize_row(&x, s_x, &mut xq);
            // One buffer for the three, holding the last call's values: nothing stale is read.
            let mut acc = Accumulators::new();
            let mut deq = vec![0.0f32; outputs];
            linear_i8_dequantized::<ReferenceKernels>(&layer, &xq, &mut acc, &mut deq);
            let mut req = vec![0i16; outputs];
            linear_i8_requantized::<ReferenceKernels>(&layer, &xq, &mut acc, &mut req, false);
            let mut relu_q = vec![0i16; outputs];
            linear_i8_requantized::<ReferenceKernels>(&layer, &xq, &mut acc, &mut relu_q, true);
            for o in 0..outputs {
                let row = &w[o * inputs..(o + 1) * inputs];
                let bound: f32 = row.iter().zip(&x).map(|(wi, xi)| wi.abs() * s_x / 2.0 + xi.abs() * s_w[o] / 2.0 + s_w[o] * s_x / 4.0).sum::<f32>() + acc_scale[o] / 2.0 + 1e-4;
                prop_assert!((deq[o] - expected[o]).abs() <= bound, "output {o}: {} vs {} (bound {bound})", deq[o], expected[o]);
                let clipped = expected[o].clamp(-127.0 * s_out, 127.0 * s_out);
                prop_assert!((f32::from(req[o]) * s_out - clipped).abs() <= bound + s_out / 2.0 + 1e-4);
                prop_assert_eq!(relu_q[o], req[o].max(0));
            }
        }
    }

    proptest! {
        /// The f32-only exponential against libm's; the integer exponential against
        /// `32767 · e^(−d·factor)` within 2; the normalization against the exact quotient
        /// within one half and the normalizer's rounding; and the integer softmax (weights, then their
        /// weighted sums normalized) against the exact softmax within what the weights'
        /// roundings allow, and against the f32 softmax (which the float network runs).
        #[test]
        fn integer_softmax_follows_the_float_softmax(
            products in proptest::collection::vec(-129_032i32..129_032, 1..100),
            factor in 2.2e-5f32..0.01,
            x in -86.0f32..0.0,
            d in 0u32..600_000,
            acc in -(32767 * 128 * 100)..(32767 * 128 * 100),
            sum in 32767u32..32767 * 100,
        ) {
            let exact = libm::exp(f64::from(x));
            prop_assert!((f64::from(exp_nonpositive(x)) - exact).abs() <= (2e-6 + 1e-7 * f64::from(x.abs())) * exact);
            let table = ExpTable::new(factor);
            let exact = 32767.0 * libm::exp(-f64::from(d) * f64::from(factor));
            prop_assert!((f64::from(table.weight(d)) - exact).abs() <= 2.0, "32767·e^(-{d}·{factor}): {} vs {exact}", table.weight(d));
            let normalized = f64::from(acc) * 32767.0 / f64::from(sum);
            // The normalizer's rounding: 2⁻²⁴ relative, and its truncation one unit.
            let normalizer = weight_normalizer(sum);
            let bound = 0.5 + normalized.abs() * (2f64.powi(-24) + 1.0 / f64::from(normalizer)) + 1e-6;
            prop_assert!((f64::from(normalize(acc, normalizer)) - normalized).abs() <= bound, "{acc}·32767/{sum}");
            let max = *products.iter().max().unwrap();
            let exponentials: Vec<f64> = products.iter().map(|p| libm::exp(-f64::from(max - p) * f64::from(factor))).collect();
            let exact_sum: f64 = exponentials.iter().sum();
            let mut float: Vec<f32> = products.iter().map(|p| *p as f32 * factor).collect();
            softmax(&mut float);
            let mut weights = vec![0i16; products.len()];
            let sum = attention_weights(&products, max, &table, &mut weights);
            prop_assert_eq!(sum, weights.iter().map(|w| *w as u32).sum::<u32>());
            let normalizer = weight_normalizer(sum);
            let n = products.len() as f64;
            for ((e, f), w) in exponentials.iter().zip(&float).zip(&weights) {
                // One weight's probability: its weight against one value of 1.
                let p = f64::from(normalize(i32::from(*w), normalizer));
                let bound = 32767.0 * (2.0 / f64::from(sum) + f64::from(*w) * 2.0 * n / f64::from(sum).powi(2)) + 1.0;
                prop_assert!((e / exact_sum * 32767.0 - p).abs() <= bound, "{} vs {p} (bound {bound})", e / exact_sum);
                prop_assert!((f64::from(*f) * 32767.0 - p).abs() <= bound + 7.0, "{f} vs {p}");
            }
        }
    }

    /// A head's values take distinct places inside its block, for this build's head width
    /// (8, or the wide network's 19, whose last group of dims is padded).
    #[test]
    fn every_value_has_its_own_place_in_a_head() {
        let mut taken = vec![false; HEAD_VALUES];
        for dim in 0..HEAD_DIM {
            for token in 0..WINDOW {
                let i = value_index(dim, token);
                assert!(i < HEAD_VALUES && !taken[i], "dim {dim} token {token}: {i}");
                taken[i] = true;
            }
        }
    }

    /// The near table holds the fine and coarse entries' product of every residue, and the
    /// weights past it the far entry's product with it: the three tables' exponential.
    #[test]
    fn near_table_holds_the_fine_and_coarse_products() {
        for factor in [2.2e-5f32, 3e-4, 0.01, 1.0] {
            let table = ExpTable::new(factor);
            let factors = NearFactors::new(factor);
            let near = |d: usize| near_weight(factors.fine[d % EXP_FINE], factors.coarse[(d / EXP_FINE) % EXP_COARSE]);
            for d in (0..64 * EXP_NEAR as usize + 9).step_by(5).chain([8191, 8192, 8193, 63 * 8192 + 8191, 64 * 8192]) {
                let far = d / EXP_NEAR as usize;
                let expected = match far {
                    0 => near(d),
                    1..64 => q15_product(exp_entry(Q15_ONE, far * EXP_NEAR as usize, factor), near(d)),
                    _ => 0,
                };
                assert_eq!(table.weight(d as u32), expected, "distance {d}, factor {factor}");
            }
            assert_eq!(table.tables().0[EXP_NEAR as usize..], [0, 0], "two zeros past the near weights");
        }
    }

    #[test]
    fn integer_softmax_edge_cases() {
        let table = ExpTable::new(1e-3);
        assert_eq!(table.weight(0), 32767, "the largest score weighs one");
        assert_eq!(table.weight(64 * EXP_NEAR), 0, "past the far table");
        assert_eq!(table.weight(u32::MAX), 0);
        let mut weights = [7i16; 3];
        assert_eq!(attention_weights(&[5, i32::MIN, 5], 5, &table, &mut weights), 2 * 32767);
        assert_eq!(weights, [32767, 0, 32767], "a distance past 2³¹ weighs nothing");
        assert_eq!(weight_normalizer(0), 0, "no weights, no sums");
        assert_eq!(weight_normalizer(32767), 1 << 30);
        assert_eq!(normalize(-3 * 32767, weight_normalizer(3 * 32767)), -32767);
        let nan = ExpTable::new(f32::NAN);
        assert_eq!(attention_weights(&[1, 2], 2, &nan, &mut weights), 0, "a factor that is not a number gives no weights");
    }

    #[test]
    fn exponential_edge_cases() {
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-100.0), 0.0);
        assert_eq!(exp_nonpositive(f32::NAN), 0.0);
        assert_eq!(exp_nonpositive(5.0), 1.0);
        assert!((exp_nonpositive(-1.0) - core::f32::consts::E.recip()).abs() < 1e-6);
    }

    #[test]
    fn softmax_and_layer_norm_are_normalized() {
        let mut s = [1.0f32, 2.0, 3.0];
        softmax(&mut s);
        assert!((s.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(s[2] > s[1] && s[1] > s[0]);
        let mut out = [7i32; 3];
        dot_rows_reference(&[0xFF, 2, 5, 1, 0x80, 3], 2, &[3, -4], &mut out);
        assert_eq!(out, [-3 - 8, 15 - 4, -384 - 12]);
        dot_rows_reference(&[1, 2, 3], 2, &[1, 1], &mut out);
        assert_eq!(out, [3, 0, 0], "a row not whole in the bytes is 0");
        dot_rows_reference(&[1, 2, 3], 1, &[1, 1], &mut out);
        assert_eq!(out, [0, 0, 0], "a stride below the length gives 0");
        // The int16 rows: the same sums over the same values, and past int8.
        dot_rows_wide_reference(&[-1, 2, 5, 1, -128, 3], 2, &[3, -4], &mut out);
        assert_eq!(out, [-3 - 8, 15 - 4, -384 - 12]);
        dot_rows_wide_reference(&[300, 2, 3], 2, &[2, 1], &mut out);
        assert_eq!(out, [602, 0, 0], "a row not whole in the values is 0");
        dot_rows_wide_reference(&[1, 2, 3], 1, &[1, 1], &mut out);
        assert_eq!(out, [0, 0, 0], "a stride below the length gives 0");
        assert_eq!((ReferenceKernels::dot_rows_wide_max(&[1, 2, -3, 4, 9, 9], 2, &[1, 1], &mut out), out), (18, [3, 1, 18]));
        assert_eq!(ReferenceKernels::dot_rows_wide_max(&[], 2, &[1, 1], &mut []), i32::MIN);
    }
}
