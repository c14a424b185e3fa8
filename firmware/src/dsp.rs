//! The dot kernel on the Cortex-M4's DSP instructions. The int16 vector is packed once per
//! call into halfword pairs `(x₀, x₂)` and `(x₁, x₃)` per group of four; each 32-bit load of
//! four int8 row bytes is split into the matching sign-extended pairs (`SXTB16`, and
//! `SXTB16 …, ROR #8` for the odd bytes) and multiply-accumulated two at a time (`SMLAD`).
//! SMLAD's sum wraps like the reference kernel's, so the results equal
//! [`shared_model::inference::kernels::dot_rows_reference`] for every input; [`self_test`]
//! checks that on the MCU itself at every boot.

use shared_model::inference::kernels::{dot_reference, dot_rows_reference, DotI8};

/// The DSP kernel.
#[derive(Clone, Copy, Debug, Default)]
pub struct DspDot;

/// Longest vector packed (the network's widest: the feed-forward hidden width); longer ones
/// go to the reference kernel.
const MAX_LEN: usize = 128;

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

/// Two int16 values as one halfword pair, `low` in bits 0-15.
fn pair(low: i16, high: i16) -> u32 {
    u32::from(low as u16) | (u32::from(high as u16) << 16)
}

/// The pairs of `x` (zero past its end) for the lanes of `G` groups of four.
fn pack<const G: usize>(x: &[i16]) -> [(u32, u32); G] {
    core::array::from_fn(|g| {
        let v = |i: usize| x.get(4 * g + i).copied().unwrap_or(0);
        (pair(v(0), v(2)), pair(v(1), v(3)))
    })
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
            "tst {n}, #1",
            "beq 3f",
            two_row_group!(),
            "subs {n}, {n}, #1",
            "beq 4f",
            "3:",
            two_row_group!(),
            two_row_group!(),
            "subs {n}, {n}, #2",
            "bne 3b",
            "4:",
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

/// The products of the last `x.len() % 4` elements of `row` and `x`.
fn dot_tail(row: &[u8], x: &[i16]) -> i32 {
    let start = x.len() / 4 * 4;
    dot_reference(row.get(start..).unwrap_or(&[]), x.get(start..).unwrap_or(&[]))
}

/// `acc[r] = Σ row_r · x` for rows of exactly eight bytes (an attention head) at `stride`,
/// `x` packed in registers for the whole loop; `rows` holds at least `acc.len()` of them.
fn dot_rows_head(rows: &[u8], stride: usize, packed: &[(u32, u32); 2], acc: &mut [i32]) {
    let count = acc.len();
    if count == 0 || stride < 8 || rows.len() < (count - 1) * stride + 8 {
        return;
    }
    let [(e0, o0), (e1, o1)] = *packed;
    // SAFETY: reads two words (LDR, unaligned allowed) at each of `count` row starts
    // `r · stride`, whose last byte `(count − 1) · stride + 7` lies inside `rows` (checked
    // above), and writes `count` words into `acc`.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {w}, [{r}]",
            "ldr {v}, [{r}, #4]",
            "add {r}, {r}, {stride}",
            "sxtb16 {t}, {w}",
            "sxtb16 {w}, {w}, ror #8",
            "smuad {a}, {t}, {e0}",
            "smlad {a}, {w}, {o0}, {a}",
            "sxtb16 {t}, {v}",
            "sxtb16 {v}, {v}, ror #8",
            "smlad {a}, {t}, {e1}, {a}",
            "smlad {a}, {v}, {o1}, {a}",
            "str {a}, [{out}], #4",
            "subs {n}, {n}, #1",
            "bne 2b",
            r = inout(reg) rows.as_ptr() => _,
            out = inout(reg) acc.as_mut_ptr() => _,
            n = inout(reg) count => _,
            stride = in(reg) stride,
            e0 = in(reg) e0,
            o0 = in(reg) o0,
            e1 = in(reg) e1,
            o1 = in(reg) o1,
            w = out(reg) _,
            v = out(reg) _,
            t = out(reg) _,
            a = out(reg) _,
            options(nostack),
        );
    }
}

/// Rows of `x.len()` bytes at `stride`: the packed groups of two rows at a time in
/// [`dot2_packed`] (of a last odd row in [`dot_packed`]), then [`dot_tail`] when the length
/// is not a multiple of four; 0 for rows not whole in `rows`.
fn dot_rows_packed(rows: &[u8], stride: usize, x: &[i16], packed: &[(u32, u32)], out: &mut [i32]) {
    let n = x.len();
    let count = whole_rows(rows.len(), stride, n).min(out.len());
    let (done, rest) = out.split_at_mut(count);
    rest.fill(0);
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

impl DotI8 for DspDot {
    fn dot_rows(rows: &[u8], stride: usize, x: &[i16], out: &mut [i32]) {
        let n = x.len();
        match n {
            _ if n > MAX_LEN || stride < n => dot_rows_reference(rows, stride, x, out),
            8 => {
                let (done, rest) = out.split_at_mut(whole_rows(rows.len(), stride, 8).min(out.len()));
                rest.fill(0);
                dot_rows_head(rows, stride, &pack::<2>(x), done);
            }
            32 => dot_rows_packed(rows, stride, x, &pack::<8>(x), out),
            _ => {
                let packed = pack::<{ MAX_LEN / 4 }>(x);
                dot_rows_packed(rows, stride, x, packed.get(..n / 4).unwrap_or(&[]), out);
            }
        }
    }
}

/// Compares [`DspDot`] with the reference kernel on pseudo-random rows and vectors of every
/// length from 0 to 131 (past the packed maximum), at every start alignment, with strides
/// equal to and longer than the length and more rows than the bytes hold, extremes (int8
/// ±127 and −128, int16 ±32767 and −32768) included; returns the cases compared and the
/// mismatches.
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
    (cases, mismatches)
}
