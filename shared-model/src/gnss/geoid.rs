//! The geoid undulation `N` (EGM2008), for the geoid separation of NMEA's GGA: a height above
//! mean sea level is the ellipsoidal height less `N`. From a 3° grid of centimetres in flash
//! (61 × 121 `i16`, 14 762 bytes; `geoid/grid.rs`, written by `cargo xtask geoid-grid` from the
//! `egm2008` crate), interpolated bilinearly as that crate does: the same value within the
//! grid's centimetre rounding (tested against the crate). A 3° grid smooths the geoid's
//! shorter wavelengths, which the full model resolves.

mod grid;

use grid::GRID;

/// Grid spacing (degrees).
const SPACING_DEG: f64 = 3.0;

/// `N` (m) at geodetic latitude `lat` and longitude `lon` (radians); 0 for a non-finite input.
/// Latitudes are clamped to ±90°, longitudes taken modulo 360°.
pub fn undulation_m(lat: f64, lon: f64) -> f64 {
    if !(lat.is_finite() && lon.is_finite()) {
        return 0.0;
    }
    let rows = GRID.len() - 1;
    let y = ((lat.to_degrees() + 90.0) / SPACING_DEG).clamp(0.0, rows as f64);
    let lon_deg = lon.to_degrees() + 180.0;
    let x = (lon_deg - 360.0 * libm::floor(lon_deg / 360.0)) / SPACING_DEG;
    let (r, c) = ((y as usize).min(rows - 1), (x as usize).min(GRID[0].len() - 2));
    let (fy, fx) = (y - r as f64, x - c as f64);
    let at = |r: usize, c: usize| GRID.get(r).and_then(|row| row.get(c)).map_or(0.0, |cm| f64::from(*cm) / 100.0);
    let (south, north) = (at(r, c) + fx * (at(r, c + 1) - at(r, c)), at(r + 1, c) + fx * (at(r + 1, c + 1) - at(r + 1, c)));
    south + fy * (north - south)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Anywhere on the globe, the `egm2008` crate's value within the grid's centimetre
        /// rounding (and the crate's f32 arithmetic).
        #[test]
        fn follows_the_egm2008_crate(lat in -90.0f64..=90.0, lon in -180.0f64..=180.0) {
            let theirs = f64::from(egm2008::geoid_height(lat as f32, lon as f32).unwrap());
            let ours = undulation_m(lat.to_radians(), lon.to_radians());
            prop_assert!((ours - theirs).abs() < 0.006, "{lat}, {lon}: {ours} against {theirs}");
        }
    }

    #[test]
    fn nodes_cells_and_the_edges() {
        let deg = f64::to_radians;
        // The grid's nodes: (0°, 0°) and the poles' rows (one value each).
        assert!((undulation_m(0.0, 0.0) - f64::from(GRID[30][60]) / 100.0).abs() < 1e-12);
        assert!((undulation_m(deg(90.0), deg(17.0)) - f64::from(GRID[60][0]) / 100.0).abs() < 1e-9);
        // Longitude wraps: 180° and −180° are one meridian, 181° is −179°.
        assert!((undulation_m(deg(10.0), deg(180.0)) - undulation_m(deg(10.0), deg(-180.0))).abs() < 1e-9);
        assert!((undulation_m(deg(10.0), deg(181.0)) - undulation_m(deg(10.0), deg(-179.0))).abs() < 1e-9);
        // A cell's centre is the mean of its corners.
        let mean = (GRID[31][61] + GRID[31][62] + GRID[32][61] + GRID[32][62]) as f64 / 400.0;
        assert!((undulation_m(deg(4.5), deg(4.5)) - mean).abs() < 1e-9);
        assert_eq!(undulation_m(f64::NAN, 0.0), 0.0);
        assert!(undulation_m(deg(95.0), 0.0).is_finite());
    }
}
