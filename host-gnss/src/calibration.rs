//! Is a fix's reported uncertainty honest? The horizontal error of each evaluated epoch
//! against the fix's own formal covariance (east-north block at the truth): the share of
//! epochs inside its 1σ and its 95 % error ellipse, per method and category, against the
//! shares a calibrated Gaussian gives (39.3 % and 95 % in two dimensions); and the same with
//! the covariance scaled by the fit's a-posteriori variance factor χ²/dof where it exceeds 1.
//!
//! A run's reported covariance is its formal covariance times the run's inflation factor,
//! chosen on the validation split by [`inflation_for_95_everywhere`] (`dlepvt eval --on
//! validation --calibrate-uncertainty` stores it in the run folder as [`UNCERTAINTY_FILE`]).

use crate::comparison::RunEvaluation;
use crate::evaluation::percentile;
use crate::output::enu_covariance;
use crate::scenario::Category;
use shared_model::fix::solver::Solution;
use shared_model::gnss::geometry::{ecef_to_enu, ecef_to_geodetic};
use shared_model::Vec3;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// χ² quantile with two degrees of freedom of the 1σ ellipse: 1 (share 1 − e^(−1/2) = 39.3 %).
pub const ONE_SIGMA: f64 = 1.0;
/// χ² quantile with two degrees of freedom of the 95 % ellipse: −2 ln 0.05.
pub const NINETY_FIVE: f64 = 5.991_464_547_107_979;

/// The squared Mahalanobis distance of `fix`'s horizontal error against `truth` under its
/// east-north covariance; `None` when that block is not positive definite.
pub fn horizontal_mahalanobis(fix: &Solution, truth: &Vec3) -> Option<f64> {
    let at = ecef_to_geodetic(truth);
    let e = ecef_to_enu(&(fix.pos - truth), &at);
    let c = enu_covariance(&fix.pos_covariance, &at);
    let (a, b, d) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
    let det = a * d - b * b;
    (a > 0.0 && det > 0.0).then(|| (d * e.x * e.x - 2.0 * b * e.x * e.y + a * e.y * e.y) / det)
}

/// The fit's a-posteriori variance factor, χ²/dof, at least 1 (1 without redundancy).
pub fn variance_factor(fix: &Solution) -> f64 {
    if fix.validity.dof == 0 {
        return 1.0;
    }
    (fix.validity.chi_square / f64::from(fix.validity.dof)).max(1.0)
}

/// The shares of one method in one category.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Coverage {
    /// Epochs with a fix, truth and a positive definite horizontal covariance.
    pub epochs: usize,
    /// Share inside the 1σ ellipse (calibrated: 0.393).
    pub inside_one_sigma: f64,
    /// Share inside the 95 % ellipse (calibrated: 0.95).
    pub inside_ninety_five: f64,
    /// Share inside the 95 % ellipse of the covariance scaled by [`variance_factor`].
    pub inside_ninety_five_scaled: f64,
    /// The factor on the covariance that would put 95 % of these epochs inside the 95 %
    /// ellipse: the 95th percentile of the squared distances over [`NINETY_FIVE`].
    pub inflation_for_95: f64,
}

impl Coverage {
    /// The shares of the squared distances `d2`, each with its fit's variance factor.
    pub fn of(d2: &[(f64, f64)]) -> Coverage {
        let share = |inside: &dyn Fn(&(f64, f64)) -> bool| d2.iter().filter(|x| inside(x)).count() as f64 / d2.len().max(1) as f64;
        Coverage {
            epochs: d2.len(),
            inside_one_sigma: share(&|(x, _)| *x <= ONE_SIGMA),
            inside_ninety_five: share(&|(x, _)| *x <= NINETY_FIVE),
            inside_ninety_five_scaled: share(&|(x, factor)| *x <= NINETY_FIVE * factor),
            inflation_for_95: percentile(&d2.iter().map(|x| x.0).collect::<Vec<_>>(), 95.0).map_or(f64::NAN, |q| q / NINETY_FIVE),
        }
    }
}

/// The file in a run folder that holds the run's covariance inflation ([`Uncertainty`]).
pub const UNCERTAINTY_FILE: &str = "uncertainty.json";

/// A run's uncertainty calibration, as stored in [`UNCERTAINTY_FILE`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Uncertainty {
    /// The factor on the formal covariance of the run's DLE-PVT fixes.
    pub covariance_inflation: f64,
    /// How it was chosen, in words.
    pub rule: String,
    /// The split it was chosen on.
    pub split: String,
}

/// The smallest factor on the covariance of `evaluation`'s DLE-PVT fixes that puts 95 % of
/// the epochs inside their 95 % ellipse in every category: the largest of the categories'
/// [`Coverage::inflation_for_95`], at least 1. `None` without any epoch to measure.
pub fn inflation_for_95_everywhere(evaluation: &RunEvaluation) -> Option<f64> {
    // The shares are of the run's current inflation; the factor is relative to it.
    coverage(std::slice::from_ref(evaluation))
        .iter()
        .filter(|((_, method), c)| *method == evaluation.method && c.epochs > 0)
        .map(|(_, c)| c.inflation_for_95 * evaluation.covariance_inflation)
        .reduce(f64::max)
        .map(|k| k.max(1.0))
}

/// Coverage per (category, method) of the evaluations' DLE-PVT fixes (runs pooled; each
/// run's covariance times its inflation), and of the reference fit ("baseline", from the
/// first evaluation, its formal covariance).
pub fn coverage(evaluations: &[RunEvaluation]) -> BTreeMap<(Category, String), Coverage> {
    let mut d2: BTreeMap<(Category, String), Vec<(f64, f64)>> = BTreeMap::new();
    for (k, evaluation) in evaluations.iter().enumerate() {
        for s in &evaluation.scenarios {
            for e in &s.epochs {
                let Some(truth) = e.fixes.truth else { continue };
                let mut add = |method: &str, fix: Option<Solution>, inflation: f64| {
                    if let Some((x, factor)) = fix.and_then(|f| Some((horizontal_mahalanobis(&f, &truth)? / inflation, variance_factor(&f)))) {
                        d2.entry((s.category, method.to_string())).or_default().push((x, factor));
                    }
                };
                add(&evaluation.method, e.fixes.dle, evaluation.covariance_inflation);
                if k == 0 {
                    add("baseline", e.fixes.reference_fit, 1.0);
                }
            }
        }
    }
    d2.into_iter().map(|(key, v)| (key, Coverage::of(&v))).collect()
}

/// The coverage of `evaluations` ([`coverage`]) as a Markdown paragraph naming each run's
/// inflation, then its table ([`markdown_coverage`]): what `dlepvt eval` and `report` print.
pub fn markdown_uncertainty(evaluations: &[RunEvaluation]) -> String {
    let inflations: Vec<String> = evaluations.iter().map(|e| format!("{} × {:.2}", e.method, e.covariance_inflation)).collect();
    format!(
        "Honest uncertainty: horizontal errors inside each fix's error ellipse (its formal east-north covariance at the truth times the run's inflation: {}):\n\n{}",
        inflations.join(", "),
        markdown_coverage(&coverage(evaluations))
    )
}

/// The coverage table in Markdown.
pub fn markdown_coverage(coverage: &BTreeMap<(Category, String), Coverage>) -> String {
    let mut out = String::from(
        "| method | category | epochs | inside 1σ ellipse (calibrated 39.3 %) | inside 95 % ellipse (calibrated 95 %) | inside 95 % ellipse × χ²/dof | factor for 95 % |\n|---|---|---:|---:|---:|---:|---:|\n",
    );
    let share = |x: f64| format!("{:.1} %", 100.0 * x);
    for ((category, method), c) in coverage {
        let row = [share(c.inside_one_sigma), share(c.inside_ninety_five), share(c.inside_ninety_five_scaled)];
        let _ = writeln!(out, "| {method} | {} | {} | {} | {:.1} |", category.manifest_name(), c.epochs, row.join(" | "), c.inflation_for_95);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_model::fix::validity::Validity;
    use shared_model::gnss::geometry::{enu_rotation, geodetic_to_ecef, Geodetic};
    use shared_model::Mat3;

    fn fix(pos: Vec3, covariance: Mat3) -> Solution {
        Solution { pos, clocks: [None; 4], velocity: None, iterations: 1, pos_covariance: covariance, validity: Validity::NONE }
    }

    #[test]
    fn the_distance_is_measured_in_the_east_north_ellipse() {
        let truth = geodetic_to_ecef(&Geodetic { lat: 0.3, lon: 2.0, height: 10.0 });
        let r = enu_rotation(&ecef_to_geodetic(&truth));
        // σ east 2 m, north 0.5 m, up 10 m, as an ECEF covariance.
        let covariance = r.transpose() * Mat3::from_diagonal(&Vec3::new(4.0, 0.25, 100.0)) * r;
        let at = |east: f64, north: f64, up: f64| horizontal_mahalanobis(&fix(truth + r.transpose() * Vec3::new(east, north, up), covariance), &truth).unwrap();
        assert!((at(2.0, 0.0, 0.0) - 1.0).abs() < 1e-9 && (at(0.0, 0.5, 0.0) - 1.0).abs() < 1e-9);
        // The vertical does not count; a north error weighs by its own σ.
        assert!((at(0.0, 0.0, 50.0)).abs() < 1e-9 && (at(0.0, 2.0, 0.0) - 16.0).abs() < 1e-9);
        assert_eq!(horizontal_mahalanobis(&fix(truth, Mat3::zeros()), &truth), None);
    }

    #[test]
    fn the_chosen_inflation_covers_95_percent_in_the_worst_category() {
        use crate::dle_run::{DleEpoch, EpochFixes, ScenarioEval};
        use shared_model::fix::initial::Mode;
        use shared_model::gnss::time::GpsTime;
        let truth = geodetic_to_ecef(&Geodetic { lat: 0.9, lon: 0.2, height: 50.0 });
        let r = enu_rotation(&ecef_to_geodetic(&truth));
        // Unit covariance; 100 epochs per category, east errors 0.1, 0.2, ... in m, scaled by the category.
        let scenario = |category: Category, scale: f64| ScenarioEval {
            name: format!("{category:?}"),
            category,
            mode: Mode::Undifferenced,
            epochs: (1..=100)
                .map(|k| {
                    let pos = truth + r.transpose() * Vec3::new(scale * 0.1 * f64::from(k), 0.0, 0.0);
                    let fixes = EpochFixes { initial: None, reference_fit: None, dle: Some(fix(pos, Mat3::identity())), truth: Some(truth) };
                    DleEpoch { tag: GpsTime::new(2000, f64::from(k)), reference_fit: None, dle: None, fixes, tokens: Vec::new() }
                })
                .collect(),
        };
        let mut run = RunEvaluation {
            method: "SPRVO".into(),
            scenarios: vec![scenario(Category::InDistribution, 1.0), scenario(Category::HeavyOod, 3.0)],
            covariance_inflation: 1.0,
        };
        let k = inflation_for_95_everywhere(&run).unwrap();
        run.covariance_inflation = k;
        let shares: Vec<f64> = coverage(std::slice::from_ref(&run)).values().map(|c| c.inside_ninety_five).collect();
        assert!(shares.iter().all(|&x| x >= 0.95) && shares.iter().any(|&x| x < 0.97), "{shares:?} with {k}");
        // Relative to an inflation already applied, the same factor comes out.
        assert!((inflation_for_95_everywhere(&run).unwrap() - k).abs() < 1e-9 * k);
    }

    #[test]
    fn shares_count_against_the_two_dimensional_quantiles() {
        let c = Coverage::of(&[(0.5, 1.0), (1.0, 1.0), (3.0, 1.0), (5.9, 1.0), (7.0, 1.2)]);
        assert_eq!((c.epochs, c.inside_one_sigma, c.inside_ninety_five, c.inside_ninety_five_scaled), (5, 0.4, 0.8, 1.0));
        assert!(c.inflation_for_95 > 5.9 / NINETY_FIVE && c.inflation_for_95 <= 7.0 / NINETY_FIVE);
        // A calibrated Gaussian: 1 − e^(−q/2) of the epochs inside the quantile q.
        assert!((1.0 - (-ONE_SIGMA / 2.0f64).exp() - 0.393).abs() < 1e-3 && (1.0 - (-NINETY_FIVE / 2.0f64).exp() - 0.95).abs() < 1e-12);
    }
}
