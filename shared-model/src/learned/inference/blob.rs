//! The versioned weights blob, read in place without allocation.
//!
//! Layout (little-endian, every field 4-byte aligned):
//! - header: magic `DLEPVTWB`, version `u32`, total length `u32` (CRC included), the seven
//!   dimensions `d_model, heads, d_ff, encoder_blocks, decoder_blocks, head_hidden, window`;
//! - statistics, `f32`: time (mean, std), velocity E/N/U (mean, std), the five multipath
//!   indicators (mean, std), correction (mean, std), the UD C/N0 template (9 bins);
//! - f32 section: every parameter in compute order: constellation table `[4][d]`, satellite
//!   table `[window][d]`, the time, velocity, angles and MP linears; per encoder block the
//!   attention (q, k, v, o), its LayerNorm (γ, β), feed-forward inner and outer, LayerNorm;
//!   per decoder block self-attention, LayerNorm, cross-attention, LayerNorm, feed-forward,
//!   LayerNorm; the head's hidden and output linears. A linear is its weight `[out][in]`
//!   followed by its bias `[out]`.
//! - int8 section: one record per linear of the attention and feed-forward layers in
//!   compute order ([`INT8_LINEARS`]): input scale `f32`, output scale `f32` (0 when the
//!   [`Role`] dequantizes its output to f32), weights `i8 [out][in]`, bias `i32 [out]` (in units of
//!   input scale × weight scale), requantization multiplier `i32 [out]` and shift `i32 [out]`,
//!   dequantization factor `f32 [out]`; then per attention (encoder blocks, then decoder
//!   self and cross per block) the multiplier and shift that requantize the
//!   probability-weighted values;
//! - CRC-32 of everything before it.

use super::{CONSTELLATIONS, DECODER_BLOCKS, D_FF, D_MODEL, ENCODER_BLOCKS, HEADS, HEAD_HIDDEN, OUTPUTS};
use crate::learned::tokens::{Cn0Template, MP_INDICATORS, TEMPLATE_BINS};
use crate::learned::window::{FeatureStats, MeanStd, WINDOW};
use crate::wire::crc32::crc32;

/// First eight bytes of every blob.
pub const MAGIC: [u8; 8] = *b"DLEPVTWB";
/// The blob version this crate reads.
pub const VERSION: u32 = 2;
/// The dimensions this crate is built for, in header order.
pub const DIMENSIONS: [u32; 7] = [D_MODEL as u32, HEADS as u32, D_FF as u32, ENCODER_BLOCKS as u32, DECODER_BLOCKS as u32, HEAD_HIDDEN as u32, WINDOW as u32];

const HEADER_BYTES: usize = 8 + 4 + 4 + 4 * DIMENSIONS.len();
/// `f32` values of the statistics block.
pub const STATS_FLOATS: usize = 2 + 2 * 3 + 2 * MP_INDICATORS + 2 + TEMPLATE_BINS;

const fn linear(out: usize, inp: usize) -> usize {
    out * inp + out
}
const NORM: usize = 2 * D_MODEL;
const ATTENTION: usize = 4 * linear(D_MODEL, D_MODEL);
const FEED_FORWARD: usize = linear(D_FF, D_MODEL) + linear(D_MODEL, D_FF);
const EMBEDDING: usize =
    CONSTELLATIONS * D_MODEL + WINDOW * D_MODEL + linear(D_MODEL, 1) + linear(D_MODEL, 3) + linear(D_MODEL, 4) + linear(D_MODEL, MP_INDICATORS);
const ENCODER_BLOCK: usize = ATTENTION + NORM + FEED_FORWARD + NORM;
const DECODER_BLOCK: usize = 2 * ATTENTION + 3 * NORM + FEED_FORWARD;
const HEAD: usize = linear(HEAD_HIDDEN, D_MODEL) + linear(OUTPUTS, HEAD_HIDDEN);
/// Parameters in the f32 section (the trained model less its SSL MASK embedding).
pub const F32_PARAMETERS: usize = EMBEDDING + ENCODER_BLOCKS * ENCODER_BLOCK + DECODER_BLOCKS * DECODER_BLOCK + HEAD;

/// Integer linears per encoder block (q, k, v, o, feed-forward inner, outer).
const ENCODER_LINEARS: usize = 6;
/// Integer linears per decoder block (self q, k, v, o, cross q, k, v, o, inner, outer).
const DECODER_LINEARS: usize = 10;
/// Number of integer linears (the head stays in f32: 2 k multiply-accumulates per token, and
/// its log-sigma output is exponentiated, so its rounding would show in every σ).
pub const INT8_LINEAR_COUNT: usize = ENCODER_BLOCKS * ENCODER_LINEARS + DECODER_BLOCKS * DECODER_LINEARS;
/// Number of attentions (each with a requantization of its weighted values).
pub const ATTENTIONS: usize = ENCODER_BLOCKS + 2 * DECODER_BLOCKS;

/// What an integer linear is in the network; fixes its shape and whether its output stays int8.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Attention query projection (int8 output).
    Query,
    /// Attention key projection (int8 output).
    Key,
    /// Attention value projection (int8 output).
    Value,
    /// Attention output projection (f32 output).
    Output,
    /// Feed-forward inner layer, ReLU (int8 output).
    Inner,
    /// Feed-forward outer layer (f32 output; input = the inner layer's output).
    Outer,
}

impl Role {
    /// `(out, in)`.
    pub const fn shape(self) -> (usize, usize) {
        match self {
            Role::Query | Role::Key | Role::Value | Role::Output => (D_MODEL, D_MODEL),
            Role::Inner => (D_FF, D_MODEL),
            Role::Outer => (D_MODEL, D_FF),
        }
    }
    /// Whether the output is requantized to int8 (else dequantized to f32).
    pub const fn requantized(self) -> bool {
        matches!(self, Role::Query | Role::Key | Role::Value | Role::Inner)
    }
}

/// Every integer linear, in compute order.
pub const INT8_LINEARS: [Role; INT8_LINEAR_COUNT] = int8_linears();

// Evaluated at compile time only: an index out of range fails the build, never a run.
#[allow(clippy::indexing_slicing)]
const fn int8_linears() -> [Role; INT8_LINEAR_COUNT] {
    let attention = [Role::Query, Role::Key, Role::Value, Role::Output];
    let mut list = [Role::Query; INT8_LINEAR_COUNT];
    let mut k = 0;
    let mut block = 0;
    while block < ENCODER_BLOCKS + DECODER_BLOCKS {
        let attentions = if block < ENCODER_BLOCKS { 1 } else { 2 };
        let mut a = 0;
        while a < 4 * attentions {
            list[k] = attention[a % 4];
            k += 1;
            a += 1;
        }
        list[k] = Role::Inner;
        list[k + 1] = Role::Outer;
        k += 2;
        block += 1;
    }
    list
}

/// Bytes of one integer linear record.
pub const fn int8_record_bytes(out: usize, inp: usize) -> usize {
    8 + out * inp + 16 * out
}

// Evaluated at compile time only (see `int8_linears`).
#[allow(clippy::indexing_slicing)]
const fn int8_section_bytes() -> usize {
    let mut total = 0;
    let mut k = 0;
    while k < INT8_LINEAR_COUNT {
        let (out, inputs) = INT8_LINEARS[k].shape();
        total += int8_record_bytes(out, inputs);
        k += 1;
    }
    total + 8 * ATTENTIONS
}
/// Bytes of the int8 section.
pub const INT8_BYTES: usize = int8_section_bytes();
/// Bytes of a whole blob.
pub const BLOB_BYTES: usize = HEADER_BYTES + 4 * STATS_FLOATS + 4 * F32_PARAMETERS + INT8_BYTES + 4;

/// Why a blob was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobError {
    /// Shorter than its header or its declared length.
    Truncated {
        /// Bytes present.
        found: usize,
    },
    /// Not a DLE-PVT weights blob.
    BadMagic,
    /// Written for another blob version.
    Version {
        /// The blob's version.
        found: u32,
    },
    /// A network of other dimensions than this build's [`DIMENSIONS`].
    Dimensions {
        /// The blob's dimensions, in header order.
        found: [u32; 7],
    },
    /// Length field or byte count differ from this version's layout.
    Length {
        /// What the layout needs.
        expected: usize,
        /// What the blob declares or holds.
        found: usize,
    },
    /// CRC-32 mismatch: the blob is damaged.
    Checksum {
        /// CRC stored in the blob.
        stored: u32,
        /// CRC of its content.
        computed: u32,
    },
    /// An integer record with a non-finite or non-positive scale, or a requantization shift
    /// outside 1..=62 (record index: linears first, then attentions).
    Quantization {
        /// Index of the record.
        record: usize,
    },
    /// A standardization statistic or f32 parameter that is not a finite number (index into
    /// the statistics, then the f32 parameters), though the CRC matches: a damaged export.
    NonFinite {
        /// Index of the value.
        index: usize,
    },
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BlobError::Truncated { found } => write!(f, "weights blob truncated ({found} bytes)"),
            BlobError::BadMagic => write!(f, "not a DLE-PVT weights blob (bad magic)"),
            BlobError::Version { found } => write!(f, "weights blob version {found}, this build reads version {VERSION}"),
            BlobError::Dimensions { found } => {
                write!(f, "weights blob for dimensions {found:?}, this build is {DIMENSIONS:?} (d_model, heads, d_ff, encoder, decoder, head hidden, window)")
            }
            BlobError::Length { expected, found } => write!(f, "weights blob length {found}, version {VERSION} needs {expected}"),
            BlobError::Checksum { stored, computed } => write!(f, "weights blob damaged: CRC-32 {computed:#010x}, stored {stored:#010x}"),
            BlobError::Quantization { record } => write!(f, "weights blob: invalid quantization parameters in integer record {record}"),
            BlobError::NonFinite { index } => write!(f, "weights blob: value {index} (statistics, then f32 parameters) is not a finite number"),
        }
    }
}

/// Little-endian `f32` values read in place.
#[derive(Clone, Copy, Debug)]
pub struct F32s<'a>(&'a [u8]);

impl<'a> F32s<'a> {
    /// Values stored in `bytes` (a trailing partial value is ignored).
    pub fn new(bytes: &'a [u8]) -> Self {
        F32s(bytes)
    }
    /// Number of values.
    pub fn len(&self) -> usize {
        self.0.len() / 4
    }
    /// Whether there is no value.
    pub fn is_empty(&self) -> bool {
        self.0.len() < 4
    }
    /// Value `i` (0 past the end).
    pub fn get(&self, i: usize) -> f32 {
        word(self.0, i).map_or(0.0, f32::from_le_bytes)
    }
    /// All values in order.
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        words(self.0).iter().map(|c| f32::from_le_bytes(*c))
    }
    /// The values as their little-endian words, in place (for a kernel that loads them
    /// itself).
    pub fn words(&self) -> &'a [[u8; 4]] {
        words(self.0)
    }
    /// The consecutive whole rows of `width` values (a row-major matrix's rows; none for a
    /// width of 0), each as its little-endian words.
    pub fn rows(&self, width: usize) -> impl Iterator<Item = &'a [[u8; 4]]> + 'a {
        let words = if width == 0 { &[] } else { words(self.0) };
        words.chunks_exact(width.max(1))
    }
    /// Values `start..start + len` (fewer past the end).
    pub fn slice(&self, start: usize, len: usize) -> F32s<'a> {
        F32s(self.0.get(4 * start..4 * (start + len)).unwrap_or(&[]))
    }
}

/// Little-endian `i32` values read in place.
#[derive(Clone, Copy, Debug)]
pub struct I32s<'a>(&'a [u8]);

impl<'a> I32s<'a> {
    /// Values stored in `bytes` (a trailing partial value is ignored).
    pub fn new(bytes: &'a [u8]) -> Self {
        I32s(bytes)
    }
    /// Value `i` (0 past the end).
    pub fn get(&self, i: usize) -> i32 {
        word(self.0, i).map_or(0, i32::from_le_bytes)
    }
    /// All values in order.
    pub fn iter(&self) -> impl Iterator<Item = i32> + 'a {
        words(self.0).iter().map(|c| i32::from_le_bytes(*c))
    }
    /// The values from `start` on (none past the end).
    pub fn skip(&self, start: usize) -> I32s<'a> {
        I32s(self.0.get(start.saturating_mul(4)..).unwrap_or(&[]))
    }
    /// The whole little-endian words (for a kernel that loads them itself).
    pub fn words(&self) -> &'a [[u8; 4]] {
        words(self.0)
    }
}

/// The whole 4-byte words of `bytes` (a trailing partial word left out).
#[inline]
fn words(bytes: &[u8]) -> &[[u8; 4]] {
    bytes.as_chunks::<4>().0
}

/// Word `i` of `bytes`.
#[inline]
fn word(bytes: &[u8], i: usize) -> Option<[u8; 4]> {
    words(bytes).get(i).copied()
}

/// A float linear layer: `y = W x + b`, `W` stored `[out][in]`.
#[derive(Clone, Copy, Debug)]
pub struct LinearF32<'a> {
    /// Weights, row-major `[out][in]`.
    pub weight: F32s<'a>,
    /// Bias `[out]`.
    pub bias: F32s<'a>,
    /// Input width.
    pub inputs: usize,
}

/// LayerNorm parameters.
#[derive(Clone, Copy, Debug)]
pub struct NormF32<'a> {
    /// Scale γ.
    pub gamma: F32s<'a>,
    /// Shift β.
    pub beta: F32s<'a>,
}

/// An integer linear layer (see the module documentation for the fields).
#[derive(Clone, Copy, Debug)]
pub struct LinearI8<'a> {
    /// Scale of the int8 input.
    pub in_scale: f32,
    /// Scale of the int8 output; 0 when the output is dequantized to f32.
    pub out_scale: f32,
    /// Weights `i8 [out][in]` (bytes).
    pub weight: &'a [u8],
    /// Bias in accumulator units.
    pub bias: I32s<'a>,
    /// Requantization multiplier per output channel.
    pub multiplier: I32s<'a>,
    /// Requantization shift per output channel.
    pub shift: I32s<'a>,
    /// Accumulator → f32 factor per output channel (input scale × weight scale).
    pub dequant: F32s<'a>,
    /// Input width.
    pub inputs: usize,
}

/// Sequential reader over a section (compute order).
#[derive(Clone, Copy, Debug)]
pub struct Cursor<'a> {
    rest: &'a [u8],
}

impl<'a> Cursor<'a> {
    fn take(&mut self, bytes: usize) -> Result<&'a [u8], BlobError> {
        let (head, tail) = self.rest.split_at_checked(bytes).ok_or(BlobError::Truncated { found: self.rest.len() })?;
        self.rest = tail;
        Ok(head)
    }
    fn f32s(&mut self, n: usize) -> Result<F32s<'a>, BlobError> {
        self.take(4 * n).map(F32s)
    }
    fn i32s(&mut self, n: usize) -> Result<I32s<'a>, BlobError> {
        self.take(4 * n).map(I32s)
    }
    /// The next scalar `f32`.
    pub fn scalar(&mut self) -> Result<f32, BlobError> {
        Ok(self.f32s(1)?.get(0))
    }
    /// The next scalar `i32`.
    pub fn scalar_i32(&mut self) -> Result<i32, BlobError> {
        Ok(self.i32s(1)?.get(0))
    }
    /// The next `rows × cols` table.
    pub fn table(&mut self, rows: usize, cols: usize) -> Result<F32s<'a>, BlobError> {
        self.f32s(rows * cols)
    }
    /// The next float linear.
    pub fn linear(&mut self, out: usize, inputs: usize) -> Result<LinearF32<'a>, BlobError> {
        Ok(LinearF32 { weight: self.f32s(out * inputs)?, bias: self.f32s(out)?, inputs })
    }
    /// The next LayerNorm.
    pub fn norm(&mut self) -> Result<NormF32<'a>, BlobError> {
        Ok(NormF32 { gamma: self.f32s(D_MODEL)?, beta: self.f32s(D_MODEL)? })
    }
    /// The next integer linear record.
    pub fn linear_i8(&mut self, out: usize, inputs: usize) -> Result<LinearI8<'a>, BlobError> {
        Ok(LinearI8 {
            in_scale: self.scalar()?,
            out_scale: self.scalar()?,
            weight: self.take(out * inputs)?,
            bias: self.i32s(out)?,
            multiplier: self.i32s(out)?,
            shift: self.i32s(out)?,
            dequant: self.f32s(out)?,
            inputs,
        })
    }
}

/// A validated blob.
#[derive(Clone, Copy, Debug)]
pub struct Blob<'a> {
    stats: F32s<'a>,
    f32_section: &'a [u8],
    int8_section: &'a [u8],
}

fn positive(x: f32) -> bool {
    x.is_finite() && x > 0.0
}

/// Whether a requantization `(multiplier, shift)` is usable by [`super::requant::requantize`].
pub fn valid_requantization(multiplier: i32, shift: i32) -> bool {
    multiplier > 0 && (1..=62).contains(&shift)
}

impl<'a> Blob<'a> {
    /// Checks header, dimensions, length, checksum and quantization parameters.
    pub fn parse(bytes: &'a [u8]) -> Result<Blob<'a>, BlobError> {
        let mut header = Cursor { rest: bytes };
        let magic = header.take(8).map_err(|_| BlobError::Truncated { found: bytes.len() })?;
        if magic != MAGIC {
            return Err(BlobError::BadMagic);
        }
        let mut field = || header.scalar_i32().map(|v| v as u32).map_err(|_| BlobError::Truncated { found: bytes.len() });
        let version = field()?;
        if version != VERSION {
            return Err(BlobError::Version { found: version });
        }
        let declared = field()? as usize;
        let mut dims = [0u32; 7];
        for d in dims.iter_mut() {
            *d = field()?;
        }
        if dims != DIMENSIONS {
            return Err(BlobError::Dimensions { found: dims });
        }
        if declared != BLOB_BYTES {
            return Err(BlobError::Length { expected: BLOB_BYTES, found: declared });
        }
        if bytes.len() != BLOB_BYTES {
            return Err(BlobError::Length { expected: BLOB_BYTES, found: bytes.len() });
        }
        let (content, crc) = bytes.split_at(BLOB_BYTES - 4);
        let stored = word(crc, 0).map_or(0, u32::from_le_bytes);
        let computed = crc32(content);
        if stored != computed {
            return Err(BlobError::Checksum { stored, computed });
        }
        let mut c = Cursor { rest: content.get(HEADER_BYTES..).unwrap_or(&[]) };
        let stats = c.f32s(STATS_FLOATS)?;
        let f32_section = c.take(4 * F32_PARAMETERS)?;
        let blob = Blob { stats, f32_section, int8_section: c.rest };
        let f32_values =
            (0..stats.len()).map(|i| stats.get(i)).chain(f32_section.chunks_exact(4).map(|w| <[u8; 4]>::try_from(w).map_or(0.0, f32::from_le_bytes)));
        if let Some(index) = f32_values.enumerate().find_map(|(i, v)| (!v.is_finite()).then_some(i)) {
            return Err(BlobError::NonFinite { index });
        }
        blob.check_quantization()?;
        Ok(blob)
    }

    fn check_quantization(&self) -> Result<(), BlobError> {
        let mut c = self.int8_cursor();
        for (record, role) in INT8_LINEARS.iter().enumerate() {
            let (out, inputs) = role.shape();
            let l = c.linear_i8(out, inputs)?;
            let requantizes = role.requantized();
            let ok = positive(l.in_scale)
                && (!requantizes || positive(l.out_scale))
                && l.dequant.iter().all(|d| d.is_finite())
                && (!requantizes || l.multiplier.iter().zip(l.shift.iter()).all(|(m, s)| valid_requantization(m, s)));
            if !ok {
                return Err(BlobError::Quantization { record });
            }
        }
        for a in 0..ATTENTIONS {
            let (m, s) = (c.scalar_i32()?, c.scalar_i32()?);
            if !valid_requantization(m, s) {
                return Err(BlobError::Quantization { record: INT8_LINEAR_COUNT + a });
            }
        }
        Ok(())
    }

    fn moments(&self, k: usize) -> MeanStd {
        MeanStd { mean: self.stats.get(2 * k), std: self.stats.get(2 * k + 1) }
    }

    /// Feature standardization of the training split.
    pub fn feature_stats(&self) -> FeatureStats {
        FeatureStats { time: self.moments(0), velocity: [self.moments(1), self.moments(2), self.moments(3)], mp: core::array::from_fn(|i| self.moments(4 + i)) }
    }

    /// Correction standardization of the training split.
    pub fn correction(&self) -> MeanStd {
        self.moments(4 + MP_INDICATORS)
    }

    /// The UD clear-sky C/N0 template of the training split.
    pub fn cn0_template(&self) -> Cn0Template {
        let first = 2 * (5 + MP_INDICATORS);
        Cn0Template { cn0: core::array::from_fn(|i| self.stats.get(first + i)) }
    }

    /// Reader over the f32 parameters.
    pub fn f32_cursor(&self) -> Cursor<'a> {
        Cursor { rest: self.f32_section }
    }

    /// Requantization `(multiplier, shift)` of the weighted values of attention `index`
    /// (encoder blocks, then per decoder block self- and cross-attention).
    pub fn attention_requantization(&self, index: usize) -> (i32, i32) {
        let table = I32s(self.int8_section.get(INT8_BYTES - 8 * ATTENTIONS..).unwrap_or(&[]));
        (table.get(2 * index), table.get(2 * index + 1))
    }

    /// Reader over the integer records.
    pub fn int8_cursor(&self) -> Cursor<'a> {
        Cursor { rest: self.int8_section }
    }
}
