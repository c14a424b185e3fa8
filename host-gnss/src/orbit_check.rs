//! Independent check of satellite positions: the libRSF `pseudorange3` records of the smartLoc
//! data set carry, per pseudorange, the satellite's ECEF position computed by the data set's
//! authors. We compute ours from the same broadcast ephemerides at the same signal's
//! transmission time and report the differences per constellation, both for our positions
//! as they are (ECEF at transmission) and rotated by the Earth's rotation during the flight
//! (ECEF at reception), to tell which convention the reference uses.

use crate::error::IngestError;
use crate::evaluation::percentile;
use crate::scenario::Scenario;
use crate::text::{parse_real, read_text};
use shared_model::gnss::ephemeris::{select, GlonassSteps};
use shared_model::gnss::geometry::rotate_earth;
use shared_model::gnss::observables::transmission_state;
use shared_model::gnss::satellite::{Constellation, SatId};
use shared_model::{Vec3, SPEED_OF_LIGHT};
use std::collections::BTreeMap;
use std::path::Path;

/// Differences (m) of one constellation.
#[derive(Debug, Clone, PartialEq)]
pub struct OrbitDifferences {
    /// Constellation.
    pub constellation: Constellation,
    /// Records compared.
    pub count: usize,
    /// Median and maximum |ours − reference| with ours at transmission (no rotation).
    pub plain: (f64, f64),
    /// Median and maximum with ours rotated by ω·τ into the reception frame.
    pub rotated: (f64, f64),
    /// Records that found no rover observation or ephemeris.
    pub unmatched: usize,
}

/// Compares the satellite positions of a libRSF input file (times relative to
/// `time_origin_tow` in the rover's GPS week) with ours for `scenario`.
pub fn compare_librsf(path: &Path, scenario: &Scenario, time_origin_tow: f64) -> Result<Vec<OrbitDifferences>, IngestError> {
    let text = read_text(path)?;
    let mut diffs: BTreeMap<Constellation, (Vec<f64>, Vec<f64>, usize)> = BTreeMap::new();
    let week = scenario.rover.epochs.first().map(|e| e.time.week()).unwrap_or(0);
    for (i, line) in text.lines().enumerate().filter(|(_, l)| l.starts_with("pseudorange3")) {
        let v: Vec<f64> = line
            .split_whitespace()
            .skip(1)
            .map(|f| parse_real(f).map(|x| x.unwrap_or(0.0)))
            .collect::<Result<_, _>>()
            .map_err(|p| IngestError::at(path, i + 1, p))?;
        let [t, _, _, x, y, z, id, system, ..] = v[..] else {
            return Err(IngestError::at(path, i + 1, "pseudorange3 record with fewer than 10 values"));
        };
        let (constellation, prn) = match system as i64 {
            1 => (Constellation::Gps, id),
            4 => (Constellation::Glonass, id - 300.0),
            8 => (Constellation::Galileo, id),
            32 => (Constellation::BeiDou, id),
            _ => continue,
        };
        let Some(sat) = SatId::new(constellation, prn as u8) else { continue };
        let entry = diffs.entry(constellation).or_default();
        let tow = time_origin_tow + t;
        let epoch = scenario.rover.epochs.iter().find(|e| e.time.week() == week && (e.time.tow() - tow).abs() < 0.02);
        let found = epoch.and_then(|e| {
            let obs = e.find(sat)?;
            let eph = select(&scenario.nav.ephemerides, sat, e.time).ok()?;
            transmission_state(eph, e.time, obs.code, &mut GlonassSteps::new()).ok().map(|s| (s, obs.code))
        });
        let Some((state, code)) = found else {
            entry.2 += 1;
            continue;
        };
        let reference = Vec3::new(x, y, z);
        entry.0.push((state.pos - reference).norm());
        entry.1.push((rotate_earth(&state.pos, code / SPEED_OF_LIGHT) - reference).norm());
    }
    Ok(diffs
        .into_iter()
        .map(|(constellation, (plain, rotated, unmatched))| {
            let stat = |v: &[f64]| (percentile(v, 50.0).unwrap_or(f64::NAN), v.iter().copied().fold(0.0, f64::max));
            OrbitDifferences { constellation, count: plain.len(), plain: stat(&plain), rotated: stat(&rotated), unmatched }
        })
        .collect())
}
