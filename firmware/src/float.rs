//! The firmware's binary64 addition, subtraction and multiplication, the Cortex-M4F's
//! commonest library calls (the solver and the orbits run in `f64`, which its FPU lacks):
//! the `softfloat` crate's fast paths — normal operands, a normal result, correctly rounded —
//! written in Thumb-2 assembly (`float.s`: 40-60 instructions where compiler-builtins' generic
//! routines take about 100), and compiler-builtins' routines for zeros, subnormals,
//! infinities, NaNs and results outside the normal range. These strong definitions of the
//! EABI symbols take the place of compiler-builtins' (weak) ones at link time, so every `f64`
//! addition, subtraction and multiplication of `shared-model` comes here. [`self_test`]
//! checks them on the MCU at every boot against compiler-builtins and against `softfloat`
//! (whose property tests on the host compare it with IEEE-754 hardware).

use core::hint::black_box;

core::arch::global_asm!(include_str!("float.s"), options(raw));

// compiler-builtins' general routines with the soft-float calling convention (its
// `__subdf3` takes the hard-float one; subtraction is the addition of `b` with its sign
// flipped, as there and in `float.s`).
extern "aapcs" {
    fn __adddf3(a: f64, b: f64) -> f64;
    fn __muldf3(a: f64, b: f64) -> f64;
}

/// Operand pairs that reach every branch of the fast paths: any bits; exponents close
/// together (every alignment shift, carries, cancellations); mantissas with their low bits
/// clear (exact sums and products, ties); `b` near `−a` (deep cancellations); exponent sums
/// near the ends of the normal range (products that underflow or overflow); a carrying sum
/// with a `b` of few set bits 33-60 places down (the sticky bit alone below the half place).
fn operands(round: u32, a: u64, r: u64) -> (u64, u64) {
    const EXPONENT: u64 = 0x7FF << 52;
    let ea = (a >> 52) & 0x7FF;
    match round % 6 {
        0 => (a, r),
        1 => (a, (r & !EXPONENT) | ((ea.saturating_sub(r >> 58) & 0x7FF) << 52)),
        2 => {
            let short = !((1u64 << (20 + (r >> 60))) - 1);
            (a & short, ((r & !EXPONENT) | ((ea.saturating_sub(r >> 62) & 0x7FF) << 52)) & short)
        }
        3 => (a, (a ^ (1 << 63)).wrapping_add(r >> 56).wrapping_sub(r >> 60)),
        4 => (a, (r & !EXPONENT) | (((2046 - ea.min(2046) + (r >> 61) + if r & 1 == 0 { 0 } else { 1020 }) & 0x7FF) << 52)),
        _ => {
            let carrying = a | 0x000F_FFFF_FFFF_FFF0;
            let eb = ea.saturating_sub(33 + (r >> 32) % 28).max(1);
            (carrying, (a & (1 << 63)) | (eb << 52) | (r >> 61))
        }
    }
}

/// The three operations on pseudo-random operand pairs ([`operands`]) against
/// compiler-builtins' routines, and against `softfloat` where its fast path answers:
/// `(cases, mismatches)`.
pub fn self_test() -> (u32, u32) {
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut cases, mut mismatches) = (0, 0);
    for round in 0..20_000u32 {
        let (a, b) = operands(round, next(), next());
        let (x, y) = (f64::from_bits(a), f64::from_bits(b));
        let ours = [black_box(x) + black_box(y), black_box(x) - black_box(y), black_box(x) * black_box(y)];
        // SAFETY: compiler-builtins' routines, pure functions of their two arguments.
        let general = unsafe { [__adddf3(x, y), __adddf3(x, f64::from_bits(b ^ (1 << 63))), __muldf3(x, y)] };
        let specification = [softfloat::add(a, b), softfloat::sub(a, b), softfloat::mul(a, b)];
        for ((o, g), s) in ours.iter().zip(general).zip(specification) {
            cases += 1;
            let differs = o.to_bits() != g.to_bits() || s.is_some_and(|s| s != o.to_bits());
            mismatches += u32::from(differs);
        }
    }
    (cases, mismatches)
}
