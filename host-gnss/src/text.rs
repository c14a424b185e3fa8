//! Reading text inputs: plain or gzip-compressed files, fixed-column fields, Fortran numbers.

use crate::error::{IngestError, Problem};
use std::io::Read;
use std::path::Path;

/// The bytes of `path`, transparently decompressing gzip (detected by its magic bytes, not by
/// the file name).
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, IngestError> {
    let bytes = std::fs::read(path).map_err(|e| IngestError::file(path, format!("cannot read: {e}")))?;
    if !bytes.starts_with(&[0x1f, 0x8b]) {
        return Ok(bytes);
    }
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(bytes.as_slice()).read_to_end(&mut out).map_err(|e| IngestError::file(path, format!("corrupt gzip data: {e}")))?;
    Ok(out)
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
