//! The int8 dot product on the Cortex-M4's DSP instructions: four bytes of weights and four
//! of activations per 32-bit load, split into sign-extended halfword pairs (`SXTB16`, and
//! `SXTB16 …, ROR #8` for the odd bytes) and multiply-accumulated two at a time (`SMLAD`).
//! SMLAD's sum wraps like the reference kernel's, so the result equals
//! [`shared_model::inference::kernels::dot_i8`] for every input; [`self_test`] checks that on
//! the MCU itself at every boot.

use shared_model::inference::kernels::{dot_i8, DotI8};

/// The DSP kernel.
#[derive(Clone, Copy, Debug, Default)]
pub struct DspDot;

/// `acc + Σ w_k·x_k` over four packed int8 lanes.
#[inline(always)]
fn smlad4(acc: i32, w: u32, x: u32) -> i32 {
    let out: i32;
    // SAFETY: register-only arithmetic (no memory, no stack, flags untouched: SMLAD only
    // sets the sticky Q flag, which nothing here reads).
    unsafe {
        core::arch::asm!(
            "sxtb16 {we}, {w}",
            "sxtb16 {wo}, {w}, ror #8",
            "sxtb16 {xe}, {x}",
            "sxtb16 {xo}, {x}, ror #8",
            "smlad {acc}, {we}, {xe}, {acc}",
            "smlad {acc}, {wo}, {xo}, {acc}",
            w = in(reg) w,
            x = in(reg) x,
            we = out(reg) _,
            wo = out(reg) _,
            xe = out(reg) _,
            xo = out(reg) _,
            acc = inout(reg) acc => out,
            options(pure, nomem, nostack),
        );
    }
    out
}

impl DotI8 for DspDot {
    fn dot(weights: &[u8], x: &[i8]) -> i32 {
        let n = weights.len().min(x.len());
        let (w, x) = (weights.get(..n).unwrap_or(&[]), x.get(..n).unwrap_or(&[]));
        let mut acc = 0i32;
        let (w4, x4) = (w.chunks_exact(4), x.chunks_exact(4));
        let (w_tail, x_tail) = (w4.remainder(), x4.remainder());
        for (a, b) in w4.zip(x4) {
            let (Ok(a), Ok(b)) = (<[u8; 4]>::try_from(a), <[i8; 4]>::try_from(b)) else { continue };
            acc = smlad4(acc, u32::from_le_bytes(a), u32::from_le_bytes(b.map(|v| v as u8)));
        }
        acc.wrapping_add(dot_i8(w_tail, x_tail))
    }
}

/// Compares [`DspDot`] with the reference kernel on pseudo-random vectors of every length
/// from 0 to 131, at every start alignment, extremes (±127, −128) included; returns the
/// cases compared and the mismatches.
pub fn self_test() -> (u32, u32) {
    let mut state = 0x2545_F491_u32;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state
    };
    let mut w = [0u8; 136];
    let mut x = [0i8; 136];
    let (mut cases, mut mismatches) = (0, 0);
    for round in 0..4 {
        for (a, b) in w.iter_mut().zip(x.iter_mut()) {
            let (r, s) = (next(), next());
            // Round 0: the extremes only; then uniform bytes.
            (*a, *b) = if round == 0 { ([0x80, 0x7F, 0x81][(r % 3) as usize], [-128, 127, -127][(s % 3) as usize]) } else { (r as u8, s as i8) };
        }
        for start in 0..4 {
            for len in 0..132 {
                let (Some(ws), Some(xs)) = (w.get(start..start + len), x.get(start..start + len)) else { continue };
                cases += 1;
                mismatches += u32::from(DspDot::dot(ws, xs) != dot_i8(ws, xs));
            }
        }
    }
    (cases, mismatches)
}
