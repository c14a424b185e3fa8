//! Firmware size snapshot (rtic-style): the section sizes of the firmware ELF, summed into
//! flash (vector table, code, read-only data, initialized data image), RAM data and bss, and
//! the core-coupled RAM's sections, are
//! compared with `firmware/size-snapshot.txt`; growth past it fails until the snapshot is
//! updated in the commit that explains it.

use std::collections::BTreeMap;
use std::path::Path;

/// Section name → size of an ELF32 little-endian file.
fn sections(elf: &[u8]) -> Result<BTreeMap<String, u64>, String> {
    let u16_at = |o: usize| elf.get(o..o + 2).map(|b| u16::from_le_bytes([b[0], b[1]]) as usize).ok_or("truncated ELF");
    let u32_at = |o: usize| elf.get(o..o + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize).ok_or("truncated ELF");
    if elf.get(..5) != Some(&[0x7F, b'E', b'L', b'F', 1][..]) {
        return Err("not an ELF32 file".into());
    }
    let (shoff, shentsize, shnum, shstrndx) = (u32_at(0x20)?, u16_at(0x2E)?, u16_at(0x30)?, u16_at(0x32)?);
    let header = |i: usize| shoff + i * shentsize;
    let strtab = u32_at(header(shstrndx) + 0x10)?;
    let mut out = BTreeMap::new();
    for i in 0..shnum {
        let h = header(i);
        let name_at = strtab + u32_at(h)?;
        let name: Vec<u8> = elf.get(name_at..).unwrap_or(&[]).iter().take_while(|&&c| c != 0).copied().collect();
        out.insert(String::from_utf8_lossy(&name).into_owned(), u32_at(h + 0x14)? as u64);
    }
    Ok(out)
}

/// flash, data, bss and ccm of the firmware ELF.
pub fn measure(elf: &Path) -> Result<BTreeMap<&'static str, u64>, String> {
    let bytes = std::fs::read(elf).map_err(|e| format!("{}: {e}", elf.display()))?;
    let s = sections(&bytes)?;
    let get = |n: &str| s.get(n).copied().unwrap_or(0);
    Ok(BTreeMap::from([
        ("flash", get(".vector_table") + get(".text") + get(".rodata") + get(".data")),
        ("data", get(".data")),
        ("bss", get(".bss") + get(".uninit")),
        ("ccm", get(".ccmram")),
    ]))
}

/// `key value` lines of the snapshot (comments after `#`).
pub fn read_snapshot(path: &Path) -> Result<BTreeMap<String, u64>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut it = line.split_whitespace();
        let (Some(k), Some(v)) = (it.next(), it.next()) else { return Err(format!("{}: bad line {line:?}", path.display())) };
        out.insert(k.to_string(), v.parse().map_err(|_| format!("{}: bad number in {line:?}", path.display()))?);
    }
    Ok(out)
}

/// Fails when a measured size exceeds the snapshot.
pub fn check(elf: &Path, snapshot: &Path) -> Result<(), String> {
    let measured = measure(elf)?;
    let allowed = read_snapshot(snapshot)?;
    for (k, v) in &measured {
        let limit = allowed.get(*k).copied().ok_or_else(|| format!("{} has no {k} entry", snapshot.display()))?;
        eprintln!("xtask: firmware {k}: {v} bytes (snapshot {limit})");
        if *v > limit {
            return Err(format!("firmware {k} grew to {v} bytes past the snapshot's {limit}: explain it and update {}", snapshot.display()));
        }
    }
    Ok(())
}
