//! The firmware's binary64 addition, subtraction and multiplication, the Cortex-M4F's
//! commonest library calls (the solver and the orbits run in `f64`, which its FPU lacks):
//! [`softfloat`]'s bit-exact fast paths, and compiler-builtins' general routines for zeros,
//! subnormals, infinities, NaNs and results outside the normal range. These strong
//! definitions of the EABI symbols take the place of compiler-builtins' (weak) ones at link
//! time, so every `f64` operation of `shared-model` comes here. [`self_test`] compares them
//! with the general routines on the MCU at every boot.

// compiler-builtins' general routines with the soft-float calling convention (its
// `__subdf3` takes the hard-float one; subtraction is the addition of `b` with its sign
// flipped, as there).
extern "aapcs" {
    fn __adddf3(a: f64, b: f64) -> f64;
    fn __muldf3(a: f64, b: f64) -> f64;
}

/// `b` with its sign bit flipped (no arithmetic: no library call).
fn negated(b: f64) -> f64 {
    f64::from_bits(b.to_bits() ^ (1 << 63))
}

/// `a + b` (the EABI's double addition).
#[no_mangle]
pub extern "aapcs" fn __aeabi_dadd(a: f64, b: f64) -> f64 {
    // SAFETY: compiler-builtins' addition, a pure function of its two arguments.
    softfloat::add(a.to_bits(), b.to_bits()).map_or_else(|| unsafe { __adddf3(a, b) }, f64::from_bits)
}

/// `a − b` (the EABI's double subtraction).
#[no_mangle]
pub extern "aapcs" fn __aeabi_dsub(a: f64, b: f64) -> f64 {
    // SAFETY: as in `__aeabi_dadd`.
    softfloat::sub(a.to_bits(), b.to_bits()).map_or_else(|| unsafe { __adddf3(a, negated(b)) }, f64::from_bits)
}

/// `a · b` (the EABI's double multiplication).
#[no_mangle]
pub extern "aapcs" fn __aeabi_dmul(a: f64, b: f64) -> f64 {
    // SAFETY: as in `__aeabi_dadd`.
    softfloat::mul(a.to_bits(), b.to_bits()).map_or_else(|| unsafe { __muldf3(a, b) }, f64::from_bits)
}

/// The fast paths against compiler-builtins' routines on pseudo-random operand pairs (any
/// bits; exponents close together, for cancellations and carries; every special class):
/// `(cases, mismatches)`, a case counted when the fast path answered.
pub fn self_test() -> (u32, u32) {
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut cases, mut mismatches) = (0, 0);
    for round in 0..4000u32 {
        let (a, mut b) = (next(), next());
        if round % 2 == 1 {
            // b's exponent within 64 of a's.
            let exponent = ((a >> 52) & 0x7FF).saturating_sub(b >> 58) & 0x7FF;
            b = (b & !(0x7FF << 52)) | (exponent << 52);
        }
        // SAFETY: as in `__aeabi_dadd`.
        let general = unsafe { [__adddf3(f64::from_bits(a), f64::from_bits(b)), __adddf3(f64::from_bits(a), negated(f64::from_bits(b))), __muldf3(f64::from_bits(a), f64::from_bits(b))] };
        let fast = [softfloat::add(a, b), softfloat::sub(a, b), softfloat::mul(a, b)];
        for (f, g) in fast.iter().zip(general) {
            if let Some(f) = f {
                cases += 1;
                mismatches += u32::from(*f != g.to_bits());
            }
        }
    }
    (cases, mismatches)
}
