//! Puts the board's memory layout on the linker search path as memory.x for cortex-m-rt's
//! link.x: memory.x (STM32F405 / QEMU netduinoplus2) by default, memory-mps2.x with the
//! `board-mps2` feature (QEMU mps2-an386).
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").unwrap_or_default());
    let layout: &[u8] = if env::var_os("CARGO_FEATURE_BOARD_MPS2").is_some() { include_bytes!("memory-mps2.x") } else { include_bytes!("memory.x") };
    if fs::write(out.join("memory.x"), layout).is_ok() {
        println!("cargo:rustc-link-search={}", out.display());
    }
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=memory-mps2.x");
}
