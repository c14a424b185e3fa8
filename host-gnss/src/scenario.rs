//! Scenario manifests (TOML) and loading everything a scenario names.
//!
//! ```toml
//! name = "ucr_riverside_dgnss_20200712"
//! category = "in_distribution"        # in_distribution | slight_ood | heavy_ood
//! rover = "path/to/rover.obs.gz"      # paths are relative to the manifest's folder
//! navigation = ["path/to/file.nav"]   # RINEX or RTCM 3 logs (their ephemerides); optional for
//!                                     # a u-blox log, whose GPS ephemerides join
//!
//! [base]                              # optional: enables single differencing
//! observations = "path/to/base.obs"
//! position_ecef = [-2430697.636, -4704189.056, 3544329.070]
//! # or position_llh = [lat_deg, lon_deg, h_m], or position_file = "lat lon h" file
//!
//! [truth]                             # optional: needed for errors and labels
//! format = "ucr_csv"                  # see truth::TruthFormat
//! path = "groundtruth.csv"
//! week = 2114                         # for formats that carry seconds of week only
//! time_offset_s = 0.0                 # added to the file's times
//! static = false                      # average the file into one surveyed point
//! ```
//!
//! Observation files are RINEX, or u-blox logs (`.ubx`, `.ubx.gz`, [`crate::ubx_log`]), or for
//! a base RTCM 3 logs (`.rtcm`, `.rtcm3`, [`crate::rtcm_log`]): a log's ephemerides (and a u-blox
//! log's ionosphere) join the navigation files', and a base log that states its position (a
//! NAV-SVIN survey-in's mean, an RTCM station message) may leave the position out.
//!
//! `undifferenced = true` at the top level processes the scenario in UD mode although it has a
//! base (for example simulated drives meant to look like base-less ones).

use crate::error::{until_error, IngestError};
use crate::initial_fix_run::{differenced, BaseWindow, EpochSource, InitialFixOptions, ReceiverStreams};
use crate::rinex::nav::{read_nav, NavData};
use crate::rinex::obs::{ObsFile, ObsReader};
use crate::rtcm_log::{is_rtcm_log, read_rtcm_log};
use crate::text::{read_text, ByteCount};
use crate::truth::{read_truth, Truth, TruthFile, TruthFormat};
use crate::ubx_log::{is_ubx_log, read_ubx_log, ReceiverFix};
use serde::Deserialize;
use shared_model::gnss::atmosphere::Klobuchar;
use shared_model::gnss::geometry::{geodetic_to_ecef, Geodetic};
use shared_model::gnss::observables::ObsEpoch;
use shared_model::gnss::time::GpsTime;
use shared_model::Vec3;
use std::fmt;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// The paper's scenario categories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Like the training environments.
    InDistribution,
    /// Somewhat harder or different.
    SlightOod,
    /// Harsh urban canyons, unlike training.
    HeavyOod,
}

impl Category {
    /// The manifest spelling (`category = "..."`), the inverse of its deserialization.
    pub fn manifest_name(self) -> &'static str {
        match self {
            Category::InDistribution => "in_distribution",
            Category::SlightOod => "slight_ood",
            Category::HeavyOod => "heavy_ood",
        }
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Category::InDistribution => "in-distribution",
            Category::SlightOod => "slight OOD",
            Category::HeavyOod => "heavy OOD",
        })
    }
}

/// `[base]` of a manifest.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseSpec {
    /// Base observation file (RINEX or u-blox log).
    pub observations: PathBuf,
    /// Surveyed ECEF position (m).
    pub position_ecef: Option<[f64; 3]>,
    /// Surveyed latitude (deg), longitude (deg), ellipsoidal height (m).
    pub position_llh: Option<[f64; 3]>,
    /// File holding `lat lon h` of the base.
    pub position_file: Option<PathBuf>,
}

/// `[truth]` of a manifest.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthSpec {
    /// File format.
    pub format: TruthFormat,
    /// Truth file.
    pub path: PathBuf,
    /// GPS week for formats with seconds of week only.
    pub week: Option<i32>,
    /// Seconds added to the file's times.
    #[serde(default)]
    pub time_offset_s: f64,
    /// Average the samples into one static point.
    #[serde(default, rename = "static")]
    pub is_static: bool,
}

/// A scenario manifest as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Unique scenario name (used for output files and splits).
    pub name: String,
    /// Evaluation category.
    pub category: Category,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Rover observation file (RINEX or u-blox log).
    pub rover: PathBuf,
    /// Navigation files.
    #[serde(default)]
    pub navigation: Vec<PathBuf>,
    /// Optional base station.
    pub base: Option<BaseSpec>,
    /// Optional ground truth.
    pub truth: Option<TruthSpec>,
    /// Process in UD mode even though a base is given (the mode is a property of the scenario).
    #[serde(default)]
    pub undifferenced: bool,
}

/// A loaded base station.
#[derive(Debug, Clone)]
pub struct BaseStation {
    /// Its observations.
    pub obs: ObsFile,
    /// Surveyed position (m, ECEF).
    pub position: Vec3,
}

/// Everything a manifest names, read and checked.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The manifest.
    pub manifest: Manifest,
    /// Where the manifest is.
    pub manifest_path: PathBuf,
    /// Rover observations.
    pub rover: ObsFile,
    /// Base station, if any.
    pub base: Option<BaseStation>,
    /// Navigation data of all files.
    pub nav: NavData,
    /// Ground truth, if any.
    pub truth: Option<Truth>,
    /// The rover receiver's own fixes, when its observations are a u-blox log with NAV-PVT
    /// or NAV-SOL (the peer `dlepvt solve` compares with); empty otherwise.
    pub receiver_fixes: Vec<ReceiverFix>,
}

/// Reads a manifest file (without loading what it names).
pub fn read_manifest(path: &Path) -> Result<Manifest, IngestError> {
    let text = read_text(path)?;
    toml::from_str(&text).map_err(|e| {
        let line = e.span().map(|s| text[..s.start.min(text.len())].lines().count().max(1));
        IngestError { path: path.to_path_buf(), line, problem: e.message().to_string() }
    })
}

fn llh_point(v: [f64; 3]) -> Vec3 {
    geodetic_to_ecef(&Geodetic { lat: v[0].to_radians(), lon: v[1].to_radians(), height: v[2] })
}

/// A receiver's observation epochs as a file gives them: a RINEX file read epoch by epoch as
/// they are used, or a u-blox or RTCM 3 log decoded whole (its navigation data must be known
/// before its first epoch is processed).
pub enum ObsSource {
    /// A RINEX observation file, its header read, with the epoch read ahead for its time and
    /// the bytes of the file read so far.
    Rinex { reader: Box<ObsReader<Box<dyn BufRead + Send>>>, first: Option<Box<ObsEpoch>>, bytes: ByteCount },
    /// A decoded log.
    Decoded(ObsFile),
}

impl ObsSource {
    /// The time of the first epoch, `None` for a source without epochs.
    pub fn first_time(&self) -> Option<GpsTime> {
        match self {
            ObsSource::Rinex { first, .. } => first.as_ref().map(|e| e.time),
            ObsSource::Decoded(f) => f.epochs.first().map(|e| e.time),
        }
    }

    /// Every epoch, read whole.
    pub fn into_file(self) -> Result<ObsFile, IngestError> {
        match self {
            ObsSource::Rinex { reader, first, .. } => {
                let mut file = reader.read_all()?;
                file.epochs.splice(0..0, first.map(|e| *e));
                Ok(file)
            }
            ObsSource::Decoded(file) => Ok(file),
        }
    }

    /// Bytes of the file read so far, for a file streamed (RINEX).
    pub fn bytes_read(&self) -> Option<ByteCount> {
        match self {
            ObsSource::Rinex { bytes, .. } => Some(bytes.clone()),
            ObsSource::Decoded(_) => None,
        }
    }

    /// The epochs in file order, read as they are taken.
    pub fn into_epochs(self) -> EpochSource<'static> {
        match self {
            ObsSource::Rinex { mut reader, first, .. } => Box::new(first.map(|e| Ok(*e)).into_iter().chain(until_error(move || reader.next_epoch()))),
            ObsSource::Decoded(file) => Box::new(file.epochs.into_iter().map(Ok)),
        }
    }
}

/// Observations of a rover or base: a RINEX file, or a u-blox or RTCM 3 log with the
/// navigation data it carries and the position it states (a NAV-SVIN survey-in, an RTCM
/// station message).
struct Observations {
    obs: ObsSource,
    nav: NavData,
    stated_position: Option<Vec3>,
    receiver_fixes: Vec<ReceiverFix>,
}

/// Opens `path` by its name ([`is_ubx_log`], [`is_rtcm_log`], else RINEX); `reference` (the
/// rover's first epoch) resolves an RTCM log's times.
fn open_observations(path: &Path, reference: Option<GpsTime>) -> Result<Observations, IngestError> {
    if is_ubx_log(path) {
        let log = read_ubx_log(path)?;
        return Ok(Observations { obs: ObsSource::Decoded(log.obs), nav: log.nav, stated_position: log.survey_in, receiver_fixes: log.receiver_fixes });
    }
    if is_rtcm_log(path) {
        let reference = reference.ok_or_else(|| IngestError::file(path, "an RTCM 3 log can only be a base (its times need the rover's)"))?;
        let log = read_rtcm_log(path, reference)?;
        return Ok(Observations { obs: ObsSource::Decoded(log.obs), nav: log.nav, stated_position: log.station, receiver_fixes: Vec::new() });
    }
    let (mut reader, bytes) = ObsReader::open(path)?;
    let first = reader.next_epoch()?.map(Box::new);
    let obs = ObsSource::Rinex { reader: Box::new(reader), first, bytes };
    Ok(Observations { obs, nav: NavData::default(), stated_position: None, receiver_fixes: Vec::new() })
}

/// Reads a manifest and everything it names.
pub fn load_scenario(path: &Path) -> Result<Scenario, IngestError> {
    open_scenario(path)?.load()
}

/// Opens a manifest for streaming: everything it names read but the observation epochs.
pub fn open_scenario(path: &Path) -> Result<OpenScenario, IngestError> {
    let manifest = read_manifest(path)?;
    open_manifest(manifest, path)
}

/// Loads everything `manifest` names, its paths relative to the folder of `manifest_path`
/// (where the manifest was read from, or a stand-in such as the working folder's
/// `command line` for one built from arguments, which error messages then name).
pub fn load_manifest(manifest: Manifest, manifest_path: &Path) -> Result<Scenario, IngestError> {
    open_manifest(manifest, manifest_path)?.load()
}

/// A scenario opened for streaming: the manifest, navigation data, truth and base position
/// read, the observation epochs still in their files.
pub struct OpenScenario {
    /// The manifest.
    pub manifest: Manifest,
    /// Where the manifest is.
    pub manifest_path: PathBuf,
    /// Rover observations (at least one epoch).
    pub rover: ObsSource,
    /// Size of the rover file (bytes; progress against [`ObsSource::bytes_read`]).
    pub rover_file_size: u64,
    /// Base observations and surveyed position (m, ECEF), if any.
    pub base: Option<(ObsSource, Vec3)>,
    /// Navigation data of all files.
    pub nav: NavData,
    /// Ground truth, if any (read or opened as it is used).
    pub truth: Option<TruthFile>,
    /// The rover receiver's own fixes (see [`Scenario::receiver_fixes`]).
    pub receiver_fixes: Vec<ReceiverFix>,
}

impl OpenScenario {
    /// The receivers' epochs as streams for `opts` (SD when there is a base and neither the
    /// options nor the manifest ask for UD), read as the streams are taken. The epochs move
    /// into the streams: the scenario holds none afterwards.
    pub fn streams(&mut self, opts: &InitialFixOptions) -> ReceiverStreams<'static> {
        let take = |source: &mut ObsSource| std::mem::replace(source, ObsSource::Decoded(ObsFile::default())).into_epochs();
        let differenced = differenced(&self.manifest, opts);
        ReceiverStreams {
            rover: take(&mut self.rover),
            base: self.base.as_mut().filter(|_| differenced).map(|(obs, position)| BaseWindow::new(take(obs), *position)),
            klobuchar: self.nav.klobuchar.unwrap_or(Klobuchar::DEFAULT),
        }
    }

    /// Reads the observation epochs whole.
    pub fn load(self) -> Result<Scenario, IngestError> {
        let base = match self.base {
            None => None,
            Some((obs, position)) => Some(BaseStation { obs: obs.into_file()?, position }),
        };
        let truth = self.truth.as_ref().map(TruthFile::read).transpose()?;
        let (manifest, manifest_path, nav, receiver_fixes) = (self.manifest, self.manifest_path, self.nav, self.receiver_fixes);
        Ok(Scenario { manifest, manifest_path, rover: self.rover.into_file()?, base, nav, truth, receiver_fixes })
    }
}

/// Opens everything `manifest` names (see [`load_manifest`]), leaving the epochs in their files.
pub fn open_manifest(manifest: Manifest, manifest_path: &Path) -> Result<OpenScenario, IngestError> {
    let path = manifest_path;
    let dir = path.parent().unwrap_or(Path::new("."));
    let rel = |p: &Path| dir.join(p);
    let rover_path = rel(&manifest.rover);
    let Observations { obs: rover, mut nav, receiver_fixes, .. } = open_observations(&rover_path, None)?;
    let Some(rover_start) = rover.first_time() else {
        return Err(IngestError::file(&rover_path, "no observation epochs"));
    };
    let rover_file_size = std::fs::metadata(&rover_path).map_or(0, |m| m.len());
    for n in &manifest.navigation {
        let n = rel(n);
        nav.merge(if is_rtcm_log(&n) { read_rtcm_log(&n, rover_start)?.nav } else { read_nav(&n)? });
    }
    let base = match &manifest.base {
        None => None,
        Some(b) => {
            let observed = open_observations(&rel(&b.observations), Some(rover_start))?;
            nav.merge(observed.nav);
            let position = match (b.position_ecef, b.position_llh, &b.position_file, observed.stated_position) {
                (Some(xyz), None, None, _) => Vec3::new(xyz[0], xyz[1], xyz[2]),
                (None, Some(llh), None, _) => llh_point(llh),
                (None, None, Some(f), _) => match read_truth(&rel(f), TruthFormat::LlhPoint, None, 0.0, true)? {
                    Truth::Static(p) => p,
                    Truth::Track(_) => return Err(IngestError::file(&rel(f), "expected one point")),
                },
                (None, None, None, Some(stated)) => stated,
                _ => return Err(IngestError::file(path, "[base] needs exactly one of position_ecef, position_llh, position_file (or a log that states it: a u-blox NAV-SVIN survey-in, an RTCM 1005/1006 station message)")),
            };
            Some((observed.obs, position))
        }
    };
    if nav.ephemerides.is_empty() {
        let logs = if is_ubx_log(&rover_path) { " or the u-blox log's GPS subframes (RXM-SFRBX)" } else { "" };
        return Err(IngestError::file(path, format!("the navigation files{logs} hold no usable ephemeris")));
    }
    let truth = manifest.truth.as_ref().map(|t| TruthFile {
        path: rel(&t.path),
        format: t.format,
        week: t.week,
        time_offset_s: t.time_offset_s,
        is_static: t.is_static,
    });
    Ok(OpenScenario { manifest, manifest_path: path.to_path_buf(), rover, rover_file_size, base, nav, truth, receiver_fixes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn category_names_round_trip() {
        for c in [Category::InDistribution, Category::SlightOod, Category::HeavyOod] {
            let back: Category = toml::from_str::<toml::Value>(&format!("c = \"{}\"", c.manifest_name())).unwrap()["c"].clone().try_into().unwrap();
            assert_eq!(back, c);
        }
    }

    #[test]
    fn manifest_errors_name_the_line() {
        let dir = std::env::temp_dir().join(format!("dlepvt-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.toml");
        std::fs::write(&p, "name = \"x\"\ncategory = \"downtown\"\nrover = \"r\"\nnavigation = []\n").unwrap();
        let e = read_manifest(&p).unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        std::fs::write(&p, "name = \"x\"\ncategory = \"heavy_ood\"\nrover = \"r.obs\"\nnavigation = []\ncolour = 1\n").unwrap();
        assert!(read_manifest(&p).unwrap_err().problem.contains("colour"));
        std::fs::write(&p, "name = \"x\"\ncategory = \"heavy_ood\"\nrover = \"missing.obs\"\nnavigation = []\n").unwrap();
        assert!(load_scenario(&p).unwrap_err().path.ends_with("missing.obs"));
    }
}
