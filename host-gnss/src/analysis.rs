//! The paper's analyses of the network's outputs: the weighted range residual error per bin of
//! reference multipath (analysis (a) of the analyses issue), the correlation of the
//! predicted correction and log-sigma with each input feature (analysis (b)), and the mean
//! attention per layer in a relative sky plot (analysis (c)).

use shared_model::learned::inference::Prediction;
use shared_model::learned::tokens::Token;

/// Pearson correlation of paired samples; `None` with fewer than 3 pairs or a constant side.
pub fn pearson(pairs: &[(f64, f64)]) -> Option<f64> {
    let n = pairs.len() as f64;
    if pairs.len() < 3 {
        return None;
    }
    let (mx, my) = (pairs.iter().map(|p| p.0).sum::<f64>() / n, pairs.iter().map(|p| p.1).sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// The token features the correlations are taken with, by name.
pub const FEATURES: [&str; 11] = [
    "elevation",
    "sin azimuth",
    "cos azimuth",
    "velocity east",
    "velocity north",
    "velocity up",
    "C/N0",
    "C/N0 ratio",
    "range-rate consistency",
    "Doppler residual",
    "code residual",
];

fn features(t: &Token) -> [f64; 11] {
    let az = f64::from(t.azimuth).to_radians();
    let [ve, vn, vu] = t.velocity_enu.map(f64::from);
    let [cn0, ratio, consistency, doppler, code] = t.mp.map(f64::from);
    [f64::from(t.elevation), az.sin(), az.cos(), ve, vn, vu, cn0, ratio, consistency, doppler, code]
}

/// Per feature: correlation with the predicted correction and with log σ.
pub fn feature_correlations(samples: &[(Token, Prediction)]) -> Vec<(&'static str, Option<f64>, Option<f64>)> {
    let rows: Vec<([f64; 11], f64, f64)> =
        samples.iter().filter(|(_, p)| p.sigma_m > 0.0).map(|(t, p)| (features(t), f64::from(p.correction_m), f64::from(p.sigma_m).ln())).collect();
    FEATURES
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let with =
                |pick: fn(&([f64; 11], f64, f64)) -> f64| pearson(&rows.iter().filter(|r| r.0[k].is_finite()).map(|r| (r.0[k], pick(r))).collect::<Vec<_>>());
            (*name, with(|r| r.1), with(|r| r.2))
        })
        .collect()
}

/// Upper edges (m) of the reference-multipath bins of [`weighted_residuals`] (|label|); the
/// last bin is everything above the last edge.
pub const MULTIPATH_BINS_M: [f64; 5] = [1.0, 3.0, 10.0, 30.0, 100.0];

/// The 5th, 25th, 50th, 75th and 95th percentiles of the weighted residual error
/// `(label − correction) / σ` of one multipath bin, with its token count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualBin {
    /// Upper edge of |label| (m); infinite for the last bin.
    pub up_to_m: f64,
    /// Tokens in the bin.
    pub tokens: usize,
    /// p5, p25, p50, p75, p95.
    pub percentiles: [f64; 5],
}

/// Distribution of the weighted residual error per bin of |reference multipath| (the label):
/// what is left of the multipath after the correction, in units of the predicted σ (a
/// calibrated Laplace σ puts 63 % of it inside ±1).
pub fn weighted_residuals(samples: &[(f32, Prediction)]) -> Vec<ResidualBin> {
    let mut edges: Vec<f64> = MULTIPATH_BINS_M.to_vec();
    edges.push(f64::INFINITY);
    let mut low = 0.0;
    edges
        .into_iter()
        .map(|up| {
            let v: Vec<f64> = samples
                .iter()
                .filter(|(label, p)| (low..up).contains(&f64::from(label.abs())) && p.sigma_m > 0.0)
                .map(|(label, p)| f64::from(label - p.correction_m) / f64::from(p.sigma_m))
                .collect();
            low = up;
            let q = |x: f64| crate::evaluation::percentile(&v, x).unwrap_or(f64::NAN);
            ResidualBin { up_to_m: up, tokens: v.len(), percentiles: [q(5.0), q(25.0), q(50.0), q(75.0), q(95.0)] }
        })
        .collect()
}

/// Elevation bins (degrees, of the attending token) of the relative sky plot.
pub const SKY_ELEVATION_BINS: usize = 6;
/// Relative azimuth bins (degrees between attending and attended token, 0–180).
pub const SKY_AZIMUTH_BINS: usize = 6;
/// Attention layers of the network: 4 encoder self-attentions, then per decoder block its
/// self- and cross-attention.
pub const ATTENTION_LAYERS: usize = 8;

/// Mean attention per layer (heads averaged) in a relative sky plot: elevation of the
/// attending token (15° bins) against the azimuth between attending and attended token
/// (30° bins, 0° = same direction, 180° = opposite), relative to uniform attention (a value
/// of 1 is what attending every token of the window alike gives). A
/// [`shared_model::learned::inference::reference::Observer`] of the f32 forward pass: give it each
/// window's tokens with [`AttentionSky::set_window`] before the pass.
#[derive(Debug, Clone)]
pub struct AttentionSky {
    /// (elevation, azimuth) in degrees of the current window's tokens, in window order.
    window: Vec<(f32, f32)>,
    /// Per layer, elevation bin, azimuth bin: sum of p·len over heads and pairs, and pairs.
    cells: Vec<[[(f64, u64); SKY_AZIMUTH_BINS]; SKY_ELEVATION_BINS]>,
}

impl Default for AttentionSky {
    fn default() -> Self {
        AttentionSky { window: Vec::new(), cells: vec![[[(0.0, 0); SKY_AZIMUTH_BINS]; SKY_ELEVATION_BINS]; ATTENTION_LAYERS] }
    }
}

impl AttentionSky {
    /// The tokens of the window the next forward pass runs on (window order).
    pub fn set_window<'a>(&mut self, tokens: impl IntoIterator<Item = &'a Token>) {
        self.window = tokens.into_iter().map(|t| (t.elevation, t.azimuth)).collect();
    }

    /// Mean attention relative to uniform per `[layer][elevation bin][azimuth bin]`; `None`
    /// for a cell no pair fell into.
    pub fn means(&self) -> Vec<[[Option<f64>; SKY_AZIMUTH_BINS]; SKY_ELEVATION_BINS]> {
        self.cells.iter().map(|layer| layer.map(|row| row.map(|(sum, n)| (n > 0).then(|| sum / n as f64)))).collect()
    }

    fn bins(&self, row: usize, key: usize) -> Option<(usize, usize)> {
        let (&(el, az_row), &(_, az_key)) = (self.window.get(row)?, self.window.get(key)?);
        let d = (az_row - az_key).rem_euclid(360.0);
        let relative = if d > 180.0 { 360.0 - d } else { d };
        let el_bin = ((el.clamp(0.0, 89.999) / 15.0) as usize).min(SKY_ELEVATION_BINS - 1);
        let az_bin = ((relative / 30.0) as usize).min(SKY_AZIMUTH_BINS - 1);
        Some((el_bin, az_bin))
    }
}

impl shared_model::learned::inference::reference::Observer for AttentionSky {
    fn input(&mut self, _: usize, _: &[f32]) {}
    fn output(&mut self, _: usize, _: &[f32]) {}
    fn attention(&mut self, layer: usize, row: usize, head: usize, probabilities: &[f32]) {
        let heads = shared_model::learned::inference::HEADS as f64;
        let len = probabilities.len() as f64;
        for (key, p) in probabilities.iter().enumerate() {
            let (Some((e, a)), Some(cells)) = (self.bins(row, key), self.cells.get_mut(layer)) else { continue };
            let cell = &mut cells[e][a];
            cell.0 += f64::from(*p) * len / heads;
            // One pair per (row, key): counted with the first head.
            cell.1 += u64::from(head == 0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_model::gnss::satellite::{Constellation, SatId};
    use shared_model::gnss::time::GpsTime;
    use shared_model::learned::tokens::Exclusion;

    #[test]
    fn a_known_attention_pattern_lands_in_its_sky_cells() {
        use shared_model::learned::inference::reference::Observer;
        let token = |elevation: f32, azimuth: f32| Token {
            sat: SatId { constellation: Constellation::Gps, prn: 1 },
            time: GpsTime::new(2000, 0.0),
            azimuth,
            elevation,
            velocity_enu: [0.0; 3],
            mp: [0.0; 5],
            exclusion: Exclusion::default(),
        };
        // Three tokens: two high (70°) at azimuth 10° and 190° (opposite), one low (5°) at 20°.
        let window = [token(70.0, 10.0), token(70.0, 190.0), token(5.0, 20.0)];
        let mut sky = AttentionSky::default();
        sky.set_window(&window);
        // Layer 2: every head of every row puts all its weight on token 0.
        for head in 0..shared_model::learned::inference::HEADS {
            for row in 0..3 {
                sky.attention(2, row, head, &[1.0, 0.0, 0.0]);
            }
        }
        let m = sky.means();
        // Weight 1 on token 0 is 3 relative to uniform (1/3). High rows (elevation bin 4):
        // 0→0 (0° apart: 3), 0→2 (10°: 0), 1→1 (0°: 0) in the 0-30° bin; 0→1 (180°: 0),
        // 1→0 (180°: 3), 1→2 (170°: 0) in the 150-180° bin. The low row (bin 0): 2→0 (10°: 3),
        // 2→2 (0°: 0); 2→1 (170°: 0).
        assert_eq!(m[2][4][0], Some(1.0));
        assert_eq!(m[2][4][5], Some(1.0));
        assert_eq!(m[2][0][0], Some(1.5));
        assert_eq!(m[2][0][5], Some(0.0));
        assert_eq!(m[2][2][2], None, "no pair at mid elevation");
        assert!(m[0].iter().flatten().all(Option::is_none), "other layers saw nothing");
    }

    #[test]
    fn weighted_residuals_are_binned_by_reference_multipath() {
        let p = |c: f32, s: f32| Prediction { correction_m: c, sigma_m: s };
        // Small multipath corrected exactly; large multipath half corrected with σ = 10 m.
        let mut samples = vec![(0.5, p(0.5, 1.0)), (-0.8, p(-0.8, 2.0)), (0.2, p(0.2, 1.0))];
        samples.extend((0..10).map(|i| (40.0 + i as f32, p(20.0 + i as f32 / 2.0, 10.0))));
        let bins = weighted_residuals(&samples);
        assert_eq!(bins.len(), MULTIPATH_BINS_M.len() + 1);
        assert_eq!((bins[0].tokens, bins[0].percentiles[2]), (3, 0.0));
        let big = bins.iter().find(|b| b.up_to_m == 100.0).unwrap();
        assert_eq!(big.tokens, 10);
        // (40 + i − 20 − i/2) / 10 = 2 + i/20, i = 0..9: median 2.225.
        assert!((big.percentiles[2] - 2.225).abs() < 1e-6);
        assert_eq!(bins.iter().map(|b| b.tokens).sum::<usize>(), 13);
    }

    #[test]
    fn pearson_of_known_relations() {
        let line: Vec<(f64, f64)> = (0..20).map(|i| (f64::from(i), 2.0 * f64::from(i) + 1.0)).collect();
        assert!((pearson(&line).unwrap() - 1.0).abs() < 1e-12);
        let anti: Vec<(f64, f64)> = (0..20).map(|i| (f64::from(i), -f64::from(i))).collect();
        assert!((pearson(&anti).unwrap() + 1.0).abs() < 1e-12);
        // x and x² over a symmetric range: uncorrelated.
        let parabola: Vec<(f64, f64)> = (-10..=10).map(|i| (f64::from(i), f64::from(i * i))).collect();
        assert!(pearson(&parabola).unwrap().abs() < 1e-12);
        assert_eq!(pearson(&[(1.0, 2.0), (1.0, 3.0), (1.0, 4.0)]), None);
    }

    #[test]
    fn correlations_find_the_feature_the_outputs_follow() {
        // Corrections made from the code residual, sigmas from the elevation: each shows up.
        let samples: Vec<(Token, Prediction)> = (0..50)
            .map(|i| {
                let x = f32::from(i as u8);
                let t = Token {
                    sat: SatId { constellation: Constellation::Gps, prn: 1 },
                    time: GpsTime::new(2000, f64::from(i)),
                    azimuth: 10.0 + 7.0 * x % 300.0,
                    elevation: 5.0 + x,
                    velocity_enu: [1.0, (x * 0.37).sin(), 0.0],
                    mp: [40.0 + (x * 1.7) % 5.0, 0.0, (x * 0.91).cos(), 0.1, 3.0 * x - 20.0],
                    exclusion: Exclusion::default(),
                };
                (t, Prediction { correction_m: 0.5 * (3.0 * x - 20.0), sigma_m: (-0.05 * (5.0 + x)).exp() })
            })
            .collect();
        let c = feature_correlations(&samples);
        let get = |name: &str| c.iter().find(|r| r.0 == name).unwrap();
        assert!((get("code residual").1.unwrap() - 1.0).abs() < 1e-9);
        assert!((get("elevation").2.unwrap() + 1.0).abs() < 1e-6);
        assert_eq!(get("velocity east").1, None, "a constant feature has no correlation");
        assert!(get("C/N0").1.unwrap().abs() < 0.5);
    }
}
