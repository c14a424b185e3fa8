//! Ground truth: a static surveyed point or a time-tagged trajectory, read from the formats
//! of the shared data sets or from a generic CSV, and interpolated to epoch times.

use crate::error::{until_error, IngestError};
use crate::text::{parse_real, read_text, TextLines};
use crate::time_window::{TimeWindow, Timed};
use serde::Deserialize;
use shared_model::gnss::geometry::{geodetic_to_ecef, Geodetic};
use shared_model::gnss::time::GpsTime;
use shared_model::Vec3;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// File formats of ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TruthFormat {
    /// `Index,GPS time,X,Y,Z,...` with a header line (UCR): time is GPS seconds of `week`.
    UcrCsv,
    /// libRSF `point3 t X Y Z ...` lines (smartLoc): time is `t + time_offset_s` in `week`.
    Librsf,
    /// Headerless `tow,tow,lat,lon,alt` (UrbanNav TST): seconds of `week`.
    TowLatLonCsv,
    /// One line `lat lon h` (degrees, metres): a static point valid at all times.
    LlhPoint,
    /// Generic CSV with a header naming `gps_week,tow` and `lat,lon,h` or `x,y,z`.
    Csv,
    /// Google Smartphone Decimeter Challenge 2021: `millisSinceGpsEpoch,latDeg,lngDeg,
    /// heightAboveWgs84EllipsoidM` (GPS time scale).
    Gsdc2021,
    /// GSDC 2022/2023: `UnixTimeMillis` (UTC) with `LatitudeDegrees,LongitudeDegrees,AltitudeMeters`.
    Gsdc2022,
}

/// A trajectory sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// GPS time.
    pub time: GpsTime,
    /// ECEF antenna position (m).
    pub pos: Vec3,
}

/// Reference positions.
#[derive(Debug, Clone, PartialEq)]
pub enum Truth {
    /// One point, valid at every epoch (static receiver).
    Static(Vec3),
    /// Samples sorted by time.
    Track(Vec<TruthSample>),
}

/// Largest gap (s) between two truth samples that is interpolated across.
pub const MAX_INTERPOLATION_GAP_S: f64 = 2.0;
/// How far (s) outside the first/last sample a time may lie and still take that sample.
const END_TOLERANCE_S: f64 = 0.05;

impl Truth {
    /// The reference position at `t`: linear interpolation between the samples around `t`
    /// when they are at most [`MAX_INTERPOLATION_GAP_S`] apart; `None` otherwise.
    pub fn at(&self, t: GpsTime) -> Option<Vec3> {
        let samples = match self {
            Truth::Static(p) => return Some(*p),
            Truth::Track(s) => s,
        };
        let idx = samples.partition_point(|s| s.time.diff(t) < 0.0);
        interpolate([idx.checked_sub(1).and_then(|i| samples.get(i)), samples.get(idx)], t)
    }

    /// Whether the truth is one static point.
    pub fn is_static(&self) -> bool {
        matches!(self, Truth::Static(_))
    }
}

/// The position at `t` from the last sample before it and the first at or after it (see
/// [`Truth::at`]).
fn interpolate(around: [Option<&TruthSample>; 2], t: GpsTime) -> Option<Vec3> {
    match around {
        [Some(a), Some(b)] => {
            let span = b.time.diff(a.time);
            if span > MAX_INTERPOLATION_GAP_S {
                return None;
            }
            if span <= 0.0 {
                return Some(b.pos);
            }
            let f = t.diff(a.time) / span;
            Some(a.pos + (b.pos - a.pos) * f)
        }
        [None, Some(b)] if b.time.diff(t).abs() <= END_TOLERANCE_S => Some(b.pos),
        [Some(a), None] if t.diff(a.time).abs() <= END_TOLERANCE_S => Some(a.pos),
        _ => None,
    }
}

impl Timed for TruthSample {
    fn time(&self) -> GpsTime {
        self.time
    }
}

/// Samples of a trajectory file in file order, read as they are taken.
pub type TruthSource = Box<dyn Iterator<Item = Result<TruthSample, IngestError>> + Send>;

/// Truth samples beyond the asked time that the stream reads before it interpolates (a file
/// may be out of time order by this many places), and behind it that it keeps.
const TRUTH_WINDOW: usize = 64;

/// Ground truth read as the epochs' time advances: a static point, or a trajectory file's
/// samples in a [`TimeWindow`] (its answers equal [`Truth::at`] of the whole file).
pub enum TruthStream {
    /// One point, valid at every epoch.
    Static(Vec3),
    /// The samples around the time last asked for.
    Track(TimeWindow<TruthSample, TruthSource>),
}

impl TruthStream {
    /// The reference position at `t` ([`Truth::at`]); times should not step back by more
    /// than [`TRUTH_WINDOW`] samples.
    pub fn at(&mut self, t: GpsTime) -> Result<Option<Vec3>, IngestError> {
        match self {
            TruthStream::Static(p) => Ok(Some(*p)),
            TruthStream::Track(window) => Ok(interpolate(window.around(t)?, t)),
        }
    }
}

/// A manifest's truth file and how to read it (the arguments of [`read_truth`]).
#[derive(Debug, Clone)]
pub struct TruthFile {
    /// The file.
    pub path: PathBuf,
    /// Its format.
    pub format: TruthFormat,
    /// GPS week for formats with seconds of week only.
    pub week: Option<i32>,
    /// Seconds added to the file's times.
    pub time_offset_s: f64,
    /// Average the samples into one static point.
    pub is_static: bool,
}

impl TruthFile {
    /// The whole file ([`read_truth`]).
    pub fn read(&self) -> Result<Truth, IngestError> {
        read_truth(&self.path, self.format, self.week, self.time_offset_s, self.is_static)
    }

    /// The file for streaming: a static point or a file averaged into one is read whole, a
    /// trajectory sample by sample.
    pub fn open(&self) -> Result<TruthStream, IngestError> {
        if self.format == TruthFormat::LlhPoint || self.is_static {
            return match self.read()? {
                Truth::Static(p) => Ok(TruthStream::Static(p)),
                Truth::Track(_) => Err(IngestError::file(&self.path, "expected one point")),
            };
        }
        let mut samples = TruthSamples::open(&self.path, self.format, self.week, self.time_offset_s)?;
        let first = samples.next_sample()?.ok_or_else(|| IngestError::file(&self.path, "no ground-truth samples"))?;
        let source: TruthSource = Box::new(std::iter::once(Ok(first)).chain(until_error(move || samples.next_sample())));
        Ok(TruthStream::Track(TimeWindow::new(source, TRUTH_WINDOW, TRUTH_WINDOW)))
    }
}

fn llh(lat: f64, lon: f64, h: f64) -> Vec3 {
    geodetic_to_ecef(&Geodetic { lat: lat.to_radians(), lon: lon.to_radians(), height: h })
}

/// Reads ground truth of `format` from `path`; `week` and `time_offset_s` place formats
/// that carry only seconds. With `is_static`, a trajectory file is averaged into one point
/// (a surveyed static antenna whose file covers only part of the data).
pub fn read_truth(path: &Path, format: TruthFormat, week: Option<i32>, time_offset_s: f64, is_static: bool) -> Result<Truth, IngestError> {
    if format == TruthFormat::LlhPoint {
        let text = read_text(path)?;
        let (i, line) = text.lines().enumerate().find(|(_, l)| !l.trim().is_empty()).ok_or_else(|| IngestError::file(path, "empty truth file"))?;
        let v = numbers(path, i + 1, line, &char::is_whitespace)?;
        let [lat, lon, h] = v[..] else { return Err(too_short(path, i + 1, 3)) };
        return Ok(Truth::Static(llh(lat, lon, h)));
    }
    let mut reader = TruthSamples::open(path, format, week, time_offset_s)?;
    let mut samples = until_error(|| reader.next_sample()).collect::<Result<Vec<_>, _>>()?;
    if samples.is_empty() {
        return Err(IngestError::file(path, "no ground-truth samples"));
    }
    if is_static {
        let mean = samples.iter().fold(Vec3::zeros(), |acc, s| acc + s.pos) / samples.len() as f64;
        return Ok(Truth::Static(mean));
    }
    samples.sort_by(|a, b| a.time.diff(b.time).total_cmp(&0.0));
    Ok(Truth::Track(samples))
}

/// The numbers of `line` (line `n` of `path`) split at `sep`, blank fields left out.
fn numbers(path: &Path, n: usize, line: &str, sep: &dyn Fn(char) -> bool) -> Result<Vec<f64>, IngestError> {
    line.split(sep).filter(|f| !f.trim().is_empty()).map(|f| parse_real(f).map(|v| v.unwrap_or(0.0)).map_err(|p| IngestError::at(path, n, p))).collect()
}

fn too_short(path: &Path, n: usize, columns: usize) -> IngestError {
    IngestError::at(path, n, format!("expected at least {columns} columns"))
}

/// How the lines of a trajectory file give samples.
enum Layout {
    /// [`TruthFormat::UcrCsv`] in `week` (its first line is a header).
    Ucr(i32),
    /// [`TruthFormat::Librsf`] in `week`.
    Librsf(i32),
    /// [`TruthFormat::TowLatLonCsv`] in `week`.
    TowLatLon(i32),
    /// A CSV with named columns (header read).
    Named(NamedColumns),
}

/// The samples of a trajectory file (every format but [`TruthFormat::LlhPoint`]) in file
/// order, one line at a time.
struct TruthSamples {
    lines: TextLines<Box<dyn BufRead + Send>>,
    layout: Layout,
    time_offset_s: f64,
}

impl TruthSamples {
    fn open(path: &Path, format: TruthFormat, week: Option<i32>, time_offset_s: f64) -> Result<Self, IngestError> {
        let (mut lines, _) = TextLines::open(path)?;
        let need_week = || week.ok_or_else(|| IngestError::file(path, "this truth format needs `week` in the manifest"));
        let layout = match format {
            TruthFormat::UcrCsv => {
                let week = need_week()?;
                lines.next_line()?;
                Layout::Ucr(week)
            }
            TruthFormat::Librsf => Layout::Librsf(need_week()?),
            TruthFormat::TowLatLonCsv => Layout::TowLatLon(need_week()?),
            TruthFormat::Csv => Layout::Named(NamedColumns::read(&mut lines, TimeColumns::WeekTow)?),
            TruthFormat::Gsdc2021 => Layout::Named(NamedColumns::read(&mut lines, TimeColumns::MillisSinceGpsEpoch)?),
            TruthFormat::Gsdc2022 => Layout::Named(NamedColumns::read(&mut lines, TimeColumns::UnixMillisUtc)?),
            TruthFormat::LlhPoint => return Err(IngestError::file(path, "a single point is not a trajectory")),
        };
        Ok(TruthSamples { lines, layout, time_offset_s })
    }

    /// The next sample, `None` at the end of the file.
    fn next_sample(&mut self) -> Result<Option<TruthSample>, IngestError> {
        while let Some(line) = self.lines.next_owned()? {
            let (path, n) = (self.lines.path(), self.lines.number());
            let blank = line.trim().is_empty();
            let sample = match &self.layout {
                Layout::Ucr(_) | Layout::TowLatLon(_) | Layout::Named(_) if blank => continue,
                Layout::Ucr(week) => {
                    let v = numbers(path, n, &line, &|c| c == ',')?;
                    let (Some(t), Some(x), Some(y), Some(z)) = (v.get(1), v.get(2), v.get(3), v.get(4)) else { return Err(too_short(path, n, 5)) };
                    TruthSample { time: GpsTime::new(*week, t + self.time_offset_s), pos: Vec3::new(*x, *y, *z) }
                }
                Layout::Librsf(week) => {
                    if !line.starts_with("point3") {
                        continue;
                    }
                    let v = numbers(path, n, line.trim_start_matches("point3"), &char::is_whitespace)?;
                    let [t, x, y, z, ..] = v[..] else { return Err(too_short(path, n, 5)) };
                    TruthSample { time: GpsTime::new(*week, t + self.time_offset_s), pos: Vec3::new(x, y, z) }
                }
                Layout::TowLatLon(week) => {
                    let v = numbers(path, n, &line, &|c| c == ',')?;
                    let [t, _, lat, lon, h, ..] = v[..] else { return Err(too_short(path, n, 5)) };
                    TruthSample { time: GpsTime::new(*week, t + self.time_offset_s), pos: llh(lat, lon, h) }
                }
                Layout::Named(columns) => columns.sample(path, n, &line, self.time_offset_s)?,
            };
            return Ok(Some(sample));
        }
        Ok(None)
    }
}

/// How a named-column CSV gives time.
#[derive(Clone, Copy, PartialEq, Eq)]
enum TimeColumns {
    /// `gps_week` and `tow` (s).
    WeekTow,
    /// `millisSinceGpsEpoch` (GPS time scale).
    MillisSinceGpsEpoch,
    /// `UnixTimeMillis` (UTC, leap seconds applied here).
    UnixMillisUtc,
}

/// Seconds from the Unix epoch to the GPS epoch (1980-01-06, UTC = GPS then).
const UNIX_TO_GPS_EPOCH_S: f64 = 315_964_800.0;

/// The columns of a CSV whose header names them (any order, case-insensitive, other columns
/// ignored): time as given by `time`, position as `lat,lon,h` (also GSDC's names; degrees,
/// metres) or `x,y,z` (ECEF metres).
struct NamedColumns {
    time: TimeColumns,
    time_columns: Vec<usize>,
    geodetic: bool,
    position_columns: [usize; 3],
}

impl NamedColumns {
    /// Reads the header, the first non-blank line of `lines`.
    fn read<R: BufRead>(lines: &mut TextLines<R>, time: TimeColumns) -> Result<Self, IngestError> {
        let header = loop {
            match lines.next_line()? {
                Some(l) if l.trim().is_empty() => continue,
                Some(l) => break l.to_string(),
                None => return Err(IngestError::file(lines.path(), "empty truth file")),
            }
        };
        let path = lines.path();
        let names: Vec<String> = header.split(',').map(|s| s.trim().to_ascii_lowercase()).collect();
        let col = |candidates: &[&str]| candidates.iter().find_map(|n| names.iter().position(|c| c == n));
        let time_columns: Vec<usize> = match time {
            TimeColumns::WeekTow => [col(&["gps_week"]), col(&["tow"])].into_iter().flatten().collect(),
            TimeColumns::MillisSinceGpsEpoch => col(&["millissincegpsepoch"]).into_iter().collect(),
            TimeColumns::UnixMillisUtc => col(&["unixtimemillis"]).into_iter().collect(),
        };
        let needed = if matches!(time, TimeColumns::WeekTow) { 2 } else { 1 };
        if time_columns.len() != needed {
            return Err(IngestError::at(path, 1, "header must name the time columns (gps_week,tow / millisSinceGpsEpoch / UnixTimeMillis)"));
        }
        let lat = col(&["lat", "latdeg", "latitudedegrees"]);
        let lon = col(&["lon", "lngdeg", "longitudedegrees"]);
        let h = col(&["h", "heightabovewgs84ellipsoidm", "altitudemeters"]);
        let (geodetic, position_columns) = match (lat, lon, h, col(&["x"]), col(&["y"]), col(&["z"])) {
            (Some(a), Some(b), Some(c), _, _, _) => (true, [a, b, c]),
            (_, _, _, Some(a), Some(b), Some(c)) => (false, [a, b, c]),
            _ => return Err(IngestError::at(path, 1, "header must name lat,lon,h or x,y,z")),
        };
        Ok(NamedColumns { time, time_columns, geodetic, position_columns })
    }

    /// The sample of data line `n`.
    fn sample(&self, path: &Path, n: usize, line: &str, time_offset_s: f64) -> Result<TruthSample, IngestError> {
        let fields: Vec<&str> = line.split(',').collect();
        let get = |k: usize| -> Result<f64, IngestError> {
            let f = fields.get(k).ok_or_else(|| IngestError::at(path, n, format!("missing column {}", k + 1)))?;
            parse_real(f).map_err(|p| IngestError::at(path, n, p))?.ok_or_else(|| IngestError::at(path, n, format!("empty column {}", k + 1)))
        };
        let [a, b, c] = self.position_columns;
        let (a, b, c) = (get(a)?, get(b)?, get(c)?);
        let pos = if self.geodetic { llh(a, b, c) } else { Vec3::new(a, b, c) };
        let t = match (self.time, self.time_columns.as_slice()) {
            (TimeColumns::WeekTow, [w, tow]) => GpsTime::new(get(*w)? as i32, get(*tow)?),
            (TimeColumns::MillisSinceGpsEpoch, [ms]) => GpsTime::new(0, get(*ms)? / 1000.0),
            (TimeColumns::UnixMillisUtc, [ms]) => {
                let as_if_gps = GpsTime::new(0, get(*ms)? / 1000.0 - UNIX_TO_GPS_EPOCH_S);
                as_if_gps.add_seconds(f64::from(as_if_gps.leap_seconds()))
            }
            _ => return Err(IngestError::at(path, 1, "time columns")),
        };
        Ok(TruthSample { time: t.add_seconds(time_offset_s), pos })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, body: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dlepvt-truth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    }

    #[test]
    fn generic_csv_in_both_forms_interpolates() {
        let p = write("a.csv", "gps_week,tow,x,y,z\n2114,100,0,0,0\n2114,101,10,0,0\n");
        let t = read_truth(&p, TruthFormat::Csv, None, 0.0, false).unwrap();
        assert_eq!(t.at(GpsTime::new(2114, 100.25)), Some(Vec3::new(2.5, 0.0, 0.0)));
        assert_eq!(t.at(GpsTime::new(2114, 101.5)), None);
        assert_eq!(t.at(GpsTime::new(2114, 99.98)), Some(Vec3::zeros()));
        let p = write("b.csv", "tow,gps_week,h,lat,lon\n5,2000,100,45,10\n");
        let t = read_truth(&p, TruthFormat::Csv, None, 0.0, false).unwrap();
        let expected = llh(45.0, 10.0, 100.0);
        assert!((t.at(GpsTime::new(2000, 5.0)).unwrap() - expected).norm() < 1e-9);
    }

    #[test]
    fn gaps_are_not_bridged_and_static_files_average() {
        let p = write("c.csv", "gps_week,tow,x,y,z\n1,0,0,0,0\n1,10,10,0,0\n");
        let t = read_truth(&p, TruthFormat::Csv, None, 0.0, false).unwrap();
        assert_eq!(t.at(GpsTime::new(1, 5.0)), None);
        let t = read_truth(&p, TruthFormat::Csv, None, 0.0, true).unwrap();
        assert_eq!(t, Truth::Static(Vec3::new(5.0, 0.0, 0.0)));
    }

    #[test]
    fn librsf_relative_time_and_errors() {
        let p = write("d.txt", "point3 0 1 2 3 0 0\npoint3 0.29999995 4 5 6 0 0\nodom3 0 1\n");
        let t = read_truth(&p, TruthFormat::Librsf, Some(1900), 126_641.7, false).unwrap();
        assert_eq!(t.at(GpsTime::new(1900, 126_641.7)), Some(Vec3::new(1.0, 2.0, 3.0)));
        assert!(read_truth(&p, TruthFormat::Librsf, None, 0.0, false).unwrap_err().problem.contains("week"));
        let p = write("e.csv", "gps_week,tow,x,y,z\n1,0,0,zz,0\n");
        let e = read_truth(&p, TruthFormat::Csv, None, 0.0, false).unwrap_err();
        assert_eq!(e.line, Some(2));
        let p = write("f.csv", "week,tow,x,y,z\n");
        assert!(read_truth(&p, TruthFormat::Csv, None, 0.0, false).unwrap_err().problem.contains("gps_week"));
    }

    #[test]
    fn gsdc_time_scales() {
        // 2021: GPS milliseconds; 1273529463442 ms = week 2105, TOW 425 463.442 s (2105 × 604800 = 1273104000).
        let p =
            write("g.csv", "collectionName,phoneName,millisSinceGpsEpoch,latDeg,lngDeg,heightAboveWgs84EllipsoidM\nc,p,1273529463442,37.42,-122.09,33.21\n");
        let Truth::Track(s) = read_truth(&p, TruthFormat::Gsdc2021, None, 0.0, false).unwrap() else { panic!() };
        assert_eq!(s[0].time.week(), 2105);
        assert!((s[0].time.tow() - 425_463.442).abs() < 1e-6, "{}", s[0].time.tow());
        // 2022: UTC Unix milliseconds; 1619735725999 = 2021-04-29 22:35:25.999 UTC = +18 s GPS.
        let p = write("h.csv", "MessageType,LatitudeDegrees,LongitudeDegrees,AltitudeMeters,UnixTimeMillis\nFix,37.39,-122.10,-4.488,1619735725999\n");
        let Truth::Track(s) = read_truth(&p, TruthFormat::Gsdc2022, None, 0.0, false).unwrap() else { panic!() };
        let expected = GpsTime::from_utc(shared_model::gnss::time::Calendar { year: 2021, month: 4, day: 29, hour: 22, minute: 35, second: 25.999 }).unwrap();
        assert!(s[0].time.diff(expected).abs() < 1e-6);
    }
}
