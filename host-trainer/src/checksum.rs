//! Checksums of the saved models and checkpoints (burnpack `.bpk` files), which burn loads
//! without one: a byte flipped on disk would otherwise train or export silently. Each file
//! written by training gets a sidecar `<file>.crc32` with its CRC-32 (hex); every load by
//! training (resume, the FNT route's SSL encoder) and export checks it. Files of runs made
//! before the sidecars existed have none and are loaded unchecked.

use crate::error::TrainError;
use shared_model::wire::crc32::crc32;
use std::path::{Path, PathBuf};

/// The sidecar of `file`.
pub fn sidecar(file: &Path) -> PathBuf {
    let mut name = file.as_os_str().to_os_string();
    name.push(".crc32");
    PathBuf::from(name)
}

/// Writes the sidecar of `file` (which must exist).
pub fn write_checksum(file: &Path) -> Result<(), TrainError> {
    let bytes = std::fs::read(file).map_err(|e| TrainError::file(file, e))?;
    std::fs::write(sidecar(file), format!("{:08x}\n", crc32(&bytes))).map_err(|e| TrainError::file(&sidecar(file), e))
}

/// Checks `file` against its sidecar: an error naming the file when they differ or the
/// sidecar cannot be read; `Ok` when there is none (files written before the sidecars).
pub fn verify_checksum(file: &Path) -> Result<(), TrainError> {
    let side = sidecar(file);
    let text = match std::fs::read_to_string(&side) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(TrainError::file(&side, e)),
    };
    let expected = u32::from_str_radix(text.trim(), 16).map_err(|_| TrainError::file(&side, format!("not a CRC-32: {:?}", text.trim())))?;
    let bytes = std::fs::read(file).map_err(|e| TrainError::file(file, e))?;
    let found = crc32(&bytes);
    if found != expected {
        return Err(TrainError::file(file, format!("damaged: CRC-32 {found:08x}, its {} says {expected:08x}", side.display())));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flipped_byte_is_found_and_a_missing_sidecar_tolerated() {
        let dir = std::env::temp_dir().join(format!("dlepvt-checksum-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("model.bpk");
        std::fs::write(&file, (0..5000u32).map(|i| (i * 7) as u8).collect::<Vec<_>>()).unwrap();
        assert!(verify_checksum(&file).is_ok(), "no sidecar: unchecked");
        write_checksum(&file).unwrap();
        assert!(verify_checksum(&file).is_ok());
        let mut bytes = std::fs::read(&file).unwrap();
        for k in [0, 2500, 4999] {
            bytes[k] ^= 0x10;
            std::fs::write(&file, &bytes).unwrap();
            let e = verify_checksum(&file).unwrap_err().to_string();
            assert!(e.contains("model.bpk") && e.contains("damaged"), "{e}");
            bytes[k] ^= 0x10;
        }
        std::fs::write(sidecar(&file), "zz\n").unwrap();
        assert!(verify_checksum(&file).unwrap_err().to_string().contains("not a CRC-32"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
