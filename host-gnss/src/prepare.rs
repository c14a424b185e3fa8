//! `prepare`: scenarios → initial fixes → labels → tokens → one [`Dataset`] per scenario, plus the
//! standardization statistics of the training split ([`Stats`], which travel with the model).
//!
//! Order of work: every scenario's initial fixes are run first, for the UD clear-sky C/N0
//! template fitted on the training split's measurements (90th percentile of rover C/N0 per
//! 10° elevation bin); then every scenario runs again through the epoch driver with that
//! template ([`run_initial_fix`]: the fixes and tokens the engine and the co-processor make of
//! the same epochs) and is labelled; finally the feature and correction statistics are taken
//! over the training split's included tokens.

use crate::dataset::{Dataset, TokenRecord};
use crate::evaluation::percentile;
use crate::initial_fix_run::{run_initial_fix, InitialFixOptions, InitialFixRun};
use crate::labels::{label_run, ClockGraphConfig};
use crate::parallel::map_in_order;
use crate::scenario::Scenario;
use crate::split::{Split, SplitName};
use serde::{Deserialize, Serialize};
use shared_model::fix::initial::Mode;
use shared_model::gnss::time::GpsTime;
use shared_model::learned::tokens::{Cn0Template, RuleCounts, MP_INDICATORS, TEMPLATE_BINS};
use shared_model::learned::window::{FeatureStats, MeanStd, Window};

/// Version of the statistics file.
pub const STATS_VERSION: u32 = 1;
/// Relative difference up to which two statistics files describe the same training data: it
/// lets through the last digits that numerics changes move (a token more or less, f32 sums),
/// not another split or another preparation.
pub const STATS_TOLERANCE: f64 = 1e-3;
/// Percentile of rover C/N0 per elevation bin taken as "clear sky" (bins without any
/// training measurement keep [`Cn0Template::TYPICAL_U_BLOX_L1`]).
const TEMPLATE_PERCENTILE: f64 = 90.0;

/// Mean and standard deviation, as stored in the statistics file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    /// Mean.
    pub mean: f32,
    /// Standard deviation.
    pub std: f32,
}

impl From<Moments> for MeanStd {
    fn from(m: Moments) -> Self {
        MeanStd { mean: m.mean, std: m.std }
    }
}

fn moments(values: &[f64]) -> Moments {
    if values.is_empty() {
        return Moments { mean: 0.0, std: 1.0 };
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    Moments { mean: mean as f32, std: (var.sqrt() as f32).max(1e-6) }
}

/// The training split's statistics: feature standardization, correction standardization and
/// the UD C/N0 template.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// [`STATS_VERSION`].
    pub version: u32,
    /// Scenarios (or their blocks) the statistics come from.
    pub train_scenarios: Vec<String>,
    /// Included training tokens.
    pub train_tokens: usize,
    /// Relative time index of window positions.
    pub time: Moments,
    /// Receiver velocity east, north, up.
    pub velocity: [Moments; 3],
    /// Multipath indicators.
    pub mp: [Moments; MP_INDICATORS],
    /// Labels (corrections) of included training tokens.
    pub correction: Moments,
    /// UD clear-sky C/N0 per 10° elevation bin.
    pub cn0_template: [f32; TEMPLATE_BINS],
}

impl Stats {
    /// The standardization the window applies.
    pub fn feature_stats(&self) -> FeatureStats {
        FeatureStats { time: self.time.into(), velocity: self.velocity.map(Into::into), mp: self.mp.map(Into::into) }
    }

    /// The UD template.
    pub fn template(&self) -> Cn0Template {
        Cn0Template { cn0: self.cn0_template }
    }

    /// Where `other` stops describing the same training data within [`STATS_TOLERANCE`]: the
    /// same version and scenarios, the token counts, standard deviations and template values
    /// within the tolerance relative to their size, the means relative to their standard
    /// deviation. `None` when it is the same; otherwise the first difference, in words.
    pub fn first_difference(&self, other: &Stats) -> Option<String> {
        if self.version != other.version {
            return Some(format!("statistics version {} against {}", self.version, other.version));
        }
        if self.train_scenarios != other.train_scenarios {
            return Some("other training scenarios".into());
        }
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= STATS_TOLERANCE * scale.abs();
        if !close(self.train_tokens as f64, other.train_tokens as f64, self.train_tokens.max(other.train_tokens) as f64) {
            return Some(format!("{} training tokens against {}", self.train_tokens, other.train_tokens));
        }
        let moments = |s: &Stats| {
            [("time", s.time), ("correction", s.correction)]
                .into_iter()
                .chain(s.velocity.map(|m| ("velocity", m)))
                .chain(s.mp.map(|m| ("multipath indicator", m)))
        };
        for ((name, a), (_, b)) in moments(self).zip(moments(other)) {
            let spread = f64::from(a.std.max(b.std));
            if !close(a.mean.into(), b.mean.into(), spread) || !close(a.std.into(), b.std.into(), spread) {
                return Some(format!("{name} mean/std {}/{} against {}/{}", a.mean, a.std, b.mean, b.std));
            }
        }
        for (bin, (a, b)) in self.cn0_template.iter().zip(&other.cn0_template).enumerate() {
            if !close(f64::from(*a), f64::from(*b), f64::from(a.abs().max(b.abs()))) {
                return Some(format!("C/N0 template bin {bin}: {a} against {b} dB-Hz"));
            }
        }
        None
    }
}

/// Label statistics of one scenario (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelStats {
    /// Labelled included tokens.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// 5th, 50th, 95th percentiles.
    pub p5: f64,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
}

/// What `prepare` reports per scenario.
#[derive(Debug, Clone)]
pub struct ScenarioSummary {
    /// Scenario name.
    pub name: String,
    /// SD or UD.
    pub mode: Mode,
    /// Rover epochs.
    pub epochs: usize,
    /// Token and rule counts.
    pub counts: RuleCounts,
    /// Labels of included tokens, when the scenario has truth.
    pub labels: Option<LabelStats>,
}

fn label_stats(v: &[f64]) -> Option<LabelStats> {
    let m = moments(v);
    Some(LabelStats {
        count: v.len(),
        mean: f64::from(m.mean),
        std: f64::from(m.std),
        p5: percentile(v, 5.0)?,
        p50: percentile(v, 50.0)?,
        p95: percentile(v, 95.0)?,
    })
}

/// Seconds of `t` since the run's first rover epoch.
fn seconds_in(run: &InitialFixRun, t: GpsTime) -> f64 {
    run.epochs.first().map_or(0.0, |e| t.diff(e.tag))
}

/// Fits the template on the training split's fixes of `scenarios` (their initial fixes on up to
/// `threads` threads).
fn fit_template(scenarios: &[Scenario], split: &Split, initial: &InitialFixOptions, threads: usize, progress: &(dyn Fn(&str) + Sync)) -> Cn0Template {
    let per_scenario = map_in_order(scenarios, threads, |sc| {
        progress(&format!("initial fix {}", sc.manifest.name));
        let mut bins: Vec<Vec<f64>> = vec![Vec::new(); TEMPLATE_BINS];
        let run = run_initial_fix(sc, initial, &mut || {});
        for e in &run.epochs {
            let Ok(fix) = &e.result else { continue };
            if split.of(&sc.manifest.name, seconds_in(&run, e.tag)) != Some(SplitName::Train) {
                continue;
            }
            for (m, s) in fix.epoch.measurements.iter().zip(&fix.pvt.sats) {
                let (Some(cn0), el) = (m.cn0, s.el.to_degrees()) else { continue };
                if el > 0.0 && el < 90.0 {
                    bins[((el / 10.0) as usize).min(TEMPLATE_BINS - 1)].push(cn0);
                }
            }
        }
        bins
    });
    let mut bins: Vec<Vec<f64>> = vec![Vec::new(); TEMPLATE_BINS];
    for scenario_bins in per_scenario {
        for (all, more) in bins.iter_mut().zip(scenario_bins) {
            all.extend(more);
        }
    }
    let mut t = Cn0Template::TYPICAL_U_BLOX_L1;
    for (slot, b) in t.cn0.iter_mut().zip(&bins) {
        if let Some(p) = percentile(b, TEMPLATE_PERCENTILE) {
            *slot = p as f32;
        }
    }
    t
}

/// Runs, labels and tokenizes every scenario with `template` (on up to `threads` threads):
/// one dataset and one summary per scenario, in the scenarios' order.
fn tokenize(
    scenarios: &[Scenario],
    initial: &InitialFixOptions,
    template: &Cn0Template,
    clock: &ClockGraphConfig,
    threads: usize,
    progress: &(dyn Fn(&str) + Sync),
) -> (Vec<Dataset>, Vec<ScenarioSummary>) {
    let options = InitialFixOptions { template: *template, ..*initial };
    map_in_order(scenarios, threads, |sc| {
        progress(&format!("labels and tokens {}", sc.manifest.name));
        let run = run_initial_fix(sc, &options, &mut || {});
        let labels = sc.truth.as_ref().map(|t| label_run(&run, t, clock));
        let mut records = Vec::new();
        let mut labelled = Vec::new();
        for (k, e) in run.epochs.iter().enumerate() {
            let epoch_labels = labels.as_ref().and_then(|l| l[k].as_ref());
            for (i, token) in e.tokens.iter().copied().enumerate() {
                let label = epoch_labels.and_then(|l| l.get(i).copied()).filter(|v| v.is_finite()).map(|v| v as f32);
                if let (Some(l), true) = (label, token.exclusion.included()) {
                    labelled.push(f64::from(l));
                }
                records.push(TokenRecord { epoch: k as u32, token, label });
            }
        }
        let summary = ScenarioSummary {
            name: sc.manifest.name.clone(),
            mode: run.mode,
            epochs: run.epochs.len(),
            counts: run.rule_counts,
            labels: label_stats(&labelled),
        };
        let dataset = Dataset {
            scenario: sc.manifest.name.clone(),
            category: sc.manifest.category,
            mode: run.mode,
            epochs: run.epochs.len() as u32,
            start: run.epochs.first().map_or(GpsTime::new(0, 0.0), |e| e.tag),
            tokens: records,
        };
        (dataset, summary)
    })
    .into_iter()
    .unzip()
}

/// Runs the whole preparation, scenarios on up to `threads` threads (the results do not depend
/// on how many); `progress` is called once per scenario step.
pub fn prepare(
    scenarios: &[Scenario],
    split: &Split,
    initial: &InitialFixOptions,
    clock: &ClockGraphConfig,
    threads: usize,
    progress: &(dyn Fn(&str) + Sync),
) -> (Vec<Dataset>, Stats, Vec<ScenarioSummary>) {
    let template = fit_template(scenarios, split, initial, threads, progress);
    let (datasets, summaries) = tokenize(scenarios, initial, &template, clock, threads, progress);
    let stats = training_stats(&datasets, split, template);
    (datasets, stats, summaries)
}

/// The preparation of further data for an existing training set (say, unlabelled
/// pretraining data): tokenized with `stats`' C/N0 template, so that the datasets are
/// standardized by `stats` exactly like the set `stats` came from; no statistics are fitted
/// (scenarios on up to `threads` threads, as [`prepare`]).
pub fn prepare_with_stats(
    scenarios: &[Scenario],
    stats: &Stats,
    initial: &InitialFixOptions,
    clock: &ClockGraphConfig,
    threads: usize,
    progress: &(dyn Fn(&str) + Sync),
) -> (Vec<Dataset>, Vec<ScenarioSummary>) {
    tokenize(scenarios, initial, &stats.template(), clock, threads, progress)
}

fn training_stats(datasets: &[Dataset], split: &Split, template: Cn0Template) -> Stats {
    let mut velocity: [Vec<f64>; 3] = Default::default();
    let mut mp: [Vec<f64>; MP_INDICATORS] = Default::default();
    let mut correction = Vec::new();
    let mut time = Vec::new();
    let mut names = Vec::new();
    let unit = MeanStd { mean: 0.0, std: 1.0 };
    let raw = FeatureStats { time: unit, velocity: [unit; 3], mp: [unit; MP_INDICATORS] };
    for d in datasets {
        let mut window = Window::new();
        let mut in_train = false;
        let mut last_epoch = None;
        for r in &d.tokens {
            if split.of(&d.scenario, r.token.time.diff(d.start)) != Some(SplitName::Train) || !r.token.exclusion.included() {
                continue;
            }
            in_train = true;
            if last_epoch.is_some_and(|e| e != r.epoch) {
                let t = window.tensors(&raw);
                time.extend(t.time[..t.len].iter().map(|v| f64::from(*v)));
            }
            last_epoch = Some(r.epoch);
            window.push(r.token);
            for (v, x) in velocity.iter_mut().zip(r.token.velocity_enu) {
                v.push(f64::from(x));
            }
            for (v, x) in mp.iter_mut().zip(r.token.mp) {
                v.push(f64::from(x));
            }
            if let Some(l) = r.label {
                correction.push(f64::from(l));
            }
        }
        if in_train {
            names.push(d.scenario.clone());
        }
    }
    Stats {
        version: STATS_VERSION,
        train_scenarios: names,
        train_tokens: mp[0].len(),
        time: moments(&time),
        velocity: [moments(&velocity[0]), moments(&velocity[1]), moments(&velocity[2])],
        mp: [moments(&mp[0]), moments(&mp[1]), moments(&mp[2]), moments(&mp[3]), moments(&mp[4])],
        correction: moments(&correction),
        cn0_template: template.cn0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats() -> Stats {
        let m = |mean, std| Moments { mean, std };
        Stats {
            version: STATS_VERSION,
            train_scenarios: vec!["a".into(), "b".into()],
            train_tokens: 714_524,
            time: m(-4.5, 2.9),
            velocity: [m(-0.335, 10.8), m(-0.33, 9.6), m(0.0, 0.4)],
            mp: [m(0.1, 1.0), m(0.2, 2.0), m(0.3, 3.0), m(0.4, 4.0), m(0.5, 5.0)],
            correction: m(0.8657635, 0.94264114),
            cn0_template: Cn0Template::TYPICAL_U_BLOX_L1.cn0,
        }
    }

    #[test]
    fn statistics_that_differ_in_their_last_digits_are_close_and_other_data_is_not() {
        let a = stats();
        let against = |change: fn(&mut Stats)| {
            let mut c = a.clone();
            change(&mut c);
            a.first_difference(&c)
        };
        // The differences between two preparations of the same split across a numerics change.
        assert_eq!(
            against(|c| {
                c.train_tokens += 1;
                c.correction = Moments { mean: 0.8657664, std: 0.9426437 };
                c.velocity[0].mean = -0.33539534;
            }),
            None
        );
        let why = |change| against(change).unwrap();
        assert!(why(|c| drop(c.train_scenarios.pop())).contains("scenarios"));
        assert!(why(|c| c.train_tokens += 2_000).contains("tokens"));
        assert!(why(|c| c.mp[4].std *= 1.01).contains("multipath"));
        // A mean near zero compares by the feature's spread, not by its own size.
        assert!(why(|c| c.velocity[2].mean = 0.01).contains("velocity"));
        assert_eq!(against(|c| c.velocity[2].mean = 1e-4), None);
        assert!(why(|c| c.cn0_template[3] += 0.5).contains("template bin 3"));
        assert!(why(|c| c.version += 1).contains("version"));
    }
}
