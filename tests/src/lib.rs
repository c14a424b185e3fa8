//! Helpers of the system tests: where the shipped and the shared data are, stream runs, the
//! fuzzing harness ([`fuzz`]).

pub mod fuzz;

use shared_model::gnss::time::GpsTime;
use shared_model::Vec3;
use std::path::PathBuf;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A manifest shipped under `data/`.
pub fn shipped_manifest(name: &str) -> PathBuf {
    repo_root().join("data").join(name).join("scenario.toml")
}

/// The manifest of a shared data set (`scenarios/shared/<name>.toml`), or `None` when
/// `../shared/data` is not beside the repository (a fresh clone): tests that need it then
/// print why they did nothing.
pub fn shared_manifest(name: &str) -> Option<PathBuf> {
    shared_data_present(name).then(|| repo_root().join("scenarios/shared").join(format!("{name}.toml")))
}

/// The manifest `scenarios/pool/<name>.toml` (real sets added to the training pool) whose
/// data lie in `../shared/data/<folder>`, or `None` as for [`shared_manifest`].
pub fn pool_manifest(folder: &str, name: &str) -> Option<PathBuf> {
    shared_data_present(folder).then(|| repo_root().join("scenarios/pool").join(format!("{name}.toml")))
}

/// `../shared/data/<folder>/<file>`, or `None` as for [`shared_manifest`].
pub fn shared_data_file(folder: &str, file: &str) -> Option<PathBuf> {
    shared_data_present(folder).then(|| repo_root().join("../shared/data").join(folder).join(file))
}

fn shared_data_present(folder: &str) -> bool {
    let data = repo_root().join("../shared/data").join(folder);
    if !data.is_dir() {
        eprintln!("skipping: {} not present", data.display());
    }
    data.is_dir()
}

/// embedded-io writer into a Vec (the host side of a stream run).
pub struct Sink(pub Vec<u8>);

impl embedded_io::ErrorType for Sink {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for Sink {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// The firmware's weights blob.
pub fn firmware_blob() -> Vec<u8> {
    std::fs::read(repo_root().join("firmware/model.dleb")).expect("firmware/model.dleb")
}

/// Runs the host's stream engine with the firmware's blob and integer network over `rover`
/// and `base` bytes: what the firmware writes to out.bin, and the counters.
pub fn host_stream_run(rover: &[u8], base: &[u8]) -> (Vec<u8>, shared_model::engine::stream::StreamSummary) {
    host_stream_run_reporting(rover, base, |_, _| Ok(()))
}

/// [`host_stream_run`] with `report` after each epoch's output (as
/// `shared_model::engine::stream::run_reporting`).
pub fn host_stream_run_reporting(
    rover: &[u8],
    base: &[u8],
    report: impl FnMut(&shared_model::engine::stream::StreamSummary, &mut Sink) -> Result<(), shared_model::engine::stream::StreamError>,
) -> (Vec<u8>, shared_model::engine::stream::StreamSummary) {
    use shared_model::engine::{Engine, EngineConfig, IntegerNetwork, Workspace};
    let bytes = firmware_blob();
    let blob = shared_model::learned::inference::blob::Blob::parse(&bytes).expect("firmware blob");
    let mut work = Box::new(Workspace::new(IntegerNetwork::new()));
    let mut engine = Engine::new(blob, &mut work, EngineConfig::device());
    let mut out = Sink(Vec::new());
    let (mut r, mut b) = (rover, base);
    let mut streams = Box::<shared_model::engine::stream::StreamState>::default();
    let summary = shared_model::engine::stream::run_reporting(&mut streams, &mut r, Some(&mut b), &mut engine, &mut out, report).expect("host stream run");
    (out.0, summary)
}

/// The result frames of a stream engine's output (NMEA lines skipped).
pub fn result_frames(out: &[u8]) -> Vec<Vec<u8>> {
    use shared_model::wire::ubx::{Frame, FrameDecoder};
    let mut decoder = FrameDecoder::<4096>::new();
    let mut frames = Vec::new();
    decoder.decode_all(out, |f| {
        if Frame::of(f).class == shared_model::engine::frames::RESULT_CLASS {
            frames.push(f.to_vec());
        }
    });
    frames
}

/// `s` with what the streams cannot carry exactly already rounded as they round it: Doppler
/// to f32 and C/N0 to whole dB-Hz (RXM-RAWX), ephemerides to their ICD resolution (GPS LNAV subframes, RTCM 1019/1020
/// and the others), the ionosphere to its LNAV page. RINEX prints them in decimal.
pub fn as_the_wire_carries_it(mut s: host_gnss::scenario::Scenario) -> host_gnss::scenario::Scenario {
    use shared_model::gnss::ephemeris::Ephemeris;
    use shared_model::gnss::satellite::Constellation;
    use shared_model::wire::lnav;
    use shared_model::wire::rtcm::{self, encode_ephemeris, BaseMessage};
    for o in s.rover.epochs.iter_mut().flat_map(|e| e.observations.iter_mut()) {
        o.doppler = o.doppler.map(|d| f64::from(d as f32));
        // RXM-RAWX carries whole dB-Hz.
        o.cn0 = o.cn0.map(|c| c.round().clamp(0.0, 255.0)).filter(|c| *c > 0.0);
    }
    let reference = s.rover.epochs[0].time;
    let mut frame = vec![0u8; 2048];
    for e in s.nav.ephemerides.iter_mut() {
        *e = match e {
            Ephemeris::Kepler(k) if k.sat.constellation == Constellation::Gps => {
                let [f1, f2, f3] = lnav::encode(k);
                Ephemeris::Kepler(lnav::decode(k.sat.prn, &f1, &f2, &f3, reference).unwrap())
            }
            _ => {
                let n = encode_ephemeris(e, &mut frame).unwrap();
                let Ok(BaseMessage::Ephemeris(back)) = rtcm::decode(&frame[..n], reference) else { panic!("{e:?} does not come back from RTCM") };
                back
            }
        };
    }
    s.nav.klobuchar = s.nav.klobuchar.map(|k| lnav::decode_ionosphere(&lnav::encode_ionosphere(&k, 0)).unwrap());
    s
}

/// A `.pos` file in RTKLIB's llh form, strictly: `%` header lines including the column line,
/// then lines of exactly 15 fields: `yyyy/mm/dd hh:mm:ss.sss`, latitude and longitude (deg)
/// in range, height (m), Q in 1..=6, satellites, sdn/sde/sdu ≥ 0, sdne/sdeu/sdun, age, ratio.
/// Returns GPST and ECEF position per line; panics naming the line on anything else.
pub fn read_rtklib_pos(text: &str) -> std::collections::BTreeMap<String, (GpsTime, Vec3, u8)> {
    use shared_model::gnss::geometry::{geodetic_to_ecef, Geodetic};
    use shared_model::gnss::time::Calendar;
    let mut lines = text.lines().enumerate();
    let mut columns = false;
    let mut out = std::collections::BTreeMap::new();
    for (k, line) in &mut lines {
        if let Some(header) = line.strip_prefix('%') {
            columns |= header.split_whitespace().collect::<Vec<_>>()
                == [
                    "GPST",
                    "latitude(deg)",
                    "longitude(deg)",
                    "height(m)",
                    "Q",
                    "ns",
                    "sdn(m)",
                    "sde(m)",
                    "sdu(m)",
                    "sdne(m)",
                    "sdeu(m)",
                    "sdun(m)",
                    "age(s)",
                    "ratio",
                ];
            continue;
        }
        assert!(columns, "line {}: data before the column header", k + 1);
        let f: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(f.len(), 15, "line {}: {line}", k + 1);
        let date: Vec<u32> = f[0].split('/').map(|v| v.parse().unwrap()).collect();
        let time: Vec<&str> = f[1].split(':').collect();
        assert!(date.len() == 3 && time.len() == 3 && f[1].len() == 12, "line {}: time {} {}", k + 1, f[0], f[1]);
        let number = |i: usize| -> f64 { f[i].parse().unwrap_or_else(|_| panic!("line {}: field {} '{}'", k + 1, i + 1, f[i])) };
        let (lat, lon, height) = (number(2), number(3), number(4));
        assert!(lat.abs() <= 90.0 && lon.abs() <= 180.0, "line {}", k + 1);
        let q: u8 = f[5].parse().unwrap();
        assert!((1..=6).contains(&q) && f[6].parse::<u32>().is_ok(), "line {}", k + 1);
        assert!((7..=9).all(|i| number(i) >= 0.0) && (10..15).all(|i| number(i).is_finite()), "line {}", k + 1);
        let calendar = Calendar {
            year: date[0] as i32,
            month: date[1] as u8,
            day: date[2] as u8,
            hour: time[0].parse().unwrap(),
            minute: time[1].parse().unwrap(),
            second: time[2].parse().unwrap(),
        };
        let pos = geodetic_to_ecef(&Geodetic { lat: lat.to_radians(), lon: lon.to_radians(), height });
        out.insert(format!("{} {}", f[0], f[1]), (GpsTime::from_calendar(calendar).unwrap(), pos, q));
    }
    out
}
