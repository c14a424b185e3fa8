//! Atmospheric delays for undifferenced (UD) mode: the broadcast Klobuchar ionosphere
//! (IS-GPS-200 20.3.3.5.2.5) and the Saastamoinen troposphere with a standard atmosphere.
//! In single-differenced mode both cancel between rover and base and are not used.

use crate::gnss::geometry::{sin_cos_f32, Geodetic};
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
        self.l1_delay_with(tow, rx, (libm::sin(az), libm::cos(az)), el, libm::cos)
    }

    /// [`Self::l1_delay`] from the azimuth's sine and cosine, with the pierce point's cosines
    /// by `cos`.
    #[inline]
    fn l1_delay_with(&self, tow: f64, rx: &Geodetic, (sin_az, cos_az): (f64, f64), el: f64, cos: impl Fn(f64) -> f64) -> f64 {
        if rx.height < -1e3 || el <= 0.0 {
            return 0.0;
        }
        let el_sc = el / PI;
        let psi = 0.0137 / (el_sc + 0.11) - 0.022;
        let phi_i = (rx.lat / PI + psi * cos_az).clamp(-0.416, 0.416);
        let lam_i = rx.lon / PI + psi * sin_az / cos(phi_i * PI);
        let phi_m = phi_i + 0.064 * cos((lam_i - 1.617) * PI);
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
        self.l1_delay(tow, rx, az, el) * l1_scale(frequency)
    }

    /// [`Self::delay`] toward the unit direction `enu` (east, north, up) in f32 angles: the
    /// azimuth's sine and cosine as `e/h` and `n/h` (`h` the horizontal part), the elevation
    /// by `atan2f`, the pierce point's cosines by [`sin_cos_f32`]; the model's arithmetic in
    /// f64 as [`Self::delay`]'s. Within micrometres of [`Self::delay`] (the angles' f32
    /// rounding, 10⁻⁷ rad), without its five trigonometric calls in software doubles on the
    /// Cortex-M4F.
    pub fn delay_toward(&self, tow: f64, rx: &Geodetic, enu: [f32; 3], frequency: f64) -> f64 {
        let [e, n, u] = enu;
        let horizontal = libm::sqrtf(e * e + n * n);
        // At the zenith the azimuth is atan2(0, 0) = 0, as in `azimuth_of_enu`.
        let (sin_az, cos_az) = if horizontal > 0.0 { (e / horizontal, n / horizontal) } else { (0.0, 1.0) };
        let el = f64::from(libm::atan2f(u, horizontal));
        let cos = |x: f64| f64::from(sin_cos_f32(x as f32).1);
        self.l1_delay_with(tow, rx, (f64::from(sin_az), f64::from(cos_az)), el, cos) * l1_scale(frequency)
    }
}

/// The first-order ionosphere's factor from L1 to a carrier of `frequency` Hz, `(f_L1/f)²`.
fn l1_scale(frequency: f64) -> f64 {
    (FREQ_L1 / frequency) * (FREQ_L1 / frequency)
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
        if el > 0.0 {
            self.slant_delay_at_sine(libm::cos(PI / 2.0 - el))
        } else {
            0.0
        }
    }

    /// The delay (m) at the elevation whose sine is `sin_el`; zero at and below the horizon.
    pub fn slant_delay_at_sine(&self, sin_el: f64) -> f64 {
        match self.zenith {
            Some((hydrostatic, wet)) if sin_el > 0.0 => hydrostatic / sin_el + wet / sin_el,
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

    /// The f32-angle delays toward a direction follow the f64 ones from its azimuth and
    /// elevation: within 5 µm over the sky, sites and times of a week (1.3 µm measured; a tenth of a
    /// millimetre would already be far below the models' own error).
    #[test]
    fn delays_toward_a_direction_follow_the_f64_angles() {
        let mut worst = 0.0f64;
        for (lat, lon, height) in [(0.6, -2.0, 300.0), (-0.7, 2.5, 10.0), (1.2, 0.1, 2000.0), (0.0, 3.1, 0.0)] {
            let rx = Geodetic { lat, lon, height };
            let troposphere = Troposphere::at(&rx);
            for tow in [0.0, 30_000.0, 50_400.0, 70_000.0, 604_000.0] {
                for az_step in 0..24 {
                    for el_step in 1..18 {
                        let (az, el) = (f64::from(az_step) * PI / 12.0, f64::from(el_step) * PI / 36.0);
                        let enu = [libm::sin(az) * libm::cos(el), libm::cos(az) * libm::cos(el), libm::sin(el)].map(|v| v as f32);
                        let fast = Klobuchar::DEFAULT.delay_toward(tow, &rx, enu, FREQ_B1I) + troposphere.slant_delay_at_sine(f64::from(enu[2]));
                        let exact = Klobuchar::DEFAULT.delay(tow, &rx, az, el, FREQ_B1I) + troposphere.slant_delay(el);
                        worst = worst.max((fast - exact).abs());
                    }
                }
            }
        }
        assert!(worst < 5e-6, "{worst}");
        let rx = Geodetic { lat: 0.6, lon: -2.0, height: 300.0 };
        assert_eq!(Klobuchar::DEFAULT.delay_toward(0.0, &rx, [0.0, 1.0, -0.01], FREQ_L1), 0.0, "below the horizon");
        assert_eq!(Troposphere::at(&rx).slant_delay_at_sine(0.0), 0.0);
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
