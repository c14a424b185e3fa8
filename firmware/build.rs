//! Puts the memory layout on the linker search path as memory.x for cortex-m-rt's link.x:
//! memory-netduino.x (QEMU netduinoplus2) by default, memory-mps2.x with the `board-mps2`
//! feature (QEMU mps2-an386), memory.x (the STM32F405 board) with `rtt`; and ccm.x, which puts
//! the `.ccmram` sections in the core-coupled RAM (or the QEMU layouts' stand-in). Widens the
//! integer linears' int8 weights of model.dleb to int16 for the DSP kernel (`src/model.rs`):
//! `wide_weights.bin` (every linear's weights in compute order, little-endian int16, each
//! matrix's rows in groups of four interleaved four values at a time: see [`interleaved`]) and
//! `wide_index.rs` (where each linear's weights lie in the blob and in that table, and whether
//! its requantization shifts all lie in the high-word range).
use shared_model::learned::inference::blob::{Blob, INT8_LINEARS};
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").unwrap_or_default());
    let layout: &[u8] = if env::var_os("CARGO_FEATURE_BOARD_MPS2").is_some() {
        include_bytes!("memory-mps2.x")
    } else if env::var_os("CARGO_FEATURE_RTT").is_some() {
        include_bytes!("memory.x")
    } else {
        include_bytes!("memory-netduino.x")
    };
    fs::write(out.join("memory.x"), layout).expect("OUT_DIR is writable");
    fs::write(out.join("ccm.x"), include_bytes!("ccm.x")).expect("OUT_DIR is writable");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg=-Tccm.x");
    for layout in ["ccm.x", "memory.x", "memory-netduino.x", "memory-mps2.x"] {
        println!("cargo:rerun-if-changed={layout}");
    }
    println!("cargo:rerun-if-changed=model.dleb");
    let bytes = fs::read("model.dleb").expect("firmware/model.dleb (dlepvt export) is readable");
    let blob = Blob::parse(&bytes).unwrap_or_else(|e| panic!("firmware/model.dleb is refused: {e}"));
    let mut cursor = blob.int8_cursor();
    let (mut wide, mut index) = (Vec::new(), String::new());
    // Each linear's index + 1 at the bucket of its first byte (`WIDE_BUCKET` bytes a bucket,
    // no longer than the smallest matrix, so that no two matrices start in one bucket).
    let mut buckets = vec![0u8; bytes.len() / WIDE_BUCKET + 1];
    for (i, role) in INT8_LINEARS.iter().enumerate() {
        let (outputs, inputs) = role.shape();
        let linear = cursor.linear_i8(outputs, inputs).unwrap_or_else(|e| panic!("firmware/model.dleb: {e}"));
        let offset = linear.weight.as_ptr() as usize - bytes.as_ptr() as usize;
        let bucket = &mut buckets[offset / WIDE_BUCKET];
        assert!(*bucket == 0 && linear.weight.len() >= WIDE_BUCKET, "two linears' weights start in one bucket");
        *bucket = u8::try_from(i + 1).expect("at most 255 linears");
        // Whether every channel's requantization takes the high-word path (shifts 33..=62),
        // which the fused kernel assumes.
        let high_word_shifts = linear.shift.iter().all(|s| (33..=62).contains(&s));
        index += &format!(
            "    WideLinear {{ blob_offset: {offset}, bytes: {}, inputs: {inputs}, wide_offset: {}, high_word_shifts: {high_word_shifts} }},\n",
            linear.weight.len(),
            wide.len()
        );
        wide.extend(interleaved(linear.weight, inputs).iter().flat_map(|w| w.to_le_bytes()));
    }
    fs::write(out.join("wide_weights.bin"), &wide).expect("OUT_DIR is writable");
    let mut table = format!("/// Every integer linear's weights, in compute order.\nconst WIDE_LINEARS: [WideLinear; {}] = [\n{index}];\n", INT8_LINEARS.len());
    table += &format!(
        "/// The linear (index + 1, 0 for none) whose weights start in each {WIDE_BUCKET}-byte bucket of the blob.\nconst WIDE_BUCKETS: [u8; {}] = {buckets:?};\n/// Bytes of a bucket of `WIDE_BUCKETS`.\nconst WIDE_BUCKET: usize = {WIDE_BUCKET};\n",
        buckets.len()
    );
    fs::write(out.join("wide_index.rs"), table).expect("OUT_DIR is writable");
}

/// Bytes of the blob per bucket of the widened weights' index: the smallest integer linear's
/// matrix (32 × 32).
const WIDE_BUCKET: usize = 1024;

/// A matrix of int8 rows `inputs` long (a multiple of 4) as int16, its rows in groups of four:
/// for each group, for each four columns, the four rows' four values in turn (so that one
/// pass over a group reads its 32 bytes of every four columns in order); the last
/// `rows % 4` rows after the groups, row by row.
fn interleaved(weights: &[u8], inputs: usize) -> Vec<i16> {
    assert!(inputs.is_multiple_of(4), "an integer linear's input width is a multiple of 4");
    let value = |r: usize, c: usize| i16::from(weights[r * inputs + c] as i8);
    let rows = weights.len() / inputs;
    let mut out = Vec::with_capacity(rows * inputs);
    for group in 0..rows / 4 {
        for column in (0..inputs).step_by(4) {
            for r in 4 * group..4 * group + 4 {
                out.extend((column..column + 4).map(|c| value(r, c)));
            }
        }
    }
    for r in rows / 4 * 4..rows {
        out.extend((0..inputs).map(|c| value(r, c)));
    }
    out
}
