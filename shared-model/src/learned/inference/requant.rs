//! Integer quantization arithmetic with one pinned rounding rule.
//!
//! - f32 → int8: `round(x / scale)` with ties away from zero (as `libm::roundf`), saturated to
//!   ±127 (symmetric: −128 is never produced).
//! - int32 accumulator → int8: `(acc · multiplier + 2^(shift−1)) >> shift` in 64-bit
//!   arithmetic, i.e. the exact product rounded half toward +∞, saturated to ±127.
//!
//! [`multiplier_and_shift`] turns a real factor into the `(multiplier, shift)` pair, with the
//! multiplier normalized to `[2^30, 2^31)` (31 significant bits).

/// Largest magnitude of a quantized value.
pub const QMAX: i32 = 127;

/// `x / scale` rounded half away from zero and saturated to ±127 (NaN → 0); `scale` must be
/// positive. The same value as `libm::roundf(x / scale)` clamped, on every input, from
/// integer operations: the quotient in units of 2⁻¹⁶ truncated toward zero (the conversion
/// saturates, NaN gives 0; the scaling by 2¹⁶ is exact), then rounded at the half. The
/// rounding's boundaries `k + ½` lie on that grid, so truncating to it first changes no
/// rounding: `⌊(t + 2¹⁵) / 2¹⁶⌋` for `t ≥ 0`, `⌊(t + 2¹⁵ − 1) / 2¹⁶⌋` below (the half away
/// from zero), the addition saturating.
#[inline]
pub fn quantize(x: f32, scale: f32) -> i8 {
    let truncated = (x / scale * 65536.0) as i32;
    // `truncated >> 31` is −1 below zero, 0 otherwise.
    let rounded = truncated.saturating_add((1 << 15) + (truncated >> 31)) >> 16;
    rounded.clamp(-QMAX, QMAX) as i8
}

/// `acc · multiplier / 2^shift` rounded half toward +∞, saturated to ±127.
/// `shift` is clamped to `1..=62`, the range [`super::blob::Blob::parse`] accepts.
#[inline]
pub fn requantize(acc: i32, multiplier: i32, shift: i32) -> i8 {
    let product = i64::from(acc) * i64::from(multiplier);
    let rounded = if (33..=62).contains(&shift) {
        // The rounding term 2^(shift−1) lies in the high word: shift the high word alone,
        // `(high + 2^(k−1)) >> k` as `((high >> (k − 1)) + 1) >> 1` with k = shift − 32
        // (floor divisions compose, so both are the same value; |high| ≤ 2^30). The blob's
        // shifts all lie here; this range is tested first.
        let high = (product >> 32) as i32;
        ((high >> (shift - 33)) + 1) >> 1
    } else if shift > 62 {
        return requantize(acc, multiplier, 62);
    } else {
        // |acc · multiplier| ≤ 2^62 and the rounding term ≤ 2^31: the sum cannot overflow.
        let shift = shift.max(1);
        ((product + (1i64 << (shift - 1))) >> shift).clamp(-i64::from(QMAX), i64::from(QMAX)) as i32
    };
    rounded.clamp(-QMAX, QMAX) as i8
}

/// The `(multiplier, shift)` with `multiplier / 2^shift` closest to `real` and the multiplier
/// in `[2^30, 2^31)`; `None` when `real` is not positive and finite or needs a shift
/// outside `1..=62` (a factor of 2^30 or more, or below 2^−31).
pub fn multiplier_and_shift(real: f64) -> Option<(i32, i32)> {
    if !(real.is_finite() && real > 0.0) {
        return None;
    }
    let (mantissa, exponent) = libm::frexp(real); // real = mantissa · 2^exponent, mantissa in [0.5, 1)
    let mut m = libm::round(mantissa * (1u64 << 31) as f64) as i64;
    let mut shift = 31 - exponent;
    if m == 1i64 << 31 {
        m /= 2;
        shift -= 1;
    }
    if !(1..=62).contains(&shift) {
        return None;
    }
    Some((m as i32, shift))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rounding_edge_cases() {
        // Exact halves: quantize rounds away from zero, requantize toward +∞.
        assert_eq!(quantize(0.5, 1.0), 1);
        assert_eq!(quantize(-0.5, 1.0), -1);
        assert_eq!(quantize(-1.5, 1.0), -2);
        assert_eq!(quantize(1000.0, 1.0), 127);
        assert_eq!(quantize(-1000.0, 1.0), -127);
        assert_eq!(quantize(f32::NAN, 1.0), 0);
        let half = 1 << 30; // multiplier/2^31 = 0.5
        assert_eq!(requantize(1, half, 31), 1); // 0.5 → 1
        assert_eq!(requantize(-1, half, 31), 0); // −0.5 → 0
        assert_eq!(requantize(3, half, 31), 2); // 1.5 → 2
        assert_eq!(requantize(-3, half, 31), -1); // −1.5 → −1
        assert_eq!(requantize(i32::MAX, i32::MAX, 1), 127);
        assert_eq!(requantize(i32::MIN, i32::MAX, 1), -127);
        assert_eq!(requantize(5, half, 0), requantize(5, half, 1));
        assert_eq!(requantize(i32::MAX, i32::MAX, 99), requantize(i32::MAX, i32::MAX, 62), "shifts past 62 are 62");
        assert_eq!(requantize(-7, half, i32::MIN), requantize(-7, half, 1));
        assert_eq!(multiplier_and_shift(0.5), Some((1 << 30, 31)));
        assert_eq!(multiplier_and_shift(1.0), Some((1 << 30, 30)));
        assert_eq!(multiplier_and_shift(0.0), None);
        assert_eq!(multiplier_and_shift(f64::NAN), None);
        assert_eq!(multiplier_and_shift(2f64.powi(31)), None);
        // Just below a power of two rounds up to the next normalized multiplier.
        let (m, s) = multiplier_and_shift(1.0 - 1e-12).unwrap();
        assert_eq!((m, s), (1 << 30, 30));
    }

    proptest! {
        #[test]
        fn requantize_is_the_exact_product_rounded(acc in any::<i32>(), m in (1i32 << 30)..i32::MAX, shift in 1i32..=62) {
            let exact = i128::from(acc) * i128::from(m);
            let denominator = 1i128 << shift;
            // floor(exact / 2^shift + 1/2)
            let rounded = (2 * exact + denominator).div_euclid(2 * denominator);
            prop_assert_eq!(i128::from(requantize(acc, m, shift)), rounded.clamp(-127, 127));
        }

        #[test]
        fn multiplier_represents_the_factor(real in 1e-9f64..1e8) {
            let (m, s) = multiplier_and_shift(real).unwrap();
            prop_assert!((1 << 30..=i32::MAX).contains(&m));
            let back = f64::from(m) / 2f64.powi(s);
            prop_assert!((back - real).abs() <= real * 2f64.powi(-30));
        }

        /// The rounding without `roundf` against `roundf`, on values spread over every
        /// magnitude (infinities and NaN included), on exact halves and just below them.
        #[test]
        fn quantize_equals_roundf(x in proptest::num::f32::ANY, half in -300i32..300, scale in 0.001f32..100.0) {
            let reference = |x: f32, scale: f32| {
                let q = libm::roundf(x / scale);
                if q.is_nan() { 0 } else { q.clamp(-127.0, 127.0) as i8 }
            };
            prop_assert_eq!(quantize(x, scale), reference(x, scale));
            let h = half as f32 + 0.5;
            prop_assert_eq!(quantize(h, 1.0), reference(h, 1.0));
            let below = f32::from_bits(h.to_bits() - 1);
            prop_assert_eq!(quantize(below, 1.0), reference(below, 1.0));
        }

        #[test]
        fn quantize_is_nearest_within_range(x in -200f32..200.0, scale in 0.01f32..10.0) {
            let q = quantize(x, scale);
            let y = x / scale;
            if y.abs() < 126.5 {
                prop_assert!((f32::from(q) - y).abs() <= 0.5 + 1e-4);
            } else {
                prop_assert_eq!(i32::from(q).abs(), 127);
            }
        }
    }
}
