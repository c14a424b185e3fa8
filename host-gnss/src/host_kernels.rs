//! The host's kernels for the integer network ([`IntKernels`]): x86-64's AVX2 when the CPU
//! has it (asked at each call; the answer is cached), the reference kernels otherwise.
//!
//! Contract: [`HostKernels`] returns the reference kernels' values for every input, bit for
//! bit. The dot products: integer sums wrap the same in any order, and `VPMADDWD`'s sum of
//! two 16-bit products wraps as the reference's sum does (it can overflow only for two
//! products of −32768 · −32768, which the attention's int16 rows may hold). The softmax: its
//! exponentials, partial sums (one per vector lane, the reference's [`SUM_LANES`](shared_model::learned::inference::kernels::SUM_LANES)) and
//! quantization are the reference's f32 operations lane by lane (IEEE-754 arithmetic is the
//! same in a vector lane), and every lane the vector path cannot take exactly (past the
//! exponential's tables, out of the conversion's range) takes the reference's scalar
//! code. The property tests below check this equality; the firmware has its own dot kernel
//! (`firmware/src/dsp.rs`) under the same contract.

use shared_model::learned::inference::blob::I32s;
use shared_model::learned::inference::kernels::{dot_rows_reference, dot_rows_wide_reference, requantize_channels, softmax_quantized, ExpTable, IntKernels};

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

    fn softmax_quantized(products: &[i32], max: i32, table: &ExpTable, one: f32, work: &mut [f32], out: &mut [i16]) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::softmax_quantized(products, max, table, one, work, out) };
            return;
        }
        softmax_quantized(products, max, table, one, work, out);
    }

    fn requantize_channels(acc: &[i32], multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { avx2::requantize_channels(acc, multiplier, shift, relu, out) };
            return;
        }
        requantize_channels(acc, multiplier, shift, relu, out);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use shared_model::learned::inference::blob::I32s;
    use shared_model::learned::inference::kernels::{lane_sum, ExpTable, EXP_COARSE, EXP_FINE, SUM_LANES};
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
    pub(super) fn requantize_channels(acc: &[i32], multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
        let n = out.len().min(acc.len()).min(multiplier.words().len()).min(shift.words().len());
        let (out, acc, m, s) = (&mut out[..n], &acc[..n], &multiplier.words()[..n], &shift.words()[..n]);
        // ±127, and with ReLU at least 0.
        let (low, high) = (_mm256_set1_epi32(if relu { 0 } else { -127 }), _mm256_set1_epi32(127));
        let (lowest, highest) = (_mm256_set1_epi32(32), _mm256_set1_epi32(63));
        let mut done = 0;
        for (((o, a), m), s) in out.chunks_exact_mut(8).zip(acc.chunks_exact(8)).zip(m.chunks_exact(8)).zip(s.chunks_exact(8)) {
            // SAFETY: loads of 8 values each (the words little-endian, as x86-64 is).
            let (a, m, s) = unsafe { (_mm256_loadu_si256(a.as_ptr().cast()), _mm256_loadu_si256(m.as_ptr().cast()), _mm256_loadu_si256(s.as_ptr().cast())) };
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
        super::requantize_channels(&acc[done..], I32s::new(m[done..].as_flattened()), I32s::new(s[done..].as_flattened()), relu, &mut out[done..]);
    }

    /// [`shared_model::learned::inference::kernels::exp_nonpositive`] in each lane: the same
    /// f32 operations in the same order.
    #[target_feature(enable = "avx2")]
    fn exp_nonpositive(x: __m256) -> __m256 {
        // NaN or at most −87: 0 (an ordered comparison, false for NaN).
        let kept = _mm256_cmp_ps::<_CMP_GT_OQ>(x, _mm256_set1_ps(-87.0));
        let t = _mm256_mul_ps(_mm256_min_ps(x, _mm256_setzero_ps()), _mm256_set1_ps(core::f32::consts::LOG2_E));
        let truncated = _mm256_cvttps_epi32(t);
        // k = ⌊t⌋: one less where the truncation rounded up (the comparison's mask is −1).
        let k = _mm256_add_epi32(truncated, _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(_mm256_cvtepi32_ps(truncated), t)));
        let y = _mm256_mul_ps(_mm256_sub_ps(t, _mm256_cvtepi32_ps(k)), _mm256_set1_ps(core::f32::consts::LN_2));
        let coefficients = [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0];
        let series = coefficients.iter().fold(_mm256_set1_ps(1.0 / 5040.0), |a, c| _mm256_add_ps(_mm256_set1_ps(*c), _mm256_mul_ps(y, a)));
        let power = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(k, _mm256_set1_epi32(127))));
        _mm256_and_ps(_mm256_mul_ps(series, power), kept)
    }

    /// [`shared_model::learned::inference::kernels::softmax_quantized`], eight lanes a step
    /// (see the module's contract).
    #[target_feature(enable = "avx2")]
    pub(super) fn softmax_quantized(products: &[i32], max: i32, table: &ExpTable, one: f32, work: &mut [f32], out: &mut [i16]) {
        let (factor, fine, coarse) = table.tables();
        let n = products.len().min(work.len());
        let (products, exponentials) = (products.get(..n).unwrap_or(&[]), work.get_mut(..n).unwrap_or(&mut []));
        let max_lanes = _mm256_set1_epi32(max);
        let (fine_mask, coarse_len) = (_mm256_set1_epi32(EXP_FINE as i32 - 1), _mm256_set1_epi32(EXP_COARSE as i32));
        let mut p_chunks = products.chunks_exact(8);
        let mut e_chunks = exponentials.chunks_exact_mut(8);
        // Lane k holds partial sum k (SUM_LANES = 8).
        let mut partial_lanes = _mm256_setzero_ps();
        for (p, e) in (&mut p_chunks).zip(&mut e_chunks) {
            // SAFETY: loads from a chunk of 8 values.
            let d = _mm256_sub_epi32(max_lanes, unsafe { _mm256_loadu_si256(p.as_ptr().cast()) });
            // d / 64 as unsigned (a logical shift): below 2²⁶, so a signed comparison holds.
            let coarse_index = _mm256_srli_epi32::<6>(d);
            let in_tables = _mm256_cmpgt_epi32(coarse_len, coarse_index);
            // SAFETY: gathers at indices below 64 from the 64-entry fine table, and where
            // `in_tables` below 128 from the 128-entry coarse table (the others masked and
            // clamped to 0).
            let (f, c) = unsafe {
                (
                    _mm256_i32gather_ps::<4>(fine.as_ptr(), _mm256_and_si256(d, fine_mask)),
                    _mm256_mask_i32gather_ps::<4>(
                        _mm256_setzero_ps(),
                        coarse.as_ptr(),
                        _mm256_and_si256(coarse_index, in_tables),
                        _mm256_castsi256_ps(in_tables),
                    ),
                )
            };
            let mut e_lanes = _mm256_mul_ps(c, f);
            if _mm256_movemask_ps(_mm256_castsi256_ps(in_tables)) != 0xFF {
                // Past the coarse table: `exp_nonpositive(−(d as f32) · factor)` in the lanes.
                let past = exp_nonpositive(_mm256_mul_ps(_mm256_xor_ps(_mm256_cvtepi32_ps(d), _mm256_set1_ps(-0.0)), _mm256_set1_ps(factor)));
                e_lanes = _mm256_blendv_ps(past, e_lanes, _mm256_castsi256_ps(in_tables));
            }
            let mut lanes = [0f32; 8];
            // SAFETY: stores into an array of 32 bytes.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), e_lanes) };
            // Distances of 2³¹ or more (negative as i32, where the signed conversion differs):
            // the reference's own code.
            if _mm256_movemask_ps(_mm256_castsi256_ps(d)) != 0 {
                for (lane, q) in lanes.iter_mut().zip(p) {
                    let d = max.wrapping_sub(*q) as u32;
                    if d >= 1 << 31 {
                        *lane = table.exp(d);
                    }
                }
            }
            e.copy_from_slice(&lanes);
            // SAFETY: loads from an array of 8 values.
            partial_lanes = _mm256_add_ps(partial_lanes, unsafe { _mm256_loadu_ps(lanes.as_ptr()) });
        }
        let mut partial = [0f32; SUM_LANES];
        // SAFETY: stores into an array of 32 bytes.
        unsafe { _mm256_storeu_ps(partial.as_mut_ptr(), partial_lanes) };
        for ((s, e), p) in partial.iter_mut().zip(e_chunks.into_remainder()).zip(p_chunks.remainder()) {
            *e = table.exp(max.wrapping_sub(*p) as u32);
            *s += *e;
        }
        let scale = one / lane_sum(&partial);
        let quantize = |e: &f32| (e * scale + 0.5) as i32 as i16;
        let count = out.len().min(work.len());
        let (out, work) = (out.get_mut(..count).unwrap_or(&mut []), work.get(..count).unwrap_or(&[]));
        let (scale_lanes, half) = (_mm256_set1_ps(scale), _mm256_set1_ps(0.5));
        let (low, high) = (_mm256_set1_ps(-32768.0), _mm256_set1_ps(32768.0));
        let mut q_chunks = out.chunks_exact_mut(8);
        let mut w_chunks = work.chunks_exact(8);
        for (q, e) in (&mut q_chunks).zip(&mut w_chunks) {
            // SAFETY: loads from a chunk of 8 values.
            let v = _mm256_add_ps(_mm256_mul_ps(unsafe { _mm256_loadu_ps(e.as_ptr()) }, scale_lanes), half);
            // Ordered comparisons: NaN is out of range.
            let in_range = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(v, low), _mm256_cmp_ps::<_CMP_LT_OQ>(v, high));
            if _mm256_movemask_ps(in_range) != 0xFF {
                for (qi, ei) in q.iter_mut().zip(e) {
                    *qi = quantize(ei);
                }
                continue;
            }
            // Truncation toward zero, as `as i32`; every lane within int16 (so the saturating
            // pack is the narrowing).
            let t = _mm256_cvttps_epi32(v);
            let packed = _mm_packs_epi32(_mm256_castsi256_si128(t), _mm256_extracti128_si256::<1>(t));
            let mut eight = [0i16; 8];
            // SAFETY: stores into an array of 16 bytes.
            unsafe { _mm_storeu_si128(eight.as_mut_ptr().cast(), packed) };
            q.copy_from_slice(&eight);
        }
        for (qi, ei) in q_chunks.into_remainder().iter_mut().zip(w_chunks.remainder()) {
            *qi = quantize(ei);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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

    fn softmax_equal_to_reference(products: &[i32], max: i32, factor: f32, work_len: usize, out_len: usize) -> Result<(), TestCaseError> {
        let table = ExpTable::new(factor);
        let (mut work, mut out) = (vec![0.25f32; work_len], vec![3i16; out_len]);
        let (mut work_ref, mut out_ref) = (work.clone(), out.clone());
        HostKernels::softmax_quantized(products, max, &table, 32767.0, &mut work, &mut out);
        softmax_quantized(products, max, &table, 32767.0, &mut work_ref, &mut out_ref);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(&work), bits(&work_ref));
        prop_assert_eq!(out, out_ref);
        Ok(())
    }

    proptest! {
        /// The softmax on scores spread from tiny to far past the tables (factors from 10⁻⁶,
        /// where every distance lies in them, to 1, where most lie past them), with the row's
        /// maximum or any other value as the maximum, and buffers of any length.
        #[test]
        fn softmax_equals_the_reference_on_any_input(
            products in proptest::collection::vec(-300_000i32..300_000, 0..110),
            factor_exponent in -6.0f32..0.0,
            other_max in any::<i32>(),
            take_other_max in any::<bool>(),
            work_len in 0usize..120,
            out_len in 0usize..120,
        ) {
            let max = if take_other_max { other_max } else { products.iter().copied().max().unwrap_or(0) };
            let factor = 10f32.powf(factor_exponent);
            softmax_equal_to_reference(&products, max, factor, work_len, out_len)?;
            softmax_equal_to_reference(&products, max, factor, products.len(), products.len())?;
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
            multiplier in proptest::collection::vec(any::<i32>(), 0..300),
            shift in proptest::collection::vec(prop_oneof![8 => 33i32..=62, 1 => -5i32..80], 0..300),
            relu in any::<bool>(),
            out_len in 0usize..300,
        ) {
            let (m, s) = (words(&multiplier), words(&shift));
            let (mut fast, mut reference) = (vec![5i16; out_len], vec![5i16; out_len]);
            HostKernels::requantize_channels(&acc, I32s::new(&m), I32s::new(&s), relu, &mut fast);
            requantize_channels(&acc, I32s::new(&m), I32s::new(&s), relu, &mut reference);
            prop_assert_eq!(fast, reference);
        }
    }

    /// Quantized values past int16 (stale work entries beyond the products, far above a
    /// small sum), and a sum of 0 (every exponential past the tables' range).
    #[test]
    fn softmax_equals_the_reference_past_the_int16_range() {
        softmax_equal_to_reference(&[0, 5], 1000, 0.01, 16, 16).unwrap();
        softmax_equal_to_reference(&[0; 9], i32::MAX, 1.0, 9, 9).unwrap();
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
