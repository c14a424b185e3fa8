//! The dataset file of one scenario: every token with its label (or none), inclusion flags,
//! epoch id, the scenario's name, category and SD/UD mode. Little-endian binary, versioned and
//! checksummed:
//!
//! ```text
//! "DLEPVTDS"  u32 version  u16 name length, name (UTF-8)  u8 category  u8 mode
//! u32 epochs  u16 GPS week + f64 TOW of the first rover epoch  u64 tokens   tokens × 61 bytes:
//!   u32 epoch id  u16 GPS week  f64 TOW  u8 constellation  u8 PRN  f32 azimuth  f32 elevation
//!   f32 × 3 velocity ENU  f32 × 5 MP indicators (NaN = missing)  u8 exclusion bits  f32 label (NaN = none)
//! u32 CRC-32 of everything before it
//! ```

use crate::error::{IngestError, Problem};
use crate::scenario::Category;
use shared_model::fix::initial::Mode;
use shared_model::gnss::satellite::{Constellation, SatId};
use shared_model::gnss::time::GpsTime;
use shared_model::learned::tokens::{Exclusion, Token, MP_INDICATORS};
use shared_model::wire::crc32::crc32;
use std::path::Path;

/// File magic.
pub const MAGIC: &[u8; 8] = b"DLEPVTDS";
/// Format version written and accepted.
pub const VERSION: u32 = 2;
const RECORD_BYTES: usize = 4 + 2 + 8 + 1 + 1 + 4 + 4 + 12 + 4 * MP_INDICATORS + 1 + 4;

/// One token and its reference multipath label (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TokenRecord {
    /// Index of the rover epoch in the scenario.
    pub epoch: u32,
    /// The token.
    pub token: Token,
    /// Reference multipath (m), `None` where there is no ground truth.
    pub label: Option<f32>,
}

/// All tokens of one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Scenario name.
    pub scenario: String,
    /// Category.
    pub category: Category,
    /// SD or UD.
    pub mode: Mode,
    /// Rover epochs of the scenario.
    pub epochs: u32,
    /// Time tag of the scenario's first rover epoch (the origin of split time blocks).
    pub start: GpsTime,
    /// Tokens in epoch order.
    pub tokens: Vec<TokenRecord>,
}

fn category_code(c: Category) -> u8 {
    match c {
        Category::InDistribution => 0,
        Category::SlightOod => 1,
        Category::HeavyOod => 2,
    }
}

/// The file bytes of a dataset.
pub fn encode(d: &Dataset) -> Vec<u8> {
    let mut b = Vec::with_capacity(64 + d.tokens.len() * RECORD_BYTES);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    let name = d.scenario.as_bytes();
    b.extend_from_slice(&(name.len().min(u16::MAX as usize) as u16).to_le_bytes());
    b.extend_from_slice(&name[..name.len().min(u16::MAX as usize)]);
    b.push(category_code(d.category));
    b.push(u8::from(d.mode == Mode::SingleDifferenced));
    b.extend_from_slice(&d.epochs.to_le_bytes());
    b.extend_from_slice(&(d.start.week().clamp(0, u16::MAX as i32) as u16).to_le_bytes());
    b.extend_from_slice(&d.start.tow().to_le_bytes());
    b.extend_from_slice(&(d.tokens.len() as u64).to_le_bytes());
    for r in &d.tokens {
        let t = &r.token;
        b.extend_from_slice(&r.epoch.to_le_bytes());
        b.extend_from_slice(&(t.time.week().clamp(0, u16::MAX as i32) as u16).to_le_bytes());
        b.extend_from_slice(&t.time.tow().to_le_bytes());
        b.push(t.sat.constellation as u8);
        b.push(t.sat.prn);
        for v in [t.azimuth, t.elevation].iter().chain(&t.velocity_enu).chain(&t.mp) {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.push(t.exclusion.0);
        b.extend_from_slice(&r.label.unwrap_or(f32::NAN).to_le_bytes());
    }
    let crc = crc32(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// Cursor over the bytes with "file too short" errors.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], Problem> {
        let s = self.bytes.get(self.at..self.at + n).ok_or_else(|| format!("truncated at byte {}", self.at))?;
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, Problem> {
        Ok(self.take(1)?[0])
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], Problem> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn f32(&mut self) -> Result<f32, Problem> {
        Ok(f32::from_le_bytes(self.array()?))
    }
}

/// Parses dataset bytes; errors say what is wrong (magic, version, checksum, content).
fn decode(bytes: &[u8]) -> Result<Dataset, Problem> {
    if bytes.len() < MAGIC.len() + 8 || &bytes[..MAGIC.len()] != MAGIC {
        return Err("not a DLE-PVT dataset file (bad magic)".into());
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != VERSION {
        return Err(format!("dataset format version {version}, this build reads version {VERSION}: run `dlepvt prepare` again"));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    if crc32(body) != stored {
        return Err("checksum mismatch: the file is corrupt or truncated".into());
    }
    let mut r = Reader { bytes: body, at: 12 };
    let name_len = u16::from_le_bytes(r.array()?) as usize;
    let scenario = String::from_utf8(r.take(name_len)?.to_vec()).map_err(|_| "scenario name is not UTF-8".to_string())?;
    let category = match r.u8()? {
        0 => Category::InDistribution,
        1 => Category::SlightOod,
        2 => Category::HeavyOod,
        c => return Err(format!("unknown category code {c}")),
    };
    let mode = if r.u8()? == 1 { Mode::SingleDifferenced } else { Mode::Undifferenced };
    let epochs = u32::from_le_bytes(r.array()?);
    let start = GpsTime::new(i32::from(u16::from_le_bytes(r.array()?)), f64::from_le_bytes(r.array()?));
    let count = u64::from_le_bytes(r.array()?) as usize;
    if body.len() - r.at != count * RECORD_BYTES {
        return Err(format!("header announces {count} tokens, the file holds {} bytes of records", body.len() - r.at));
    }
    let mut tokens = Vec::with_capacity(count);
    for _ in 0..count {
        let epoch = u32::from_le_bytes(r.array()?);
        let week = u16::from_le_bytes(r.array()?);
        let tow = f64::from_le_bytes(r.array()?);
        let c = r.u8()?;
        let prn = r.u8()?;
        let constellation = *Constellation::ALL.get(c as usize).ok_or_else(|| format!("unknown constellation code {c}"))?;
        let sat = SatId::new(constellation, prn).ok_or_else(|| format!("satellite number {prn} out of range"))?;
        let azimuth = r.f32()?;
        let elevation = r.f32()?;
        let velocity_enu = [r.f32()?, r.f32()?, r.f32()?];
        let mut mp = [0.0; MP_INDICATORS];
        for v in mp.iter_mut() {
            *v = r.f32()?;
        }
        let exclusion = Exclusion(r.u8()?);
        let label = Some(r.f32()?).filter(|v| !v.is_nan());
        let token = Token { sat, time: GpsTime::new(i32::from(week), tow), azimuth, elevation, velocity_enu, mp, exclusion };
        tokens.push(TokenRecord { epoch, token, label });
    }
    Ok(Dataset { scenario, category, mode, epochs, start, tokens })
}

/// Writes a dataset file (to a temporary name first, then renamed: never half-written).
pub fn write_dataset(path: &Path, d: &Dataset) -> Result<(), IngestError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, encode(d)).map_err(|e| IngestError::file(path, format!("cannot write: {e}")))?;
    std::fs::rename(&tmp, path).map_err(|e| IngestError::file(path, format!("cannot rename into place: {e}")))
}

/// Reads a dataset file.
pub fn read_dataset(path: &Path) -> Result<Dataset, IngestError> {
    let bytes = std::fs::read(path).map_err(|e| IngestError::file(path, format!("cannot read: {e}")))?;
    decode(&bytes).map_err(|p| IngestError::file(path, p))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Dataset {
        let token = Token {
            sat: SatId::new(Constellation::Glonass, 21).unwrap(),
            time: GpsTime::new(1900, 126_641.7),
            azimuth: 359.5,
            elevation: 12.25,
            velocity_enu: [1.0, -2.0, 0.5],
            mp: [38.0, f32::NAN, 0.25, -0.125, 17.5],
            exclusion: Exclusion(Exclusion::MISSING),
        };
        Dataset {
            scenario: "smartloc_berlin_excerpt".into(),
            category: Category::HeavyOod,
            mode: Mode::Undifferenced,
            epochs: 2,
            start: GpsTime::new(1900, 126_641.7),
            tokens: vec![
                TokenRecord { epoch: 0, token, label: Some(12.5) },
                TokenRecord { epoch: 1, token: Token { exclusion: Exclusion(0), ..token }, label: None },
            ],
        }
    }

    fn same(a: &Dataset, b: &Dataset) -> bool {
        // NaN != NaN: compare the encodings.
        encode(a) == encode(b)
    }

    #[test]
    fn round_trip() {
        let d = sample();
        let back = decode(&encode(&d)).unwrap();
        assert!(same(&d, &back));
        assert_eq!(back.tokens[0].label, Some(12.5));
        assert_eq!(back.tokens[1].label, None);
        assert!(back.tokens[0].token.mp[1].is_nan());
        assert_eq!(back.tokens[0].token.sat, d.tokens[0].token.sat);
        let path = std::env::temp_dir().join(format!("dlepvt-ds-{}.dleds", std::process::id()));
        write_dataset(&path, &d).unwrap();
        assert!(same(&read_dataset(&path).unwrap(), &d));
    }

    #[test]
    fn corrupt_and_foreign_files_are_refused_with_reasons() {
        let bytes = encode(&sample());
        let mut flipped = bytes.clone();
        flipped[40] ^= 0x10;
        assert!(decode(&flipped).unwrap_err().contains("checksum"));
        assert!(decode(&bytes[..bytes.len() - 7]).unwrap_err().contains("checksum"));
        let mut old = bytes.clone();
        old[8] = 0;
        assert!(decode(&old).unwrap_err().contains("version 0"));
        assert!(decode(b"RINEX   whatever").unwrap_err().contains("magic"));
        assert!(decode(b"").unwrap_err().contains("magic"));
        let missing = read_dataset(Path::new("/nonexistent/x.dleds")).unwrap_err();
        assert!(missing.problem.contains("cannot read"));
    }
}
