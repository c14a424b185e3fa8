//! Reading text inputs: plain or gzip-compressed files, fixed-column fields, Fortran numbers.

use crate::error::{IngestError, Problem};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The bytes of `path`, transparently decompressing gzip (detected by its magic bytes, not by
/// the file name).
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, IngestError> {
    let (mut reader, _, gzip) = open_buffered(path)?;
    let mut out = Vec::new();
    reader.read_to_end(&mut out).map_err(|e| read_error(path, gzip, &e))?;
    Ok(out)
}

/// The error of a failed read of `path` (decompressed when `gzip`: then the data is corrupt).
fn read_error(path: &Path, gzip: bool, e: &std::io::Error) -> IngestError {
    let what = if gzip { "corrupt gzip data" } else { "cannot read" };
    IngestError::file(path, format!("{what}: {e}"))
}

/// A plain file, or its gzip-decompressed content (detected by its magic bytes), read
/// buffered; [`ByteCount`] tells how many bytes of the file itself were read, the flag whether
/// it is gzip.
pub fn open_buffered(path: &Path) -> Result<(Box<dyn BufRead + Send>, ByteCount, bool), IngestError> {
    let file = std::fs::File::open(path).map_err(|e| IngestError::file(path, format!("cannot read: {e}")))?;
    let count = ByteCount::default();
    let mut plain = BufReader::new(Counting { inner: file, count: count.clone() });
    let magic = plain.fill_buf().map_err(|e| IngestError::file(path, format!("cannot read: {e}")))?;
    if magic.starts_with(&[0x1f, 0x8b]) {
        Ok((Box::new(BufReader::new(flate2::bufread::MultiGzDecoder::new(plain))), count, true))
    } else {
        Ok((Box::new(plain), count, false))
    }
}

/// Bytes read so far of a file opened by [`open_buffered`] (shared with its reader).
#[derive(Debug, Clone, Default)]
pub struct ByteCount(Arc<AtomicU64>);

impl ByteCount {
    /// Bytes of the file read so far.
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// A reader that adds what it reads to a [`ByteCount`].
struct Counting<R> {
    inner: R,
    count: ByteCount,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.0.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

/// The lines of a text, one at a time and without their endings (`\n` or `\r\n`, as
/// [`str::lines`] splits them), numbered from 1: the streaming readers' input.
pub struct TextLines<R> {
    path: PathBuf,
    reader: R,
    gzip: bool,
    bytes: Vec<u8>,
    line: String,
    number: usize,
}

impl TextLines<Box<dyn BufRead + Send>> {
    /// The lines of the file at `path` (plain or gzip, [`open_buffered`]).
    pub fn open(path: &Path) -> Result<(Self, ByteCount), IngestError> {
        let (reader, count, gzip) = open_buffered(path)?;
        Ok((TextLines::new(path, reader, gzip), count))
    }
}

impl<R: BufRead> TextLines<R> {
    /// The lines `reader` gives (`path` names it in errors; `gzip`: its bytes are decompressed
    /// ones, so a read error means corrupt gzip data).
    pub fn new(path: &Path, reader: R, gzip: bool) -> Self {
        TextLines { path: path.to_path_buf(), reader, gzip, bytes: Vec::new(), line: String::new(), number: 0 }
    }

    /// The file's path, for error messages.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The number of the last line read (1-based; 0 before the first): after the end, the
    /// number of lines in the text.
    pub fn number(&self) -> usize {
        self.number
    }

    /// The next line, `None` at the end of the text.
    pub fn next_line(&mut self) -> Result<Option<&str>, IngestError> {
        self.bytes.clear();
        let n = self.reader.read_until(b'\n', &mut self.bytes).map_err(|e| read_error(&self.path, self.gzip, &e))?;
        if n == 0 {
            return Ok(None);
        }
        self.number += 1;
        if self.bytes.last() == Some(&b'\n') {
            self.bytes.pop();
            if self.bytes.last() == Some(&b'\r') {
                self.bytes.pop();
            }
        }
        self.line.clear();
        let text = std::str::from_utf8(&self.bytes)
            .map_err(|e| IngestError::at(&self.path, self.number, format!("not text (invalid UTF-8 at byte {} of the line)", e.valid_up_to())))?;
        self.line.push_str(text);
        Ok(Some(&self.line))
    }

    /// The next line as an owned string.
    pub fn next_owned(&mut self) -> Result<Option<String>, IngestError> {
        Ok(self.next_line()?.map(str::to_string))
    }
}

/// The whole text of `path` ([`read_bytes`]: plain or gzip).
pub fn read_text(path: &Path) -> Result<String, IngestError> {
    String::from_utf8(read_bytes(path)?).map_err(|e| IngestError::file(path, format!("not text (invalid UTF-8 at byte {})", e.utf8_error().valid_up_to())))
}

/// Columns `start..start+len` of a line, clipped to the line (empty when past its end).
pub fn column(line: &str, start: usize, len: usize) -> &str {
    let end = (start + len).min(line.len());
    line.get(start.min(end)..end).unwrap_or("")
}

/// A Fortran-style real (`D` or `E` exponent, optional leading digit); `Ok(None)` when blank.
pub(crate) fn parse_real(field: &str) -> Result<Option<f64>, Problem> {
    let t = field.trim();
    if t.is_empty() {
        return Ok(None);
    }
    let normalised = t.replace(['D', 'd'], "E");
    normalised.parse::<f64>().ok().filter(|v| v.is_finite()).map(Some).ok_or_else(|| format!("'{t}' is not a number"))
}

/// A blank-or-integer field.
pub(crate) fn parse_int(field: &str) -> Result<Option<i64>, Problem> {
    let t = field.trim();
    if t.is_empty() {
        return Ok(None);
    }
    t.parse::<i64>().map(Some).map_err(|_| format!("'{t}' is not an integer"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_reals_and_columns() {
        assert_eq!(parse_real(" 0.2270D-04"), Ok(Some(0.2270e-4)));
        assert_eq!(parse_real("-.1234E+02"), Ok(Some(-12.34)));
        assert_eq!(parse_real("   "), Ok(None));
        assert!(parse_real("1.2.3").is_err());
        assert!(parse_real("NaN").is_err());
        assert_eq!(column("abcdef", 2, 3), "cde");
        assert_eq!(column("abc", 2, 10), "c");
        assert_eq!(column("abc", 5, 2), "");
        assert_eq!(parse_int(" 42 "), Ok(Some(42)));
        assert!(parse_int("4x").is_err());
    }

    #[test]
    fn gzip_is_detected_by_content() {
        use std::io::Write;
        let dir = std::env::temp_dir().join(format!("dlepvt-text-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("plain-name.obs");
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        enc.write_all(b"hello\nworld\n").unwrap();
        std::fs::write(&path, enc.finish().unwrap()).unwrap();
        assert_eq!(read_text(&path).unwrap(), "hello\nworld\n");
        std::fs::write(&path, [0x1f, 0x8b, 0x00, 0x01]).unwrap();
        assert!(read_text(&path).unwrap_err().problem.contains("gzip"));
        let missing = read_text(&dir.join("nope")).unwrap_err();
        assert!(missing.problem.contains("cannot read") && missing.line.is_none());
    }
}
