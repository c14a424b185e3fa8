//! Earth geometry on WGS84: ECEF ⇄ geodetic, the local East-North-Up frame, azimuth and
//! elevation, and the Earth rotation during signal flight (Sagnac effect).

use crate::{Mat3, Vec3, SPEED_OF_LIGHT};

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 Earth rotation rate (rad/s), the value GPS uses for the Sagnac correction.
pub const OMEGA_EARTH: f64 = 7.292_115_146_7e-5;

const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// Latitude (rad), longitude (rad), ellipsoidal height (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geodetic {
    /// Geodetic latitude (rad).
    pub lat: f64,
    /// Longitude (rad), east positive.
    pub lon: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub height: f64,
}

/// ECEF (m) to geodetic coordinates (iterative, converges to < 1e-4 mm in a few steps).
/// The Earth's centre maps to latitude 0, height −a.
pub fn ecef_to_geodetic(r: &Vec3) -> Geodetic {
    let p2 = r.x * r.x + r.y * r.y;
    let mut z = r.z;
    let mut zk = 0.0;
    let mut v = WGS84_A;
    for _ in 0..20 {
        if libm::fabs(z - zk) < 1e-4 {
            break;
        }
        zk = z;
        let sinp = z / libm::sqrt(p2 + z * z);
        v = WGS84_A / libm::sqrt(1.0 - WGS84_E2 * sinp * sinp);
        z = r.z + v * WGS84_E2 * sinp;
    }
    let (lat, lon) = if p2 > 1e-12 {
        (libm::atan(z / libm::sqrt(p2)), libm::atan2(r.y, r.x))
    } else if r.z > 0.0 {
        (core::f64::consts::FRAC_PI_2, 0.0)
    } else if r.z < 0.0 {
        (-core::f64::consts::FRAC_PI_2, 0.0)
    } else {
        (0.0, 0.0)
    };
    Geodetic { lat, lon, height: libm::sqrt(p2 + z * z) - v }
}

/// Geodetic coordinates to ECEF (m).
pub fn geodetic_to_ecef(g: &Geodetic) -> Vec3 {
    let (sinp, cosp) = (libm::sin(g.lat), libm::cos(g.lat));
    let (sinl, cosl) = (libm::sin(g.lon), libm::cos(g.lon));
    let v = WGS84_A / libm::sqrt(1.0 - WGS84_E2 * sinp * sinp);
    Vec3::new((v + g.height) * cosp * cosl, (v + g.height) * cosp * sinl, (v * (1.0 - WGS84_E2) + g.height) * sinp)
}

/// The rotation from ECEF to the local East-North-Up frame at `at` (rows: E, N, U).
pub fn enu_rotation(at: &Geodetic) -> Mat3 {
    let (sinp, cosp) = (libm::sin(at.lat), libm::cos(at.lat));
    let (sinl, cosl) = (libm::sin(at.lon), libm::cos(at.lon));
    Mat3::new(-sinl, cosl, 0.0, -sinp * cosl, -sinp * sinl, cosp, cosp * cosl, cosp * sinl, sinp)
}

/// An ECEF vector (difference) expressed in the local East-North-Up frame at `at`.
pub fn ecef_to_enu(delta: &Vec3, at: &Geodetic) -> Vec3 {
    enu_rotation(at) * delta
}

/// A receiver position with what every satellite's geometry needs from it, computed once:
/// geodetic coordinates and the ENU rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Site {
    /// Geodetic coordinates of the position.
    pub geodetic: Geodetic,
    /// ECEF → ENU rotation there ([`enu_rotation`]).
    pub enu: Mat3,
}

impl Site {
    /// The site of ECEF position `pos`.
    pub fn at(pos: &Vec3) -> Site {
        let geodetic = ecef_to_geodetic(pos);
        Site { geodetic, enu: enu_rotation(&geodetic) }
    }

    /// [`azimuth_elevation`] of `los` from this site (the same values, bit for bit).
    pub fn azimuth_elevation(&self, los: &Vec3) -> (f64, f64) {
        azimuth_elevation_of_enu(&self.to_enu(los))
    }

    /// The direction `los` (ECEF) in this site's ENU frame.
    pub fn to_enu(&self, los: &Vec3) -> Vec3 {
        self.enu * los
    }

    /// The local up direction (ECEF unit vector): its product with a unit line of sight is
    /// the sine of the elevation (three products instead of [`Self::to_enu`]'s nine).
    pub fn up(&self) -> Vec3 {
        self.enu.row(2).transpose()
    }
}

/// Azimuth in `[0, 2π)` (from north, clockwise) and elevation in `[−π/2, π/2]` (rad) of the
/// direction `los` (ECEF) seen from `at`.
pub fn azimuth_elevation(los: &Vec3, at: &Geodetic) -> (f64, f64) {
    azimuth_elevation_of_enu(&ecef_to_enu(los, at))
}

/// Azimuth and elevation (rad) of a direction given in ENU.
fn azimuth_elevation_of_enu(enu: &Vec3) -> (f64, f64) {
    (azimuth_of_enu(enu), elevation_of_enu(enu))
}

/// Azimuth (from north, clockwise, in `[0, 2π]`) and elevation (in `[−π/2, π/2]`), rad, of a
/// direction given in ENU, to f32 precision: what a fix reports and a token carries (f32
/// degrees), from `atan2f` on the FPU (the f64 `atan2` is software on the Cortex-M4F).
pub fn azimuth_elevation_f32_of_enu(enu: &Vec3) -> (f64, f64) {
    let (e, n, u) = (enu.x as f32, enu.y as f32, enu.z as f32);
    let el = libm::atan2f(u, libm::sqrtf(e * e + n * n));
    let az = libm::atan2f(e, n);
    let az = if az < 0.0 { az + 2.0 * core::f32::consts::PI } else { az };
    (f64::from(az), f64::from(el))
}

/// `(sin x, cos x)` in f32 arithmetic only (|x| up to a few turns: the tokens' angles, the
/// broadcast ionosphere's): `x` reduced by the nearest multiple `k` of π/2 with π/2 in three parts (Cody-Waite: each
/// product with `k` exact), then Cephes' minimax polynomials on |r| ≤ π/4 (S. Moshier, Cephes
/// `sinf.c`), the quadrant chosen by `k mod 4`. Within 2·10⁻⁷ of the exact values (a test
/// against libm), where libm's `sinf` and `cosf` take the Cortex-M4F's software doubles.
pub fn sin_cos_f32(x: f32) -> (f32, f32) {
    const TWO_OVER_PI: f32 = core::f32::consts::FRAC_2_PI;
    // π/2 = P1 + P2 + P3, P1 and P2 with their low bits zero.
    const P1: f32 = 1.570_312_5;
    const P2: f32 = 4.837_513e-4;
    const P3: f32 = 7.549_79e-8;
    let k = x * TWO_OVER_PI;
    let k = if k < 0.0 { k - 0.5 } else { k + 0.5 } as i32;
    let kf = k as f32;
    let r = ((x - kf * P1) - kf * P2) - kf * P3;
    let z = r * r;
    let sin_r = r + r * z * (-1.666_665_5e-1 + z * (8.332_161e-3 + z * -1.951_529_6e-4));
    let cos_r = 1.0 - 0.5 * z + z * z * (4.166_664_6e-2 + z * (-1.388_731_6e-3 + z * 2.443_315_7e-5));
    match k & 3 {
        0 => (sin_r, cos_r),
        1 => (cos_r, -sin_r),
        2 => (-sin_r, -cos_r),
        _ => (-cos_r, sin_r),
    }
}

/// Elevation in `[−π/2, π/2]` (rad) of a direction given in ENU.
pub fn elevation_of_enu(enu: &Vec3) -> f64 {
    libm::atan2(enu.z, libm::sqrt(enu.x * enu.x + enu.y * enu.y))
}

/// Azimuth in `[0, 2π)` (rad, from north, clockwise) of a direction given in ENU.
pub fn azimuth_of_enu(enu: &Vec3) -> f64 {
    let az = libm::atan2(enu.x, enu.y);
    if az < 0.0 {
        az + 2.0 * core::f64::consts::PI
    } else {
        az
    }
}

/// Geometric range (m) from receiver `rx` to a satellite whose ECEF position is taken at the
/// transmission time, including the Earth rotation during the flight (Sagnac term), and the
/// unit line-of-sight vector from receiver to satellite.
pub fn range_with_sagnac(sat: &Vec3, rx: &Vec3) -> (f64, Vec3) {
    let d = sat - rx;
    let r = d.norm();
    let los = if r > 0.0 { d * (1.0 / r) } else { Vec3::zeros() };
    (r + sagnac(sat, rx), los)
}

/// The Sagnac term (m) of the range from receiver `rx` to a satellite whose ECEF position
/// `sat` is taken at the transmission time: the Earth's rotation during the flight.
pub fn sagnac(sat: &Vec3, rx: &Vec3) -> f64 {
    (OMEGA_EARTH / SPEED_OF_LIGHT) * (sat.x * rx.y - sat.y * rx.x)
}

/// The ECEF position of a point given in the frame of `flight_time` seconds earlier, rotated
/// into the frame of the reception time (Earth rotation during signal flight).
pub fn rotate_earth(pos: &Vec3, flight_time: f64) -> Vec3 {
    let a = OMEGA_EARTH * flight_time;
    let (s, c) = (libm::sin(a), libm::cos(a));
    Vec3::new(c * pos.x + s * pos.y, -s * pos.x + c * pos.y, pos.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_sine_and_cosine_follow_libm() {
        // Elevations and azimuths as the tokens give them (−π/2 .. 2π and a turn beyond) and
        // the broadcast ionosphere's pierce-point angles (down to −3π), every 10⁻⁴ rad and the
        // quadrants' edges.
        let mut worst = 0.0f64;
        let edges = (-7..=12).map(|q| q as f32 * core::f32::consts::FRAC_PI_2);
        for x in (-100_000..=70_000).map(|i| i as f32 * 1e-4).chain(edges) {
            let (s, c) = sin_cos_f32(x);
            let exact = f64::from(x);
            worst = worst.max((f64::from(s) - libm::sin(exact)).abs()).max((f64::from(c) - libm::cos(exact)).abs());
        }
        assert!(worst < 2e-7, "{worst}");
    }

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    #[test]
    fn f32_azimuth_and_elevation_follow_the_f64_ones() {
        for (e, n, u) in [(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.3, -0.5, 0.81), (-0.7, -0.1, 0.7), (-1e-9, 1.0, 0.0), (0.0, 0.0, 1.0)] {
            let enu = Vec3::new(e, n, u).normalize();
            let (az, el) = azimuth_elevation_f32_of_enu(&enu);
            assert!((el - elevation_of_enu(&enu)).abs() < 1e-6, "{enu:?}");
            // The azimuth modulo a turn (north can come out as 0 or 2π).
            let d = (az - azimuth_of_enu(&enu)).rem_euclid(2.0 * core::f64::consts::PI);
            assert!(d.min(2.0 * core::f64::consts::PI - d) < 1e-6, "{enu:?} {az}");
            assert!((0.0..=2.0 * core::f64::consts::PI + 1e-6).contains(&az));
        }
    }

    #[test]
    fn geodetic_matches_the_published_ucr_truth() {
        // groundtruth.csv row 0 of the UCR drive gives both forms of the same point.
        let ecef = Vec3::new(-2_430_550.69, -4_703_759.45, 3_544_971.765);
        let g = ecef_to_geodetic(&ecef);
        assert!((g.lat.to_degrees() - 33.982_147_5).abs() < 1e-7);
        assert!((g.lon.to_degrees() + 117.326_535).abs() < 1e-7);
        assert!((g.height - 298.899).abs() < 0.01);
        // smartLoc: TOW 126641.7 point, published as 52.5045700668 N, 13.3736627708 E, 76.0109 m.
        let g = Geodetic { lat: deg(52.504_570_066_8), lon: deg(13.373_662_770_8), height: 76.0109 };
        let r = geodetic_to_ecef(&g);
        assert!((r - Vec3::new(3_785_108.110_7, 899_901.493_9, 5_037_234.457_2)).norm() < 2e-3);
    }

    #[test]
    fn geodetic_round_trip_and_poles() {
        for &(lat, lon, h) in &[(0.0, 0.0, 0.0), (45.0, -120.0, 1000.0), (-89.9, 179.9, -50.0)] {
            let g = Geodetic { lat: deg(lat), lon: deg(lon), height: h };
            let back = ecef_to_geodetic(&geodetic_to_ecef(&g));
            assert!((back.lat - g.lat).abs() < 1e-11 && (back.height - h).abs() < 1e-5);
            assert!((back.lon - g.lon).abs() < 1e-11);
        }
        let pole = ecef_to_geodetic(&Vec3::new(0.0, 0.0, 6_356_752.314_2));
        assert!((pole.lat - core::f64::consts::FRAC_PI_2).abs() < 1e-12 && pole.height.abs() < 1e-3);
        let centre = ecef_to_geodetic(&Vec3::zeros());
        assert_eq!(centre.lat, 0.0);
    }

    #[test]
    fn enu_axes_and_azimuth_elevation() {
        let at = Geodetic { lat: deg(45.0), lon: deg(90.0), height: 0.0 };
        // At lon 90°, east is −X and up is (0, cos φ, sin φ).
        let east = ecef_to_enu(&Vec3::new(-1.0, 0.0, 0.0), &at);
        assert!((east - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let up = Vec3::new(0.0, deg(45.0).cos(), deg(45.0).sin());
        let (_, el) = azimuth_elevation(&up, &at);
        assert!((el - deg(90.0)).abs() < 1e-12);
        let north = Vec3::new(0.0, -deg(45.0).sin(), deg(45.0).cos());
        let (az, el) = azimuth_elevation(&(north + up), &at);
        assert!(az.abs() < 1e-12 && (el - deg(45.0)).abs() < 1e-12);
        let west = Vec3::new(1.0, 0.0, 0.0);
        let (az, _) = azimuth_elevation(&west, &at);
        assert!((az - deg(270.0)).abs() < 1e-12);
    }

    #[test]
    fn sagnac_term_is_the_rotation_of_the_satellite() {
        // The Sagnac-corrected range equals the plain range to the satellite rotated by ωτ.
        let rx = Vec3::new(-2_430_550.0, -4_703_759.0, 3_544_971.0);
        let sat = Vec3::new(-15_000_000.0, -20_000_000.0, 8_000_000.0);
        let (r, _) = range_with_sagnac(&sat, &rx);
        let tau = (sat - rx).norm() / SPEED_OF_LIGHT;
        let rotated = rotate_earth(&sat, tau);
        assert!((r - (rotated - rx).norm()).abs() < 1e-3);
        assert!((r - (sat - rx).norm()).abs() > 1.0);
    }
}
