//! RINEX 2.11 and 3.x observation files → one [`ObsEpoch`] per epoch, main frequency only.
//!
//! Signals taken (first present wins): GPS `C1C` (v2 `C1`, then `P1`), Galileo `C1C`/`C1X`/`C1B`,
//! BeiDou B1I `C2I` (or `C1I`, as RINEX 3.02 writers label it), GLONASS `C1C` (v2 `C1`); the
//! Doppler and C/N0 of the same signal. Zero or blank values are missing values. SBAS, QZSS
//! and IRNSS satellites are counted and left out.

use super::{epoch_calendar, sat_id, TimeScale};
use crate::error::{IngestError, Problem};
use crate::text::{column, parse_int, parse_real, ByteCount, TextLines};
use shared_model::gnss::observables::{ObsEpoch, Observation};
use shared_model::gnss::satellite::Constellation;
use shared_model::Vec3;
use std::collections::HashMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// Everything read from an observation file.
#[derive(Debug, Clone, Default)]
pub struct ObsFile {
    /// RINEX version from the header (0 for a u-blox log).
    pub version: f64,
    /// Epochs in file order.
    pub epochs: Vec<ObsEpoch>,
    /// Header `APPROX POSITION XYZ`, when non-zero.
    pub approx_position: Option<Vec3>,
    /// What the file held that DLE-PVT does not use.
    pub counts: ObsCounts,
}

/// Records and epochs of an observation file that DLE-PVT does not use.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ObsCounts {
    /// Satellite records of systems DLE-PVT does not use (SBAS, QZSS, IRNSS).
    pub other_system_records: usize,
    /// Satellite records without a main-frequency pseudorange.
    pub records_without_code: usize,
    /// Event epochs (flags 2-6) skipped.
    pub event_epochs: usize,
}

/// Column indices of the main-frequency code, Doppler and C/N0 for one constellation.
#[derive(Debug, Clone, Copy, Default)]
struct Signals {
    code: Option<usize>,
    doppler: Option<usize>,
    cn0: Option<usize>,
}

fn main_signals(system: Constellation, types: &[String]) -> Signals {
    let find = |kind: char, candidates: &[&str]| candidates.iter().find_map(|c| types.iter().position(|t| *t == format!("{kind}{c}")));
    let bands: &[&str] = match system {
        Constellation::Gps | Constellation::Glonass => &["1C"],
        Constellation::Galileo => &["1C", "1X", "1B"],
        Constellation::BeiDou => &["2I", "1I"],
    };
    let code = find('C', bands);
    // Doppler and C/N0 of the same band and attribute as the code.
    let same = |kind: char| code.and_then(|i| types.get(i)).and_then(|c| find(kind, &[&c[1..]]));
    Signals { code, doppler: same('D'), cn0: same('S') }
}

fn v2_signals(types: &[String]) -> Signals {
    let at = |name: &str| types.iter().position(|t| t == name);
    Signals { code: at("C1").or_else(|| at("P1")), doppler: at("D1"), cn0: at("S1") }
}

struct Header {
    version: f64,
    signals: HashMap<Constellation, Signals>,
    ntypes: HashMap<char, usize>,
    v2_ntypes: usize,
    scale: TimeScale,
    approx_position: Option<Vec3>,
}

fn parse_header(path: &Path, lines: &[&str]) -> Result<Header, IngestError> {
    let mut version = None;
    let mut types3: HashMap<char, Vec<String>> = HashMap::new();
    let mut types2: Vec<String> = Vec::new();
    let mut v2_count = 0;
    let mut last_sys = ' ';
    let mut scale = TimeScale::Gps;
    let mut approx_position = None;
    for (i, line) in lines.iter().enumerate() {
        let label = column(line, 60, 20).trim();
        let err = |p: String| IngestError::at(path, i + 1, p);
        match label {
            "RINEX VERSION / TYPE" => {
                let v = parse_real(column(line, 0, 9)).map_err(err)?;
                if column(line, 20, 1) != "O" {
                    return Err(IngestError::at(path, i + 1, "not an observation file (type is not 'O')"));
                }
                version = v;
            }
            "APPROX POSITION XYZ" => {
                let xyz: Result<Vec<_>, _> = (0..3).map(|k| parse_real(column(line, 14 * k, 14))).collect();
                let xyz = xyz.map_err(err)?;
                if let [Some(x), Some(y), Some(z)] = xyz[..] {
                    approx_position = Some(Vec3::new(x, y, z)).filter(|p| p.norm() > 1.0);
                }
            }
            "SYS / # / OBS TYPES" => {
                let sys = column(line, 0, 1).chars().next().unwrap_or(' ');
                if sys != ' ' {
                    last_sys = sys;
                    parse_int(column(line, 3, 3)).map_err(err)?;
                }
                let list = types3.entry(last_sys).or_default();
                for k in 0..13 {
                    let t = column(line, 7 + 4 * k, 3).trim();
                    if !t.is_empty() {
                        list.push(t.to_string());
                    }
                }
            }
            "# / TYPES OF OBSERV" => {
                if let Some(n) = parse_int(column(line, 0, 6)).map_err(err)? {
                    v2_count = n as usize;
                }
                for k in 0..9 {
                    let t = column(line, 10 + 6 * k, 2).trim();
                    if !t.is_empty() {
                        types2.push(t.to_string());
                    }
                }
            }
            "TIME OF FIRST OBS" => {
                scale = match column(line, 48, 3).trim() {
                    "" | "GPS" | "GAL" => TimeScale::Gps,
                    "GLO" => TimeScale::Glonass,
                    "BDT" => TimeScale::BeiDou,
                    other => return Err(err(format!("time system '{other}' is not supported"))),
                };
            }
            "END OF HEADER" => {
                let version = version.ok_or_else(|| IngestError::file(path, "no RINEX VERSION / TYPE line"))?;
                let mut signals = HashMap::new();
                let mut ntypes = HashMap::new();
                if version < 3.0 {
                    if types2.len() != v2_count {
                        return Err(err(format!("header announces {v2_count} observation types, lists {}", types2.len())));
                    }
                    let s = v2_signals(&types2);
                    for c in Constellation::ALL {
                        signals.insert(c, s);
                    }
                } else {
                    for (sys, types) in &types3 {
                        ntypes.insert(*sys, types.len());
                        if let Some(c) = Constellation::from_letter(*sys).filter(|_| *sys != ' ') {
                            signals.insert(c, main_signals(c, types));
                        }
                    }
                }
                return Ok(Header { version, signals, ntypes, v2_ntypes: v2_count, scale, approx_position });
            }
            _ => {}
        }
    }
    Err(IngestError::file(path, "no END OF HEADER line"))
}

/// Reads a whole RINEX 2.11 or 3.x observation file (plain or gzip).
pub fn read_obs(path: &Path) -> Result<ObsFile, IngestError> {
    ObsReader::open(path)?.0.read_all()
}

/// Parses the `text` of a RINEX observation file (`path` names it in errors).
pub fn parse_obs(path: &Path, text: &str) -> Result<ObsFile, IngestError> {
    ObsReader::new(TextLines::new(path, text.as_bytes(), false))?.read_all()
}

/// A RINEX 2.11 or 3.x observation file read epoch by epoch: the header when opened, then one
/// [`ObsEpoch`] per data epoch in file order (event epochs skipped and counted), holding one
/// epoch's lines at a time.
pub struct ObsReader<R> {
    /// The file (`lines` has it too, but is borrowed while an epoch is read).
    path: PathBuf,
    lines: TextLines<R>,
    header: Header,
    counts: ObsCounts,
}

impl ObsReader<Box<dyn BufRead + Send>> {
    /// Opens `path` (plain or gzip) and reads its header; the count follows the bytes read.
    pub fn open(path: &Path) -> Result<(Self, ByteCount), IngestError> {
        let (lines, count) = TextLines::open(path)?;
        Ok((ObsReader::new(lines)?, count))
    }
}

impl<R: BufRead> ObsReader<R> {
    /// Reads the header from `lines`.
    pub fn new(mut lines: TextLines<R>) -> Result<Self, IngestError> {
        let path = lines.path().to_path_buf();
        let mut header_lines = Vec::new();
        while let Some(line) = lines.next_owned()? {
            let end = column(&line, 60, 20).trim() == "END OF HEADER";
            header_lines.push(line);
            if end {
                break;
            }
        }
        let refs: Vec<&str> = header_lines.iter().map(String::as_str).collect();
        let header = parse_header(&path, &refs)?;
        Ok(ObsReader { path, lines, header, counts: ObsCounts::default() })
    }

    /// The rest of the file, whole.
    pub fn read_all(mut self) -> Result<ObsFile, IngestError> {
        let mut epochs = Vec::new();
        while let Some(epoch) = self.next_epoch()? {
            epochs.push(epoch);
        }
        Ok(ObsFile { version: self.header.version, epochs, approx_position: self.header.approx_position, counts: self.counts })
    }

    /// The next data epoch, `None` at the end of the file.
    pub fn next_epoch(&mut self) -> Result<Option<ObsEpoch>, IngestError> {
        while let Some(line) = self.lines.next_owned()? {
            if line.trim().is_empty() {
                continue;
            }
            let epoch = if self.header.version >= 3.0 { self.read_epoch_v3(&line)? } else { self.read_epoch_v2(&line)? };
            if epoch.is_some() {
                return Ok(epoch);
            }
        }
        Ok(None)
    }

    /// Passes the `n` special lines of an event epoch (flags 2-6).
    fn skip_event(&mut self, n: usize) -> Result<Option<ObsEpoch>, IngestError> {
        self.counts.event_epochs += 1;
        for _ in 0..n {
            if self.lines.next_line()?.is_none() {
                break;
            }
        }
        Ok(None)
    }

    fn read_epoch_v3(&mut self, line: &str) -> Result<Option<ObsEpoch>, IngestError> {
        let (path, line_no) = (&self.path, self.lines.number());
        if !line.starts_with('>') {
            return Err(IngestError::at(path, line_no, "expected an epoch line starting with '>'"));
        }
        let (flag, n) = flag_and_count(path, line_no, line, 31, 32)?;
        if flag >= 2 {
            return self.skip_event(n);
        }
        let time = epoch_calendar(column(line, 2, 27), 4, self.header.scale).map_err(|p| IngestError::at(path, line_no, p))?;
        let mut epoch = ObsEpoch::new(time);
        for k in 0..n {
            let Some(rec) = self.lines.next_line()? else {
                return Err(IngestError::at(path, self.lines.number(), format!("epoch announces {n} satellites, file ends after {k}")));
            };
            let sys = column(rec, 0, 1).chars().next().unwrap_or(' ');
            let count = self.header.ntypes.get(&sys).copied().unwrap_or(0);
            let values = |idx: usize| if idx < count { obs_value(rec, 3 + 16 * idx) } else { Ok(None) };
            push_record(&mut self.counts, &mut epoch, column(rec, 0, 3), &values, &self.header).map_err(|p| IngestError::at(path, self.lines.number(), p))?;
        }
        Ok(Some(epoch))
    }

    fn read_epoch_v2(&mut self, line: &str) -> Result<Option<ObsEpoch>, IngestError> {
        let (path, line_no) = (&self.path, self.lines.number());
        let (flag, n) = flag_and_count(path, line_no, line, 28, 29)?;
        if flag >= 2 {
            return self.skip_event(n);
        }
        let time = epoch_calendar(column(line, 1, 25), 2, self.header.scale).map_err(|p| IngestError::at(path, line_no, p))?;
        // Satellite list: 12 per line from column 32 of the epoch line, continued on following
        // lines. The epoch line is consumed even when it announces no satellite.
        let mut sats = Vec::with_capacity(n);
        let mut list_line = line.to_string();
        loop {
            for k in 0..12.min(n - sats.len()) {
                sats.push(column(&list_line, 32 + 3 * k, 3).to_string());
            }
            if sats.len() == n {
                break;
            }
            list_line = self.lines.next_owned()?.ok_or_else(|| IngestError::at(path, self.lines.number(), "satellite list cut short"))?;
        }
        let lines_per_sat = self.header.v2_ntypes.div_ceil(5).max(1);
        let mut epoch = ObsEpoch::new(time);
        let mut block = Vec::with_capacity(lines_per_sat);
        for sat in &sats {
            block.clear();
            for _ in 0..lines_per_sat {
                let l = self.lines.next_owned()?.ok_or_else(|| IngestError::at(path, self.lines.number(), format!("observations of {sat} cut short")))?;
                block.push(l);
            }
            let values = |idx: usize| obs_value(block.get(idx / 5).map_or("", String::as_str), 16 * (idx % 5));
            let first_line = self.lines.number() + 1 - lines_per_sat;
            push_record(&mut self.counts, &mut epoch, sat, &values, &self.header).map_err(|p| IngestError::at(path, first_line, p))?;
        }
        Ok(Some(epoch))
    }
}

/// Epoch flag and satellite count; flags 2-6 mean `n` following special lines.
fn flag_and_count(path: &Path, line_no: usize, line: &str, flag_col: usize, n_col: usize) -> Result<(i64, usize), IngestError> {
    let flag = parse_int(column(line, flag_col, 1)).map_err(|p| IngestError::at(path, line_no, p))?.unwrap_or(0);
    let n = parse_int(column(line, n_col, 3))
        .map_err(|p| IngestError::at(path, line_no, p))?
        .ok_or_else(|| IngestError::at(path, line_no, "epoch line without satellite count"))?;
    if !(0..=6).contains(&flag) || n < 0 {
        return Err(IngestError::at(path, line_no, format!("bad epoch flag {flag} or count {n}")));
    }
    Ok((flag, n as usize))
}

fn push_record(
    counts: &mut ObsCounts,
    epoch: &mut ObsEpoch,
    sat_field: &str,
    values: &dyn Fn(usize) -> Result<Option<f64>, Problem>,
    header: &Header,
) -> Result<(), Problem> {
    let Some(sat) = sat_id(sat_field)? else {
        counts.other_system_records += 1;
        return Ok(());
    };
    let sig = header.signals.get(&sat.constellation).copied().unwrap_or_default();
    let get = |idx: Option<usize>| -> Result<Option<f64>, Problem> {
        Ok(match idx {
            Some(k) => values(k)?.filter(|v| *v != 0.0),
            None => None,
        })
    };
    let Some(code) = get(sig.code)? else {
        counts.records_without_code += 1;
        return Ok(());
    };
    let obs = Observation { sat, code, doppler: get(sig.doppler)?, cn0: get(sig.cn0)? };
    epoch.push(obs).map_err(|_| "more satellites in one epoch than the engine's capacity".to_string())
}

/// One 16-column observation field (value only, LLI and signal strength ignored).
fn obs_value(line: &str, start: usize) -> Result<Option<f64>, Problem> {
    parse_real(column(line, start, 14))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, body: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dlepvt-obs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    }

    fn hdr(label_lines: &[(&str, &str)]) -> String {
        label_lines.iter().map(|(body, label)| format!("{body:<60}{label}\n")).collect()
    }

    const V3_HEADER: &[(&str, &str)] = &[
        ("     3.03           OBSERVATION DATA    M: Mixed", "RINEX VERSION / TYPE"),
        ("G    4 C1C L1C D1C S1C", "SYS / # / OBS TYPES"),
        ("C    4 C2I L2I D2I S2I", "SYS / # / OBS TYPES"),
        ("  2020     7    12     1    36   23.9940000     GPS", "TIME OF FIRST OBS"),
        ("", "END OF HEADER"),
    ];

    #[test]
    fn v3_records_are_read_with_their_signals() {
        let body = hdr(V3_HEADER)
            + "> 2020  7 12  1 36 23.9940000  0  3\n"
            + "G24  21710986.981 1 114092012.053 2     -1528.782          40.000  \n"
            + "C20  21047070.924 1 109597622.628 1       184.827          50.000  \n"
            + "S33  21047070.924 1 109597622.628 1       184.827          50.000  \n";
        let f = read_obs(&write("a.obs", &body)).unwrap();
        assert_eq!(f.epochs.len(), 1);
        let e = &f.epochs[0];
        assert_eq!((e.time.week(), (e.time.tow() * 1000.0).round()), (2114, 5_783_994.0));
        assert_eq!(e.observations.len(), 2);
        assert_eq!(e.observations[0].doppler, Some(-1528.782));
        assert_eq!(e.observations[1].cn0, Some(50.0));
        assert_eq!(f.counts.other_system_records, 1);
    }

    #[test]
    fn malformed_files_name_the_line() {
        let body = hdr(V3_HEADER) + "> 2020  7 12  1 36 23.9940000  0  2\n" + "G24  21710986.981 1\n";
        let e = read_obs(&write("b.obs", &body)).unwrap_err();
        assert!(e.problem.contains("announces 2"), "{e}");
        let body = hdr(V3_HEADER) + "> 2020  7 12  1 36 23.9940000  0  1\n" + "G24  2171x986.981 1\n";
        let e = read_obs(&write("c.obs", &body)).unwrap_err();
        assert_eq!(e.line, Some(V3_HEADER.len() + 2));
        assert!(e.problem.contains("not a number"), "{e}");
        let body = hdr(V3_HEADER) + "> 2020 13 12  1 36 23.9940000  0  0\n";
        assert!(read_obs(&write("d.obs", &body)).unwrap_err().problem.contains("calendar"));
        let e = read_obs(&write("e.obs", "garbage\n")).unwrap_err();
        assert!(e.problem.contains("END OF HEADER"), "{e}");
    }

    const V2_HEADER: &[(&str, &str)] = &[
        ("     2.11           Observation data    M (MIXED)", "RINEX VERSION / TYPE"),
        ("     4    C1    L1    S1    D1", "# / TYPES OF OBSERV"),
        ("", "END OF HEADER"),
    ];

    #[test]
    fn v2_epochs_with_continued_satellite_lists() {
        let mut body = hdr(V2_HEADER);
        body += " 16  6  6 11 10 41.7000000  0 13G12R20R02G19G32R01R10R21R19G14R11G06\n";
        body += "                                R09\n";
        for k in 0..13 {
            body += &format!("  {:12.3} 8 104231461.634 8        49.000 8       {:7.3} 8\n", 2.0e7 + f64::from(k), 221.941);
        }
        let f = read_obs(&write("f.obs", &body)).unwrap();
        let e = &f.epochs[0];
        assert_eq!(e.observations.len(), 13);
        assert_eq!(e.observations[12].sat.constellation, Constellation::Glonass);
        assert_eq!(e.observations[12].code, 2.0e7 + 12.0);
        assert_eq!(e.observations[1].doppler, Some(221.941));
        assert_eq!(e.observations[1].cn0, Some(49.0));
    }

    /// A fuzzing finding: an epoch line announcing no satellite was never consumed, and the
    /// reader pushed empty epochs until memory ran out.
    #[test]
    fn v2_epoch_without_satellites_is_read_and_passed() {
        let mut body = hdr(V2_HEADER);
        body += " 16  6  6 11 10 41.7000000  0  0\n";
        body += " 16  6  6 11 10 42.7000000  0  1G12\n";
        body += "  20000000.000 8 104231461.634 8        49.000 8       221.941 8\n";
        let f = read_obs(&write("g.obs", &body)).unwrap();
        assert_eq!(f.epochs.len(), 2);
        assert_eq!((f.epochs[0].observations.len(), f.epochs[1].observations.len()), (0, 1));
    }
}
