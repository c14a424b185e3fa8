//! Reference-multipath labels: `label = code − ρ(truth) − atmosphere − clock`, the clock of
//! each constellation estimated over the whole scenario by a robust factor graph.
//!
//! The graph of one constellation is a chain: states `x_k = [clock_k, drift_k]` (m, m/s) at
//! the epochs with truth; a between factor per consecutive pair (clock random walk with
//! drift: `x_{k+1} = F x_k + w`, `Q` the integrated white-noise covariance over Δt) and one
//! code factor per satellite (`y = clock_k + v`, σ from the initial fix's C/N0-elevation model).
//! Code factors use the Cauchy M-estimator (NLOS errors are large and one-sided), between
//! factors Huber (so a genuine clock jump is followed rather than smeared).
//!
//! Solver choice: each iteratively re-weighted least-squares (IRLS) step is a linear Gaussian
//! problem on a chain, whose normal matrix is block-tridiagonal with 2×2 blocks; it is solved
//! exactly in O(N) by block-tridiagonal elimination (the sparse Cholesky a general factor-graph
//! library would perform on this graph, without its machinery). IRLS starts from the per-epoch
//! median, so the first weights are already robust.

use crate::initial_fix_run::InitialFixRun;
use crate::truth::Truth;
use nalgebra::{Matrix2, Vector2};
use shared_model::gnss::geometry::range_with_sagnac;
use shared_model::gnss::satellite::{Constellation, CONSTELLATIONS};

/// Noise and robustness of the clock graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockGraphConfig {
    /// Clock (phase) random-walk spectral density (m²/s).
    pub q_clock: f64,
    /// Drift random-walk spectral density (m²/s³).
    pub q_drift: f64,
    /// Cauchy scale of code factors, in units of their σ.
    pub cauchy_scale: f64,
    /// Huber threshold of between factors, in Mahalanobis units.
    pub huber_between: f64,
    /// IRLS iterations.
    pub iterations: usize,
}

impl Default for ClockGraphConfig {
    fn default() -> Self {
        ClockGraphConfig { q_clock: 0.1, q_drift: 0.01, cauchy_scale: 2.0, huber_between: 3.0, iterations: 15 }
    }
}

/// One code factor: epoch index in the chain, observed clock value (m) and its σ (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockObservation {
    /// Index into the chain's epochs.
    pub epoch: usize,
    /// `code − ρ − atmosphere` (m).
    pub value: f64,
    /// σ (m).
    pub sigma: f64,
}

fn transition(dt: f64) -> Matrix2<f64> {
    Matrix2::new(1.0, dt, 0.0, 1.0)
}

fn process_noise(dt: f64, cfg: &ClockGraphConfig) -> Matrix2<f64> {
    let dt = dt.max(1e-3);
    Matrix2::new(cfg.q_clock * dt + cfg.q_drift * dt.powi(3) / 3.0, cfg.q_drift * dt * dt / 2.0, cfg.q_drift * dt * dt / 2.0, cfg.q_drift * dt)
}

/// Solves the normal equations of a chain: `diag[k]` blocks, `upper[k]` between k and k+1.
fn solve_block_tridiagonal(diag: &[Matrix2<f64>], upper: &[Matrix2<f64>], rhs: &[Vector2<f64>]) -> Option<Vec<Vector2<f64>>> {
    let n = diag.len();
    let mut c_prime: Vec<Matrix2<f64>> = Vec::with_capacity(n);
    let mut d_prime: Vec<Vector2<f64>> = Vec::with_capacity(n);
    for k in 0..n {
        let (mut m, mut r) = (diag[k], rhs[k]);
        if k > 0 {
            m -= upper[k - 1].transpose() * c_prime[k - 1];
            r -= upper[k - 1].transpose() * d_prime[k - 1];
        }
        let inv = m.try_inverse()?;
        c_prime.push(if k + 1 < n { inv * upper[k] } else { Matrix2::zeros() });
        d_prime.push(inv * r);
    }
    let mut x = d_prime.clone();
    for k in (0..n.saturating_sub(1)).rev() {
        x[k] = d_prime[k] - c_prime[k] * x[k + 1];
    }
    Some(x)
}

/// The robust clock estimate (m) at each of the chain's epochs (`times` in seconds,
/// increasing). Epochs without observations are bridged by the between factors. `None` when
/// there is no observation at all.
pub fn solve_clock_chain(times: &[f64], obs: &[ClockObservation], cfg: &ClockGraphConfig) -> Option<Vec<f64>> {
    let n = times.len();
    if n == 0 || obs.is_empty() {
        return None;
    }
    // Robust start: per-epoch median, carried over epochs without observations.
    let mut start = vec![f64::NAN; n];
    for (k, slot) in start.iter_mut().enumerate() {
        let mut v: Vec<f64> = obs.iter().filter(|o| o.epoch == k).map(|o| o.value).collect();
        if !v.is_empty() {
            v.sort_by(f64::total_cmp);
            *slot = v[v.len() / 2];
        }
    }
    let first = start.iter().copied().find(|v| v.is_finite())?;
    let mut last = first;
    for v in start.iter_mut() {
        if v.is_finite() {
            last = *v;
        } else {
            *v = last;
        }
    }
    let mut clock = start;
    let mut states: Vec<Vector2<f64>> = Vec::new();
    for _ in 0..cfg.iterations {
        let mut diag = vec![Matrix2::identity() * 1e-9; n];
        let mut upper = vec![Matrix2::zeros(); n.saturating_sub(1)];
        let mut rhs = vec![Vector2::zeros(); n];
        for o in obs {
            let u = (o.value - clock[o.epoch]) / (cfg.cauchy_scale * o.sigma);
            let w = 1.0 / (1.0 + u * u) / (o.sigma * o.sigma);
            diag[o.epoch][(0, 0)] += w;
            rhs[o.epoch][0] += w * o.value;
        }
        for k in 0..n.saturating_sub(1) {
            let dt = times[k + 1] - times[k];
            let (f, q) = (transition(dt), process_noise(dt, cfg));
            let q_inv = q.try_inverse()?;
            let mut w = 1.0;
            if let (Some(a), Some(b)) = (states.get(k), states.get(k + 1)) {
                let r = b - f * a;
                let m = (r.transpose() * q_inv * r)[(0, 0)].max(0.0).sqrt();
                if m > cfg.huber_between {
                    w = cfg.huber_between / m;
                }
            }
            let wq = q_inv * w;
            diag[k] += f.transpose() * wq * f;
            diag[k + 1] += wq;
            upper[k] -= f.transpose() * wq;
        }
        states = solve_block_tridiagonal(&diag, &upper, &rhs)?;
        clock = states.iter().map(|s| s[0]).collect();
    }
    Some(clock)
}

/// Labels of a run: for each rover epoch with a fix and truth, one label (m) per measurement
/// (same order as the fix's measurements); `None` for epochs without truth or fix.
pub fn label_run(run: &InitialFixRun, truth: &Truth, cfg: &ClockGraphConfig) -> Vec<Option<Vec<f64>>> {
    let mut out: Vec<Option<Vec<f64>>> = vec![None; run.epochs.len()];
    // y = code − ρ(truth) − atmosphere for every measurement of epochs with fix and truth.
    let mut residuals: Vec<Option<Vec<f64>>> = vec![None; run.epochs.len()];
    for (k, e) in run.epochs.iter().enumerate() {
        let Ok(fix) = &e.result else { continue };
        let Some(pos) = truth.at(fix.time) else { continue };
        let y = fix.epoch.measurements.iter().zip(&fix.pvt.sats).map(|(m, s)| m.code - range_with_sagnac(&m.sat_pos, &pos).0 - s.atmosphere).collect();
        residuals[k] = Some(y);
    }
    for c in Constellation::ALL.iter().take(CONSTELLATIONS) {
        let mut chain_epochs = Vec::new();
        let mut times = Vec::new();
        let mut obs = Vec::new();
        for (k, e) in run.epochs.iter().enumerate() {
            let (Ok(fix), Some(y)) = (&e.result, &residuals[k]) else { continue };
            let mine: Vec<(f64, f64)> = fix
                .epoch
                .measurements
                .iter()
                .zip(&fix.pvt.sats)
                .zip(y)
                .filter(|((m, _), _)| m.sat.constellation == *c)
                .map(|((_, s), v)| (*v, s.code_sigma))
                .collect();
            if mine.is_empty() {
                continue;
            }
            let idx = times.len();
            times.push(fix.time.diff(run.epochs[0].tag));
            chain_epochs.push(k);
            obs.extend(mine.into_iter().map(|(value, sigma)| ClockObservation { epoch: idx, value, sigma }));
        }
        let Some(clock) = solve_clock_chain(&times, &obs, cfg) else { continue };
        for (idx, &k) in chain_epochs.iter().enumerate() {
            let (Ok(fix), Some(y)) = (&run.epochs[k].result, &residuals[k]) else { continue };
            let labels = out[k].get_or_insert_with(|| vec![f64::NAN; y.len()]);
            for (i, m) in fix.epoch.measurements.iter().enumerate() {
                if m.sat.constellation == *c {
                    labels[i] = y[i] - clock[idx];
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random numbers (xorshift), uniform in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            let (u, v) = (self.next().max(1e-12), self.next());
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        }
    }

    #[test]
    fn robust_chain_follows_a_wandering_clock_through_outliers_and_a_jump() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let n = 600;
        let times: Vec<f64> = (0..n).map(f64::from).collect();
        let (mut clock, mut drift) = (1000.0, 2.0);
        let mut truth = Vec::new();
        let mut obs = Vec::new();
        let mut injected = Vec::new();
        for k in 0..n as usize {
            if k == 300 {
                clock += 30.0; // a clock step
            }
            truth.push(clock);
            for _ in 0..8 {
                let noise = 0.3 * rng.gauss();
                let mp = if rng.next() < 0.2 { 10.0 + 70.0 * rng.next() } else { 0.0 };
                obs.push(ClockObservation { epoch: k, value: clock + noise + mp, sigma: 0.3 });
                injected.push((k, mp, noise));
            }
            drift += 0.02 * rng.gauss();
            clock += drift + 0.05 * rng.gauss();
        }
        let est = solve_clock_chain(&times, &obs, &ClockGraphConfig::default()).unwrap();
        let errors: Vec<f64> = (0..n as usize).filter(|k| !(298..=302).contains(k)).map(|k| (est[k] - truth[k]).abs()).collect();
        let p95 = crate::evaluation::percentile(&errors, 95.0).unwrap();
        assert!(p95 < 0.5, "clock p95 error {p95}");
        // Labels = observation − clock recover the injected multipath within the noise.
        let mut worst: f64 = 0.0;
        for (o, (k, mp, noise)) in obs.iter().zip(&injected) {
            if (298..=302).contains(k) {
                continue;
            }
            worst = worst.max((o.value - est[*k] - mp - noise).abs());
        }
        assert!(worst < 1.0, "worst label error beyond the noise {worst}");
    }

    #[test]
    fn epochs_without_observations_are_bridged() {
        let times = [0.0, 1.0, 2.0, 3.0, 4.0];
        let obs: Vec<ClockObservation> = [0usize, 1, 3, 4].iter().map(|&k| ClockObservation { epoch: k, value: 10.0 + 2.0 * k as f64, sigma: 0.5 }).collect();
        let est = solve_clock_chain(&times, &obs, &ClockGraphConfig::default()).unwrap();
        assert!((est[2] - 14.0).abs() < 0.05, "{est:?}");
        assert!(solve_clock_chain(&times, &[], &ClockGraphConfig::default()).is_none());
    }
}
