//! The dot kernel on the Cortex-M4's DSP instructions. The int16 vector is packed once per
//! call into halfword pairs `(x₀, x₂)` and `(x₁, x₃)` per group of four; each 32-bit load of
//! four int8 row bytes is split into the matching sign-extended pairs (`SXTB16`, and
//! `SXTB16 …, ROR #8` for the odd bytes) and multiply-accumulated two at a time (`SMLAD`).
//! The attention's keys, kept as int16, load as halfword pairs directly (`LDM`, no
//! unpacking); the linears' weights, widened to int16 in flash and interleaved in groups of
//! four rows, load 16 values of a group with two `LDM`s, and so do the attention's values,
//! kept in the same layout. The linears requantize (`SMULL`, `SSAT`) or dequantize
//! (`VCVT`, `VMUL`) each group's accumulators in the same pass; the attention's weights take
//! one near-table load a weight (the far table's product past 8192) after the near table's
//! fill (`SMMULR`). The head's f32 linears run on `VMLA.F32`, the LayerNorm's root on
//! `VSQRT.F32`, the activations' quantization on `VDIV` and `VCVT`.
//! SMLAD's sum wraps like the reference kernels', so the results equal
//! [`shared_model::learned::inference::kernels::dot_rows_reference`] and
//! [`shared_model::learned::inference::kernels::dot_rows_wide_reference`] for every input, and
//! the requantization equals the reference's integer arithmetic;
//! [`self_test`] checks that on the MCU itself at every boot.

use crate::model;
use shared_model::learned::inference::blob::{Blob, F32s, I32s, LinearF32, LinearI8, INT8_LINEARS};
use shared_model::learned::inference::kernels::{
    attention_values_reference, attention_weights, dot_reference, dot_rows_reference, dot_rows_wide_reference, linear, near_weight, near_weights,
    products_dequantized, products_requantized, quantize_row, requantize_channels, Accumulators, ExpTable, IntKernels, NearFactors, ReferenceKernels,
    EXP_COARSE, EXP_FINE, EXP_NEAR, HEAD_VALUES, NEAR_ENTRIES,
};
use shared_model::learned::inference::HEAD_DIM;
use shared_model::learned::window::WINDOW;

/// The DSP kernel.
#[derive(Clone, Copy, Debug, Default)]
pub struct DspDot;

/// Longest vector packed (the network's widest: the feed-forward hidden width); longer ones
/// go to the reference kernel.
const MAX_LEN: usize = 128;

/// A loop over `{n}` ≥ 1 turns of `$body` (instructions without the local labels 8 and 9),
/// two a turn: an odd count starts with one.
macro_rules! odd_then_pairs {
    ($body:expr) => {
        concat!("tst {n}, #1\n", "beq 8f\n", $body, "\nsubs {n}, {n}, #1\n", "beq 9f\n", "8:\n", $body, "\n", $body, "\nsubs {n}, {n}, #2\n", "bne 8b\n", "9:",)
    };
}

/// `acc + Σ w_k·x_k` over four int8 lanes of `w` and the packed pairs `(x₀, x₂)`, `(x₁, x₃)`.
#[inline(always)]
fn smlad4(acc: i32, w: u32, even: u32, odd: u32) -> i32 {
    let out: i32;
    // SAFETY: register-only arithmetic (no memory, no stack, flags untouched: SMLAD only
    // sets the sticky Q flag, which nothing here reads).
    unsafe {
        core::arch::asm!(
            "sxtb16 {we}, {w}",
            "sxtb16 {wo}, {w}, ror #8",
            "smlad {acc}, {we}, {xe}, {acc}",
            "smlad {acc}, {wo}, {xo}, {acc}",
            w = in(reg) w,
            xe = in(reg) even,
            xo = in(reg) odd,
            we = out(reg) _,
            wo = out(reg) _,
            acc = inout(reg) acc => out,
            options(pure, nomem, nostack),
        );
    }
    out
}

/// The halfword pairs `(x₀, x₂)` and `(x₁, x₃)` of four int16 values.
#[inline(always)]
fn pairs_of(group: [i16; 4]) -> (u32, u32) {
    let [x0, x1, x2, x3] = group.map(|v| u32::from(v as u16));
    (x0 | (x2 << 16), x1 | (x3 << 16))
}

/// The pairs of `x` for the lanes of `G` groups of four: the whole groups of `x`, then its
/// last partial group zero-padded; the groups past `x` stay zero.
fn pack<const G: usize>(x: &[i16]) -> [(u32, u32); G] {
    let mut packed = [(0, 0); G];
    let (groups, tail) = x.as_chunks::<4>();
    for (p, g) in packed.iter_mut().zip(groups) {
        *p = pairs_of(*g);
    }
    if let (Some(p), false) = (packed.get_mut(groups.len()), tail.is_empty()) {
        let mut last = [0i16; 4];
        for (l, v) in last.iter_mut().zip(tail) {
            *l = *v;
        }
        *p = pairs_of(last);
    }
    packed
}

/// Σ over the groups of `row` (four bytes each) times `packed`.
#[inline(always)]
fn dot_packed(row: &[u8], packed: &[(u32, u32)]) -> i32 {
    let mut acc = 0i32;
    for (w, (even, odd)) in row.chunks_exact(4).zip(packed) {
        if let [a, b, c, d] = *w {
            acc = smlad4(acc, u32::from_le_bytes([a, b, c, d]), *even, *odd);
        }
    }
    acc
}

/// One group of [`dot2_packed`]'s loop: the next pair of `packed` and four bytes of each row,
/// sign-extended and multiply-accumulated into both sums.
macro_rules! two_row_group {
    () => {
        concat!(
            "ldrd {xe}, {xo}, [{p}], #8\n",
            "ldr {wa}, [{ra}], #4\n",
            "ldr {wb}, [{rb}], #4\n",
            "sxtb16 {t}, {wa}\n",
            "sxtb16 {wa}, {wa}, ror #8\n",
            "smlad {aa}, {t}, {xe}, {aa}\n",
            "smlad {aa}, {wa}, {xo}, {aa}\n",
            "sxtb16 {t}, {wb}\n",
            "sxtb16 {wb}, {wb}, ror #8\n",
            "smlad {ab}, {t}, {xe}, {ab}\n",
            "smlad {ab}, {wb}, {xo}, {ab}",
        )
    };
}

/// [`dot_packed`] of two rows at once (each pair of `packed` loaded once for both): the
/// groups that lie whole in both rows.
#[inline(always)]
fn dot2_packed(a: &[u8], b: &[u8], packed: &[(u32, u32)]) -> (i32, i32) {
    let groups = packed.len().min(a.len() / 4).min(b.len() / 4);
    let (mut acc_a, mut acc_b) = (0i32, 0i32);
    if groups == 0 {
        return (0, 0);
    }
    // Two groups per turn of the loop (one loop test per 16 multiply-accumulates); an odd
    // count starts with one group.
    // SAFETY: the loop reads `groups` (> 0) pairs of `packed` (8-byte elements of a u32
    // array, so word-aligned as LDRD needs) and `groups` words of each row (LDR takes
    // unaligned addresses on the Cortex-M4), all inside the slices; it writes registers only.
    unsafe {
        core::arch::asm!(
            odd_then_pairs!(two_row_group!()),
            p = inout(reg) packed.as_ptr() => _,
            ra = inout(reg) a.as_ptr() => _,
            rb = inout(reg) b.as_ptr() => _,
            n = inout(reg) groups => _,
            xe = out(reg) _,
            xo = out(reg) _,
            wa = out(reg) _,
            wb = out(reg) _,
            t = out(reg) _,
            aa = inout(reg) acc_a,
            ab = inout(reg) acc_b,
            options(readonly, nostack),
        );
    }
    (acc_a, acc_b)
}

/// How many rows of `n ≥ 1` bytes at `stride ≥ n` lie whole in `len` bytes.
fn whole_rows(len: usize, stride: usize, n: usize) -> usize {
    if n == 0 || len < n {
        0
    } else {
        (len - n) / stride.max(1) + 1
    }
}

/// Zeroes the outputs of the rows not whole in the input: none in the network's own calls, so
/// the empty case is tested first and calls no `memset` (61 000 calls an epoch did).
fn zero(rest: &mut [i32]) {
    if !rest.is_empty() {
        rest.fill(0);
    }
}

/// The products of the last `x.len() % 4` elements of `row` and `x`.
fn dot_tail(row: &[u8], x: &[i16]) -> i32 {
    let start = x.len() / 4 * 4;
    dot_reference(row.get(start..).unwrap_or(&[]), x.get(start..).unwrap_or(&[]))
}

/// Rows of `x.len()` bytes at `stride`: the packed groups of two rows at a time in
/// [`dot2_packed`] (of a last odd row in [`dot_packed`]), then [`dot_tail`] when the length
/// is not a multiple of four; 0 for rows not whole in `rows`.
fn dot_rows_packed(rows: &[u8], stride: usize, x: &[i16], packed: &[(u32, u32)], out: &mut [i32]) {
    let n = x.len();
    let count = whole_rows(rows.len(), stride, n).min(out.len());
    let (done, rest) = out.split_at_mut(count);
    zero(rest);
    let row = |r: usize| rows.get(r * stride..r * stride + n).unwrap_or(&[]);
    let mut pairs = done.chunks_exact_mut(2);
    for (i, pair) in pairs.by_ref().enumerate() {
        if let [oa, ob] = pair {
            let (a, b) = (row(2 * i), row(2 * i + 1));
            (*oa, *ob) = dot2_packed(a, b, packed);
            if !n.is_multiple_of(4) {
                *oa = oa.wrapping_add(dot_tail(a, x));
                *ob = ob.wrapping_add(dot_tail(b, x));
            }
        }
    }
    if let [last] = pairs.into_remainder() {
        let a = row(count - 1);
        *last = dot_packed(a, packed).wrapping_add(dot_tail(a, x));
    }
}

/// `wide` as int16 (little-endian, as this target is); `None` unless word-aligned.
fn as_i16(wide: &[u8]) -> Option<&[i16]> {
    if !(wide.as_ptr() as usize).is_multiple_of(4) {
        return None;
    }
    // SAFETY: an aligned pointer (checked above) to the `len / 2` whole int16 inside `wide`
    // (every bit pattern is an int16), borrowed read-only for `wide`'s lifetime.
    Some(unsafe { core::slice::from_raw_parts(wide.as_ptr().cast::<i16>(), wide.len() / 2) })
}

/// `out[r] = Σ wide_r · x` over the int16 rows of `wide` (laid out as `firmware/build.rs`'s
/// `interleaved` writes them, `x.len()` values each, one of the network's widths; `wide` and
/// `x` word-aligned); `false` (nothing written) otherwise.
fn dot_rows_widened_weights(wide: &[u8], x: &[i16], out: &mut [i32]) -> bool {
    let (Some(rows), true) = (as_i16(wide), (x.as_ptr() as usize).is_multiple_of(4)) else { return false };
    match x.len() {
        32 => dot_rows_interleaved::<32>(rows, x, out),
        128 => dot_rows_interleaved::<128>(rows, x, out),
        _ => false,
    }
}

/// `out[r] = Σ row_r · x` over int16 rows of `x.len() = S` values, in groups of four rows
/// interleaved four values at a time (`firmware/build.rs`'s `interleaved`; the last
/// `rows % 4` rows after the groups, row by row; `rows` and `x` word-aligned): each group in
/// one pass, its `S / 4` steps unrolled, each step one `LDRD` of `x` and two `LDM`s of the
/// group's 16 values; 0 for rows not whole in `rows`. `false` (nothing written) unless `x`
/// is `S` long.
fn dot_rows_interleaved<const S: usize>(rows: &[i16], x: &[i16], out: &mut [i32]) -> bool {
    const { assert!(S.is_multiple_of(4) && 2 * S <= 4095) };
    if x.len() != S {
        return false;
    }
    let count = whole_rows(rows.len(), S, x.len()).min(out.len());
    let (done, rest) = out.split_at_mut(count);
    zero(rest);
    let quads = count / 4;
    if quads > 0 {
        // SAFETY: reads `4 · quads · S ≤ count · S ≤ rows.len()` int16 of `rows` in order (LDM,
        // word-aligned: the start is, every step 16 bytes) and the `S` of `x` once per group
        // (LDRD, word-aligned); writes `4 · quads ≤ count` words of `done` (STRD, an i32 slice,
        // so word-aligned). The output pointer and the count of groups stay on the stack (8
        // bytes, taken and given back, so the stack stays 8-byte aligned), as every other
        // register holds the kernel's operands.
        unsafe {
            core::arch::asm!(
                "strd r0, r1, [sp, #-8]!",
                "mov r8, #0",
                "mov r9, #0",
                "mov r10, #0",
                "mov r11, #0",
                "2:",
                ".rept {steps}",
                "ldrd r4, r5, [lr], #8",
                "ldm r12!, {{r0-r3}}",
                "smlad r8, r0, r4, r8",
                "smlad r8, r1, r5, r8",
                "smlad r9, r2, r4, r9",
                "smlad r9, r3, r5, r9",
                "ldm r12!, {{r0-r3}}",
                "smlad r10, r0, r4, r10",
                "smlad r10, r1, r5, r10",
                "smlad r11, r2, r4, r11",
                "smlad r11, r3, r5, r11",
                ".endr",
                "sub lr, lr, #{x_bytes}",
                "ldr r0, [sp]",
                "strd r8, r9, [r0], #8",
                "strd r10, r11, [r0], #8",
                "str r0, [sp]",
                "mov r8, #0",
                "mov r9, #0",
                "mov r10, #0",
                "mov r11, #0",
                "ldr r0, [sp, #4]",
                "subs r0, r0, #1",
                "str r0, [sp, #4]",
                "bne 2b",
                "add sp, sp, #8",
                steps = const S / 4,
                x_bytes = const 2 * S,
                inout("r0") done.as_mut_ptr() => _,
                inout("r1") quads => _,
                out("r2") _,
                out("r3") _,
                out("r4") _,
                out("r5") _,
                out("r8") _,
                out("r9") _,
                out("r10") _,
                out("r11") _,
                inout("r12") rows.as_ptr() => _,
                inout("lr") x.as_ptr() => _,
            );
        }
    }
    let first = quads * 4;
    dot_rows_wide_reference(rows.get(first * S..).unwrap_or(&[]), S, x, done.get_mut(first..).unwrap_or(&mut []));
    true
}

/// One key of [`dot_keys_max`]'s loop: its eight int16 (one `LDM` into r2-r5) times the
/// query's pairs, summed into r2, stored, and the maximum updated.
macro_rules! one_key {
    () => {
        concat!(
            "ldm {r}!, {{r2, r3, r4, r5}}\n",
            "smuad r2, r2, {x0}\n",
            "smlad r2, r3, {x1}, r2\n",
            "smlad r2, r4, {x2}, r2\n",
            "smlad r2, r5, {x3}, r2\n",
            "str r2, [{out}], #4\n",
            "cmp r2, {m}\n",
            "it gt\n",
            "movgt {m}, r2\n",
        )
    };
}

/// `acc[r] = Σ key_r · x` over consecutive int16 rows of eight (an attention head's keys,
/// word-aligned, at least `acc.len()` of them), `x` the query's four halfword pairs in
/// registers for the whole loop, two keys a turn (an odd count starts with one). Returns the
/// largest `acc[r]` (`i32::MIN` for none), tracked in the same loop.
fn dot_keys_max(keys: &[i16], x: [u32; 4], acc: &mut [i32]) -> i32 {
    let count = acc.len();
    let mut max = i32::MIN;
    if count == 0 || keys.len() < 8 * count || !(keys.as_ptr() as usize).is_multiple_of(4) {
        return max;
    }
    let [x0, x1, x2, x3] = x;
    // SAFETY: reads `8 · count` int16 of `keys` (inside it, checked above) with LDM at
    // word-aligned addresses (the start is word-aligned, every step 16 bytes), and writes
    // `count` words into `acc`; r2-r5 are declared clobbered.
    unsafe {
        core::arch::asm!(
            odd_then_pairs!(one_key!()),
            r = inout(reg) keys.as_ptr() => _,
            out = inout(reg) acc.as_mut_ptr() => _,
            n = inout(reg) count => _,
            m = inout(reg) max,
            x0 = in(reg) x0,
            x1 = in(reg) x1,
            x2 = in(reg) x2,
            x3 = in(reg) x3,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            options(nostack),
        );
    }
    max
}

/// The halfword pairs of a word-aligned int16 slice's first eight values.
fn query_pairs(x: &[i16]) -> Option<[u32; 4]> {
    let x: &[i16; 8] = x.try_into().ok()?;
    let pair = |k: usize| u32::from(x[2 * k] as u16) | (u32::from(x[2 * k + 1] as u16) << 16);
    Some([pair(0), pair(1), pair(2), pair(3)])
}

/// One channel of [`requantize_high_words`]'s loop up to the clamp: the shift (leaving for
/// `3:` when outside 33..=62), the accumulator plus the bias, the multiplier, the 64-bit
/// product's high word shifted by `shift − 33` and the rounding term added; the last shift by
/// one is the clamp's.
macro_rules! requantize_channel {
    () => {
        concat!(
            "ldr {s}, [{ps}], #4\n",
            "sub {s}, {s}, #33\n",
            "cmp {s}, #29\n",
            "bhi 3f\n",
            "ldr {a}, [{pa}], #4\n",
            "ldr {m}, [{pb}], #4\n",
            "add {a}, {a}, {m}\n",
            "ldr {m}, [{pm}], #4\n",
            "smull {m}, {a}, {a}, {m}\n",
            "asr {a}, {a}, {s}\n",
            "add {a}, {a}, #1\n",
        )
    };
}

/// The requantization's clamp of register `$r` (an operand like `"{a}"` or a register like
/// `"r8"`): `USAT` to 0..=127 after the last shift with ReLU; `SSAT` to −128..=127 and −128
/// raised to −127 without.
macro_rules! clamp_relu {
    ($r:literal) => {
        concat!("usat ", $r, ", #7, ", $r, ", asr #1\n")
    };
}
macro_rules! clamp_plain {
    ($r:literal) => {
        concat!("ssat ", $r, ", #8, ", $r, ", asr #1\n", "cmn ", $r, ", #128\n", "it eq\n", "mvneq ", $r, ", #126\n")
    };
}

/// The end of two channels' requantization, each `[accumulator plus bias, scratch for the
/// low word, multiplier, shift − 33]` (registers or operands): the 64-bit product's high word
/// (`SMULL`) shifted by `shift − 33`, the rounding term, the clamp `$clamp` (whose last shift
/// by one completes the rounding).
macro_rules! rounded_high_words {
    ([$a:literal, $lo_a:literal, $m_a:literal, $s_a:literal], [$b:literal, $lo_b:literal, $m_b:literal, $s_b:literal], $clamp:ident) => {
        concat!(
            "smull ",
            $lo_a,
            ", ",
            $a,
            ", ",
            $a,
            ", ",
            $m_a,
            "\n",
            "smull ",
            $lo_b,
            ", ",
            $b,
            ", ",
            $b,
            ", ",
            $m_b,
            "\n",
            "asr ",
            $a,
            ", ",
            $a,
            ", ",
            $s_a,
            "\n",
            "asr ",
            $b,
            ", ",
            $b,
            ", ",
            $s_b,
            "\n",
            "add ",
            $a,
            ", ",
            $a,
            ", #1\n",
            "add ",
            $b,
            ", ",
            $b,
            ", #1\n",
            $clamp!($a),
            $clamp!($b),
        )
    };
}

/// Two channels of [`requantize_high_words`]' loop on word-aligned inputs, one `LDRD` per
/// input for both (leaving for `3:` when either shift lies outside 33..=62), each clamped by
/// `$clamp`; otherwise [`requantize_channel`]'s steps.
macro_rules! requantize_pair {
    ($clamp:ident) => {
        concat!(
            "ldrd {s}, {s1}, [{ps}], #8\n",
            "sub {s}, {s}, #33\n",
            "sub {s1}, {s1}, #33\n",
            "cmp {s}, #29\n",
            "it ls\n",
            "cmpls {s1}, #29\n",
            "bhi 3f\n",
            "ldrd {a}, {a1}, [{pa}], #8\n",
            "ldrd {m}, {m1}, [{pb}], #8\n",
            "add {a}, {a}, {m}\n",
            "add {a1}, {a1}, {m1}\n",
            "ldrd {m}, {m1}, [{pm}], #8\n",
            rounded_high_words!(["{a}", "{m}", "{m}", "{s}"], ["{a1}", "{m1}", "{m1}", "{s1}"], $clamp),
            "strh {a}, [{po}], #2\n",
            "strh {a1}, [{po}], #2\n",
        )
    };
}

/// [`requantize_high_words`]' loop over `left` channels on word-aligned inputs, two a turn
/// (an odd count starts with one), each clamped by `$clamp`.
macro_rules! requantize_loop {
    ($left:ident, $acc:expr, $bias:expr, $multiplier:expr, $shift:expr, $out:expr, $clamp:ident) => {
        core::arch::asm!(
            "tst {n}, #1",
            "beq 8f",
            requantize_channel!(),
            $clamp!("{a}"),
            "strh {a}, [{po}], #2",
            "subs {n}, {n}, #1",
            "beq 3f",
            "8:",
            requantize_pair!($clamp),
            "subs {n}, {n}, #2",
            "bne 8b",
            "3:",
            pa = inout(reg) $acc => _,
            pb = inout(reg) $bias => _,
            pm = inout(reg) $multiplier => _,
            ps = inout(reg) $shift => _,
            po = inout(reg) $out => _,
            n = inout(reg) $left,
            a = out(reg) _,
            m = out(reg) _,
            s = out(reg) _,
            a1 = out(reg) _,
            m1 = out(reg) _,
            s1 = out(reg) _,
            options(nostack),
        )
    };
}

/// [`requantize_channels`] while every channel's shift lies in `33..=62` (the blob's all do:
/// the reference's high-word path, `((high >> (shift − 33)) + 1) >> 1` of the 64-bit product,
/// `SMULL`), the last shift and the clamp in one saturation ([`clamp_relu`], [`clamp_plain`]),
/// two channels a turn, where every input is word-aligned (the firmware's blob is; none
/// written otherwise). Returns how many channels it wrote, stopping at the first shift
/// outside the range (in a pair, before either channel).
fn requantize_high_words(acc: &[i32], bias: &[[u8; 4]], multiplier: &[[u8; 4]], shift: &[[u8; 4]], relu: bool, out: &mut [i16]) -> usize {
    let n = out.len().min(acc.len()).min(bias.len()).min(multiplier.len()).min(shift.len());
    if n == 0 {
        return 0;
    }
    let mut left = n;
    let (pa, pb, pm, ps, po) = (acc.as_ptr(), bias.as_ptr(), multiplier.as_ptr(), shift.as_ptr(), out.as_mut_ptr());
    if ![pa as usize, pb as usize, pm as usize, ps as usize].iter().all(|p| p.is_multiple_of(4)) {
        return 0;
    }
    // SAFETY: reads `n` words of `acc`, `bias`, `multiplier` and `shift` (LDR and LDRD, all
    // four word-aligned, checked above) and writes `n` halfwords of `out`, all inside the
    // slices (`n` is the shortest length); it stops early, before any access past the
    // elements it tests, at a shift outside 33..=62.
    unsafe {
        if relu {
            requantize_loop!(left, pa, pb, pm, ps, po, clamp_relu);
        } else {
            requantize_loop!(left, pa, pb, pm, ps, po, clamp_plain);
        }
    }
    n - left
}

/// The weight of lane `$r` (an explicit register holding the distance `d`) in
/// [`weights_from_tables`]' loop: below 8192 the near weight, one load; from there on a jump
/// to `far_weight!`'s code at label `$far`, which comes back to label `$back`.
macro_rules! near_weight_of {
    ($r:literal, $far:literal, $back:literal) => {
        concat!("cmp ", $r, ", #8192\n", "bhs ", $far, "f\n", "ldrh ", $r, ", [{near}, ", $r, ", lsl #1]\n", $back, ":\n")
    };
}

/// The weight of lane `$r` from 8192 on, out of the loop (at label `$far`, back to label
/// `$back`): 0 from `64 · 8192` on (as unsigned: 2³¹ and more too), otherwise the near weight
/// of `d mod 8192` times the far entry `far[d >> 13]` (the 64 words `NEAR_BYTES` past the
/// near table), plus 2¹⁴, shifted by 15 (`kernels::q15_product`).
macro_rules! far_weight {
    ($r:literal, $far:literal, $back:literal) => {
        concat!(
            $far,
            ":\n",
            "lsr {f}, ",
            $r,
            ", #13\n",
            "cmp {f}, #64\n",
            "itt hs\n",
            "movhs ",
            $r,
            ", #0\n",
            "bhs ",
            $back,
            "b\n",
            "ubfx ",
            $r,
            ", ",
            $r,
            ", #0, #13\n",
            "ldrh ",
            $r,
            ", [{near}, ",
            $r,
            ", lsl #1]\n",
            "add {f}, {near}, {f}, lsl #2\n",
            "add {f}, {f}, #{far_high}\n",
            "ldr {f}, [{f}, #{far_low}]\n",
            "mul ",
            $r,
            ", ",
            $r,
            ", {f}\n",
            "add ",
            $r,
            ", ",
            $r,
            ", #16384\n",
            "lsr ",
            $r,
            ", ",
            $r,
            ", #15\n",
            "b ",
            $back,
            "b\n",
        )
    };
}

/// `$lane!` for each of [`weights_from_tables`]' four lanes: its register (r2-r5) and the
/// labels of its far code and of its way back.
macro_rules! for_each_lane {
    ($lane:ident) => {
        concat!($lane!("r2", "12", "22"), $lane!("r3", "13", "23"), $lane!("r4", "14", "24"), $lane!("r5", "15", "25"))
    };
}

/// Bytes of [`ExpTable`]'s near table: its far table follows (C layout).
const NEAR_BYTES: usize = 2 * NEAR_ENTRIES;

/// [`attention_weights`] over the first `4 · ⌊n/4⌋` products in one loop, four a turn: one
/// `LDM` of the products into r2-r5, per lane the distance `d = max − p` and its weight
/// ([`near_weight_of`]; `far_weight!` from 8192 on), the four packed in two words (`PKHBT`),
/// stored by one `STRD` and summed by two `SMLAD`s with `(1, 1)`. Returns how many it wrote
/// and their sum; none where `out` is not word-aligned.
fn weights_from_tables(products: &[i32], max: i32, table: &ExpTable, out: &mut [i16]) -> (usize, u32) {
    let (near, far) = table.tables();
    let quads = products.len().min(out.len()) / 4;
    if quads == 0 || !(out.as_ptr() as usize).is_multiple_of(4) || far.as_ptr() as usize != near.as_ptr() as usize + NEAR_BYTES {
        return (0, 0);
    }
    let mut sum = 0u32;
    // SAFETY: reads `4 · quads` words of `products` (LDM, word-aligned as any i32 slice) and
    // writes as many halfwords of `out` (STRD at word-aligned addresses, checked above), both
    // inside (`quads` is a quarter of the shorter length); reads the near table at indices
    // below 8192 and the far one (right after it, checked above) below 64; r2-r5 are
    // declared clobbered.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldm {pp}!, {{r2, r3, r4, r5}}",
            "sub r2, {max}, r2",
            "sub r3, {max}, r3",
            "sub r4, {max}, r4",
            "sub r5, {max}, r5",
            for_each_lane!(near_weight_of),
            "pkhbt r2, r2, r3, lsl #16",
            "pkhbt r4, r4, r5, lsl #16",
            "strd r2, r4, [{pw}], #8",
            "smlad {sum}, r2, {ones}, {sum}",
            "smlad {sum}, r4, {ones}, {sum}",
            "subs {n}, {n}, #1",
            "bne 2b",
            "b 9f",
            for_each_lane!(far_weight),
            "9:",
            pp = inout(reg) products.as_ptr() => _,
            pw = inout(reg) out.as_mut_ptr() => _,
            n = inout(reg) quads => _,
            sum = inout(reg) sum,
            max = in(reg) max,
            near = in(reg) near.as_ptr(),
            ones = in(reg) 0x0001_0001u32,
            far_high = const NEAR_BYTES & !0xFFF,
            far_low = const NEAR_BYTES & 0xFFF,
            f = out(reg) _,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            options(nostack),
        );
    }
    (4 * quads, sum)
}

/// [`near_weights`] in one loop over the coarse entries, eight fine ones a turn: two `LDM`s
/// of four into r2-r5, each entry's product with the coarse one by its rounded high word
/// (`SMMULR`: the stored entries are scaled for it, `kernels::near_weight`), packed in pairs
/// (`PKHBT`) and stored by `STRD`. Returns `false` (nothing written) where `near` is shorter
/// than the [`EXP_NEAR`] weights or not word-aligned.
fn near_weights_by_smmulr(factors: &NearFactors, near: &mut [u16]) -> bool {
    if near.len() < EXP_NEAR as usize || !(near.as_ptr() as usize).is_multiple_of(4) {
        return false;
    }
    // SAFETY: reads the 128 coarse and, per coarse entry, the 64 fine words (LDM at
    // word-aligned addresses: the fields of a struct of u32), and writes 128 · 64 = 8192
    // halfwords of `near` (STRD at word-aligned addresses, checked above with its length);
    // r2-r5 are declared clobbered.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {c}, [{pc}], #4",
            "mov {pf}, {fine}",
            "mov {k}, #{turns}",
            "3:",
            ".rept 2",
            "ldm {pf}!, {{r2, r3, r4, r5}}",
            "smmulr r2, r2, {c}",
            "smmulr r3, r3, {c}",
            "smmulr r4, r4, {c}",
            "smmulr r5, r5, {c}",
            "pkhbt r2, r2, r3, lsl #16",
            "pkhbt r4, r4, r5, lsl #16",
            "strd r2, r4, [{pn}], #8",
            ".endr",
            "subs {k}, {k}, #1",
            "bne 3b",
            "subs {n}, {n}, #1",
            "bne 2b",
            pc = inout(reg) factors.coarse.as_ptr() => _,
            pn = inout(reg) near.as_mut_ptr() => _,
            n = inout(reg) EXP_COARSE => _,
            fine = in(reg) factors.fine.as_ptr(),
            turns = const EXP_FINE / 8,
            c = out(reg) _,
            pf = out(reg) _,
            k = out(reg) _,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            options(nostack),
        );
    }
    true
}

/// The quantized value of register `$v` (the quotient with 16 fraction bits, truncated) in
/// place, `$t` a scratch register, r4 holding 2¹⁵: the rounding half away from zero (`QADD` of
/// 2¹⁵, less one below zero), the shift by 16 saturated to −128..=127 (`SSAT`), −128 raised to
/// −127.
macro_rules! quantized_value {
    ($v:literal, $t:literal) => {
        concat!(
            "    add ",
            $t,
            ", r4, ",
            $v,
            ", asr #31\n",
            "    qadd ",
            $v,
            ", ",
            $v,
            ", ",
            $t,
            "\n",
            "    ssat ",
            $v,
            ", #8, ",
            $v,
            ", asr #16\n",
            "    cmn ",
            $v,
            ", #128\n",
            "    it eq\n",
            "    mvneq ",
            $v,
            ", #126\n",
        )
    };
}

// [`quantize_values`]' loop, as an AAPCS-VFP function (x in r0, q in r1, the count in r2, the
// scale in s0): two values a turn (an odd count starts with one), in the caller-saved s1, s2, r3
// and r12 and r5 (saved); r4 (saved) holds 2¹⁵. The
// Cortex-M4F's FPU named for the assembler (module-level assembly does not take the target's
// features).
core::arch::global_asm!(
    ".fpu fpv4-sp-d16",
    ".section .text.dsp_quantize_values,\"ax\",%progbits",
    ".global dsp_quantize_values",
    ".type dsp_quantize_values,%function",
    ".thumb_func",
    "dsp_quantize_values:",
    "    cmp r2, #0",
    "    beq 3f",
    "    push {{r4, r5}}",
    "    mov r4, #32768",
    "    tst r2, #1",
    "    beq 2f",
    "    vldmia r0!, {{s1}}",
    "    vdiv.f32 s1, s1, s0",
    "    vcvt.s32.f32 s1, s1, #16",
    "    vmov r3, s1",
    quantized_value!("r3", "r5"),
    "    strh r3, [r1], #2",
    "    subs r2, r2, #1",
    "    beq 4f",
    "2:",
    "    vldmia r0!, {{s1, s2}}",
    "    vdiv.f32 s1, s1, s0",
    "    vdiv.f32 s2, s2, s0",
    "    vcvt.s32.f32 s1, s1, #16",
    "    vcvt.s32.f32 s2, s2, #16",
    "    vmov r3, r12, s1, s2",
    quantized_value!("r3", "r5"),
    quantized_value!("r12", "r5"),
    "    strh r3, [r1], #2",
    "    strh r12, [r1], #2",
    "    subs r2, r2, #2",
    "    bne 2b",
    "4:",
    "    pop {{r4, r5}}",
    "3:",
    "    bx lr",
    ".size dsp_quantize_values, . - dsp_quantize_values",
);

extern "C" {
    fn dsp_quantize_values(x: *const f32, q: *mut i16, n: usize, scale: f32);
}

/// [`quantize_row`] in one loop, per value: the quotient by `scale` (`VDIV`), its conversion
/// with 16 fraction bits (`VCVT` to fixed point: the product by 2¹⁶ and the truncation toward
/// zero in one, saturating, NaN to 0, as Rust's `as`), the rounding half away from zero
/// (`QADD` of 2¹⁵, less one below zero), the shift by 16 saturated to −128..=127 (`SSAT`) and
/// −128 raised to −127.
fn quantize_values(x: &[f32], scale: f32, q: &mut [i16]) {
    let n = x.len().min(q.len());
    // SAFETY: reads `n` f32 of `x` and writes `n` halfwords of `q` (`n` is the shorter length;
    // none for 0), touching only the registers the procedure call standard lets it.
    unsafe { dsp_quantize_values(x.as_ptr(), q.as_mut_ptr(), n, scale) }
}

/// Two channels (accumulators in `$a`, `$b`) of [`linear_requantized_fused`]'s requantization:
/// the multipliers and shifts from their arrays `4 · OUT` and `8 · OUT` bytes past the biases
/// at `lr` (which moves on by two biases), then as [`requantize_high_words`]: the bias, then
/// [`rounded_high_words`] with `$clamp`.
macro_rules! requantize_accumulators {
    ($a:literal, $b:literal, $clamp:ident) => {
        concat!(
            "ldrd r0, r1, [lr, #{multipliers}]\n",
            "ldr r2, [lr, #{shifts}]\n",
            "ldr r3, [lr, #{shifts} + 4]\n",
            "ldrd r4, r5, [lr], #8\n",
            "add ",
            $a,
            ", ",
            $a,
            ", r4\n",
            "add ",
            $b,
            ", ",
            $b,
            ", r5\n",
            "sub r2, r2, #33\n",
            "sub r3, r3, #33\n",
            rounded_high_words!([$a, "r4", "r0", "r2"], [$b, "r5", "r1", "r3"], $clamp),
        )
    };
}

/// The products of one group of four interleaved rows (weights at r12, `x` at lr, both moving
/// on) in r8-r11, as [`dot_rows_interleaved`]'s steps, `{steps}` of them: the first by
/// `SMUAD`, so that no accumulator is zeroed.
macro_rules! four_row_products {
    () => {
        concat!(
            "ldrd r4, r5, [lr], #8\n",
            "ldm r12!, {{r0-r3}}\n",
            "smuad r8, r0, r4\n",
            "smlad r8, r1, r5, r8\n",
            "smuad r9, r2, r4\n",
            "smlad r9, r3, r5, r9\n",
            "ldm r12!, {{r0-r3}}\n",
            "smuad r10, r0, r4\n",
            "smlad r10, r1, r5, r10\n",
            "smuad r11, r2, r4\n",
            "smlad r11, r3, r5, r11\n",
            ".rept {steps} - 1\n",
            "ldrd r4, r5, [lr], #8\n",
            "ldm r12!, {{r0-r3}}\n",
            "smlad r8, r0, r4, r8\n",
            "smlad r8, r1, r5, r8\n",
            "smlad r9, r2, r4, r9\n",
            "smlad r9, r3, r5, r9\n",
            "ldm r12!, {{r0-r3}}\n",
            "smlad r10, r0, r4, r10\n",
            "smlad r10, r1, r5, r10\n",
            "smlad r11, r2, r4, r11\n",
            "smlad r11, r3, r5, r11\n",
            ".endr\n",
        )
    };
}

/// The end of one group in the fused loops: the output pointer (at `[sp]`) moved on past
/// the group's outputs stored by `$store` (which takes it in r0), `x`'s start (`[sp, #12]`)
/// back in lr, and the group count (`[sp, #4]`) down by one, looping back to `2:`.
macro_rules! next_group {
    ($store:literal) => {
        concat!(
            "ldr r0, [sp]\n",
            $store,
            "\nstr r0, [sp]\n",
            "ldr lr, [sp, #12]\n",
            "ldr r0, [sp, #4]\n",
            "subs r0, r0, #1\n",
            "str r0, [sp, #4]\n",
            "bne 2b\n",
        )
    };
}

/// The fused linears' loop over `$groups` groups of four interleaved rows (`$rows`, `$x`): per
/// group the products in r8-r11 ([`four_row_products`]), the biases' pointer in lr for
/// `$finish` (which turns them into the group's outputs and moves lr past its biases), the
/// store `$store` at the output pointer in r0, then [`next_group`]. The output pointer, the
/// group count, the biases' pointer and `x` stay on the stack (16 bytes, taken and given
/// back), as every other register holds the kernel's operands. `[$named]` are the `const`
/// operands the text names, `[$clobbered]` the further registers it writes.
macro_rules! fused_rows_loop {
    ($finish:expr, $store:literal, $out:expr, $groups:expr, $bias:expr, $x:expr, $rows:expr, [$($named:tt)*], [$($clobbered:tt)*]) => {
        core::arch::asm!(
            "stmdb sp!, {{r0-r3}}",
            "mov lr, r3",
            "2:",
            four_row_products!(),
            "ldr lr, [sp, #8]",
            $finish,
            "str lr, [sp, #8]",
            next_group!($store),
            "add sp, sp, #16",
            $($named)*
            inout("r0") $out => _,
            inout("r1") $groups => _,
            inout("r2") $bias => _,
            inout("r3") $x => _,
            out("r4") _,
            out("r5") _,
            out("r8") _,
            out("r9") _,
            out("r10") _,
            out("r11") _,
            inout("r12") $rows => _,
            out("lr") _,
            $($clobbered)*
        )
    };
}

/// [`linear_requantized_fused`]'s loop over `groups` groups of four rows of 32 inputs
/// ([`fused_rows_loop`]): the four channels' requantization ([`requantize_accumulators`],
/// `$clamp` the activation's clamp), packed in two words and stored by one `STRD`.
macro_rules! fused_requantized_loop {
    ($out:expr, $groups:expr, $bias:expr, $x:expr, $rows:expr, $outputs:expr, $clamp:ident) => {
        fused_rows_loop!(
            concat!(
                requantize_accumulators!("r8", "r9", $clamp),
                requantize_accumulators!("r10", "r11", $clamp),
                "pkhbt r8, r8, r9, lsl #16\n",
                "pkhbt r10, r10, r11, lsl #16\n",
            ),
            "strd r8, r10, [r0], #8",
            $out,
            $groups,
            $bias,
            $x,
            $rows,
            [steps = const 8, multipliers = const 4 * $outputs, shifts = const 8 * $outputs,],
            []
        )
    };
}

/// [`products_requantized`] in one pass for the network's requantized linears of the blob
/// ([`model::widened`], every shift in 33..=62): 32 inputs, the keys', values' and queries'
/// 32 outputs without ReLU or the feed-forward's 128 with it, `y` as long as the outputs and
/// word-aligned, `x` word-aligned, the multipliers and shifts right after the biases (as in
/// the blob). Returns `false` (nothing written) for anything else.
fn linear_requantized_fused(l: &LinearI8<'_>, x: &[i16], y: &mut [i16], relu: bool) -> bool {
    const INPUTS: usize = 32;
    let outputs = y.len();
    let (bias, multiplier, shift) = (l.bias.words(), l.multiplier.words(), l.shift.words());
    let shape = l.inputs == INPUTS && x.len() == INPUTS && matches!((outputs, relu), (32, false) | (128, true));
    let arrays = [bias.len(), multiplier.len(), shift.len()] == [outputs; 3]
        && multiplier.as_ptr() == bias.as_ptr().wrapping_add(outputs)
        && shift.as_ptr() == bias.as_ptr().wrapping_add(2 * outputs);
    let aligned = [x.as_ptr() as usize, y.as_ptr() as usize, bias.as_ptr() as usize].iter().all(|p| p.is_multiple_of(4));
    let Some(wide) = model::widened(l.weight).filter(|w| w.high_word_shifts && w.weights.len() == 2 * INPUTS * outputs) else { return false };
    let Some(rows) = as_i16(wide.weights) else { return false };
    if !(shape && arrays && aligned) {
        return false;
    }
    let groups = outputs / 4;
    // SAFETY: reads the `outputs · 32` widened weights (LDM, word-aligned: `as_i16` checked
    // it) and `x` once per group (LDRD, word-aligned), the `outputs` biases, multipliers and
    // shifts (three consecutive arrays of `outputs` words, checked above; LDRD and LDR at
    // word-aligned addresses), and writes `outputs` halfwords of `y` (STRD, word-aligned);
    // every shift lies in 33..=62 (build.rs checked the blob's).
    unsafe {
        if relu {
            fused_requantized_loop!(y.as_mut_ptr(), groups, bias.as_ptr(), x.as_ptr(), rows.as_ptr(), 128, clamp_relu);
        } else {
            fused_requantized_loop!(y.as_mut_ptr(), groups, bias.as_ptr(), x.as_ptr(), rows.as_ptr(), 32, clamp_plain);
        }
    }
    true
}

/// [`products_dequantized`] in one pass for the network's dequantized linears of the blob
/// ([`model::widened`]): 32 or 128 inputs (`S`), 32 outputs, `y` as long and word-aligned, `x`
/// word-aligned, the dequantization factors `12 · 32` bytes past the biases (as in the blob).
/// Per group of four rows the products ([`four_row_products`]), the biases added, the sums
/// converted (`VCVT.F32.S32`, round to nearest as Rust's `as f32`), multiplied by the factors
/// (`VMUL.F32`) and stored by one `VSTM`. Returns `false` (nothing written) for anything else.
fn linear_dequantized_fused<const S: usize>(l: &LinearI8<'_>, x: &[i16], y: &mut [f32]) -> bool {
    const OUTPUTS: usize = 32;
    let (bias, dequant) = (l.bias.words(), l.dequant.words());
    let shape = l.inputs == S && x.len() == S && y.len() == OUTPUTS && bias.len() == OUTPUTS && dequant.len() == OUTPUTS;
    let aligned = [x.as_ptr() as usize, y.as_ptr() as usize, bias.as_ptr() as usize].iter().all(|p| p.is_multiple_of(4));
    let Some(wide) = model::widened(l.weight).filter(|w| w.weights.len() == 2 * S * OUTPUTS) else { return false };
    let Some(rows) = as_i16(wide.weights) else { return false };
    if !(shape && aligned && dequant.as_ptr() == bias.as_ptr().wrapping_add(3 * OUTPUTS)) {
        return false;
    }
    // SAFETY: reads the `32 · S` widened weights (LDM, word-aligned: `as_i16` checked it) and
    // `x` once per group (LDRD, word-aligned), the 32 biases and the 32 factors (`12 · 32`
    // bytes past them, checked above; LDRD and VLDM at word-aligned addresses), and writes
    // the 32 values of `y` (VSTM, word-aligned); s0-s7 are declared clobbered; the loop's
    // 16 bytes of stack are given back ([`fused_rows_loop`]).
    unsafe {
        fused_rows_loop!(
            concat!(
                "ldrd r4, r5, [lr], #8\n",
                "add r8, r8, r4\n",
                "add r9, r9, r5\n",
                "ldrd r4, r5, [lr], #8\n",
                "add r10, r10, r4\n",
                "add r11, r11, r5\n",
                "vmov s0, s1, r8, r9\n",
                "vmov s2, s3, r10, r11\n",
                "vcvt.f32.s32 s0, s0\n",
                "vcvt.f32.s32 s1, s1\n",
                "vcvt.f32.s32 s2, s2\n",
                "vcvt.f32.s32 s3, s3\n",
                "add r0, lr, #{factors} - 16\n",
                "vldmia r0, {{s4-s7}}\n",
                "vmul.f32 s0, s0, s4\n",
                "vmul.f32 s1, s1, s5\n",
                "vmul.f32 s2, s2, s6\n",
                "vmul.f32 s3, s3, s7\n",
            ),
            "vstmia r0!, {{s0-s3}}",
            y.as_mut_ptr(),
            OUTPUTS / 4,
            bias.as_ptr(),
            x.as_ptr(),
            rows.as_ptr(),
            [steps = const S / 4, factors = const 12 * OUTPUTS,],
            [out("s0") _, out("s1") _, out("s2") _, out("s3") _, out("s4") _, out("s5") _, out("s6") _, out("s7") _,]
        );
    }
    true
}

/// [`linear`] where `x` is the layer's input width, a positive multiple of 8, and the
/// weights, biases, `x` and `y` are word-aligned (the blob's are): per output its bias, then
/// eight inputs a turn, the weights and `x` loaded by `VLDM`s of eight and accumulated in
/// input order by `VMLA.F32` (the product rounded, then the sum: the reference's two roundings
/// exactly), stored by `VSTM`. Returns `false` (nothing written) otherwise.
fn linear_by_vmla(l: &LinearF32<'_>, x: &[f32], y: &mut [f32]) -> bool {
    let n = l.inputs;
    let (weights, bias) = (l.weight.words(), l.bias.words());
    let outputs = y.len().min(weights.len() / n.max(1)).min(bias.len());
    let aligned = |p: usize| p.is_multiple_of(4);
    if n == 0
        || !n.is_multiple_of(8)
        || x.len() != n
        || outputs == 0
        || ![weights.as_ptr() as usize, bias.as_ptr() as usize, x.as_ptr() as usize, y.as_ptr() as usize].into_iter().all(aligned)
    {
        return false;
    }
    // SAFETY: reads `outputs · n` weights, `outputs` biases (both inside, `outputs` is at most
    // their counts over `n` and 1) and `n` values of `x` per output, and writes `outputs`
    // values of `y`, all with word-aligned VLDM / VSTM (checked above); s0-s16 are declared
    // clobbered.
    unsafe {
        core::arch::asm!(
            "2:",
            "vldmia {pb}!, {{s16}}",
            "mov {px}, {x}",
            "mov {k}, {turns}",
            "3:",
            "vldmia {pw}!, {{s0-s7}}",
            "vldmia {px}!, {{s8-s15}}",
            "vmla.f32 s16, s0, s8",
            "vmla.f32 s16, s1, s9",
            "vmla.f32 s16, s2, s10",
            "vmla.f32 s16, s3, s11",
            "vmla.f32 s16, s4, s12",
            "vmla.f32 s16, s5, s13",
            "vmla.f32 s16, s6, s14",
            "vmla.f32 s16, s7, s15",
            "subs {k}, {k}, #1",
            "bne 3b",
            "vstmia {py}!, {{s16}}",
            "subs {n}, {n}, #1",
            "bne 2b",
            pb = inout(reg) bias.as_ptr() => _,
            pw = inout(reg) weights.as_ptr() => _,
            py = inout(reg) y.as_mut_ptr() => _,
            n = inout(reg) outputs => _,
            x = in(reg) x.as_ptr(),
            turns = in(reg) n / 8,
            px = out(reg) _,
            k = out(reg) _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _, out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _, out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _,
            options(nostack),
        );
    }
    true
}

impl IntKernels for DspDot {
    fn dot_rows(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]) {
        let n = x.len();
        if stride == n {
            if let Some(wide) = model::widened(rows) {
                if dot_rows_widened_weights(wide.weights, x, out) {
                    return;
                }
            }
        }
        match n {
            _ if n > MAX_LEN || stride < n => dot_rows_reference(rows, stride, x, out),
            32 => dot_rows_packed(rows, stride, x, &pack::<8>(x), out),
            _ => {
                let packed = pack::<{ MAX_LEN / 4 }>(x);
                dot_rows_packed(rows, stride, x, packed.get(..n / 4).unwrap_or(&[]), out);
            }
        }
    }

    fn dot_rows_wide(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) {
        if x.len() == 8 && stride == 8 {
            Self::dot_rows_wide_max(rows, stride, x, out);
        } else {
            dot_rows_wide_reference(rows, stride, x, out);
        }
    }

    /// A full window's head ([`shared_model::learned::inference::kernels::value_index`]'s layout is the linears' interleaved one, eight
    /// rows of `WINDOW`): [`dot_rows_interleaved`]; the reference otherwise.
    fn attention_values(values: &[i16], weights: &[i16], sums: &mut [i32]) {
        let aligned = (values.as_ptr() as usize).is_multiple_of(4) && (weights.as_ptr() as usize).is_multiple_of(4);
        let full = values.len() == HEAD_VALUES && sums.len() == HEAD_DIM && HEAD_DIM.is_multiple_of(4) && aligned;
        if !(full && dot_rows_interleaved::<WINDOW>(values, weights, sums)) {
            attention_values_reference(values, weights, sums);
        }
    }

    fn requantize_channels(acc: &[i32], bias: I32s<'_>, multiplier: I32s<'_>, shift: I32s<'_>, relu: bool, out: &mut [i16]) {
        let done = requantize_high_words(acc, bias.words(), multiplier.words(), shift.words(), relu, out);
        requantize_channels(
            acc.get(done..).unwrap_or(&[]),
            bias.skip(done),
            multiplier.skip(done),
            shift.skip(done),
            relu,
            out.get_mut(done..).unwrap_or(&mut []),
        );
    }

    fn near_weights(factors: &NearFactors, near: &mut [u16]) {
        if !near_weights_by_smmulr(factors, near) {
            near_weights(factors, near);
        }
    }

    fn attention_weights(products: &[i32], max: i32, table: &ExpTable, out: &mut [i16]) -> u32 {
        let (done, sum) = weights_from_tables(products, max, table, out);
        sum + attention_weights(products.get(done..).unwrap_or(&[]), max, table, out.get_mut(done..).unwrap_or(&mut []))
    }

    fn quantize_row(x: &[f32], scale: f32, q: &mut [i16]) {
        quantize_values(x, scale, q);
    }

    fn linear_requantized(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [i16], relu: bool) {
        if !linear_requantized_fused(l, x, y, relu) {
            products_requantized::<Self>(l, x, acc, y, relu);
        }
    }

    fn linear_dequantized(l: &LinearI8<'_>, x: &[i16], acc: &mut Accumulators, y: &mut [f32]) {
        let fused = match x.len() {
            32 => linear_dequantized_fused::<32>(l, x, y),
            128 => linear_dequantized_fused::<128>(l, x, y),
            _ => false,
        };
        if !fused {
            products_dequantized::<Self>(l, x, acc, y);
        }
    }

    fn linear_f32(l: &LinearF32<'_>, x: &[f32], y: &mut [f32]) {
        if !linear_by_vmla(l, x, y) {
            linear(l, x, y);
        }
    }

    /// `VSQRT.F32`: IEEE 754's correctly rounded square root, as `libm::sqrtf` computes it
    /// (the value moved through s0 by its bits).
    fn sqrt(x: f32) -> f32 {
        let root: u32;
        // SAFETY: register-only instructions; s0 is declared clobbered.
        unsafe {
            core::arch::asm!(
                "vmov s0, {x}",
                "vsqrt.f32 s0, s0",
                "vmov {r}, s0",
                x = in(reg) x.to_bits(),
                r = lateout(reg) root,
                out("s0") _,
                options(pure, nomem, nostack),
            )
        };
        f32::from_bits(root)
    }

    fn dot_rows_wide_max(rows: &[i16], stride: usize, x: &[i16], out: &mut [i32]) -> i32 {
        let pairs = query_pairs(x).filter(|_| stride == 8 && (x.as_ptr() as usize).is_multiple_of(4) && (rows.as_ptr() as usize).is_multiple_of(4));
        let Some(pairs) = pairs else {
            dot_rows_wide_reference(rows, stride, x, out);
            return out.iter().copied().max().unwrap_or(i32::MIN);
        };
        let (done, rest) = out.split_at_mut((rows.len() / 8).min(out.len()));
        zero(rest);
        let max = dot_keys_max(rows, pairs, done);
        if rest.is_empty() {
            max
        } else {
            max.max(0)
        }
    }
}

/// Compares [`DspDot`] with the reference kernels on pseudo-random rows and vectors of every
/// length from 0 to 131 (past the packed maximum), at every start alignment, with strides
/// equal to and longer than the length and more rows than the bytes hold, extremes (int8
/// ±127 and −128, int16 ±32767 and −32768) included; the attention's int16 rows (keys, with
/// the scores' maximum) the same way up to past the window's length, and a head's weighted
/// sums over its values; the requantization on any accumulators, multipliers and shifts; the
/// attention's weights and their table ([`self_test_weights`]); the quantization; the blob's
/// linears fused ([`self_test_fused`]); the f32 kernels ([`self_test_f32`]); then the
/// network's weight matrices. Returns the cases compared and the mismatches.
pub fn self_test() -> (u32, u32) {
    let mut state = 0x2545_F491_u32;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state
    };
    let mut w = [0u8; 3 * 136];
    let mut x = [0i16; 136];
    let (mut cases, mut mismatches) = (0, 0);
    for round in 0..4 {
        for a in w.iter_mut() {
            let r = next();
            *a = if round == 0 { [0x80, 0x7F, 0x81][(r % 3) as usize] } else { r as u8 };
        }
        for b in x.iter_mut() {
            let s = next();
            // Round 0: the extremes only; round 1: int8-range vectors; then any int16.
            *b = match round {
                0 => [-32768, 32767, -32767][(s % 3) as usize],
                1 => i16::from(s as i8),
                _ => s as i16,
            };
        }
        for start in 0..4 {
            for len in 0..132 {
                let stride = len + (start & 1) * 3;
                let (Some(rows), Some(xs)) = (w.get(start..start + 3 * stride.max(1)), x.get(start..start + len)) else { continue };
                let (mut fast, mut reference) = ([0i32; 4], [0i32; 4]);
                DspDot::dot_rows(rows, stride, xs, &mut fast);
                dot_rows_reference(rows, stride, xs, &mut reference);
                cases += 1;
                mismatches += u32::from(fast != reference);
            }
        }
    }
    // The attention's int16 rows: keys (stride 8) and other strides, every length up to past
    // the window, word-aligned and not, more rows than the values hold.
    let mut wide = Aligned4([0i16; 4 * WINDOW + 8]);
    let mut xw = Aligned4([0i16; WINDOW + 8]);
    for round in 0..3 {
        for v in wide.0.iter_mut().chain(xw.0.iter_mut()) {
            let s = next();
            *v = if round == 0 { [-32768, 32767, -32767][(s % 3) as usize] } else { s as i16 };
        }
        for start in 0..3 {
            for len in 0..WINDOW + 4 {
                for (stride, rows) in [(8, 5), (len, 3)] {
                    let (Some(r), Some(xs)) = (wide.0.get(start..), xw.0.get(start..start + len)) else { continue };
                    let (mut fast, mut reference, mut with_max) = ([0i32; 6], [0i32; 6], [0i32; 6]);
                    let (fast, reference, with_max) = (&mut fast[..rows], &mut reference[..rows], &mut with_max[..rows]);
                    DspDot::dot_rows_wide(r, stride, xs, fast);
                    dot_rows_wide_reference(r, stride, xs, reference);
                    let max = DspDot::dot_rows_wide_max(r, stride, xs, with_max);
                    cases += 1;
                    mismatches += u32::from(fast != reference || with_max != reference || max != reference.iter().copied().max().unwrap_or(i32::MIN));
                }
            }
        }
    }
    // A head's weighted sums: its values in their interleaved layout against weights of any
    // int16 (extremes in the first round), full windows and shorter ones, word-aligned and
    // not (the reference takes those).
    let mut head_values = Aligned4([0i16; HEAD_VALUES + 2]);
    for round in 0..6 {
        for v in head_values.0.iter_mut().chain(xw.0.iter_mut()) {
            let s = next();
            *v = if round == 0 { [-32768, 32767, -32767][(s % 3) as usize] } else { s as i16 };
        }
        let start = 2 * (round % 2);
        let (Some(values), Some(weights)) = (head_values.0.get(start / 2..start / 2 + HEAD_VALUES), xw.0.get(start..)) else { continue };
        for len in [WINDOW, WINDOW - 1, 64, 0] {
            let (mut fast, mut reference) = ([7i32; HEAD_DIM], [-7i32; HEAD_DIM]);
            DspDot::attention_values(values, weights.get(..len).unwrap_or(&[]), &mut fast);
            attention_values_reference(values, weights.get(..len).unwrap_or(&[]), &mut reference);
            cases += 1;
            mismatches += u32::from(fast != reference);
        }
    }
    // The requantization: any accumulators, biases (i32::MAX every fifth round, so that the
    // sums wrap) and multipliers (extremes included), shifts mostly
    // in the blob's 33..=62 and some outside it (where the kernel hands over to the
    // reference), with and without ReLU, every length up to 40, the words aligned (the
    // kernel) and one byte off (the reference takes them all).
    let mut acc = [0i32; 40];
    let (mut words_b, mut words_m, mut words_s) = (Aligned4([0u8; 164]), Aligned4([0u8; 164]), Aligned4([0u8; 164]));
    for round in 0..30 {
        for (k, a) in acc.iter_mut().enumerate() {
            let r = next();
            *a = if (round + k) % 7 == 0 { [i32::MIN, i32::MAX, 0][(r % 3) as usize] } else { r as i32 };
        }
        let off = round % 2;
        let (wb, wm, ws) = (&mut words_b.0[off..off + 160], &mut words_m.0[off..off + 160], &mut words_s.0[off..off + 160]);
        for ((b, m), sh) in wb.chunks_exact_mut(4).zip(wm.chunks_exact_mut(4)).zip(ws.chunks_exact_mut(4)) {
            let (r, t, u) = (next(), next(), next());
            b.copy_from_slice(&(if round % 5 == 0 { i32::MAX } else { u as i32 >> (u % 16) }).to_le_bytes());
            let multiplier = if round % 3 == 0 { r as i32 } else { (1 << 30) | (r >> 2) as i32 };
            let shift = if t % 16 == 0 { (t >> 8) as i32 % 90 - 5 } else { 33 + (t >> 8) as i32 % 30 };
            m.copy_from_slice(&multiplier.to_le_bytes());
            sh.copy_from_slice(&shift.to_le_bytes());
        }
        for len in 0..=40 {
            for relu in [false, true] {
                let (mut fast, mut reference) = ([7i16; 40], [7i16; 40]);
                let (b, m, sh) = (I32s::new(&wb[..4 * len]), I32s::new(&wm[..4 * len]), I32s::new(&ws[..4 * len]));
                DspDot::requantize_channels(&acc[..len], b, m, sh, relu, &mut fast[..len]);
                requantize_channels(&acc[..len], b, m, sh, relu, &mut reference[..len]);
                cases += 1;
                mismatches += u32::from(fast != reference);
            }
        }
    }
    let (weights_cases, weights_mismatches) = self_test_weights(&mut next);
    cases += weights_cases;
    mismatches += weights_mismatches;
    // The quantization: any f32 bits (NaN, infinities, subnormals among them) and values
    // around the rounding and clamping edges, at scales from 10⁻³⁸ to 10³⁸ and their
    // negatives, every length up to 40.
    let edges = [
        0.0f32,
        -0.0,
        0.5,
        -0.5,
        126.5,
        -126.5,
        127.49,
        -127.5,
        128.0,
        -128.0,
        1e9,
        -1e9,
        f32::MAX,
        f32::MIN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        1e-45,
    ];
    let mut values = [0f32; 40];
    for round in 0..24 {
        let scale = match round % 6 {
            0 => 1.0,
            1 => 0.013,
            2 => 7.5e-3,
            3 => 1e-38,
            4 => 1e38,
            _ => -0.02,
        };
        for (k, v) in values.iter_mut().enumerate() {
            let r = next();
            *v = match round / 6 {
                0 => edges[k % edges.len()] * scale,
                1 => f32::from_bits(r),
                _ => (r as i32 as f32) * 1e-7 * scale,
            };
        }
        for len in 0..=40 {
            let (mut fast, mut reference) = ([7i16; 40], [-7i16; 40]);
            DspDot::quantize_row(&values[..len], scale, &mut fast[..len]);
            quantize_row(&values[..len], scale, &mut reference[..len]);
            cases += 1;
            mismatches += u32::from(fast[..len] != reference[..len]);
        }
    }
    let (fused_cases, fused_mismatches) = self_test_fused(&mut next);
    cases += fused_cases;
    mismatches += fused_mismatches;
    let (f32_cases, f32_mismatches) = self_test_f32(&mut next);
    cases += f32_cases;
    mismatches += f32_mismatches;
    // The network's own weight matrices, which go to the widened int16 kernel.
    let mut aligned = Aligned4([0i16; MAX_LEN]);
    for (round, (rows, inputs)) in model::linear_weights().enumerate() {
        for (i, v) in aligned.0.iter_mut().enumerate() {
            let s = next();
            *v = if (round + i) % 5 == 0 { [-32768, 32767][(s % 2) as usize] } else { s as i16 };
        }
        let Some(xs) = aligned.0.get(..inputs) else { continue };
        let (mut fast, mut reference) = ([0i32; MAX_LEN], [0i32; MAX_LEN]);
        DspDot::dot_rows(rows, inputs, xs, &mut fast);
        dot_rows_reference(rows, inputs, xs, &mut reference);
        cases += 1;
        mismatches += u32::from(fast != reference);
    }
    (cases, mismatches)
}

/// [`self_test`]'s attention weights and their table (16 KiB, in a frame of their own that
/// is gone before the other cases run), on pseudo-random values from `next`. Returns the
/// cases compared and the mismatches.
#[inline(never)]
fn self_test_weights(next: &mut impl FnMut() -> u32) -> (u32, u32) {
    let (mut cases, mut mismatches) = (0, 0);
    // The attention's weights: products spread from equal to far past the tables (factors
    // from 10⁻⁵ to 1), the row's maximum or any other, every length up to past the window.
    let mut products = [0i32; WINDOW + 8];
    let mut table = ExpTable::ZERO;
    for round in 0..12 {
        let spread = [1u32 << 4, 1 << 10, 1 << 14, 1 << 18, 1 << 21, u32::MAX][round % 6];
        for p in products.iter_mut() {
            *p = ((next() % spread) as i32).wrapping_sub((spread / 2) as i32);
        }
        let factor = [1e-5f32, 3e-4, 0.01, 1.0][round % 4];
        table.fill::<ReferenceKernels>(factor);
        let max = if round % 3 == 0 { next() as i32 } else { products.iter().copied().max().unwrap_or(0) };
        for len in 0..WINDOW + 8 {
            let (mut fast, mut reference) = ([7i16; WINDOW + 8], [7i16; WINDOW + 8]);
            let sum = DspDot::attention_weights(&products[..len], max, &table, &mut fast);
            let sum_reference = attention_weights(&products[..len], max, &table, &mut reference);
            cases += 1;
            mismatches += u32::from(fast != reference || sum != sum_reference);
        }
    }
    // The near table's fill against the fine and coarse products, entry by entry.
    for factor in [1e-5f32, 3e-4, 0.01, 1.0, f32::NAN] {
        table.fill::<DspDot>(factor);
        let factors = NearFactors::new(factor);
        let (near, _) = table.tables();
        let expected = factors.coarse.iter().flat_map(|c| factors.fine.iter().map(move |f| near_weight(*f, *c) as u16));
        cases += 1;
        mismatches += u32::from(!near.iter().copied().eq(expected.chain([0, 0])));
    }
    // Distances at the tables' edges: 8191 and 8192, the last far entry and past it, 2³¹.
    let edges = [0, -8191, -8192, -8193, -(63 * 8192), -(64 * 8192) + 1, -(64 * 8192), i32::MIN, 1, -100];
    for factor in [1e-5f32, 2e-5] {
        table.fill::<ReferenceKernels>(factor);
        let (mut fast, mut reference) = ([7i16; 10], [7i16; 10]);
        let sum = DspDot::attention_weights(&edges, 0, &table, &mut fast);
        let sum_reference = attention_weights(&edges, 0, &table, &mut reference);
        cases += 1;
        mismatches += u32::from(fast != reference || sum != sum_reference);
    }
    (cases, mismatches)
}

/// [`self_test`]'s fused linears (in a frame of their own), on
/// pseudo-random values from `next`. Returns the cases compared and the mismatches.
#[inline(never)]
fn self_test_fused(next: &mut impl FnMut() -> u32) -> (u32, u32) {
    let (mut cases, mut mismatches) = (0, 0);
    // The network's own linears, products and requantization (with and without ReLU) or
    // dequantization fused (where they fit) against the reference's two steps, on int8 inputs
    // (extremes included).
    if let Ok(blob) = Blob::parse(model::BLOB) {
        let mut cursor = blob.int8_cursor();
        for (round, role) in INT8_LINEARS.iter().enumerate() {
            let (outputs, inputs) = role.shape();
            let Ok(l) = cursor.linear_i8(outputs, inputs) else { break };
            let mut xs = Aligned4([0i16; MAX_LEN]);
            for (i, v) in xs.0.iter_mut().enumerate() {
                let r = next();
                *v = if (round + i) % 7 == 0 { [-127, 127][(r % 2) as usize] } else { i16::from(r as i8).max(-127) };
            }
            let Some(x) = xs.0.get(..inputs) else { continue };
            for relu in [false, true] {
                let (mut fast, mut reference) = (Aligned4([7i16; MAX_LEN]), Aligned4([-7i16; MAX_LEN]));
                let (Some(fast_y), Some(reference_y)) = (fast.0.get_mut(..outputs), reference.0.get_mut(..outputs)) else { continue };
                DspDot::linear_requantized(&l, x, &mut Accumulators::new(), fast_y, relu);
                products_requantized::<ReferenceKernels>(&l, x, &mut Accumulators::new(), reference_y, relu);
                cases += 1;
                mismatches += u32::from(fast_y != reference_y);
            }
            let (mut fast, mut reference) = (Aligned4([7f32; MAX_LEN]), Aligned4([-7f32; MAX_LEN]));
            let (Some(fast_y), Some(reference_y)) = (fast.0.get_mut(..outputs), reference.0.get_mut(..outputs)) else { continue };
            DspDot::linear_dequantized(&l, x, &mut Accumulators::new(), fast_y);
            products_dequantized::<ReferenceKernels>(&l, x, &mut Accumulators::new(), reference_y);
            cases += 1;
            mismatches += u32::from(fast_y.iter().zip(reference_y.iter()).any(|(a, b)| a.to_bits() != b.to_bits()));
        }
    }
    (cases, mismatches)
}

/// [`self_test`]'s f32 kernels (in a frame of their own): the
/// square root on any f32 bits and the edges, the f32 linears on pseudo-random values from
/// `next`. Returns the cases compared and the mismatches.
#[inline(never)]
fn self_test_f32(next: &mut impl FnMut() -> u32) -> (u32, u32) {
    let (mut cases, mut mismatches) = (0, 0);
    // The square root: any f32 bits (NaN, infinities, subnormals, negatives among them) and
    // the edges; a NaN for a NaN.
    for k in 0..2000u32 {
        let x = match k {
            0 => 0.0,
            1 => -0.0,
            2 => f32::INFINITY,
            3 => f32::MIN_POSITIVE,
            4 => 1e-45,
            5 => f32::MAX,
            _ => f32::from_bits(next()),
        };
        let (fast, reference) = (DspDot::sqrt(x), ReferenceKernels::sqrt(x));
        cases += 1;
        mismatches += u32::from(fast.to_bits() != reference.to_bits() && !(fast.is_nan() && reference.is_nan()));
    }
    // The f32 linears: 8, 16 and 24 inputs (the kernel) and 12 (the reference), 1 to 6
    // outputs of 6, weights, biases and inputs of any magnitude, word-aligned and not.
    let mut floats = Aligned4([0u8; 4 * (6 * 24 + 6) + 4]);
    let mut xf = [0f32; 24];
    for round in 0..24 {
        for b in floats.0.chunks_exact_mut(4) {
            let r = next();
            b.copy_from_slice(&(((r >> 8) as i32 - (1 << 23)) as f32 * [1e-7f32, 1e-3, 1e4][round % 3]).to_le_bytes());
        }
        for v in xf.iter_mut() {
            *v = (next() as i32) as f32 * 1e-9;
        }
        let inputs = [8, 16, 24, 12][round % 4];
        let off = 2 * (round / 12);
        let bytes = &floats.0[off..];
        let l = LinearF32 { weight: F32s::new(&bytes[24..]), bias: F32s::new(&bytes[..24]), inputs };
        for outputs in 1..=6 {
            let (mut fast, mut reference) = ([7f32; 6], [7f32; 6]);
            DspDot::linear_f32(&l, &xf[..inputs], &mut fast[..outputs]);
            linear(&l, &xf[..inputs], &mut reference[..outputs]);
            cases += 1;
            mismatches += u32::from(fast.map(f32::to_bits) != reference.map(f32::to_bits));
        }
    }
    (cases, mismatches)
}

/// A word-aligned vector (as the linears pass theirs).
#[repr(align(4))]
struct Aligned4<T>(T);
