//! IEEE-754 binary64 addition and multiplication for a core without a double-precision FPU
//! (the Cortex-M4F), on integer operations alone: the common case — normal operands and a
//! normal result — in a few dozen instructions, where the generic soft-float routines take
//! about a hundred. Every result is the correctly rounded one (round to nearest, ties to
//! even), bit for bit what IEEE-754 hardware returns; the other cases (zeros, subnormals,
//! infinities, NaNs, a subnormal or overflowing result) return `None` for the caller's
//! general routine. The operands and results are raw bit patterns (`f64::to_bits`).
//!
//! This is the specification of the firmware's Thumb-2 assembly (`firmware/src/float.s`,
//! the same algorithm step by step): the property tests here compare it with the host's FPU,
//! and the firmware's boot self-test compares the assembly with it on the MCU.
#![no_std]
#![forbid(unsafe_code)]

const SIGN: u64 = 1 << 63;
const FRACTION: u64 = (1 << 52) - 1;
const IMPLICIT: u64 = 1 << 52;
/// Exponent field of infinities and NaNs.
const EXPONENT_SPECIAL: u32 = 0x7FF;
/// Past this exponent difference the smaller operand lies below a quarter of the larger one's
/// last place.
const NEGLIGIBLE_EXPONENT_GAP: u32 = 60;
/// A remainder word's value of one half of the last place.
const HALF: u32 = 1 << 31;

/// The exponent field of a normal number, `None` for zero, subnormals, infinities and NaNs.
#[inline(always)]
fn normal_exponent(bits: u64) -> Option<u32> {
    let e = (bits >> 52) as u32 & EXPONENT_SPECIAL;
    (e.wrapping_sub(1) < EXPONENT_SPECIAL - 1).then_some(e)
}

/// The double of `sign`, exponent field `exponent` (at least 1) and 53-bit `mantissa` (the
/// implicit bit included, so it carries into the exponent field), plus one last place when
/// `round_up`; `None` when the exponent, before or after rounding, is past the normal range.
#[inline(always)]
fn assemble(sign: u64, exponent: u32, mantissa: u64, round_up: bool) -> Option<u64> {
    if exponent >= EXPONENT_SPECIAL {
        return None;
    }
    let bits = sign | ((u64::from(exponent - 1) << 52) + mantissa + u64::from(round_up));
    ((bits >> 52) as u32 & EXPONENT_SPECIAL != EXPONENT_SPECIAL).then_some(bits)
}

/// Whether a mantissa whose lowest bit is `odd` and whose remainder below the last place is
/// `remainder` (its bits from the half place down; a lost tail jammed into the lowest bit)
/// rounds up, to nearest with ties to even.
#[inline(always)]
fn rounds_up(remainder: u32, odd: bool) -> bool {
    remainder > HALF || (remainder == HALF && odd)
}

/// `m >> gap` (`gap` ≤ [`NEGLIGIBLE_EXPONENT_GAP`]) and the 32 bits shifted out below it,
/// the first at the top, any further ones jammed into the lowest bit — on 32-bit words, the
/// Cortex-M's.
#[inline(always)]
fn align(m: u64, gap: u32) -> (u64, u32) {
    let (hi, lo) = ((m >> 32) as u32, m as u32);
    match gap {
        0 => (m, 0),
        1..=31 => ((u64::from(hi >> gap) << 32) | u64::from((lo >> gap) | (hi << (32 - gap))), lo << (32 - gap)),
        32 => (u64::from(hi), lo),
        _ => {
            let g = gap - 32;
            let remainder = (lo >> g) | (hi << (32 - g)) | u32::from(lo << (32 - g) != 0);
            (u64::from(hi >> g), remainder)
        }
    }
}

/// `a + b`, correctly rounded, when both are normal and so is the (non-zero) result; `+0`
/// for `x + (−x)`; `None` otherwise.
#[inline(always)]
pub fn add(a: u64, b: u64) -> Option<u64> {
    let (ea, eb) = (normal_exponent(a)?, normal_exponent(b)?);
    // |a| ≥ |b| from here on.
    let (a, b, ea, eb) = if a & !SIGN >= b & !SIGN { (a, b, ea, eb) } else { (b, a, eb, ea) };
    let gap = ea - eb;
    if gap > NEGLIGIBLE_EXPONENT_GAP {
        // |b| < 2^(ea − 1023 − 60): below half of a's last place on either side, so the
        // nearest double is a itself.
        return Some(a);
    }
    let ma = (a & FRACTION) | IMPLICIT;
    let (mb, remainder) = align((b & FRACTION) | IMPLICIT, gap);
    let sign = a & SIGN;
    if (a ^ b) & SIGN == 0 {
        let sum = ma + mb;
        if sum >> 53 != 0 {
            let remainder = (remainder >> 1) | ((sum as u32) << 31) | (remainder & 1);
            let sum = sum >> 1;
            return assemble(sign, ea + 1, sum, rounds_up(remainder, sum & 1 == 1));
        }
        return assemble(sign, ea, sum, rounds_up(remainder, sum & 1 == 1));
    }
    // ma − mb − remainder, over 96 bits.
    let remainder = remainder.wrapping_neg();
    let difference = ma - mb - u64::from(remainder != 0);
    if difference >> 52 != 0 {
        return assemble(sign, ea, difference, rounds_up(remainder, difference & 1 == 1));
    }
    if gap >= 2 {
        // The leading bit one place down (|b| < |a| / 2): shifted back, with the remainder's
        // top bit; the jammed tail stays below the half place.
        let shifted = (difference << 1) | u64::from(remainder >> 31);
        return assemble(sign, ea.checked_sub(1).filter(|e| *e >= 1)?, shifted, rounds_up(remainder << 1, shifted & 1 == 1));
    }
    // Cancellation (gap 0 or 1): exact, the remainder at most its top bit.
    let doubled = (difference << 1) | u64::from(remainder >> 31);
    if doubled == 0 {
        return Some(0);
    }
    let shift = doubled.leading_zeros() - 10;
    let exponent = ea.checked_sub(shift).filter(|e| *e >= 1)?;
    assemble(sign, exponent, (doubled << shift) >> 1, false)
}

/// `a − b` as [`add`] (`b` with its sign flipped).
#[inline(always)]
pub fn sub(a: u64, b: u64) -> Option<u64> {
    add(a, b ^ SIGN)
}

/// The 106-bit product of two 53-bit integers as (high, low) 64-bit words, from four 32 × 32
/// multiplications.
#[inline(always)]
fn wide_product(a: u64, b: u64) -> (u64, u64) {
    let (al, ah) = (a & 0xFFFF_FFFF, a >> 32);
    let (bl, bh) = (b & 0xFFFF_FFFF, b >> 32);
    let low = al * bl;
    // Each cross product is below 2^53: their sum fits.
    let middle = al * bh + ah * bl;
    let (lo, carry) = low.overflowing_add(middle << 32);
    (ah * bh + (middle >> 32) + u64::from(carry), lo)
}

/// `a · b`, correctly rounded, when both are normal and so is the result; `None` otherwise.
#[inline(always)]
pub fn mul(a: u64, b: u64) -> Option<u64> {
    let (ea, eb) = (normal_exponent(a)?, normal_exponent(b)?);
    let (mut hi, mut lo) = wide_product((a & FRACTION) | IMPLICIT, (b & FRACTION) | IMPLICIT);
    // The product lies in [2^104, 2^106); moved to [2^105, 2^106), its top 53 bits are the
    // mantissa, bit 52 the round bit, the rest sticky.
    let mut exponent = ea + eb;
    if hi >> 41 == 0 {
        hi = (hi << 1) | (lo >> 63);
        lo <<= 1;
        exponent -= 1;
    }
    // A result below the normal range rounds at a coarser place: the general routine's case.
    let exponent = exponent.checked_sub(1022).filter(|e| *e >= 1)?;
    let mantissa = (hi << 11) | (lo >> 53);
    let round = lo >> 52 & 1 == 1;
    let sticky = lo & FRACTION != 0;
    assemble((a ^ b) & SIGN, exponent, mantissa, round && (sticky || mantissa & 1 == 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check_add(a: u64, b: u64) {
        let exact = (f64::from_bits(a) + f64::from_bits(b)).to_bits();
        match add(a, b) {
            Some(r) => assert_eq!(r, exact, "{:e} + {:e}", f64::from_bits(a), f64::from_bits(b)),
            None => {
                let normal = |x: u64| normal_exponent(x).is_some();
                assert!(
                    !normal(a) || !normal(b) || !normal(exact),
                    "fast path refused {:e} + {:e} = {:e}",
                    f64::from_bits(a),
                    f64::from_bits(b),
                    f64::from_bits(exact)
                );
            }
        }
        let exact = (f64::from_bits(a) - f64::from_bits(b)).to_bits();
        if let Some(r) = sub(a, b) {
            assert_eq!(r, exact);
        }
    }

    fn check_mul(a: u64, b: u64) {
        let exact = (f64::from_bits(a) * f64::from_bits(b)).to_bits();
        match mul(a, b) {
            Some(r) => assert_eq!(r, exact, "{:e} · {:e}", f64::from_bits(a), f64::from_bits(b)),
            None => {
                let normal = |x: u64| normal_exponent(x).is_some();
                // Refused only for a non-normal operand or a product at or below the
                // smallest normal's range (its rounding may still land on a normal).
                let tiny = f64::from_bits(exact).abs() <= f64::MIN_POSITIVE * 2.0;
                assert!(!normal(a) || !normal(b) || !normal(exact) || tiny, "fast path refused {:e} · {:e}", f64::from_bits(a), f64::from_bits(b));
            }
        }
    }

    /// Bit patterns with the exponent drawn near `centre` and the fraction's ends often all
    /// ones or zeros (carries, ties and cancellations).
    fn near(centre: u64) -> impl Strategy<Value = u64> {
        (any::<bool>(), 0u64..8, prop_oneof![Just(0u64), Just(FRACTION), Just(FRACTION - 1), Just(1u64), any::<u64>()], any::<u64>()).prop_map(
            move |(s, d, f, mix)| {
                let fraction = (f ^ (mix & 0x00F0_0000_000F)) & FRACTION;
                (u64::from(s) << 63) | ((centre + d).min(u64::from(EXPONENT_SPECIAL)) << 52) | fraction
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        #[test]
        fn random_bits_match_the_hardware(a in any::<u64>(), b in any::<u64>()) {
            check_add(a, b);
            check_mul(a, b);
        }

        #[test]
        fn close_exponents_match_the_hardware((a, b) in (0u64..0x7FF, 0u64..3, 0u64..70).prop_flat_map(|(e, a_gap, b_gap)| (near(e.saturating_sub(a_gap)), near(e.saturating_sub(b_gap))))) {
            // Cancellations, carries and every alignment shift, at every exponent.
            check_add(a, b);
            check_mul(a, b);
        }

        #[test]
        fn short_mantissas_match_the_hardware(a in any::<u64>(), b in any::<u64>(), low in 20u32..30) {
            // Significands of at most 53 − low bits: exact sums and products, and ties.
            let short = |x: u64| x & !((1 << low) - 1);
            check_add(short(a), short(b));
            check_mul(short(a), short(b));
            check_mul(short(a), short(b) & !(0x3FF << 52) | (0x3FF << 52));
        }

        #[test]
        fn products_at_the_range_ends_match_the_hardware((a, b) in (1u64..0x7FE, -4i64..4, any::<bool>()).prop_flat_map(|(ea, d, top)| {
            // Exponent sums at the underflow (ea + eb ≈ 1023) and overflow (≈ 3069) ends.
            let target = if top { 3069i64 } else { 1023 };
            let eb = (target + d - ea as i64).clamp(1, 0x7FE) as u64;
            (near(ea), near(eb))
        })) {
            check_mul(a, b);
        }
    }

    #[test]
    fn ties_carries_and_edges_match_the_hardware() {
        let values = [
            1.0f64,
            -1.0,
            1.5,
            0.1,
            3.0,
            f64::MAX,
            -f64::MAX,
            f64::MIN_POSITIVE,
            2.0 * f64::MIN_POSITIVE,
            1.0 + f64::EPSILON,
            1.0 - f64::EPSILON / 2.0,
            2f64.powi(53),
            2f64.powi(-1022),
            0.0,
            -0.0,
            f64::INFINITY,
            f64::NAN,
            5e-324,
            6.0e6,
            2.6e7,
            299_792_458.0,
        ];
        for &x in &values {
            for &y in &values {
                for (a, b) in [
                    (x, y),
                    (x, y * (1.0 + f64::EPSILON)),
                    (x, y / 3.0),
                    (x, -x * (1.0 + f64::EPSILON)),
                    (x, x * 2f64.powi(-53)),
                    (x, x * 2f64.powi(-54)),
                    (x, -x * 2f64.powi(-54)),
                    (x, x * 2f64.powi(-61)),
                    (x, -x * 2f64.powi(-62)),
                ] {
                    check_add(a.to_bits(), b.to_bits());
                    check_mul(a.to_bits(), b.to_bits());
                }
            }
        }
        assert_eq!(add(1.0f64.to_bits(), (-1.0f64).to_bits()), Some(0), "x + (−x) is +0");
        assert_eq!(add(f64::MAX.to_bits(), f64::MAX.to_bits()), None, "overflow is the general routine's");
        assert_eq!(mul(f64::MIN_POSITIVE.to_bits(), 0.5f64.to_bits()), None, "a subnormal product is the general routine's");
        assert_eq!(mul(3.0f64.to_bits(), 7.0f64.to_bits()), Some(21.0f64.to_bits()));
    }
}
