//! Dropout masks from a per-thread SplitMix64 stream.
//!
//! burn's `Dropout::forward` draws one Bernoulli sample per element through its ChaCha-based
//! sampler, about 15 % of a training step of this small model on the CPU backend. Here the
//! mask comes from SplitMix64 (four 16-bit uniforms per draw), already scaled by
//! `1 / (1 − p)`, and is applied with one multiplication. The module and its record stay
//! burn's `Dropout` (probability and training flag, so `freeze` and `valid` keep their
//! meaning); only the forward pass is this one. Each training step seeds the stream of the
//! thread that runs it ([`seed`]), so a run is reproducible and resumable.

use burn::nn::Dropout;
use burn::prelude::*;
use burn::tensor::TensorData;
use host_gnss::rng::Rng;
use std::cell::RefCell;

thread_local! {
    static STREAM: RefCell<Rng> = RefCell::new(Rng::new(0));
}

/// Re-seeds the calling thread's dropout stream.
pub fn seed(seed: u64) {
    STREAM.with(|s| *s.borrow_mut() = Rng::new(seed));
}

/// `1 / keep` where a 16-bit uniform falls below `round(keep · 65536)`, else 0.
fn scaled_mask(len: usize, keep: f64) -> Vec<f32> {
    let threshold = (keep * 65536.0).round() as u32;
    let scale = (1.0 / keep) as f32;
    let mut mask = Vec::with_capacity(len + 3);
    STREAM.with(|s| {
        let mut rng = s.borrow_mut();
        while mask.len() < len {
            let bits = rng.next_u64();
            mask.extend((0..4).map(|k| if ((bits >> (16 * k)) & 0xFFFF) < u64::from(threshold) { scale } else { 0.0 }));
        }
    });
    mask.truncate(len);
    mask
}

/// `layer` applied to `input`: the identity outside training, for a frozen layer and for
/// probability 0 (as burn's), else elements zeroed with probability `p` and the rest scaled.
pub fn apply<const D: usize>(layer: &Dropout, input: Tensor<D>) -> Tensor<D> {
    if !layer.training.is_enabled() || !input.device().is_autodiff() || layer.prob == 0.0 {
        return input;
    }
    let shape = input.shape();
    let mask = scaled_mask(shape.num_elements(), 1.0 - layer.prob);
    let mask = Tensor::<D>::from_data(TensorData::new(mask, shape), &input.device());
    input * mask
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::DropoutConfig;

    #[test]
    fn drops_the_configured_share_and_keeps_the_mean() {
        seed(3);
        let mask = scaled_mask(200_000, 0.9);
        let dropped = mask.iter().filter(|&&m| m == 0.0).count() as f64 / mask.len() as f64;
        assert!((dropped - 0.1).abs() < 0.003, "dropped share {dropped}");
        let mean = mask.iter().map(|&m| f64::from(m)).sum::<f64>() / mask.len() as f64;
        assert!((mean - 1.0).abs() < 0.005, "mean {mean}");
        assert!(mask.iter().all(|&m| m == 0.0 || (m - 1.0 / 0.9).abs() < 1e-6));
    }

    #[test]
    fn the_same_seed_gives_the_same_mask() {
        seed(11);
        let a = scaled_mask(1001, 0.5);
        seed(11);
        assert_eq!(a, scaled_mask(1001, 0.5));
        assert_ne!(a, scaled_mask(1001, 0.5));
    }

    #[test]
    fn identity_outside_training_and_when_frozen() {
        let device = Device::flex().autodiff();
        let x = Tensor::<2>::ones([4, 8], &device);
        let layer = DropoutConfig::new(0.5).init();
        let frozen = layer.clone().freeze();
        assert_eq!(apply(&frozen, x.clone()).into_data(), x.clone().into_data());
        let plain = Tensor::<2>::ones([4, 8], &Device::flex());
        assert_eq!(apply(&layer, plain.clone()).into_data(), plain.into_data());
        let dropped = apply(&layer, x).into_data().try_to_vec::<f32>().unwrap_or_default();
        assert!(dropped.contains(&0.0) && dropped.contains(&2.0));
    }
}
