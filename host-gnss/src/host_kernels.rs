//! The host's kernels for the integer network ([`IntKernels`]): x86-64's AVX2 when the CPU
//! has it (asked at each call; the answer is cached), the reference kernels otherwise.
//!
//! Contract: [`HostKernels`] returns the reference kernels' values for every input, bit for
//! bit. The dot products: integer sums wrap the same in any order, and `VPMADDWD`'s sum of
//! two 16-bit products wraps as the reference's sum does (it can overflow only for two
//! products of −32768 · −32768, which the attention's int16 rows may hold). The attention's
//! weights: the reference's integer table products lane by lane (exact in a lane).
//! The property tests below check this equality; the firmware has its own dot kernel
//! (`firmware/src/dsp.rs`) under the same contract.

use shared_model::learned::inference::blob::I32s;
use shared_model::learned::inference::kernels::{
    attention_values_reference, attention_weights, dot_rows_reference, dot_rows_wide_reference, requantize_channels, ExpTable, IntKernels,
};

/// The fastest kernels this host runs that equal the reference (see the module's contract).
#[derive(Clone, Copy, Debug, Default)]
pub struct HostKernels;

/// Whether the AVX2 kernels may run.
fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    return false;
}

impl IntKernels for HostKernels {
    fn dot_rows(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::dot_rows(rows, stride, x, out) };
            return;
        }
        dot_rows_reference(rows, stride, x, out);
    }

    fn dot_rows_wide(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::dot_rows_wide(rows, stride, x, out) };
            return;
        }
        dot_rows_wide_reference(rows, stride, x, out);
    }

    fn attention_values(values: &[i16], weights: &[i16], sums: &mut [i32]) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::attention_values(values, weights, sums) };
            return;
        }
        attention_values_reference(values, weights, sums);
    }

    fn attention_weights(products: &[i32], max: i32, table: &ExpTable, out: &mut [i16]) -> u32 {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { avx2::attention_weights(products, max, table, out) };
        }
        attention_weights(products, max, table, out)
    }

    fn requantize_channels(acc: &[i32], bias: I32s<'_>, multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::requantize_channels(acc, bias, multiplier, shift, relu, out) };
            return;
        }
        requantize_channels(acc, bias, multiplier, shift, relu, out);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use shared_model::learned::inference::blob::I32s;
    use shared_model::learned::inference::kernels::{value_index, ExpTable, EXP_FAR, EXP_NEAR};
    use shared_model::learned::window::WINDOW;
    use std::arch::x86_64::*;

    /// How many of `outputs` rows of `n` values at `stride` lie whole in `len` values
    /// (r · stride + n ≤ len); a zero stride (then n = 0 too) repeats the empty row 0 on every
    /// output.
    fn whole_rows(len: usize, stride: usize, n: usize, outputs: usize) -> usize {
        if stride < n || len < n {
            0
        } else {
            (len - n).checked_div(stride).map_or(outputs, |k| (k + 1).min(outputs))
        }
    }

    /// [`super::dot_rows_reference`] on AVX2: four rows at a time over 16 values a step, the
    /// rest of each row in scalar code.
    #[target_feature(enable = "avx2")]
    pub(super) fn dot_rows(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]) {
        let n = x.len();
        let (computed, zero) = out.split_at_mut(whole_rows(rows.len(), stride, n, out.len()));
        zero.fill(0);
        let row = |r: usize| rows.get(r * stride..r * stride + n).unwrap_or(&[]);
        let mut done = 0;
        for (k, o) in computed.chunks_exact_mut(4).enumerate() {
            o.copy_from_slice(&dot4([row(4 * k), row(4 * k + 1), row(4 * k + 2), row(4 * k + 3)], x));
            done += 4;
        }
        for (r, o) in computed.iter_mut().enumerate().skip(done) {
            *o = dot4([row(r), &[], &[], &[]], x)[0];
        }
    }

    /// [`super::dot_rows_wide_reference`] on AVX2: rows of 8 values at stride 8 (the keys
    /// against a query head) four rows a step, any other four rows at a time over 16 values
    /// a step, the rest of each row in scalar code.
    #[target_feature(enable = "avx2")]
    pub(super) fn dot_rows_wide(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) {
        let n = x.len();
        let (computed, zero) = out.split_at_mut(whole_rows(rows.len(), stride, n, out.len()));
        zero.fill(0);
        let row = |r: usize| rows.get(r * stride..r * stride + n).unwrap_or(&[]);
        let mut done = 0;
        if n == 8 && stride == 8 {
            done = keys_of_eight(rows, x, computed);
        } else {
            for (k, o) in computed.chunks_exact_mut(4).enumerate() {
                o.copy_from_slice(&dot4_wide([row(4 * k), row(4 * k + 1), row(4 * k + 2), row(4 * k + 3)], x));
                done += 4;
            }
        }
        for (r, o) in computed.iter_mut().enumerate().skip(done) {
            *o = dot4_wide([row(r), &[], &[], &[]], x)[0];
        }
    }

    /// The first `4·⌊out.len() / 4⌋` products of consecutive int16 rows of 8; returns how many.
    #[target_feature(enable = "avx2")]
    fn keys_of_eight(rows: &[i16], x: &[i16], out: &mut [i32]) -> usize {
        let Ok(x) = <&[i16; 8]>::try_from(x) else { return 0 };
        // SAFETY: loads from a reference of 16 bytes.
        let x = _mm256_broadcastsi128_si256(unsafe { _mm_loadu_si128(x.as_ptr().cast()) });
        let mut done = 0;
        for (block, o) in rows.chunks_exact(32).zip(out.chunks_exact_mut(4)) {
            let Ok(block) = <&[i16; 32]>::try_from(block) else { break };
            // SAFETY: loads from a reference of 64 bytes, in two halves of 32.
            let (a, b) = unsafe { (_mm256_loadu_si256(block.as_ptr().cast()), _mm256_loadu_si256(block.as_ptr().add(16).cast())) };
            // Rows 0 and 1 in the halves of the first product, 2 and 3 in the second.
            let h = _mm256_hadd_epi32(_mm256_madd_epi16(a, x), _mm256_madd_epi16(b, x));
            // Low half: row 0's pair sums, row 2's; high half: row 1's, row 3's. Then low half:
            // rows 0, 2, 0, 2; high half: rows 1, 3, 1, 3.
            let h = _mm256_hadd_epi32(h, h);
            let sums = _mm_unpacklo_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h));
            store4(sums, o);
            done += 4;
        }
        done
    }

    /// Defines `$name(rows: [&[$t]; 4], x: &[i16]) -> [i32; 4]`: `Σⱼ rowₖ[j] · x[j]` (wrapping)
    /// for four rows, each of `x`'s length (or empty: 0), 16 values a step; `$lanes` loads the
    /// 16 values of a row at the pointer `$p` as int16 lanes, `$value` is the value of element
    /// `$v` for the scalar tail.
    macro_rules! dot4_over {
        ($name:ident, $t:ty, |$p:ident| $lanes:expr, |$v:ident| $value:expr) => {
            #[target_feature(enable = "avx2")]
            fn $name(rows: [&[$t]; 4], x: &[i16]) -> [i32; 4] {
                let vectors = x.len() / 16;
                let mut acc = [_mm256_setzero_si256(); 4];
                for c in 0..vectors {
                    let Some(v) = x.get(16 * c..16 * c + 16) else { break };
                    // SAFETY: loads from a slice of 16 values.
                    let v = unsafe { _mm256_loadu_si256(v.as_ptr().cast()) };
                    for (a, row) in acc.iter_mut().zip(rows) {
                        if let Some(w) = row.get(16 * c..16 * c + 16) {
                            let $p = w.as_ptr();
                            // SAFETY: loads from a slice of 16 values.
                            let w = unsafe { $lanes };
                            *a = _mm256_add_epi32(*a, _mm256_madd_epi16(w, v));
                        }
                    }
                }
                // Per half: each row's four partial sums summed; then the halves added.
                let h = _mm256_hadd_epi32(_mm256_hadd_epi32(acc[0], acc[1]), _mm256_hadd_epi32(acc[2], acc[3]));
                let mut sums = [0i32; 4];
                store4(_mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h)), &mut sums);
                for (s, row) in sums.iter_mut().zip(rows) {
                    let tail = row.get(16 * vectors..).unwrap_or(&[]).iter().zip(x.get(16 * vectors..).unwrap_or(&[]));
                    *s = tail.fold(*s, |s, (&$v, w)| s.wrapping_add($value * i32::from(*w)));
                }
                sums
            }
        };
    }

    // The linears' int8 rows, widened in registers; the attention's int16 rows as loaded.
    dot4_over!(dot4, u8, |p| _mm256_cvtepi8_epi16(_mm_loadu_si128(p.cast())), |v| i32::from(v as i8));
    dot4_over!(dot4_wide, i16, |p| _mm256_loadu_si256(p.cast()), |v| i32::from(v));

    /// The four lanes of `v` into `out` (its first four entries).
    #[target_feature(enable = "avx2")]
    fn store4(v: __m128i, out: &mut [i32]) {
        let mut four = [0i32; 4];
        // SAFETY: stores into an array of 16 bytes.
        unsafe { _mm_storeu_si128(four.as_mut_ptr().cast(), v) };
        for (o, f) in out.iter_mut().zip(four) {
            *o = f;
        }
    }

    /// [`shared_model::learned::inference::kernels::requantize_channels`], eight channels a
    /// step where every shift of the eight lies in `33..=62` (the blob's shifts all do: the
    /// reference's high-word path), the reference's code elsewhere.
    #[target_feature(enable = "avx2")]
    pub(super) fn requantize_channels(acc: &[i32], bias: I32s<'_>, multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
        let n = out.len().min(acc.len()).min(bias.words().len()).min(multiplier.words().len()).min(shift.words().len());
        let (out, acc, b, m, s) = (&mut out[..n], &acc[..n], &bias.words()[..n], &multiplier.words()[..n], &shift.words()[..n]);
        // ±127, and with ReLU at least 0.
        let (low, high) = (_mm256_set1_epi32(if relu { 0 } else { -127 }), _mm256_set1_epi32(127));
        let (lowest, highest) = (_mm256_set1_epi32(32), _mm256_set1_epi32(63));
        let mut done = 0;
        for ((((o, a), b), m), s) in out.chunks_exact_mut(8).zip(acc.chunks_exact(8)).zip(b.chunks_exact(8)).zip(m.chunks_exact(8)).zip(s.chunks_exact(8)) {
            // SAFETY: loads of 8 values each (the words little-endian, as x86-64 is).
            let (a, b, m, s) = unsafe {
                (
                    _mm256_loadu_si256(a.as_ptr().cast()),
                    _mm256_loadu_si256(b.as_ptr().cast()),
                    _mm256_loadu_si256(m.as_ptr().cast()),
                    _mm256_loadu_si256(s.as_ptr().cast()),
                )
            };
            // The accumulator plus the bias, wrapping.
            let a = _mm256_add_epi32(a, b);
            let in_range = _mm256_and_si256(_mm256_cmpgt_epi32(s, lowest), _mm256_cmpgt_epi32(highest, s));
            if _mm256_movemask_epi8(in_range) != -1 {
                break;
            }
            // The 64-bit products' high words: even lanes from the even products, odd lanes
            // from the odd ones.
            let even = _mm256_srli_epi64::<32>(_mm256_mul_epi32(a, m));
            let odd = _mm256_mul_epi32(_mm256_srli_epi64::<32>(a), _mm256_srli_epi64::<32>(m));
            let high_words = _mm256_blend_epi32::<0b1010_1010>(even, odd);
            // ((high >> (shift − 33)) + 1) >> 1, clamped.
            let shifted = _mm256_srav_epi32(high_words, _mm256_sub_epi32(s, _mm256_set1_epi32(33)));
            let rounded = _mm256_srai_epi32::<1>(_mm256_add_epi32(shifted, _mm256_set1_epi32(1)));
            let clamped = _mm256_min_epi32(_mm256_max_epi32(rounded, low), high);
            let halves = _mm_packs_epi32(_mm256_castsi256_si128(clamped), _mm256_extracti128_si256::<1>(clamped));
            let mut eight = [0i16; 8];
            // SAFETY: stores into an array of 16 bytes.
            unsafe { _mm_storeu_si128(eight.as_mut_ptr().cast(), halves) };
            o.copy_from_slice(&eight);
            done += 8;
        }
        super::requantize_channels(&acc[done..], bias.skip(done), multiplier.skip(done), shift.skip(done), relu, &mut out[done..]);
    }

    /// [`super::attention_values_reference`] on AVX2: per group of four dims, one 16-value load
    /// of four dims' four tokens against the four weights (`VPMADDWD`, pairs of products
    /// wrapping as the reference's sums do), the two halves of each dim added at the end, the
    /// tokens past the last whole four in scalar code; the reference where the sums are not
    /// whole groups of four or the values do not hold them.
    #[target_feature(enable = "avx2")]
    pub(super) fn attention_values(values: &[i16], weights: &[i16], sums: &mut [i32]) {
        let weights = weights.get(..WINDOW).unwrap_or(weights);
        if !sums.len().is_multiple_of(4) || values.len() < sums.len() * WINDOW {
            super::attention_values_reference(values, weights, sums);
            return;
        }
        let whole = weights.len() / 4 * 4;
        for (g, four) in sums.chunks_exact_mut(4).enumerate() {
            let mut acc = _mm256_setzero_si256();
            for (q, w) in weights.chunks_exact(4).enumerate() {
                let start = g * 4 * WINDOW + 16 * q;
                let block = &values[start..start + 16];
                let w = u64::from(w[0] as u16) | u64::from(w[1] as u16) << 16 | u64::from(w[2] as u16) << 32 | u64::from(w[3] as u16) << 48;
                // SAFETY: loads the 16 values of `block`.
                let v = unsafe { _mm256_loadu_si256(block.as_ptr().cast()) };
                acc = _mm256_add_epi32(acc, _mm256_madd_epi16(v, _mm256_set1_epi64x(w as i64)));
            }
            let mut lanes = [0i32; 8];
            // SAFETY: stores into an array of 32 bytes.
            unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), acc) };
            for (d, s) in four.iter_mut().enumerate() {
                let dim = 4 * g + d;
                let tail =
                    weights.iter().enumerate().skip(whole).fold(0i32, |a, (t, w)| a.wrapping_add(i32::from(*w) * i32::from(values[value_index(dim, t)])));
                *s = lanes[2 * d].wrapping_add(lanes[2 * d + 1]).wrapping_add(tail);
            }
        }
    }

    /// [`shared_model::learned::inference::kernels::q15_product`] in each lane.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn q15(a: __m256i, b: __m256i) -> __m256i {
        _mm256_srli_epi32::<15>(_mm256_add_epi32(_mm256_mullo_epi32(a, b), _mm256_set1_epi32(1 << 14)))
    }

    /// [`shared_model::learned::inference::kernels::attention_weights`], eight lanes a step:
    /// the near and far tables by gathers, the far product rounded as the reference does (its
    /// values exactly: every product fits a lane), a distance past the far table (as
    /// unsigned: of 2³¹ or more too) weighing 0.
    #[target_feature(enable = "avx2")]
    pub(super) fn attention_weights(products: &[i32], max: i32, table: &ExpTable, out: &mut [i16]) -> u32 {
        let (near, far) = table.tables();
        let n = products.len().min(out.len());
        let (products, out) = (&products[..n], &mut out[..n]);
        let max_lanes = _mm256_set1_epi32(max);
        let (near_mask, low_half) = (_mm256_set1_epi32(EXP_NEAR as i32 - 1), _mm256_set1_epi32(0xFFFF));
        let far_len = _mm256_set1_epi32(EXP_FAR as i32);
        let mut sums = _mm256_setzero_si256();
        let mut p_chunks = products.chunks_exact(8);
        let mut w_chunks = out.chunks_exact_mut(8);
        for (p, w) in (&mut p_chunks).zip(&mut w_chunks) {
            // SAFETY: loads from a chunk of 8 values.
            let d = _mm256_sub_epi32(max_lanes, unsafe { _mm256_loadu_si256(p.as_ptr().cast()) });
            // d / 8192 as unsigned (a logical shift): below 2¹⁹, so a signed comparison holds.
            let far_index = _mm256_srli_epi32::<13>(d);
            let in_tables = _mm256_cmpgt_epi32(far_len, far_index);
            // SAFETY: gathers words at halfword indices masked below 8192 from the near
            // table, whose two entries past them keep every word inside (its low half is the
            // entry), and where `in_tables` below 64 from the 64-entry far table (the other
            // lanes masked, their indices cleared to 0).
            let (near_weights, r) = unsafe {
                (
                    _mm256_and_si256(_mm256_i32gather_epi32::<2>(near.as_ptr().cast(), _mm256_and_si256(d, near_mask)), low_half),
                    _mm256_mask_i32gather_epi32::<4>(_mm256_setzero_si256(), far.as_ptr().cast(), _mm256_and_si256(far_index, in_tables), in_tables),
                )
            };
            // The far factor is one below 8192, where the reference skips it: the same value.
            let weights = q15(r, near_weights);
            sums = _mm256_add_epi32(sums, weights);
            // Every weight within 0..=32767: the saturating pack is the narrowing.
            let packed = _mm_packs_epi32(_mm256_castsi256_si128(weights), _mm256_extracti128_si256::<1>(weights));
            let mut eight = [0i16; 8];
            // SAFETY: stores into an array of 16 bytes.
            unsafe { _mm_storeu_si128(eight.as_mut_ptr().cast(), packed) };
            w.copy_from_slice(&eight);
        }
        let mut lanes = [0u32; 8];
        // SAFETY: stores into an array of 32 bytes.
        unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), sums) };
        lanes.iter().sum::<u32>() + super::attention_weights(p_chunks.remainder(), max, table, w_chunks.into_remainder())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use shared_model::learned::window::WINDOW;

    fn equal_to_reference(rows: &[u8], stride: usize, x: &[i16], count: usize) -> Result<(), TestCaseError> {
        let (mut fast, mut reference) = (vec![7i32; count], vec![-7i32; count]);
        HostKernels::dot_rows(rows, stride, x, &mut fast);
        dot_rows_reference(rows, stride, x, &mut reference);
        prop_assert_eq!(&fast, &reference, "stride {} length {} rows {}", stride, x.len(), count);
        Ok(())
    }

    fn wide_equal_to_reference(rows: &[i16], stride: usize, x: &[i16], count: usize) -> Result<(), TestCaseError> {
        let (mut fast, mut reference) = (vec![7i32; count], vec![-7i32; count]);
        HostKernels::dot_rows_wide(rows, stride, x, &mut fast);
        dot_rows_wide_reference(rows, stride, x, &mut reference);
        prop_assert_eq!(&fast, &reference, "stride {} length {} rows {}", stride, x.len(), count);
        let max = HostKernels::dot_rows_wide_max(rows, stride, x, &mut fast);
        prop_assert_eq!(max, reference.iter().copied().max().unwrap_or(i32::MIN));
        Ok(())
    }

    proptest! {
        /// Any bytes, strides, lengths and row counts (rows running past the bytes, strides
        /// below the length, the 8-wide rows of the attention scores).
        #[test]
        fn equals_the_reference_on_any_input(
            rows in proptest::collection::vec(any::<u8>(), 0..1200),
            stride in 0usize..140,
            x in proptest::collection::vec(any::<i16>(), 0..140),
            count in 0usize..110,
        ) {
            equal_to_reference(&rows, stride, &x, count)?;
            equal_to_reference(&rows, 8, x.get(..8).unwrap_or(&x), count)?;
        }

        /// The attention's int16 rows the same way (the keys' rows of 8 at stride 8, the
        /// values' at the window's stride), extremes as likely as any value.
        #[test]
        fn wide_rows_equal_the_reference_on_any_input(
            rows in proptest::collection::vec(prop_oneof![1 => Just(i16::MIN), 1 => Just(i16::MAX), 6 => any::<i16>()], 0..1200),
            stride in prop_oneof![1 => Just(8usize), 1 => Just(100usize), 2 => 0usize..140],
            x in proptest::collection::vec(prop_oneof![1 => Just(i16::MIN), 6 => any::<i16>()], 0..140),
            count in 0usize..110,
        ) {
            wide_equal_to_reference(&rows, stride, &x, count)?;
            wide_equal_to_reference(&rows, 8, x.get(..8).unwrap_or(&x), count)?;
        }
    }

    fn weights_equal_to_reference(products: &[i32], max: i32, factor: f32, out_len: usize) -> Result<(), TestCaseError> {
        let table = ExpTable::new(factor);
        let (mut out, mut out_ref) = (vec![3i16; out_len], vec![-3i16; out_len]);
        let sum = HostKernels::attention_weights(products, max, &table, &mut out);
        let sum_ref = attention_weights(products, max, &table, &mut out_ref);
        prop_assert_eq!(sum, sum_ref);
        prop_assert_eq!(&out[..out_len.min(products.len())], &out_ref[..out_len.min(products.len())]);
        prop_assert!(out[out_len.min(products.len())..].iter().all(|w| *w == 3), "past the products: untouched");
        Ok(())
    }

    proptest! {
        /// The attention's weights on scores spread from tiny distances to far past the
        /// tables (factors from 10⁻⁶, where every distance lies in the near tables, to 1,
        /// where most lie past the far one), with the row's maximum or any other value as
        /// the maximum (distances of 2³¹ or more), and buffers of any length.
        #[test]
        fn weights_equal_the_reference_on_any_input(
            products in proptest::collection::vec(-300_000i32..300_000, 0..110),
            factor_exponent in -6.0f32..0.0,
            other_max in any::<i32>(),
            take_other_max in any::<bool>(),
            out_len in 0usize..120,
        ) {
            let max = if take_other_max { other_max } else { products.iter().copied().max().unwrap_or(0) };
            let factor = 10f32.powf(factor_exponent);
            weights_equal_to_reference(&products, max, factor, out_len)?;
            weights_equal_to_reference(&products, max, factor, products.len())?;
        }
    }

    proptest! {
        /// A head's weighted sums over values in their interleaved layout, any values and
        /// weights (extremes as likely as any), any number of weights (past the window too)
        /// and of sums, values shorter than the sums need.
        #[test]
        fn attention_values_equal_the_reference_on_any_input(
            values in proptest::collection::vec(prop_oneof![1 => Just(i16::MIN), 1 => Just(i16::MAX), 6 => any::<i16>()], 0..900),
            weights in proptest::collection::vec(prop_oneof![1 => Just(i16::MIN), 1 => Just(32767i16), 6 => any::<i16>()], 0..110),
            count in 0usize..10,
        ) {
            let (mut fast, mut reference) = (vec![7i32; count], vec![-7i32; count]);
            HostKernels::attention_values(&values, &weights, &mut fast);
            attention_values_reference(&values, &weights, &mut reference);
            prop_assert_eq!(fast, reference);
        }
    }

    /// The network's own shape (a head's 8 dims of a full window, and windows of 97 and 3
    /// tokens), pseudo-random values and weights.
    #[test]
    fn attention_values_equal_the_reference_on_a_head() {
        let mut state = 0x9E37_79B9_u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as i16
        };
        let values: Vec<i16> = (0..8 * WINDOW).map(|_| next()).collect();
        let weights: Vec<i16> = (0..WINDOW).map(|_| next() & 0x7FFF).collect();
        for len in [WINDOW, 97, 3] {
            let (mut fast, mut reference) = ([7i32; 8], [-7i32; 8]);
            HostKernels::attention_values(&values, &weights[..len], &mut fast);
            attention_values_reference(&values, &weights[..len], &mut reference);
            assert_eq!(fast, reference, "{len} tokens");
        }
    }

    fn words(v: &[i32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    proptest! {
        /// Requantization of any accumulators, multipliers and shifts (the blob's range
        /// 33..=62 mostly, every other path of the reference too), with and without ReLU, the
        /// four lengths unequal.
        #[test]
        fn requantization_equals_the_reference_on_any_input(
            acc in proptest::collection::vec(any::<i32>(), 0..300),
            bias in proptest::collection::vec(any::<i32>(), 0..300),
            multiplier in proptest::collection::vec(any::<i32>(), 0..300),
            shift in proptest::collection::vec(prop_oneof![8 => 33i32..=62, 1 => -5i32..80], 0..300),
            relu in any::<bool>(),
            out_len in 0usize..300,
        ) {
            let (b, m, s) = (words(&bias), words(&multiplier), words(&shift));
            let (mut fast, mut reference) = (vec![5i16; out_len], vec![5i16; out_len]);
            HostKernels::requantize_channels(&acc, I32s::new(&b), I32s::new(&m), I32s::new(&s), relu, &mut fast);
            requantize_channels(&acc, I32s::new(&b), I32s::new(&m), I32s::new(&s), relu, &mut reference);
            prop_assert_eq!(fast, reference);
        }
    }

    /// Distances at the tables' edges (8191 and 8192, the last far entry and past it) and of
    /// 2³¹ or more; a factor that is not a number (no weights).
    #[test]
    fn weights_equal_the_reference_at_the_edges() {
        let edges = [0, -8191, -8192, -8193, -(63 * 8192), -(64 * 8192) + 1, -(64 * 8192), i32::MIN, 1, 5, -7, 100];
        weights_equal_to_reference(&edges, 0, 1e-5, edges.len()).unwrap();
        weights_equal_to_reference(&edges, i32::MAX, 1e-5, edges.len()).unwrap();
        weights_equal_to_reference(&edges, 0, f32::NAN, edges.len()).unwrap();
    }

    /// The network's own shapes at the extremes: every weight −128 or 127 times ±32767 and
    /// −32768 values, 8-wide score rows, 100-wide value rows, 32- and 128-wide linears.
    #[test]
    fn equals_the_reference_at_the_extremes() {
        for (n, stride, count) in [(8, 8, 100), (8, 8, 97), (100, 100, 8), (37, 100, 8), (32, 32, 128), (128, 128, 32)] {
            for (w, v) in [(0x80u8, i16::MIN), (0x7F, i16::MAX), (0x80, i16::MAX), (0x7F, i16::MIN)] {
                let rows = vec![w; stride * count];
                equal_to_reference(&rows, stride, &vec![v; n], count).unwrap();
            }
        }
    }
}
