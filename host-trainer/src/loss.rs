//! Training objectives: the Laplace heteroscedastic loss, the JEPA sky-sector mask and the
//! VICReg terms.
//!
//! VICReg on token representations `z` (`[n, d]`, the valid tokens of a batch):
//! - invariance: mean squared difference of predicted and target embeddings of masked tokens;
//! - variance: mean over dimensions of `max(0, 1 − sqrt(var_j + 1e-4))`;
//! - covariance: sum of squared off-diagonal covariances divided by `d`. Tokens of the same
//!   satellite in one sequence are nearly identical, which would count one satellite many
//!   times; the covariance is therefore taken over one sample per (sequence, satellite), the
//!   mean of its tokens, so that pairs of the same satellite in a sequence do not enter it.

use burn::prelude::*;
use burn::tensor::{Bool, IndexingUpdateOp, Int, TensorData};
use host_gnss::rng::Rng;
use shared_model::learned::window::WINDOW;

/// Mean Laplace negative log-likelihood (up to log 2) of the labelled positions:
/// `|y − ŷ| / exp(s) + s`. `output` is `[b, n, 2]` (correction, log-sigma).
pub fn laplace_nll(output: Tensor<3>, target: Tensor<2>, labelled: Tensor<2>) -> Tensor<1> {
    let count = labelled.clone().sum().clamp_min(1.0);
    laplace_nll_sum(output, target, labelled) / count
}

/// The sum of [`laplace_nll`]'s per-token terms over the labelled positions (for a batch split
/// over threads, each share divided by the whole batch's count).
pub fn laplace_nll_sum(output: Tensor<3>, target: Tensor<2>, labelled: Tensor<2>) -> Tensor<1> {
    let [b, n, _] = output.dims();
    let correction = output.clone().narrow(2, 0, 1).reshape([b, n]);
    let log_sigma = output.narrow(2, 1, 1).reshape([b, n]);
    let per_token = (target - correction).abs() / log_sigma.clone().exp() + log_sigma;
    (per_token * labelled).sum()
}

/// The JEPA mask of one sequence: a random azimuth sector covering `fraction` of the sky,
/// the valid tokens below `max_el_deg` inside it.
pub fn sector_mask(az_el: &[(f32, f32); WINDOW], valid: &[bool; WINDOW], fraction: f64, max_el_deg: f64, rng: &mut Rng) -> [bool; WINDOW] {
    let start = rng.range(0.0, 360.0);
    let width = 360.0 * fraction;
    let mut mask = [false; WINDOW];
    for ((m, (az, el)), v) in mask.iter_mut().zip(az_el).zip(valid) {
        let offset = (f64::from(*az) - start).rem_euclid(360.0);
        *m = *v && offset < width && f64::from(*el) < max_el_deg;
    }
    mask
}

/// VICReg variance term of `z` `[n, d]`.
pub fn variance_term(z: Tensor<2>) -> Tensor<1> {
    let std = (z.var(0) + 1e-4).sqrt();
    (-std + 1.0).clamp_min(0.0).mean()
}

/// VICReg covariance term of `z` `[n, d]` (n ≥ 2).
pub fn covariance_term(z: Tensor<2>) -> Tensor<1> {
    let [n, d] = z.dims();
    let centred = z.clone() - z.mean_dim(0);
    let cov = centred.clone().transpose().matmul(centred) / ((n.max(2) - 1) as f64);
    let eye = Tensor::<2>::eye(d, &cov.device());
    let off = cov * (-eye + 1.0);
    (off.clone() * off).sum() / d as f64
}

/// Rows of `x` `[b, n, d]` at the flat positions `index` (`b·n + i`), as `[k, d]`.
pub fn gather_rows(x: Tensor<3>, index: &[usize]) -> Tensor<2> {
    let [b, n, d] = x.dims();
    let device = x.device();
    let idx: Vec<i64> = index.iter().map(|&i| i as i64).collect();
    let k = idx.len();
    x.reshape([b * n, d]).select(0, Tensor::<1, Int>::from_data(TensorData::new(idx, [k]), &device))
}

/// One sample per (sequence, satellite): the mean representation of its valid tokens
/// (`[groups, d]`), from `z` `[b, n, d]`.
pub fn satellite_means(z: Tensor<3>, satellite: &[[u8; WINDOW]], valid: &[[bool; WINDOW]]) -> Tensor<2> {
    let [_, n, d] = z.dims();
    // Group of every valid token, numbered per (sequence, satellite) in order of appearance;
    // the group sums are accumulated by index (memory linear in the tokens) and divided by the
    // group sizes.
    let mut rows = Vec::new();
    let mut group_of = Vec::new();
    let mut sizes: Vec<f32> = Vec::new();
    for (s, (sats, val)) in satellite.iter().zip(valid).enumerate() {
        let mut seen: Vec<(u8, usize)> = Vec::new();
        for i in (0..n).filter(|&i| val[i]) {
            let g = match seen.iter().find(|(sat, _)| *sat == sats[i]) {
                Some((_, g)) => *g,
                None => {
                    sizes.push(0.0);
                    seen.push((sats[i], sizes.len() - 1));
                    sizes.len() - 1
                }
            };
            sizes[g] += 1.0;
            rows.push(s * n + i);
            group_of.push(g as i64);
        }
    }
    let device = z.device();
    let groups = sizes.len();
    let members = gather_rows(z, &rows);
    let index = Tensor::<1, Int>::from_data(TensorData::new(group_of.clone(), [group_of.len()]), &device);
    let sums = Tensor::<2>::zeros([groups, d], &device).select_assign(0, index, members, IndexingUpdateOp::Add);
    sums / Tensor::<2>::from_data(TensorData::new(sizes, [groups, 1]), &device)
}

/// Boolean `[b, WINDOW]` tensor from host masks.
pub fn mask_tensor(masks: &[[bool; WINDOW]], device: &Device) -> Tensor<2, Bool> {
    let flat: Vec<bool> = masks.iter().flatten().copied().collect();
    Tensor::<2, Bool>::from_data(TensorData::new(flat, [masks.len(), WINDOW]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device() -> Device {
        Device::flex()
    }

    fn t2(v: &[f32], shape: [usize; 2]) -> Tensor<2> {
        Tensor::<2>::from_data(TensorData::new(v.to_vec(), shape), &device())
    }

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().try_to_vec::<f32>().unwrap()[0]
    }

    #[test]
    fn laplace_matches_a_hand_computation() {
        // Two tokens, one labelled: |1.0 − 0.5| / e^0.2 + 0.2.
        let out = Tensor::<3>::from_data(TensorData::new(vec![0.5f32, 0.2, 9.0, 9.0], [1, 2, 2]), &device());
        let l = laplace_nll(out, t2(&[1.0, 0.0], [1, 2]), t2(&[1.0, 0.0], [1, 2]));
        assert!((scalar(l) - (0.5 / 0.2f32.exp() + 0.2)).abs() < 1e-6);
    }

    #[test]
    fn vicreg_terms_match_hand_computations() {
        // z = [[0, 0], [0.2, 0.2], [0.4, 0]]: unbiased variances 0.04 and 0.04/3, both stds
        // below 1, so the term is the mean of 1 − sqrt(var + 1e-4).
        let z = t2(&[0.0, 0.0, 0.2, 0.2, 0.4, 0.0], [3, 2]);
        let expected = ((1.0 - (0.04f32 + 1e-4).sqrt()) + (1.0 - (0.04f32 / 3.0 + 1e-4).sqrt())) / 2.0;
        assert!((scalar(variance_term(z.clone())) - expected).abs() < 1e-5);
        // Perfectly correlated dims: cov_01 = cov_10 = var = 1, so (1² + 1²) / d = 1.
        let z = t2(&[0.0, 0.0, 1.0, 1.0, 2.0, 2.0], [3, 2]);
        assert!((scalar(covariance_term(z)) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn sector_mask_selects_low_tokens_inside_the_sector() {
        let mut az_el = [(0.0f32, 0.0f32); WINDOW];
        let mut valid = [false; WINDOW];
        for i in 0..36 {
            az_el[i] = (10.0 * i as f32 + 5.0, if i % 2 == 0 { 20.0 } else { 60.0 });
            valid[i] = true;
        }
        let mut rng = Rng::new(9);
        let mut probe = rng.clone();
        let start = probe.range(0.0, 360.0);
        let mask = sector_mask(&az_el, &valid, 0.25, 40.0, &mut rng);
        for i in 0..WINDOW {
            let inside = (f64::from(az_el[i].0) - start).rem_euclid(360.0) < 90.0;
            assert_eq!(mask[i], valid[i] && inside && az_el[i].1 < 40.0, "position {i}");
        }
        // A quarter of the sky holds 9 of the 36 azimuths, half of them low.
        let n = mask.iter().filter(|m| **m).count();
        assert!((4..=5).contains(&n), "{n}");
    }

    #[test]
    fn satellite_means_average_each_satellite_once() {
        let z = Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 3.0, 5.0, 7.0, 0.0, 0.0], [1, 3, 2]), &device());
        let mut sat = [0u8; WINDOW];
        let mut valid = [false; WINDOW];
        sat[..3].copy_from_slice(&[0, 0, 1]);
        valid[..2].copy_from_slice(&[true, true]);
        let m = satellite_means(z, &[sat], &[valid]);
        assert_eq!(m.dims(), [1, 2]);
        assert_eq!(m.into_data().try_to_vec::<f32>().unwrap(), vec![3.0, 5.0]);
    }
}
