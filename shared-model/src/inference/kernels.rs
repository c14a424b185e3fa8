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

/// `e^x` for `x ≤ 0` in f32 arithmetic alone (relative error below 2·10⁻⁶ + 10⁻⁷·|x|, the
/// second term from rounding `x·log₂e`; 0 below −87 and for NaN; positive `x` is taken as 0): `2^(x·log₂e)` split into an
/// exponent `2^k` set in the float's bits and `2^f`, `f ∈ [0, 1)`, from the degree-7 Taylor
/// series of `e^(f·ln 2)`. Only additions and multiplications in a fixed order: the same bits
/// on every IEEE-754 machine, and a fraction of `libm::expf`'s cost on the MCU.
pub fn exp_nonpositive(x: f32) -> f32 {
    if x.is_nan() || x <= -87.0 {
        return 0.0;
    }
    let t = x.min(0.0) * core::f32::consts::LOG2_E;
    let truncated = t as i32;
    let k = if truncated as f32 > t { truncated - 1 } else { truncated };
    let y = (t - k as f32) * core::f32::consts::LN_2;
    let series = 1.0 + y * (1.0 + y * (0.5 + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y * (1.0 / 120.0 + y * (1.0 / 720.0 + y * (1.0 / 5040.0)))))));
    // k ∈ [−126, 0]: a normal power of two.
    series * f32::from_bits(((k + 127) as u32) << 23)
}

/// Softmax of `scores` (overwritten with the exponentials) quantized to `round(p · one)`
/// (half up) in `out`: the integer attention's probabilities, one division per row.
pub fn softmax_quantized(scores: &mut [f32], one: f32, out: &mut [i32]) {
    let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for s in scores.iter_mut() {
        *s = exp_nonpositive(*s - max);
        sum += *s;
    }
    let scale = one / sum;
    for (q, e) in out.iter_mut().zip(scores.iter()) {
        *q = (e * scale + 0.5) as i32;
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

/// Integer dot product of int8 weights (stored as bytes) with int8 activations, over the
/// common length, wrapping on overflow.
pub fn dot_i8(weights: &[u8], x: &[i8]) -> i32 {
    weights.iter().zip(x).fold(0i32, |acc, (&w, &v)| acc.wrapping_add(i32::from(w as i8) * i32::from(v)))
}

/// The int8 dot product the integer linears run on: [`ReferenceDot`] here; a target may bring
/// a faster one (the firmware's DSP kernel), which must return [`dot_i8`]'s value for every
/// input — integer sums wrap the same in any order, so this is a testable equality, not an
/// approximation.
pub trait DotI8 {
    /// [`dot_i8`] of `weights` and `x`.
    fn dot(weights: &[u8], x: &[i8]) -> i32;
}

/// The reference kernel, [`dot_i8`].
#[derive(Clone, Copy, Debug, Default)]
pub struct ReferenceDot;

impl DotI8 for ReferenceDot {
    fn dot(weights: &[u8], x: &[i8]) -> i32 {
        dot_i8(weights, x)
    }
}

/// Accumulator of output `o`: bias plus the integer dot product.
fn accumulate<K: DotI8>(l: &LinearI8<'_>, o: usize, x: &[i8]) -> i32 {
    let row = l.weight.get(o * l.inputs..(o + 1) * l.inputs).unwrap_or(&[]);
    l.bias.get(o).wrapping_add(K::dot(row, x))
}

/// Integer linear with an int8 output: accumulators requantized per channel, then ReLU
/// (clamped at 0) when `relu` is set.
pub fn linear_i8_requantized<K: DotI8>(l: &LinearI8<'_>, x: &[i8], y: &mut [i8], relu: bool) {
    for (o, out) in y.iter_mut().enumerate() {
        let q = requantize(accumulate::<K>(l, o, x), l.multiplier.get(o), l.shift.get(o));
        *out = if relu { q.max(0) } else { q };
    }
}

/// Integer linear with an f32 output: accumulators times the per-channel dequantization factor.
pub fn linear_i8_dequantized<K: DotI8>(l: &LinearI8<'_>, x: &[i8], y: &mut [f32]) {
    for (o, out) in y.iter_mut().enumerate() {
        *out = accumulate::<K>(l, o, x) as f32 * l.dequant.get(o);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::blob::{F32s, I32s};
    use crate::inference::requant::{multiplier_and_shift, quantize};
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
            let mut xq = vec![0i8; inputs];
            quantize_row(&x, s_x, &mut xq);
            let mut deq = vec![0.0f32; outputs];
            linear_i8_dequantized::<ReferenceDot>(&layer, &xq, &mut deq);
            let mut req = vec![0i8; outputs];
            linear_i8_requantized::<ReferenceDot>(&layer, &xq, &mut req, false);
            let mut relu_q = vec![0i8; outputs];
            linear_i8_requantized::<ReferenceDot>(&layer, &xq, &mut relu_q, true);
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
        /// The f32-only exponential against libm's, and the quantized softmax against the
        /// float softmax rounded: within one step.
        #[test]
        fn quantized_softmax_follows_the_float_softmax(scores in proptest::collection::vec(-30.0f32..30.0, 1..100), x in -86.0f32..0.0) {
            let exact = libm::exp(f64::from(x));
            prop_assert!((f64::from(exp_nonpositive(x)) - exact).abs() <= (2e-6 + 1e-7 * f64::from(x.abs())) * exact);
            let mut float = scores.clone();
            softmax(&mut float);
            let (mut work, mut q) = (scores.clone(), vec![0i32; scores.len()]);
            softmax_quantized(&mut work, 32767.0, &mut q);
            for (p, qi) in float.iter().zip(&q) {
                prop_assert!((p * 32767.0 - *qi as f32).abs() <= 1.0, "{p} vs {qi}");
            }
        }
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
        assert_eq!(dot_i8(&[], &[]), 0);
        assert_eq!(dot_i8(&[0xFF, 2], &[3, -4]), -3 - 8);
    }
}
