//! Is a fix's reported uncertainty honest? The horizontal error of each evaluated epoch
//! against the fix's own formal covariance (east-north block at the truth): the share of
//! epochs inside its 1σ and its 95 % error ellipse, per method and category, against the
//! shares a calibrated Gaussian gives (39.3 % and 95 % in two dimensions).
//!
//! A run's reported covariance is its formal covariance times the fit's a-posteriori variance
//! factor (χ²/dof where it exceeds 1) times the run's inflation factor for the fix's mode
//! ([`Inflation`], [`CovarianceScale`]), chosen on the validation split by
//! [`inflation_for_95_everywhere`] (`dlepvt eval --on validation --calibrate-uncertainty`
//! stores it in the run folder as [`UNCERTAINTY_FILE`]). Files written before the a-posteriori
//! factor was part of the rule keep their meaning: the factor alone.

use crate::comparison::RunEvaluation;
use crate::dle_run::{EpochFixes, ScenarioEval};
use crate::evaluation::percentile;
use crate::output::enu_covariance;
use crate::scenario::Category;
use shared_model::fix::initial::Mode;
use shared_model::fix::solver::Solution;
use shared_model::gnss::geometry::{ecef_to_enu, ecef_to_geodetic};
use shared_model::{Mat3, Vec3};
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
    /// The factor on the covariance that would put 95 % of these epochs inside the 95 %
    /// ellipse: the 95th percentile of the squared distances over [`NINETY_FIVE`].
    pub inflation_for_95: f64,
}

impl Coverage {
    /// The shares of the squared distances `d2`.
    pub fn of(d2: &[f64]) -> Coverage {
        let share = |quantile: f64| d2.iter().filter(|&&x| x <= quantile).count() as f64 / d2.len().max(1) as f64;
        Coverage {
            epochs: d2.len(),
            inside_one_sigma: share(ONE_SIGMA),
            inside_ninety_five: share(NINETY_FIVE),
            inflation_for_95: percentile(d2, 95.0).map_or(f64::NAN, |q| q / NINETY_FIVE),
        }
    }
}

/// The file in a run folder that holds the run's covariance inflation ([`Uncertainty`]).
pub const UNCERTAINTY_FILE: &str = "uncertainty.json";

/// How a reported covariance follows from a fix's formal one: times `factor`, and where
/// `a_posteriori` also times the fit's [`variance_factor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CovarianceScale {
    /// The constant factor.
    pub factor: f64,
    /// Whether the fit's a-posteriori variance factor multiplies it.
    pub a_posteriori: bool,
}

impl CovarianceScale {
    /// The formal covariance as it is.
    pub const FORMAL: CovarianceScale = CovarianceScale { factor: 1.0, a_posteriori: false };

    /// The whole factor on `fix`'s formal covariance.
    pub fn of(&self, fix: &Solution) -> f64 {
        self.factor * if self.a_posteriori { variance_factor(fix) } else { 1.0 }
    }

    /// `fix`'s reported covariance (ECEF, m²).
    pub fn covariance(&self, fix: &Solution) -> Mat3 {
        fix.pos_covariance * self.of(fix)
    }
}

impl std::fmt::Display for CovarianceScale {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.2}{}", self.factor, if self.a_posteriori { " × χ²/dof" } else { "" })
    }
}

/// The factor on the covariance of a run's DLE-PVT fixes, one per positioning mode:
/// single-differenced fixes (with a base) and undifferenced ones are far apart in how much
/// their formal covariance understates their errors; with `a_posteriori`, the factor is on the
/// formal covariance times each fit's [`variance_factor`]. Stored as `{"single_differenced": …,
/// "undifferenced": …, "a_posteriori": …}`; without `a_posteriori` (the files written before
/// it) the factor is on the formal covariance, and a single number (the files written before
/// the modes were told apart) is read as that factor for both.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(from = "StoredInflation")]
pub struct Inflation {
    /// For single-differenced fixes.
    pub single_differenced: f64,
    /// For undifferenced fixes.
    pub undifferenced: f64,
    /// Whether each fit's a-posteriori variance factor multiplies the covariance too.
    pub a_posteriori: bool,
}

/// The forms an [`Inflation`] is read from.
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum StoredInflation {
    Both(f64),
    PerMode {
        single_differenced: f64,
        undifferenced: f64,
        #[serde(default)]
        a_posteriori: bool,
    },
}

impl From<StoredInflation> for Inflation {
    fn from(stored: StoredInflation) -> Inflation {
        match stored {
            StoredInflation::Both(k) => Inflation::both(k),
            StoredInflation::PerMode { single_differenced, undifferenced, a_posteriori } => Inflation { single_differenced, undifferenced, a_posteriori },
        }
    }
}

impl Inflation {
    /// The formal covariance as it is.
    pub const NONE: Inflation = Inflation::both(1.0);

    /// The factor `k` on the formal covariance in both modes.
    pub const fn both(k: f64) -> Inflation {
        Inflation { single_differenced: k, undifferenced: k, a_posteriori: false }
    }

    /// The scale of a fix in `mode`.
    pub fn of(&self, mode: Mode) -> CovarianceScale {
        let factor = match mode {
            Mode::SingleDifferenced => self.single_differenced,
            Mode::Undifferenced => self.undifferenced,
        };
        CovarianceScale { factor, a_posteriori: self.a_posteriori }
    }
}

impl std::fmt::Display for Inflation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.single_differenced == self.undifferenced {
            write!(f, "{:.2}", self.single_differenced)?;
        } else {
            write!(f, "{:.2} SD / {:.2} UD", self.single_differenced, self.undifferenced)?;
        }
        if self.a_posteriori {
            write!(f, " × χ²/dof")?;
        }
        Ok(())
    }
}

/// A run's uncertainty calibration, as stored in [`UNCERTAINTY_FILE`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Uncertainty {
    /// The factors on the formal covariance of the run's DLE-PVT fixes.
    pub covariance_inflation: Inflation,
    /// How it was chosen, in words.
    pub rule: String,
    /// The split it was chosen on.
    pub split: String,
}

/// The squared distances of `fix`'s choice over `s`'s epochs with truth, the covariance scaled
/// by `scale`.
fn distances<'a>(s: &'a ScenarioEval, fix: fn(&EpochFixes) -> Option<Solution>, scale: CovarianceScale) -> impl Iterator<Item = f64> + 'a {
    s.epochs.iter().filter_map(move |e| {
        let (truth, f) = (e.fixes.truth?, fix(&e.fixes)?);
        Some(horizontal_mahalanobis(&f, &truth)? / scale.of(&f))
    })
}

/// The smallest factor on the formal covariance times the a-posteriori variance factor of the
/// DLE-PVT fixes of `evaluation`'s scenarios in `mode` (all scenarios: `None`) that puts 95 %
/// of the epochs inside their 95 % ellipse in every category: the largest of the categories'
/// [`Coverage::inflation_for_95`].
fn inflation_for_95_in(evaluation: &RunEvaluation, mode: Option<Mode>) -> Option<f64> {
    let a_posteriori = CovarianceScale { factor: 1.0, a_posteriori: true };
    let mut d2: BTreeMap<Category, Vec<f64>> = BTreeMap::new();
    for s in evaluation.scenarios.iter().filter(|s| mode.is_none_or(|m| s.mode == m)) {
        d2.entry(s.category).or_default().extend(distances(s, |f| f.dle, a_posteriori));
    }
    d2.values().filter(|v| !v.is_empty()).map(|v| Coverage::of(v).inflation_for_95).reduce(f64::max)
}

/// The rule [`inflation_for_95_everywhere`] applies, in words (stored beside its factors).
pub const INFLATION_RULE: &str = "per mode, the smallest factor (at least 1) on the formal covariance times the fit's a-posteriori variance factor (χ²/dof where above 1) that puts 95 % of that mode's horizontal errors inside their 95 % ellipse in every category";

/// Per mode, the smallest factor on the covariance of `evaluation`'s DLE-PVT fixes times each
/// fit's a-posteriori variance factor that puts 95 % of that mode's epochs inside their 95 %
/// ellipse in every category, at least 1; a mode without any epoch to measure takes the factor
/// over all of them. `None` without any epoch.
pub fn inflation_for_95_everywhere(evaluation: &RunEvaluation) -> Option<Inflation> {
    let all = inflation_for_95_in(evaluation, None)?;
    let of = |mode| inflation_for_95_in(evaluation, Some(mode)).unwrap_or(all).max(1.0);
    Some(Inflation { single_differenced: of(Mode::SingleDifferenced), undifferenced: of(Mode::Undifferenced), a_posteriori: true })
}

/// Coverage per (category, method) of the evaluations' DLE-PVT fixes (runs pooled; each
/// run's covariance times its inflation for the scenario's mode), and of the reference fit
/// ("baseline", from the first evaluation, its formal covariance).
pub fn coverage(evaluations: &[RunEvaluation]) -> BTreeMap<(Category, String), Coverage> {
    let mut d2: BTreeMap<(Category, String), Vec<f64>> = BTreeMap::new();
    for (k, evaluation) in evaluations.iter().enumerate() {
        for s in &evaluation.scenarios {
            d2.entry((s.category, evaluation.method.clone())).or_default().extend(distances(s, |f| f.dle, evaluation.covariance_inflation.of(s.mode)));
            if k == 0 {
                d2.entry((s.category, "baseline".to_string())).or_default().extend(distances(s, |f| f.reference_fit, CovarianceScale::FORMAL));
            }
        }
    }
    d2.into_iter().filter(|(_, v)| !v.is_empty()).map(|(key, v)| (key, Coverage::of(&v))).collect()
}

/// The coverage of `evaluations` ([`coverage`]) as a Markdown paragraph naming each run's
/// inflation, then its table ([`markdown_coverage`]): what `dlepvt eval` and `report` print.
pub fn markdown_uncertainty(evaluations: &[RunEvaluation]) -> String {
    let inflations: Vec<String> = evaluations.iter().map(|e| format!("{} × {}", e.method, e.covariance_inflation)).collect();
    format!(
        "Honest uncertainty: horizontal errors inside each fix's error ellipse (its formal east-north covariance at the truth times the run's inflation; \"× χ²/dof\": times the fit's a-posteriori variance factor too, where above 1. {}):\n\n{}",
        inflations.join(", "),
        markdown_coverage(&coverage(evaluations))
    )
}

/// The coverage table in Markdown.
pub fn markdown_coverage(coverage: &BTreeMap<(Category, String), Coverage>) -> String {
    let mut out = String::from(
        "| method | category | epochs | inside 1σ ellipse (calibrated 39.3 %) | inside 95 % ellipse (calibrated 95 %) | factor for 95 % |\n|---|---|---:|---:|---:|---:|\n",
    );
    let share = |x: f64| format!("{:.1} %", 100.0 * x);
    for ((category, method), c) in coverage {
        let row = [share(c.inside_one_sigma), share(c.inside_ninety_five)];
        let _ = writeln!(out, "| {method} | {} | {} | {} | {:.1} |", category.manifest_name(), c.epochs, row.join(" | "), c.inflation_for_95);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_model::fix::validity::Validity;
    use shared_model::gnss::geometry::{enu_rotation, geodetic_to_ecef, Geodetic};

    fn fix(pos: Vec3, covariance: Mat3) -> Solution {
        Solution { pos, clocks: [None; 4], velocity: None, iterations: 1, pos_covariance: covariance, validity: Validity::NONE }
    }

    /// A fix whose fit had `chi_square_per_dof` (ten degrees of freedom).
    fn fix_with_residuals(pos: Vec3, covariance: Mat3, chi_square_per_dof: f64) -> Solution {
        Solution { validity: Validity { dops: None, chi_square: 10.0 * chi_square_per_dof, dof: 10, valid: true }, ..fix(pos, covariance) }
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
    fn the_chosen_inflation_covers_95_percent_in_the_worst_category_of_each_mode() {
        use crate::dle_run::DleEpoch;
        use shared_model::gnss::time::GpsTime;
        let truth = geodetic_to_ecef(&Geodetic { lat: 0.9, lon: 0.2, height: 50.0 });
        let r = enu_rotation(&ecef_to_geodetic(&truth));
        // Unit covariance; 100 epochs per scenario, east errors 0.1, 0.2, ... in m, scaled; the
        // fits' χ²/dof.
        let scenario_with = |category: Category, mode: Mode, scale: f64, chi_square_per_dof: f64| ScenarioEval {
            name: format!("{category:?}"),
            category,
            mode,
            epochs: (1..=100)
                .map(|k| {
                    let pos = truth + r.transpose() * Vec3::new(scale * 0.1 * f64::from(k), 0.0, 0.0);
                    let dle = fix_with_residuals(pos, Mat3::identity(), chi_square_per_dof);
                    let fixes = EpochFixes { initial: None, reference_fit: None, dle: Some(dle), truth: Some(truth) };
                    DleEpoch { tag: GpsTime::new(2000, f64::from(k)), reference_fit: None, dle: None, fixes, tokens: Vec::new() }
                })
                .collect(),
        };
        let scenario = |category, mode, scale| scenario_with(category, mode, scale, 1.0);
        let (sd, ud) = (Mode::SingleDifferenced, Mode::Undifferenced);
        let mut run = RunEvaluation {
            method: "SPRVO".into(),
            scenarios: vec![scenario(Category::InDistribution, sd, 1.0), scenario(Category::HeavyOod, sd, 1.5), scenario(Category::HeavyOod, ud, 3.0)],
            covariance_inflation: Inflation::NONE,
        };
        let k = inflation_for_95_everywhere(&run).unwrap();
        // Each mode's worst category sets its factor: errors 1.5 and 3 times as large, so
        // factors in the ratio 1.5² : 3².
        assert!((k.undifferenced / k.single_differenced - 4.0).abs() < 1e-9, "{k}");
        run.covariance_inflation = k;
        let shares: Vec<f64> =
            coverage(std::slice::from_ref(&run)).iter().filter(|((c, _), _)| *c == Category::HeavyOod).map(|(_, c)| c.inside_ninety_five).collect();
        assert!(shares.iter().all(|&x| (0.95..0.97).contains(&x)), "{shares:?} with {k}");
        // Relative to an inflation already applied, the same factors come out.
        assert_eq!(inflation_for_95_everywhere(&run), Some(k));
        // Fits whose χ²/dof tells errors twice as large (a variance four times as large) need no
        // larger factor; below 1, χ²/dof does not shrink the covariance.
        run.scenarios.push(scenario_with(Category::SlightOod, ud, 6.0, 4.0));
        run.scenarios.push(scenario_with(Category::InDistribution, ud, 3.0, 0.25));
        assert_eq!(inflation_for_95_everywhere(&run), Some(k));
        run.scenarios.truncate(3);
        // Without undifferenced epochs, that mode takes the factor over all of them.
        run.scenarios.pop();
        let k = inflation_for_95_everywhere(&run).unwrap();
        assert_eq!(k.undifferenced, k.single_differenced);
    }

    #[test]
    fn the_reported_covariance_follows_the_fit_residuals_only_where_the_rule_says_so() {
        let one = fix_with_residuals(Vec3::zeros(), Mat3::identity(), 4.0);
        let (sd, ud) = (Mode::SingleDifferenced, Mode::Undifferenced);
        let rule = Inflation { single_differenced: 2.0, undifferenced: 3.0, a_posteriori: true };
        assert_eq!((rule.of(sd).of(&one), rule.of(ud).covariance(&one)), (8.0, Mat3::identity() * 12.0));
        // χ²/dof below 1 and fits without redundancy leave the factor alone.
        assert_eq!(rule.of(sd).of(&fix_with_residuals(Vec3::zeros(), Mat3::identity(), 0.3)), 2.0);
        assert_eq!(rule.of(sd).of(&fix(Vec3::zeros(), Mat3::identity())), 2.0);
        assert_eq!((Inflation { a_posteriori: false, ..rule }.of(ud).of(&one), CovarianceScale::FORMAL.of(&one)), (3.0, 1.0));
        assert_eq!((format!("{}", rule.of(ud)), format!("{}", CovarianceScale::FORMAL)), ("3.00 × χ²/dof".into(), "1.00".into()));
    }

    #[test]
    fn inflations_are_read_as_one_number_or_one_per_mode() {
        let read = |text: &str| {
            serde_json::from_str::<Uncertainty>(&format!(r#"{{"covariance_inflation": {text}, "rule": "", "split": ""}}"#)).unwrap().covariance_inflation
        };
        assert_eq!(read("3.5"), Inflation::both(3.5));
        let per_mode = Inflation { single_differenced: 2.0, undifferenced: 9.0, a_posteriori: false };
        assert_eq!(read(r#"{"single_differenced": 2.0, "undifferenced": 9.0}"#), per_mode);
        let a_posteriori = Inflation { a_posteriori: true, ..per_mode };
        for k in [per_mode, a_posteriori] {
            assert_eq!(read(&serde_json::to_string(&k).unwrap()), k);
        }
        assert_eq!(
            (per_mode.of(Mode::SingleDifferenced).factor, format!("{per_mode}"), format!("{}", Inflation::both(3.5)), format!("{a_posteriori}")),
            (2.0, "2.00 SD / 9.00 UD".into(), "3.50".into(), "2.00 SD / 9.00 UD × χ²/dof".into())
        );
    }

    #[test]
    fn shares_count_against_the_two_dimensional_quantiles() {
        let c = Coverage::of(&[0.5, 1.0, 3.0, 5.9, 7.0]);
        assert_eq!((c.epochs, c.inside_one_sigma, c.inside_ninety_five), (5, 0.4, 0.8));
        assert!(c.inflation_for_95 > 5.9 / NINETY_FIVE && c.inflation_for_95 <= 7.0 / NINETY_FIVE);
        // A calibrated Gaussian: 1 − e^(−q/2) of the epochs inside the quantile q.
        assert!((1.0 - (-ONE_SIGMA / 2.0f64).exp() - 0.393).abs() < 1e-3 && (1.0 - (-NINETY_FIVE / 2.0f64).exp() - 0.95).abs() < 1e-12);
    }
}
