//! Wire formats: bytes in and out, no GNSS logic. Decoders take any bytes and never panic,
//! stall or lose a valid frame to a bad one; encoders write into the caller's buffer and
//! return the frame's length, or an [`EncodeError`] saying why they wrote nothing.

pub mod crc32;
pub mod framing;
pub mod lnav;
pub mod nmea;
pub mod rtcm;
pub mod ubx;
pub mod ubx_config;

/// Why an encoder wrote no frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// The caller's buffer is shorter than the frame.
    BufferTooSmall,
    /// The message cannot carry the value: what, in words.
    Unrepresentable(&'static str),
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::BufferTooSmall => f.write_str("the output buffer is shorter than the frame"),
            EncodeError::Unrepresentable(what) => write!(f, "the message cannot carry {what}"),
        }
    }
}
