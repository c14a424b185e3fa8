//! The weights the firmware flies with: the blob `model.dleb` (`dlepvt export`) and, made
//! from it at build time (build.rs), its integer linears' weight matrices widened to int16
//! (164 KiB of flash), which the DSP kernel multiplies in halfword pairs without unpacking
//! ([`widened`], [`crate::dsp`]).

/// The weights blob, word-aligned (its fields are 4-byte aligned within it, so the
/// requantization loads two channels' words at once, `LDRD`).
pub static BLOB: &[u8] = &Aligned(*include_bytes!("../model.dleb")).0;

/// 8-byte alignment for the widened table (LDRD loads of its rows) and the blob.
#[repr(C, align(8))]
struct Aligned<T: ?Sized>(T);

/// Every integer linear's weights widened to little-endian int16, in compute order, each
/// matrix's rows interleaved in groups of four ([`widened`]).
static WIDE: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/wide_weights.bin")));

/// Where one linear's weights lie: `bytes` int8 weights (rows of `inputs`) at byte
/// `blob_offset` of [`BLOB`], widened at byte `wide_offset` of [`WIDE`]; whether every
/// requantization shift of the linear (its bias, multipliers and shifts follow the weights in
/// the blob) lies in 33..=62.
struct WideLinear {
    blob_offset: usize,
    bytes: usize,
    inputs: usize,
    wide_offset: usize,
    high_word_shifts: bool,
}

/// One integer linear's weights as the DSP kernels take them ([`widened`]).
#[derive(Clone, Copy, Debug)]
pub struct Widened {
    /// The weights widened to int16, rows interleaved in groups of four (`build.rs`).
    pub weights: &'static [u8],
    /// Whether the linear's requantization shifts (in [`BLOB`] right after its weights, past
    /// the biases and multipliers) all lie in 33..=62.
    pub high_word_shifts: bool,
}

include!(concat!(env!("OUT_DIR"), "/wide_index.rs"));

/// The widened copy of `rows` (two bytes per weight, word-aligned, its rows interleaved in
/// groups of four as `build.rs`'s `interleaved` lays them out) when `rows` is exactly one
/// integer linear's weight matrix in [`BLOB`]; `None` for any other bytes.
pub fn widened(rows: &[u8]) -> Option<Widened> {
    let offset = (rows.as_ptr() as usize).checked_sub(BLOB.as_ptr() as usize)?;
    // At most one linear's weights start in a bucket (build.rs).
    let index = usize::from(*WIDE_BUCKETS.get(offset / WIDE_BUCKET)?).checked_sub(1)?;
    let linear = WIDE_LINEARS.get(index).filter(|l| l.blob_offset == offset && l.bytes == rows.len())?;
    let weights = WIDE.0.get(linear.wide_offset..linear.wide_offset + 2 * linear.bytes)?;
    Some(Widened { weights, high_word_shifts: linear.high_word_shifts })
}

/// Every integer linear's int8 weight matrix in [`BLOB`] (what [`widened`] recognizes) and
/// its input width.
pub fn linear_weights() -> impl Iterator<Item = (&'static [u8], usize)> {
    WIDE_LINEARS.iter().filter_map(|l| Some((BLOB.get(l.blob_offset..l.blob_offset + l.bytes)?, l.inputs)))
}
