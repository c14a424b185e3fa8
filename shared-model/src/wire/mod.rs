//! Wire formats: bytes in and out, no GNSS logic. Decoders take any bytes and never panic,
//! stall or lose a valid frame to a bad one; encoders write into the caller's buffer and
//! return `None` when it is too small.

pub mod crc32;
pub mod framing;
pub mod lnav;
pub mod rtcm;
pub mod ubx;
