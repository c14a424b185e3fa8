//! The attention weights as one operation: `softmax(scores / divisor)` over the keys, with
//! padding keys weighing zero.
//!
//! Built from burn's tensor operations this is seven passes over the `[b, h, n, m]`
//! scores forward (scale, mask, max, subtract, exp, sum, divide) and as many backward, each
//! allocating a tensor, and every exponential goes through the scalar `expf`. On the default
//! `flex` backend it is one pass forward and one backward, with an exponential the compiler
//! vectorizes. Other backends (CUDA, LibTorch) compose it from their own operations
//! ([`composed_forward`], [`composed_backward`]).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{unary, Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, DType, Dispatch, Flex, TensorMetadata};
use burn::prelude::*;
use burn::tensor::{Shape, TensorData};
use std::mem::size_of;

/// Attention weights of `scores` (`[b, h, n, m]`, query · key products) over the keys:
/// `softmax(scores / divisor)` along the last axis, where keys whose `key_valid` (`[b, m]`,
/// 1 real, 0 padding) is 0 weigh exactly 0. A row without any real key weighs every key alike
/// (what masking with a large negative number gives), and passes no gradient.
pub fn attention_weights(scores: Tensor<4>, key_valid: Tensor<2>, divisor: f32) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as AttentionSoftmaxOps>::attention_softmax(scores.into_dispatch(), key_valid.into_dispatch(), divisor))
}

/// The backend operation behind [`attention_weights`] and its gradient.
#[backend_extension(Flex, Autodiff, Cube: cfg(feature = "cuda"), LibTorch: cfg(feature = "tch"))]
pub trait AttentionSoftmaxOps: Backend {
    /// The weights (see [`attention_weights`]).
    fn attention_softmax(scores: FloatTensor<Self>, key_valid: FloatTensor<Self>, divisor: f32) -> FloatTensor<Self> {
        composed_forward::<Self>(scores, key_valid, divisor)
    }

    /// The gradient with respect to the scores, from the weights and their gradient.
    fn attention_softmax_backward(weights: FloatTensor<Self>, grad: FloatTensor<Self>, key_valid: FloatTensor<Self>, divisor: f32) -> FloatTensor<Self> {
        composed_backward::<Self>(weights, grad, key_valid, divisor)
    }
}

#[cfg(feature = "cuda")]
impl AttentionSoftmaxOps for burn::backend::Cube {}

#[cfg(feature = "tch")]
impl AttentionSoftmaxOps for burn::backend::LibTorch {}

/// `key_valid` `[b, m]` as `[b, h, n, m]`.
fn keys_expanded<B: Backend>(key_valid: FloatTensor<B>, shape: &Shape) -> FloatTensor<B> {
    let (b, m) = (shape[0], shape[3]);
    B::float_expand(B::float_reshape(key_valid, Shape::new([b, 1, 1, m])), shape.clone())
}

/// [`AttentionSoftmaxOps::attention_softmax`] from a backend's own operations: padding keys
/// pushed 10⁹ down before the softmax.
pub fn composed_forward<B: Backend>(scores: FloatTensor<B>, key_valid: FloatTensor<B>, divisor: f32) -> FloatTensor<B> {
    let shape = scores.shape();
    let valid = keys_expanded::<B>(key_valid, &shape);
    let penalty = B::float_mul_scalar(B::float_sub_scalar(valid, 1.0.into()), 1.0e9.into());
    let scaled = B::float_div_scalar(scores, f64::from(divisor).into());
    B::softmax(B::float_add(scaled, penalty), 3)
}

/// [`AttentionSoftmaxOps::attention_softmax_backward`] from a backend's own operations:
/// `valid · w · (g − Σ g·w) / divisor`.
pub fn composed_backward<B: Backend>(weights: FloatTensor<B>, grad: FloatTensor<B>, key_valid: FloatTensor<B>, divisor: f32) -> FloatTensor<B> {
    let shape = weights.shape();
    let valid = keys_expanded::<B>(key_valid, &shape);
    let along = B::float_expand(B::float_sum_dim(B::float_mul(grad.clone(), weights.clone()), 3), shape);
    let scores_grad = B::float_mul(weights, B::float_sub(grad, along));
    B::float_mul(B::float_div_scalar(scores_grad, f64::from(divisor).into()), valid)
}

impl<B: Backend + AttentionSoftmaxOps, C: CheckpointStrategy> AttentionSoftmaxOps for Autodiff<B, C> {
    fn attention_softmax(scores: FloatTensor<Self>, key_valid: FloatTensor<Self>, divisor: f32) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct AttentionSoftmax;

        impl<B: Backend + AttentionSoftmaxOps> Backward<B, 1> for AttentionSoftmax {
            type State = (FloatTensor<B>, FloatTensor<B>, f32);

            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
                let (weights, key_valid, divisor) = ops.state;
                unary::<B, _>(ops.parents, ops.node, grads, |grad| B::attention_softmax_backward(weights, grad, key_valid, divisor));
            }
        }

        let node = scores.node();
        let key_valid = key_valid.into_primitive();
        let weights = B::attention_softmax(scores.into_primitive(), key_valid.clone(), divisor);
        match AttentionSoftmax.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((weights.clone(), key_valid, divisor), weights),
            OpsKind::UnTracked(prep) => prep.finish(weights),
        }
    }
}

/// An f32 tensor's values, row-major, in a buffer of its own (the tensor itself where it
/// already is one).
fn owned_values(tensor: FlexTensor) -> FlexTensor {
    let n = tensor.shape().num_elements();
    let whole = tensor.layout().contiguous_offsets() == Some((0, n)) && tensor.bytes().len() == n * size_of::<f32>();
    if whole && tensor.is_unique() {
        return tensor;
    }
    let values = tensor.to_contiguous().as_slice::<f32>().map(<[f32]>::to_vec).unwrap_or_default();
    FlexTensor::from_data(TensorData::new(values, tensor.shape()))
}

/// Whether every tensor holds f32 (what the fused kernels take; others go the composed way).
fn all_f32(tensors: &[&FlexTensor]) -> bool {
    tensors.iter().all(|t| t.dtype() == DType::F32)
}

impl AttentionSoftmaxOps for Flex {
    fn attention_softmax(scores: FlexTensor, key_valid: FlexTensor, divisor: f32) -> FlexTensor {
        if !all_f32(&[&scores, &key_valid]) {
            return composed_forward::<Flex>(scores, key_valid, divisor);
        }
        let mut weights = owned_values(scores);
        let valid = key_valid.to_contiguous();
        let valid = valid.as_slice::<f32>().unwrap_or_default();
        let shape = weights.shape();
        let (rows_per_sequence, m) = (shape[1] * shape[2], shape[3]);
        if let Some(values) = weights.try_storage_mut::<f32>() {
            for (r, row) in values.chunks_exact_mut(m).enumerate() {
                let b = r / rows_per_sequence;
                rows::softmax(row, &valid[b * m..(b + 1) * m], divisor);
            }
        }
        weights
    }

    fn attention_softmax_backward(weights: FlexTensor, grad: FlexTensor, key_valid: FlexTensor, divisor: f32) -> FlexTensor {
        if !all_f32(&[&weights, &grad, &key_valid]) {
            return composed_backward::<Flex>(weights, grad, key_valid, divisor);
        }
        let mut scores_grad = owned_values(grad);
        let (w, valid) = (weights.to_contiguous(), key_valid.to_contiguous());
        let (w, valid) = (w.as_slice::<f32>().unwrap_or_default(), valid.as_slice::<f32>().unwrap_or_default());
        let shape = weights.shape();
        let (rows_per_sequence, m) = (shape[1] * shape[2], shape[3]);
        if let Some(values) = scores_grad.try_storage_mut::<f32>() {
            for (r, (g_row, w_row)) in values.chunks_exact_mut(m).zip(w.chunks_exact(m)).enumerate() {
                let b = r / rows_per_sequence;
                rows::softmax_backward(g_row, w_row, &valid[b * m..(b + 1) * m], divisor);
            }
        }
        scores_grad
    }
}

/// Row kernels: element-wise loops the compiler vectorizes, and reductions over
/// [`LANES`](rows) partial sums or maxima; with AVX2 where the processor has it (the same results
/// either way: no fused multiply-add, and the lanes fix the order of rounding).
mod rows {
    const LANES: usize = 8;

    /// One row of scores turned into weights in place: `softmax(row / divisor)` over the keys
    /// where `valid` is 1, 0 elsewhere; every key alike where no key is valid.
    pub fn softmax(row: &mut [f32], valid: &[f32], divisor: f32) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2 (checked above).
            return unsafe { softmax_avx2(row, valid, divisor) };
        }
        softmax_portable(row, valid, divisor)
    }

    /// One row of the weights' gradient `g` turned in place into the scores' gradient:
    /// `valid · w · (g − Σ g·w) / divisor`.
    pub fn softmax_backward(g: &mut [f32], w: &[f32], valid: &[f32], divisor: f32) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2 (checked above).
            return unsafe { softmax_backward_avx2(g, w, valid, divisor) };
        }
        softmax_backward_portable(g, w, valid, divisor)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn softmax_avx2(row: &mut [f32], valid: &[f32], divisor: f32) {
        softmax_portable(row, valid, divisor)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn softmax_backward_avx2(g: &mut [f32], w: &[f32], valid: &[f32], divisor: f32) {
        softmax_backward_portable(g, w, valid, divisor)
    }

    #[inline(always)]
    fn softmax_portable(row: &mut [f32], valid: &[f32], divisor: f32) {
        for x in row.iter_mut() {
            *x /= divisor;
        }
        let max = max_where_valid(row, valid);
        if max == f32::NEG_INFINITY {
            row.fill(1.0 / row.len() as f32);
            return;
        }
        for (x, &v) in row.iter_mut().zip(valid) {
            *x = exp(*x - max) * v;
        }
        let sum = dot(row, valid);
        for x in row.iter_mut() {
            *x /= sum;
        }
    }

    #[inline(always)]
    fn softmax_backward_portable(g: &mut [f32], w: &[f32], valid: &[f32], divisor: f32) {
        let along = dot(g, w);
        for ((x, &wk), &v) in g.iter_mut().zip(w).zip(valid) {
            *x = wk * (*x - along) / divisor * v;
        }
    }

    /// `Σ a·b` over lanes of partial sums.
    #[inline(always)]
    fn dot(a: &[f32], b: &[f32]) -> f32 {
        let mut sums = [0.0f32; LANES];
        let ((a_blocks, a_tail), (b_blocks, b_tail)) = (a.as_chunks::<LANES>(), b.as_chunks::<LANES>());
        for (x, y) in a_blocks.iter().zip(b_blocks) {
            for l in 0..LANES {
                sums[l] += x[l] * y[l];
            }
        }
        for (l, (x, y)) in a_tail.iter().zip(b_tail).enumerate() {
            sums[l] += x * y;
        }
        sums.iter().sum()
    }

    /// The largest `row` value where `valid` is positive, −∞ where there is none.
    #[inline(always)]
    fn max_where_valid(row: &[f32], valid: &[f32]) -> f32 {
        let mut maxima = [f32::NEG_INFINITY; LANES];
        let lane = |m: &mut f32, x: f32, v: f32| {
            let candidate = if v > 0.0 { x } else { f32::NEG_INFINITY };
            *m = if candidate > *m { candidate } else { *m };
        };
        let ((x_blocks, x_tail), (v_blocks, v_tail)) = (row.as_chunks::<LANES>(), valid.as_chunks::<LANES>());
        for (x, v) in x_blocks.iter().zip(v_blocks) {
            for l in 0..LANES {
                lane(&mut maxima[l], x[l], v[l]);
            }
        }
        for (l, (&x, &v)) in x_tail.iter().zip(v_tail).enumerate() {
            lane(&mut maxima[l], x, v);
        }
        maxima.iter().fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a })
    }

    /// `e^x` for `x ≤ 0` (the shifted scores), within 2 units in the last place of the
    /// correctly rounded value; 0 below −87 (where `e^x` leaves the normal range). Cody-Waite
    /// reduction by ln 2 and Cephes' polynomial, free of branches and calls.
    #[inline(always)]
    pub(super) fn exp(x: f32) -> f32 {
        const LOG2_E: f32 = std::f32::consts::LOG2_E;
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        // 1.5 · 2²³: adding it rounds to an integer held in the low mantissa bits.
        const ROUNDER: f32 = 12_582_912.0;
        let clamped = if x > -87.0 { x } else { -87.0 };
        let shifted = clamped * LOG2_E + ROUNDER;
        let n = shifted - ROUNDER;
        let r = clamped - n * LN2_HI - n * LN2_LO;
        let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r + 1.666_666_5e-1) * r + 0.5;
        let e_r = p * r * r + r + 1.0;
        // 2ⁿ: n + 127 into the exponent field.
        let scale = f32::from_bits(shifted.to_bits().wrapping_add(127u32.wrapping_sub(ROUNDER.to_bits())) << 23);
        if x < -87.0 {
            0.0
        } else {
            e_r * scale
        }
    }
}

#[cfg(test)]
mod tests {
    use super::rows::exp;
    use super::*;
    use burn::tensor::activation::softmax;
    use burn::tensor::Distribution;

    /// Scores `[2, 3, 5, 13]` (13 keys: one block of lanes and a tail) and key validity: the
    /// first sequence with 4 padding keys, the second all padding.
    fn case(device: &Device) -> (Tensor<4>, Tensor<2>) {
        let scores = Tensor::<4>::random([2, 3, 5, 13], Distribution::Uniform(-3.0, 3.0), device);
        let valid: Vec<f32> = (0..26).map(|k| if k < 9 { 1.0 } else { 0.0 }).collect();
        (scores, Tensor::<1>::from_floats(valid.as_slice(), device).reshape([2, 13]))
    }

    fn max_difference(a: Tensor<4>, b: Tensor<4>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn exponential_within_two_ulp_of_f64() {
        let mut worst = 0.0f64;
        for i in 0..=870_000 {
            let x = -(i as f32) * 1.0e-4;
            let reference = f64::from(x).exp();
            let ulp = f64::from(f32::EPSILON) * reference.abs();
            worst = worst.max((f64::from(exp(x)) - reference).abs() / ulp);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(exp(-87.5), 0.0);
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn weights_and_gradients_match_masked_softmax_of_burn_operations() {
        let device = Device::flex().autodiff();
        let (scores, valid) = case(&device);
        let upstream = Tensor::<4>::random([2, 3, 5, 13], Distribution::Uniform(-1.0, 1.0), &device);
        let divisor = 8f32.sqrt();

        let fused_input = scores.clone().detach().require_grad();
        let fused = attention_weights(fused_input.clone(), valid.clone(), divisor);
        let fused_grad = fused_input.grad(&(fused.clone() * upstream.clone()).sum().backward()).map(Tensor::from_inner);

        let reference_input = scores.detach().require_grad();
        let padding = valid.lower_elem(0.5).reshape([2, 1, 1, 13]).expand([2, 3, 5, 13]);
        let reference = softmax((reference_input.clone() / f64::from(divisor)).mask_fill(padding, -1.0e9), 3);
        let reference_grad = reference_input.grad(&(reference.clone() * upstream).sum().backward()).map(Tensor::from_inner);

        assert!(max_difference(fused.clone(), reference.clone()) < 1e-6);
        let padded_keys = fused.clone().slice([0..1, 0..3, 0..5, 9..13]);
        assert_eq!(padded_keys.abs().max().into_scalar::<f32>(), 0.0, "padding keys weigh exactly 0");
        let all_padding = fused.slice([1..2, 0..3, 0..5, 0..13]);
        assert!((all_padding - 1.0 / 13.0).abs().max().into_scalar::<f32>() < 1e-7, "no real key: every key alike");
        let (fused_grad, reference_grad) = (fused_grad.expect("gradient"), reference_grad.expect("gradient"));
        assert!(reference_grad.clone().abs().max().into_scalar::<f32>() > 0.01);
        assert!(max_difference(fused_grad, reference_grad) < 1e-6);
    }

    fn flex(tensor: Tensor<4>) -> FlexTensor {
        FlexTensor::from_data(tensor.into_data())
    }

    #[test]
    fn fused_flex_kernels_match_the_composed_fallback_and_leave_shared_inputs_alone() {
        let device = Device::flex();
        let (scores, valid) = case(&device);
        let upstream = Tensor::<4>::random([2, 3, 5, 13], Distribution::Uniform(-1.0, 1.0), &device);
        let valid = FlexTensor::from_data(valid.into_data());
        let (scores, upstream) = (flex(scores), flex(upstream));
        let original = scores.clone().into_data();

        let fused = <Flex as AttentionSoftmaxOps>::attention_softmax(scores.clone(), valid.clone(), 2.0);
        assert_eq!(scores.clone().into_data(), original, "a shared input is copied, not overwritten");
        let in_place = <Flex as AttentionSoftmaxOps>::attention_softmax(FlexTensor::from_data(original), valid.clone(), 2.0);
        assert_eq!(in_place.into_data(), fused.clone().into_data());
        let composed = composed_forward::<Flex>(scores, valid.clone(), 2.0);
        let fused_grad = <Flex as AttentionSoftmaxOps>::attention_softmax_backward(fused.clone(), upstream.clone(), valid.clone(), 2.0);
        let composed_grad = composed_backward::<Flex>(fused.clone(), upstream, valid, 2.0);
        let close = |a: FlexTensor, b: FlexTensor| {
            let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap_or_default(), b.into_data().try_to_vec::<f32>().unwrap_or_default());
            a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
        };
        assert!(close(fused, composed));
        assert!(close(fused_grad, composed_grad));
    }
}
