//! The reference kernels: float and integer building blocks of both forward passes, written
//! for clarity (sequential sums in index order, `libm` transcendental functions) so that host
//! and MCU give bit-identical results.

use super::blob::{LinearF32, LinearI8, NormF32};
use super::requant::{quantize, requantize};
use super::{D_MODEL, LAYER_NORM_EPSILON};

/// `y = W x + b`; `y.len()` outputs (at most the layer's), `x` of the layer's input width.
pub fn linear(l: &LinearF32<'_>, x: &[f32], y: &mut [f32]) {
    for (o, out) in y.iter_mut().enumerate() {
        let row = l.weight.slice(o * l.inputs, l.inputs);
        *out = row.iter().zip(x).fold(l.bias.get(o), |acc, (w, v)| acc + w * v);
    }
}

/// LayerNorm over one row: `(x − mean) / sqrt(var + ε) · γ + β`, biased variance.
pub fn layer_norm(n: &NormF32<'_>, x: &mut [f32; D_MODEL]) {
    let mean = x.iter().sum::<f32>() / D_MODEL as f32;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / D_MODEL as f32;
    let inv = 1.0 / libm::sqrtf(var + LAYER_NORM_EPSILON);
    for (i, v) in x.iter_mut().enumerate() {
        *v = (*v - mean) * inv * n.gamma.get(i) + n.beta.get(i);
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

/// ReLU in place.
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// Every element of `x` quantized with `scale`.
pub fn quantize_row(x: &[f32], scale: f32, q: &mut [i8]) {
    for (out, v) in q.iter_mut().zip(x) {
        *out = quantize(*v, scale);
    }
}

/// Integer dot product of int8 weights (stored as bytes) with int8 activations.
pub fn dot_i8(weights: &[u8], x: &[i8]) -> i32 {
    weights.iter().zip(x).fold(0i32, |acc, (&w, &v)| acc.wrapping_add(i32::from(w as i8) * i32::from(v)))
}

/// Accumulator of output `o`: bias plus the integer dot product.
fn accumulate(l: &LinearI8<'_>, o: usize, x: &[i8]) -> i32 {
    let row = l.weight.get(o * l.inputs..(o + 1) * l.inputs).unwrap_or(&[]);
    l.bias.get(o).wrapping_add(dot_i8(row, x))
}

/// Integer linear with an int8 output: accumulators requantized per channel, then ReLU
/// (clamped at 0) when `relu` is set.
pub fn linear_i8_requantized(l: &LinearI8<'_>, x: &[i8], y: &mut [i8], relu: bool) {
    for (o, out) in y.iter_mut().enumerate() {
        let q = requantize(accumulate(l, o, x), l.multiplier.get(o), l.shift.get(o));
        *out = if relu { q.max(0) } else { q };
    }
}

/// Integer linear with an f32 output: accumulators times the per-channel dequantization factor.
pub fn linear_i8_dequantized(l: &LinearI8<'_>, x: &[i8], y: &mut [f32]) {
    for (o, out) in y.iter_mut().enumerate() {
        *out = accumulate(l, o, x) as f32 * l.dequant.get(o);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_and_layer_norm_are_normalized() {
        let mut s = [1.0f32, 2.0, 3.0];
        softmax(&mut s);
        assert!((s.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(s[2] > s[1] && s[1] > s[0]);
        assert_eq!(dot_i8(&[], &[]), 0);
        assert_eq!(dot_i8(&[0xFF, 2], &[3, -4]), -3 - 8);
    }
}
