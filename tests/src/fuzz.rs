//! A stable fuzzing harness (no nightly, no extra crates) for what reads hostile bytes on the
//! co-processor: the UBX and RTCM 3 frame decoders with their message parsers, the stream
//! engine (rover UBX + base RTCM, SD and UD) and the weights blob parser; and the host's RINEX
//! observation and navigation readers, which read whatever file a user gives them.
//!
//! Inputs come from a seed corpus ([`Corpus`]: `dlepvt replay` streams of the shipped drives,
//! and the real u-blox logs of `../shared/data` when present) through structure-aware
//! mutations ([`mutate`]): bit flips, byte insertion and deletion, truncation, splicing with
//! another corpus input, a frame's length field corrupted, and a frame's payload edited with
//! its checksum (UBX Fletcher, RTCM CRC-24Q) recomputed so that the damage passes the framing.
//! Each execution checks invariants beyond "no panic" ([`Target::execute`]); a panic or a
//! broken invariant is a [`Finding`] that keeps its input, which `tests/fuzz-regressions/`
//! stores and `tests/tests/fuzz.rs` replays. Built with overflow checks (the test profile),
//! arithmetic overflow is a panic and so a finding.

use shared_model::engine::stream;
use shared_model::gnss::time::GpsTime;
use shared_model::learned::inference::blob::Blob;
use shared_model::wire::rtcm;
use shared_model::wire::ubx::{self, Frame};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// A xorshift64* generator: deterministic campaigns from a seed.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed` (any value).
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// The next 64 random bits.
    pub fn bits(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// A number in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.bits() % n as u64) as usize
        }
    }
}

/// Which framing a byte stream carries (for the checksum-keeping mutations).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// UBX: `B5 62`, class, id, length (LE), payload, Fletcher-8 checksum.
    Ubx,
    /// RTCM 3: `D3`, 6 reserved bits + 10-bit length, payload, CRC-24Q.
    Rtcm,
}

/// Start and total length of every frame that verifies in `bytes`.
fn frame_spans(bytes: &[u8], framing: Framing) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i + 6 <= bytes.len() {
        let span = match framing {
            Framing::Ubx if bytes[i] == 0xB5 && bytes[i + 1] == 0x62 => {
                let n = 8 + usize::from(u16::from_le_bytes([bytes[i + 4], bytes[i + 5]]));
                (i + n <= bytes.len() && ubx::checksum(&bytes[i + 2..i + n - 2]) == bytes[i + n - 2..i + n]).then_some(n)
            }
            Framing::Rtcm if bytes[i] == rtcm::PREAMBLE => {
                let n = 6 + (usize::from(bytes[i + 1] & 3) << 8 | usize::from(bytes[i + 2]));
                let crc = |f: &[u8]| u32::from(f[n - 3]) << 16 | u32::from(f[n - 2]) << 8 | u32::from(f[n - 1]);
                (i + n <= bytes.len() && rtcm::crc24q(&bytes[i..i + n - 3]) == crc(&bytes[i..])).then_some(n)
            }
            _ => None,
        };
        match span {
            Some(n) => {
                spans.push((i, n));
                i += n;
            }
            None => i += 1,
        }
    }
    spans
}

/// Recomputes the checksum of the frame at `start` of total length `n`.
fn reseal(bytes: &mut [u8], start: usize, n: usize, framing: Framing) {
    match framing {
        Framing::Ubx => {
            let ck = ubx::checksum(&bytes[start + 2..start + n - 2]);
            bytes[start + n - 2..start + n].copy_from_slice(&ck);
        }
        Framing::Rtcm => {
            let crc = rtcm::crc24q(&bytes[start..start + n - 3]);
            bytes[start + n - 3..start + n].copy_from_slice(&crc.to_be_bytes()[1..]);
        }
    }
}

/// One mutation of `input` (`other`: a second input to splice from).
pub fn mutate(input: &[u8], other: &[u8], framing: Framing, rng: &mut Rng) -> Vec<u8> {
    let mut out = input.to_vec();
    let spans = frame_spans(input, framing);
    match rng.below(7) {
        0 if !out.is_empty() => {
            // Bit flips.
            for _ in 0..1 + rng.below(4) {
                let k = rng.below(out.len());
                out[k] ^= 1 << rng.below(8);
            }
        }
        1 => {
            // Inserted bytes (a sync byte among them half of the time).
            let k = rng.below(out.len() + 1);
            let sync = if framing == Framing::Ubx { 0xB5 } else { rtcm::PREAMBLE };
            let bytes: Vec<u8> = (0..1 + rng.below(16)).map(|_| if rng.below(2) == 0 { sync } else { rng.bits() as u8 }).collect();
            out.splice(k..k, bytes);
        }
        2 if !out.is_empty() => {
            // Deleted bytes.
            let k = rng.below(out.len());
            let end = (k + 1 + rng.below(64)).min(out.len());
            out.drain(k..end);
        }
        3 => out.truncate(rng.below(out.len() + 1)),
        4 => {
            // Spliced: a prefix of this input, a suffix of the other.
            let (a, b) = (rng.below(out.len() + 1), rng.below(other.len() + 1));
            out.truncate(a);
            out.extend_from_slice(&other[b..]);
        }
        5 if !spans.is_empty() => {
            // A frame's length field corrupted.
            let (start, _) = spans[rng.below(spans.len())];
            let at = start + if framing == Framing::Ubx { 4 + rng.below(2) } else { 1 + rng.below(2) };
            out[at] = rng.bits() as u8;
        }
        _ if !spans.is_empty() => {
            // A frame's payload edited and its checksum recomputed: damage that verifies.
            let (start, n) = spans[rng.below(spans.len())];
            let (first, last) = if framing == Framing::Ubx { (start + 6, start + n - 2) } else { (start + 3, start + n - 3) };
            if last > first {
                for _ in 0..1 + rng.below(8) {
                    let k = first + rng.below(last - first);
                    out[k] = match rng.below(3) {
                        0 => 0xFF,
                        1 => 0,
                        _ => rng.bits() as u8,
                    };
                }
                reseal(&mut out, start, n, framing);
            }
        }
        _ => out.push(rng.bits() as u8),
    }
    out
}

/// One mutation of RINEX text: the byte mutations, or a line deleted, duplicated or swapped
/// with one of `other`, or a field's digits replaced (`9` runs, `-`, `D` exponents, blanks).
pub fn mutate_text(text: &[u8], other: &[u8], rng: &mut Rng) -> Vec<u8> {
    let lines: Vec<&[u8]> = text.split_inclusive(|b| *b == b'\n').collect();
    let other_lines: Vec<&[u8]> = other.split_inclusive(|b| *b == b'\n').collect();
    if lines.is_empty() || rng.below(3) == 0 {
        return mutate(text, other, Framing::Ubx, rng);
    }
    let mut out: Vec<Vec<u8>> = lines.iter().map(|l| l.to_vec()).collect();
    let k = rng.below(out.len());
    match rng.below(4) {
        0 => {
            out.remove(k);
        }
        1 => {
            let line = out[k].clone();
            out.insert(k, line);
        }
        2 if !other_lines.is_empty() => out[k] = other_lines[rng.below(other_lines.len())].to_vec(),
        _ => {
            let line = &mut out[k];
            if !line.is_empty() {
                let at = rng.below(line.len());
                let end = (at + 1 + rng.below(12)).min(line.len());
                let fill: &[u8] = [&b"99999999999999"[..], b"-", b"D+99", b" ", b"1E308", b"NaN", b"."][rng.below(7)];
                line.splice(at..end, fill.iter().copied());
            }
        }
    }
    out.concat()
}

/// The frames `decoder` finds in `bytes`, which must be the same whether the bytes come in
/// chunks of random sizes (as a serial line delivers them) or all at once.
fn chunking_independent_frames<P: shared_model::wire::framing::Protocol, const N: usize>(
    decoder: &mut shared_model::wire::framing::FrameDecoder<P, N>,
    bytes: &[u8],
    rng: &mut Rng,
) -> Result<Vec<Vec<u8>>, String> {
    let mut chunked = Vec::new();
    let mut rest = bytes;
    loop {
        while let Some(f) = decoder.next_frame() {
            chunked.push(f.to_vec());
        }
        if rest.is_empty() {
            break;
        }
        let chunk = (1 + rng.below(300)).min(rest.len());
        let taken = decoder.push(&rest[..chunk]);
        rest = &rest[taken..];
    }
    decoder.finish();
    while let Some(f) = decoder.next_frame() {
        chunked.push(f.to_vec());
    }
    let mut whole = Vec::new();
    decoder.reset();
    decoder.decode_all(bytes, |f| whole.push(f.to_vec()));
    if chunked != whole {
        return Err(format!("{} frames in chunks, {} whole", chunked.len(), whole.len()));
    }
    Ok(whole)
}

/// A broken invariant or a panic, with the input that caused it.
#[derive(Debug, Clone)]
pub struct Finding {
    /// The target.
    pub target: Target,
    /// What went wrong.
    pub what: String,
    /// The rover (or only) input.
    pub input: Vec<u8>,
    /// The base input of an engine execution (empty otherwise).
    pub base: Vec<u8>,
    /// The chunking seed of a decoder execution.
    pub seed: u64,
}

/// What is fuzzed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The UBX frame decoder and the RXM-RAWX / RXM-SFRBX parsers.
    Ubx,
    /// The RTCM 3 frame decoder and message decoder.
    Rtcm,
    /// The stream engine over a rover UBX and a base RTCM stream (the firmware's blob).
    Engine,
    /// The weights blob parser on the firmware's blob with one byte changed.
    Blob,
    /// The RINEX observation and navigation readers on damaged text.
    Rinex,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 5] = [Target::Ubx, Target::Rtcm, Target::Engine, Target::Blob, Target::Rinex];

    /// Its name on the command line and in regression files.
    pub fn name(self) -> &'static str {
        match self {
            Target::Ubx => "ubx",
            Target::Rtcm => "rtcm",
            Target::Engine => "engine",
            Target::Blob => "blob",
            Target::Rinex => "rinex",
        }
    }
}

/// The seed corpus: replayed streams of the shipped drives (Nagoya SD, Berlin UD; the engine's
/// inputs cut to their first epochs so that a run takes milliseconds), the real u-blox logs of
/// `../shared/data` when present, and the firmware's blob.
pub struct Corpus {
    /// UBX streams.
    pub ubx: Vec<Vec<u8>>,
    /// RTCM 3 streams.
    pub rtcm: Vec<Vec<u8>>,
    /// (rover, base) stream pairs for the engine, with their clean outputs.
    pub engine: Vec<(Vec<u8>, Vec<u8>, Vec<u8>)>,
    /// The firmware's weights blob.
    pub blob: Vec<u8>,
    /// RINEX observation (`true`) and navigation (`false`) files of the shipped data.
    pub rinex: Vec<(bool, Vec<u8>)>,
}

/// The first `epochs` RXM-RAWX epochs of a rover stream (and what precedes them).
fn first_epochs(rover: &[u8], epochs: usize) -> Vec<u8> {
    let spans = frame_spans(rover, Framing::Ubx);
    let end = spans.iter().filter(|(s, _)| (rover[s + 2], rover[s + 3]) == ubx::RXM_RAWX).nth(epochs).map_or(rover.len(), |(s, _)| *s);
    rover[..end].to_vec()
}

impl Corpus {
    /// Builds the corpus (replays the shipped scenarios; reads `../shared/data` when there).
    pub fn build() -> Corpus {
        use host_gnss::replay::replay;
        use host_gnss::scenario::load_scenario;
        use shared_model::wire::rtcm::MsmKind;
        let mut corpus = Corpus { ubx: Vec::new(), rtcm: Vec::new(), engine: Vec::new(), blob: crate::firmware_blob(), rinex: Vec::new() };
        let data = crate::repo_root().join("data");
        for (observations, file) in [
            (true, "smartloc_berlin_excerpt/rover.obs"),
            (true, "matrtklib_static_nagoya/rover.obs.gz"),
            (false, "smartloc_berlin_excerpt/brdc1580.16n"),
            (false, "smartloc_berlin_excerpt/brdc1580.16g"),
            (false, "matrtklib_static_nagoya/base.nav"),
        ] {
            let bytes = host_gnss::text::read_bytes(&data.join(file)).expect("shipped RINEX");
            // The header and the first records: a few KiB, as a fuzzer's inputs are short.
            let cut = bytes.iter().enumerate().filter(|(_, b)| **b == b'\n').nth(400).map_or(bytes.len(), |(k, _)| k + 1);
            corpus.rinex.push((observations, bytes[..cut].to_vec()));
        }
        for (name, ud) in [("matrtklib_static_nagoya", false), ("smartloc_berlin_excerpt", true)] {
            let s = load_scenario(&crate::shipped_manifest(name)).expect("shipped scenario");
            let streams = replay(&s, ud, MsmKind::MSM7).expect("replay");
            let rover = first_epochs(&streams.rover, 6);
            let clean = engine_output(&rover, &streams.base);
            corpus.engine.push((rover.clone(), streams.base.clone(), clean));
            corpus.ubx.push(first_epochs(&streams.rover, 40));
            corpus.rtcm.push(streams.base[..streams.base.len().min(40_000)].to_vec());
        }
        for (folder, file) in [("polyu_campus_ubx_logs", "COM18___9600_240925_072456.ubx"), ("galway_m8p_base_rover_ubx", "base-20181009-1220.ubx.gz")] {
            let path = crate::repo_root().join("../shared/data").join(folder).join(file);
            if let Ok(bytes) = host_gnss::text::read_bytes(&path) {
                // 64 KiB slices: real interleaved NMEA, vendor messages and damaged frames.
                corpus.ubx.extend(bytes.chunks(65_536).take(4).map(<[u8]>::to_vec));
            }
        }
        corpus
    }
}

/// The stream engine's output (result frames and NMEA) over `rover` and `base`, integer network
/// of the firmware's blob.
pub fn engine_output(rover: &[u8], base: &[u8]) -> Vec<u8> {
    crate::host_stream_run(rover, base).0
}

/// A random stretch of 64 B to 4 KiB of a random corpus stream: a decoder execution's input
/// (a few frames, whole or cut, as a fuzzer's inputs are short).
fn window<'a>(streams: &'a [Vec<u8>], rng: &mut Rng) -> &'a [u8] {
    let s = &streams[rng.below(streams.len())];
    let n = (64 + rng.below(4033)).min(s.len());
    let start = rng.below(s.len() - n + 1);
    &s[start..start + n]
}

/// The (rover) input and its frames' positions: every result frame's three positions all
/// finite or all NaN (absent), its time finite, its corrections and σ finite or NaN together.
fn check_result_frames(out: &[u8]) -> Result<usize, String> {
    let frames = crate::result_frames(out);
    for (k, f) in frames.iter().enumerate() {
        let p = Frame::of(f).payload;
        let tow = f64::from_le_bytes(p[2..10].try_into().map_err(|_| "short frame")?);
        if !tow.is_finite() {
            return Err(format!("result {k}: tow {tow}"));
        }
        for (i, xyz) in p[12..84].chunks(24).enumerate() {
            let v: Vec<f64> = xyz.chunks(8).map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8]))).collect();
            if !(v.iter().all(|x| x.is_finite()) || v.iter().all(|x| x.is_nan())) {
                return Err(format!("result {k}: position {i} is {v:?}"));
            }
        }
        for t in p[84..].chunks(12) {
            let (c, s) = (f32::from_le_bytes(t[4..8].try_into().unwrap_or([0; 4])), f32::from_le_bytes(t[8..12].try_into().unwrap_or([0; 4])));
            if !((c.is_finite() && s.is_finite() && s > 0.0) || (c.is_nan() && s.is_nan())) {
                return Err(format!("result {k}: correction {c}, σ {s}"));
            }
        }
    }
    Ok(frames.len())
}

impl Target {
    /// One execution on a mutated input drawn from `corpus`; `Err` with the finding when an
    /// invariant breaks or the code panics.
    pub fn execute(self, corpus: &Corpus, rng: &mut Rng) -> Result<(), Finding> {
        let mut clean = None;
        let (input, base) = match self {
            Target::Ubx => {
                let (a, b) = (window(&corpus.ubx, rng), window(&corpus.ubx, rng));
                (mutate(a, b, Framing::Ubx, rng), Vec::new())
            }
            Target::Rtcm => {
                let (a, b) = (window(&corpus.rtcm, rng), window(&corpus.rtcm, rng));
                (mutate(a, b, Framing::Rtcm, rng), Vec::new())
            }
            Target::Engine => {
                let k = rng.below(corpus.engine.len());
                clean = Some(k);
                let (rover, base, _) = &corpus.engine[k];
                if rng.below(3) == 0 {
                    (rover.clone(), mutate(base, base, Framing::Rtcm, rng))
                } else {
                    (mutate(rover, rover, Framing::Ubx, rng), base.clone())
                }
            }
            Target::Rinex => {
                let (observations, text) = &corpus.rinex[rng.below(corpus.rinex.len())];
                let (_, other) = &corpus.rinex[rng.below(corpus.rinex.len())];
                // The kind travels as the base input's one byte.
                (mutate_text(text, other, rng), vec![u8::from(*observations)])
            }
            Target::Blob => {
                let mut blob = corpus.blob.clone();
                let k = rng.below(blob.len());
                blob[k] ^= 1 + rng.below(255) as u8;
                (blob, Vec::new())
            }
        };
        let seed = rng.bits();
        let clean = clean.map(|k| &corpus.engine[k]);
        self.check(&input, &base, seed, clean).map_err(|what| Finding { target: self, what, input, base, seed })
    }

    /// Runs the target on one input (`seed`: its chunking; `clean`: for the engine, the corpus
    /// pair it was mutated from and its clean output, whose undamaged prefix it must repeat),
    /// panics caught.
    pub fn check(self, input: &[u8], base: &[u8], seed: u64, clean: Option<&(Vec<u8>, Vec<u8>, Vec<u8>)>) -> Result<(), String> {
        let result = catch_unwind(AssertUnwindSafe(|| self.invariants(input, base, &mut Rng::new(seed), clean)));
        result.unwrap_or_else(|panic| {
            let message = panic.downcast_ref::<String>().cloned().or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
            Err(format!("panic: {message}"))
        })
    }

    fn invariants(self, input: &[u8], base: &[u8], rng: &mut Rng, clean: Option<&(Vec<u8>, Vec<u8>, Vec<u8>)>) -> Result<(), String> {
        match self {
            Target::Ubx => {
                // Every frame verifies and parses without panicking.
                for f in &chunking_independent_frames(&mut Box::new(stream::RoverDecoder::new()), input, rng)? {
                    if ubx::checksum(&f[2..f.len() - 2]) != f[f.len() - 2..] {
                        return Err("a frame with a bad checksum came out".into());
                    }
                    let frame = Frame::of(f);
                    if (frame.class, frame.id) == ubx::RXM_RAWX {
                        if let Ok(e) = ubx::parse_rawx(frame.payload) {
                            if !e.time.tow().is_finite() || e.observations.iter().any(|o| !o.code.is_finite() || o.doppler.is_some_and(|d| !d.is_finite())) {
                                return Err(format!("a RAWX epoch with non-finite values: {e:?}"));
                            }
                        }
                    }
                    let _ = ubx::parse_gps_sfrbx(frame.payload);
                }
                Ok(())
            }
            Target::Rtcm => {
                for f in &chunking_independent_frames(&mut Box::new(stream::BaseDecoder::new()), input, rng)? {
                    let _ = rtcm::decode(f, GpsTime::new(2100, 3600.0));
                }
                Ok(())
            }
            Target::Engine => {
                let out = engine_output(input, base);
                let n = check_result_frames(&out)?;
                // Epochs whose RAWX frames lie wholly before the first changed rover byte, with
                // the base unchanged, are the clean run's bit for bit.
                let Some((rover, clean_base, clean)) = clean else { return Ok(()) };
                if clean_base.as_slice() == base {
                    let same = rover.iter().zip(input).take_while(|(a, b)| a == b).count();
                    let intact = frame_spans(&rover[..same], Framing::Ubx).iter().filter(|(s, _)| (rover[s + 2], rover[s + 3]) == ubx::RXM_RAWX).count();
                    let (ours, theirs) = (crate::result_frames(&out), crate::result_frames(clean));
                    let k = intact.saturating_sub(1).min(ours.len()).min(theirs.len());
                    if ours[..k] != theirs[..k] {
                        return Err(format!("the first {k} epochs before the damage differ from the clean run ({n} results)"));
                    }
                }
                Ok(())
            }
            Target::Rinex => {
                // Any text is read or refused with a located error, never a panic; what is
                // read is finite.
                let text = String::from_utf8_lossy(input);
                let path = std::path::Path::new("fuzzed.rnx");
                if base.first() == Some(&1) {
                    if let Ok(obs) = host_gnss::rinex::obs::parse_obs(path, &text) {
                        let bad = obs
                            .epochs
                            .iter()
                            .flat_map(|e| e.observations.iter())
                            .find(|o| !o.code.is_finite() || o.doppler.is_some_and(|d| !d.is_finite()) || o.cn0.is_some_and(|c| !c.is_finite()));
                        if let Some(o) = bad {
                            return Err(format!("a non-finite observation was read: {o:?}"));
                        }
                    }
                } else {
                    let _ = host_gnss::rinex::nav::parse_nav(path, &text);
                }
                Ok(())
            }
            Target::Blob => match Blob::parse(input) {
                Ok(_) => Err("a blob with a changed byte was accepted".into()),
                Err(_) => Ok(()),
            },
        }
    }
}

/// Runs `executions` of `target` from `seed`; returns the findings (at most `keep`).
pub fn campaign(target: Target, corpus: &Corpus, executions: u64, seed: u64, keep: usize) -> Vec<Finding> {
    let mut rng = Rng::new(seed ^ target as u64);
    let mut findings = Vec::new();
    for _ in 0..executions {
        if let Err(f) = target.execute(corpus, &mut rng) {
            if findings.len() < keep {
                findings.push(f);
            }
        }
    }
    findings
}

/// Where found inputs are kept as regression tests (`tests/tests/fuzz.rs` replays them).
pub fn regressions_folder() -> std::path::PathBuf {
    crate::repo_root().join("tests/fuzz-regressions")
}

impl Finding {
    /// The regression file's bytes: the chunking seed (u64 LE), the input's length (u64 LE),
    /// the input, then the base input.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = self.seed.to_le_bytes().to_vec();
        out.extend_from_slice(&(self.input.len() as u64).to_le_bytes());
        out.extend_from_slice(&self.input);
        out.extend_from_slice(&self.base);
        out
    }

    /// A regression file's finding, its target from the file name (`<target>-….bin`).
    pub fn from_file(path: &std::path::Path) -> Option<Finding> {
        let name = path.file_name()?.to_str()?;
        let target = *Target::ALL.iter().find(|t| name.starts_with(&format!("{}-", t.name())))?;
        let bytes = std::fs::read(path).ok()?;
        let seed = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?);
        let n = usize::try_from(u64::from_le_bytes(bytes.get(8..16)?.try_into().ok()?)).ok()?;
        let input = bytes.get(16..16 + n)?.to_vec();
        let base = bytes.get(16 + n..)?.to_vec();
        Some(Finding { target, what: String::new(), input, base, seed })
    }
}
