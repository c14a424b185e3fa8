//! Atmospheric delays for undifferenced (UD) mode: the broadcast Klobuchar ionosphere
//! (IS-GPS-200 20.3.3.5.2.5) and the Saastamoinen troposphere with a standard atmosphere.
//! In single-differenced mode both cancel between rover and base and are not used.

use crate::gnss::geometry::Geodetic;
use crate::gnss::satellite::FREQ_L1;
use crate::SPEED_OF_LIGHT;
use core::f64::consts::PI;

/// Klobuchar coefficients α0..α3 (s, s/sc, s/sc², s/sc³) and β0..β3 (s, ...).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Klobuchar {
    /// Amplitude polynomial α.
    pub alpha: [f64; 4],
    /// Period polynomial β.
    pub beta: [f64; 4],
}

impl Klobuchar {
    /// Coefficients used when a navigation file carries none (RTKLIB's default set, 2004/1/1).
    pub const DEFAULT: Klobuchar =
        Klobuchar { alpha: [0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06], beta: [0.1167e+06, -0.2294e+06, -0.1311e+06, 0.1049e+07] };

    /// Ionospheric delay (m) on GPS L1 for a receiver at `rx`, satellite azimuth / elevation
    /// (rad), at GPS seconds of week `tow`. Zero below the horizon or deep underground.
    pub fn l1_delay(&self, tow: f64, rx: &Geodetic, az: f64, el: f64) -> f64 {
        if rx.height < -1e3 || el <= 0.0 {
            return 0.0;
        }
        let el_sc = el / PI;
        let psi = 0.0137 / (el_sc + 0.11) - 0.022;
        let phi_i = (rx.lat / PI + psi * libm::cos(az)).clamp(-0.416, 0.416);
        let lam_i = rx.lon / PI + psi * libm::sin(az) / libm::cos(phi_i * PI);
        let phi_m = phi_i + 0.064 * libm::cos((lam_i - 1.617) * PI);
        let mut local = 43_200.0 * lam_i + tow;
        local -= libm::floor(local / 86_400.0) * 86_400.0;
        // IS-GPS-200's obliquity factor; the cube by two products (within an ulp or two of
        // `pow`'s, which costs 0.3 M instructions an epoch in software doubles on the MCU).
        let t = 0.53 - el_sc;
        let slant = 1.0 + 16.0 * (t * t * t);
        let [a0, a1, a2, a3] = self.alpha;
        let [b0, b1, b2, b3] = self.beta;
        let amp = (a0 + phi_m * (a1 + phi_m * (a2 + phi_m * a3))).max(0.0);
        let per = (b0 + phi_m * (b1 + phi_m * (b2 + phi_m * b3))).max(72_000.0);
        let x = 2.0 * PI * (local - 50_400.0) / per;
        let vertical = if libm::fabs(x) < 1.57 { 5e-9 + amp * (1.0 + x * x * (-0.5 + x * x / 24.0)) } else { 5e-9 };
        SPEED_OF_LIGHT * slant * vertical
    }

    /// Ionospheric delay (m) on a carrier of `frequency` Hz (first-order 1/f² scaling of L1).
    pub fn delay(&self, tow: f64, rx: &Geodetic, az: f64, el: f64, frequency: f64) -> f64 {
        let scale = (FREQ_L1 / frequency) * (FREQ_L1 / frequency);
        self.l1_delay(tow, rx, az, el) * scale
    }
}

/// Saastamoinen tropospheric delay (m), hydrostatic + wet, standard atmosphere with 70 %
/// relative humidity, for a receiver at `rx` and elevation `el` (rad). Zero below the
/// horizon or outside −100 m .. 10 km height.
pub fn saastamoinen(rx: &Geodetic, el: f64) -> f64 {
    Troposphere::at(rx).slant_delay(el)
}

/// The receiver-dependent part of [`saastamoinen`]: its hydrostatic and wet zenith terms, to
/// compute once per receiver position for every satellite (the same delays, bit for bit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Troposphere {
    /// Hydrostatic and wet numerators of the slant delay; `None` outside −100 m .. 10 km.
    zenith: Option<(f64, f64)>,
}

impl Troposphere {
    /// The zenith terms at `rx`.
    pub fn at(rx: &Geodetic) -> Troposphere {
        if rx.height < -100.0 || rx.height > 1e4 {
            return Troposphere { zenith: None };
        }
        let h = rx.height.max(0.0);
        let pressure = 1013.25 * libm::pow(1.0 - 2.2557e-5 * h, 5.2568);
        let temperature = 15.0 - 6.5e-3 * h + 273.16;
        let humidity = 0.7;
        let e = 6.108 * humidity * libm::exp((17.15 * temperature - 4684.0) / (temperature - 38.45));
        let hydrostatic = 0.002_276_8 * pressure / (1.0 - 0.002_66 * libm::cos(2.0 * rx.lat) - 0.000_28 * h / 1e3);
        let wet = 0.002_277 * (1255.0 / temperature + 0.05) * e;
        Troposphere { zenith: Some((hydrostatic, wet)) }
    }

    /// The delay (m) at elevation `el` (rad); zero below the horizon.
    pub fn slant_delay(&self, el: f64) -> f64 {
        match self.zenith {
            Some((hydrostatic, wet)) if el > 0.0 => {
                let cos_z = libm::cos(PI / 2.0 - el);
                hydrostatic / cos_z + wet / cos_z
            }
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::satellite::FREQ_B1I;

    #[test]
    fn saastamoinen_zenith_delay_is_the_textbook_value() {
        // Sea level, 45°: hydrostatic ≈ 2.31 m, wet ≈ 0.1-0.2 m for 15 °C and 70 % humidity.
        let rx = Geodetic { lat: 45f64.to_radians(), lon: 0.0, height: 0.0 };
        let zenith = saastamoinen(&rx, PI / 2.0);
        assert!((2.40..2.55).contains(&zenith), "{zenith}");
        // Roughly 1/sin(el) at 30°.
        let low = saastamoinen(&rx, 30f64.to_radians());
        assert!((low / zenith - 2.0).abs() < 1e-9);
        assert_eq!(saastamoinen(&rx, -0.1), 0.0);
        let high = Geodetic { height: 2000.0, ..rx };
        assert!(saastamoinen(&high, PI / 2.0) < zenith * 0.85);
    }

    #[test]
    fn klobuchar_matches_a_hand_computation() {
        // Hand-evaluated IS-GPS-200 algorithm at the 14:00 local-time peak.
        let k = Klobuchar { alpha: [1e-8, 0.0, 0.0, 0.0], beta: [100_000.0, 0.0, 0.0, 0.0] };
        let rx = Geodetic { lat: 0.0, lon: 0.0, height: 0.0 };
        let d = k.l1_delay(50_400.0, &rx, 0.0, PI / 2.0);
        let slant = 1.0 + 16.0 * (0.53f64 - 0.5).powi(3);
        // Zenith at longitude 0: the pierce point stays at longitude 0, so local time is
        // 50400 s, x = 0 and the amplitude is α0 whatever the magnetic latitude.
        let expected = SPEED_OF_LIGHT * slant * (5e-9 + 1e-8);
        assert!((d - expected).abs() < 1e-9, "{d} {expected}");
        // At night only the 5 ns floor remains.
        let night = k.l1_delay(0.0, &rx, 0.0, PI / 2.0);
        assert!((night - SPEED_OF_LIGHT * slant * 5e-9).abs() < 1e-9);
        // B1I sees a slightly larger delay than L1.
        assert!(k.delay(50_400.0, &rx, 0.0, PI / 2.0, FREQ_B1I) > d);
        assert_eq!(k.l1_delay(50_400.0, &rx, 0.0, -0.01), 0.0);
    }

    #[test]
    fn default_klobuchar_is_metres_not_kilometres() {
        let rx = Geodetic { lat: 0.6, lon: -2.0, height: 300.0 };
        for tow in [0.0, 30_000.0, 70_000.0] {
            let d = Klobuchar::DEFAULT.l1_delay(tow, &rx, 1.0, 0.3);
            assert!((0.5..30.0).contains(&d), "{d}");
        }
    }
}
