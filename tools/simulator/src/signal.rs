//! Signal models: the code tracking loop's response to a direct + reflected signal (coherent
//! early-minus-late discriminator on triangular correlation functions), clear-sky C/N0,
//! thermal noise of code and Doppler, knife-edge diffraction loss.

/// Correlation of a PRN code at an offset of `x` chips (triangle of unit height).
fn correlation(x: f64) -> f64 {
    (1.0 - x.abs()).max(0.0)
}

/// Early-minus-late discriminator at replica offset `e` (chips) with spacing `spacing`
/// (chips), direct signal at 0 and a reflection `tau` chips later with in-phase relative
/// amplitude `a = α cos φ`.
fn discriminator(e: f64, tau: f64, a: f64, spacing: f64) -> f64 {
    let r = |x: f64| correlation(x) + a * correlation(x - tau);
    r(e - spacing / 2.0) - r(e + spacing / 2.0)
}

/// Code tracking error (chips) of a coherent early-minus-late DLL locked on direct + reflected
/// signal: the zero of the discriminator nearest the direct path's correlation peak.
pub fn dll_error_chips(alpha: f64, tau_chips: f64, phase: f64, spacing: f64) -> f64 {
    let a = alpha * phase.cos();
    if a.abs() < 1e-12 || tau_chips <= 0.0 {
        return 0.0;
    }
    // Scan for the rising zero crossings (stable lock points), take the one nearest 0.
    let (lo, hi) = (-1.0, tau_chips + 1.0);
    let steps = 400;
    let h = (hi - lo) / f64::from(steps);
    let mut best: Option<f64> = None;
    let mut prev = discriminator(lo, tau_chips, a, spacing);
    for k in 1..=steps {
        let x = lo + h * f64::from(k);
        let cur = discriminator(x, tau_chips, a, spacing);
        if prev < 0.0 && cur >= 0.0 {
            let (mut a0, mut b0) = (x - h, x);
            for _ in 0..50 {
                let m = (a0 + b0) / 2.0;
                if discriminator(m, tau_chips, a, spacing) < 0.0 {
                    a0 = m;
                } else {
                    b0 = m;
                }
            }
            let root = (a0 + b0) / 2.0;
            if best.is_none_or(|b: f64| root.abs() < b.abs()) {
                best = Some(root);
            }
        }
        prev = cur;
    }
    best.unwrap_or(0.0)
}

/// Clear-sky C/N0 (dB-Hz) of an L1 signal at elevation `el` (rad) for a patch antenna:
/// about 48 dB-Hz at zenith, 36 at 5°.
pub fn clear_sky_cn0(el: f64) -> f64 {
    let s = el.sin().clamp(0.0, 1.0);
    48.0 - 14.0 * (1.0 - s).powi(2)
}

/// DLL thermal-noise σ (m): chip length `chip_m`, spacing `spacing` chips, loop bandwidth
/// 1 Hz, 20 ms integration (Kaplan & Hegarty, early-minus-late power discriminator).
pub fn code_noise_sigma(cn0_dbhz: f64, chip_m: f64, spacing: f64) -> f64 {
    let cn0 = 10f64.powf(cn0_dbhz / 10.0);
    let (bandwidth, t) = (1.0, 0.02);
    chip_m * (bandwidth * spacing / (2.0 * cn0) * (1.0 + 2.0 / (t * cn0 * (2.0 - spacing)))).sqrt()
}

/// Range-rate (Doppler) noise σ (m/s): 2 cm/s at 45 dB-Hz, growing with lower C/N0.
pub fn range_rate_noise_sigma(cn0_dbhz: f64) -> f64 {
    0.02 * 10f64.powf((45.0 - cn0_dbhz) / 20.0)
}

/// Knife-edge diffraction loss (dB) for the Fresnel-Kirchhoff parameter `nu` (ITU-R P.526).
pub fn knife_edge_loss_db(nu: f64) -> f64 {
    if nu <= -0.78 {
        0.0
    } else {
        6.9 + 20.0 * (((nu - 0.1).powi(2) + 1.0).sqrt() + nu - 0.1).log10()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dll_error_matches_the_closed_form_for_short_delays() {
        // For τ < spacing/2 and an in-phase reflection the lock point solves
        // 2ε + a(2ε − 2τ) = 0, i.e. ε = aτ / (1 + a).
        let (a, tau) = (0.5, 0.2);
        assert!((dll_error_chips(a, tau, 0.0, 1.0) - a * tau / (1.0 + a)).abs() < 1e-9);
        // Out of phase: negative error −aτ/(1 − a).
        assert!((dll_error_chips(a, tau, std::f64::consts::PI, 1.0) + a * tau / (1.0 - a)).abs() < 1e-9);
        // Long delays (beyond 1 + spacing/2 chips) leave the direct peak alone.
        assert!(dll_error_chips(0.5, 2.0, 0.0, 1.0).abs() < 1e-9);
        assert_eq!(dll_error_chips(0.0, 0.3, 0.0, 1.0), 0.0);
        // A narrower correlator suffers less from a mid-range reflection.
        assert!(dll_error_chips(0.5, 0.8, 0.0, 0.2).abs() < dll_error_chips(0.5, 0.8, 0.0, 1.0).abs());
    }

    #[test]
    fn noise_and_losses_are_physical() {
        // GPS C/A (293 m chips), 0.5-chip spacing, 45 dB-Hz: about 0.8 m.
        let s = code_noise_sigma(45.0, 293.05, 0.5);
        assert!((0.6..1.0).contains(&s), "{s}");
        assert!(code_noise_sigma(30.0, 293.05, 0.5) > 4.0 * s);
        assert!((clear_sky_cn0(std::f64::consts::FRAC_PI_2) - 48.0).abs() < 1e-12);
        assert!(clear_sky_cn0(5f64.to_radians()) < 37.0);
        // Grazing incidence on the edge (ν = 0) costs 6 dB.
        assert!((knife_edge_loss_db(0.0) - 6.0).abs() < 0.1);
        assert!(knife_edge_loss_db(2.0) > 15.0);
        assert_eq!(knife_edge_loss_db(-1.0), 0.0);
    }
}
