//! Streaming decoder of checksum-framed byte protocols (UBX, RTCM 3): bytes go in as they
//! arrive, verified frames come out. After garbage, a corrupt or a truncated frame it moves
//! one byte on and searches the next sync sequence, so one bad frame costs only itself; once
//! the stream has ended ([`FrameDecoder::finish`]) a frame start whose announced length runs
//! past the last byte is such a bad frame, so the whole frames behind it are still found. It
//! never panics and holds at most `N` bytes; a frame announcing more than `N` bytes is skipped.
//!
//! Time is linear in the input, whatever the bytes: each candidate frame start costs O(N /
//! [`CHECKPOINTS`]) checksum work however long the frame it announces, because the
//! protocols' checksums over a byte range follow from the stream's running checksum state (its
//! digest) at the range's two ends, and the decoder keeps that digest every `N / CHECKPOINTS`
//! bytes of its buffer; bytes move only when new ones would not fit.

use core::marker::PhantomData;

/// Running digests the decoder keeps over its buffer (one every `N / CHECKPOINTS` bytes).
pub const CHECKPOINTS: usize = 128;

/// A framed protocol whose checksum over any byte range follows from the running digest of the
/// stream before the range's first and after its last byte.
pub trait Protocol {
    /// First bytes of every frame.
    const SYNC: &'static [u8];
    /// Bytes from the frame start needed to know its length (≥ `SYNC.len()`).
    const HEADER: usize;
    /// Running checksum state of a byte stream.
    type Digest: Copy;
    /// The digest of the empty stream.
    const EMPTY: Self::Digest;
    /// The digest after one more byte.
    fn advance(digest: Self::Digest, byte: u8) -> Self::Digest;
    /// Whole frame length (checksum included) from its first [`Self::HEADER`] bytes; 0 for
    /// a header that cannot start a frame.
    fn frame_len(header: &[u8]) -> usize;
    /// Whether a whole frame's checksum holds, given `digest_at(i)`, the running digest of the
    /// stream before frame byte `i`, for any `i` in `0..=frame.len()`.
    fn verify(frame: &[u8], digest_at: impl Fn(usize) -> Self::Digest) -> bool;
}

/// Counters of what the decoder dropped.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DecoderStats {
    /// Frames that passed the checksum.
    pub frames: u32,
    /// Frames whose checksum failed.
    pub bad_checksum: u32,
    /// Frames announcing more bytes than the decoder decodes ([`FrameDecoder::MAX_FRAME`]) or
    /// an impossible length.
    pub oversize: u32,
    /// Frame starts whose announced length ran past the end of the stream.
    pub truncated: u32,
    /// Bytes skipped while searching for a frame start.
    pub skipped_bytes: u32,
}

/// Streaming decoder of protocol `P` with an `N`-byte buffer.
#[derive(Debug)]
pub struct FrameDecoder<P: Protocol, const N: usize> {
    buf: [u8; N],
    /// The bytes not yet decoded: `buf[start..end]`.
    start: usize,
    end: usize,
    /// The running digest before `buf[start]`, carried along as `start` moves on.
    start_digest: P::Digest,
    /// Bytes of a frame already handed out (from `start`), dropped at the next call.
    consumed: usize,
    /// `checkpoints[j]`: the running digest before `buf[j * STRIDE]`, kept for every
    /// `j * STRIDE <= end`.
    checkpoints: [P::Digest; CHECKPOINTS + 1],
    /// Whether the stream has ended ([`Self::finish`]).
    ended: bool,
    stats: DecoderStats,
    protocol: PhantomData<P>,
}

impl<P: Protocol, const N: usize> Default for FrameDecoder<P, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<P: Protocol, const N: usize> FrameDecoder<P, N> {
    /// Buffer bytes between two checkpoints.
    const STRIDE: usize = if N > CHECKPOINTS { N.div_ceil(CHECKPOINTS) } else { 1 };
    /// Bytes the buffer's content moves by at least (four strides).
    const MIN_MOVE: usize = 4 * Self::STRIDE;
    /// The longest frame decoded (checksum included); longer ones are skipped as oversize.
    pub const MAX_FRAME: usize = N - Self::MIN_MOVE;

    /// An empty decoder (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        FrameDecoder {
            buf: [0; N],
            start: 0,
            end: 0,
            consumed: 0,
            start_digest: P::EMPTY,
            checkpoints: [P::EMPTY; CHECKPOINTS + 1],
            ended: false,
            stats: DecoderStats { frames: 0, bad_checksum: 0, oversize: 0, truncated: 0, skipped_bytes: 0 },
            protocol: PhantomData,
        }
    }

    /// Forgets every byte and counter (in place), ready for a new stream.
    pub fn reset(&mut self) {
        self.start = 0;
        self.end = 0;
        self.consumed = 0;
        self.start_digest = self.checkpoints.first().copied().unwrap_or(P::EMPTY);
        self.ended = false;
        self.stats = DecoderStats::default();
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Declares the end of the stream: no byte follows the ones pushed. [`Self::next_frame`]
    /// then also returns the whole frames that a frame start announcing more bytes than came
    /// would otherwise hold back (that start is counted as truncated).
    pub fn finish(&mut self) {
        self.ended = true;
    }

    /// The running digest before `buf[i]`, from checkpoint `j` (at `j * STRIDE ≤ i`) on.
    fn digest_from(&self, j: usize, i: usize) -> P::Digest {
        let d = self.checkpoints.get(j).copied().unwrap_or(P::EMPTY);
        self.buf.get(j * Self::STRIDE..i).unwrap_or(&[]).iter().fold(d, |d, &b| P::advance(d, b))
    }

    /// The running digest before `buf[i]` (`start ≤ i ≤ end`), from `start` or from the
    /// checkpoint before `i`, whichever is nearer.
    fn digest_at(&self, i: usize) -> P::Digest {
        if i - self.start <= i % Self::STRIDE {
            self.buf.get(self.start..i).unwrap_or(&[]).iter().fold(self.start_digest, |d, &b| P::advance(d, b))
        } else {
            self.digest_from(i / Self::STRIDE, i)
        }
    }

    /// Moves the first undecoded byte `k` bytes on (one copy of the code: it is called at
    /// every turn of the search).
    #[inline(never)]
    fn skip(&mut self, k: usize) {
        let i = (self.start + k).min(self.end);
        self.start_digest = self.digest_at(i);
        self.start = i;
    }

    /// Fills the checkpoints of `buf[..end]` after the one at `first * STRIDE`.
    fn update_checkpoints(&mut self, first: usize) {
        for j in first + 1..=self.end / Self::STRIDE {
            let d = self.digest_from(j - 1, j * Self::STRIDE);
            if let Some(c) = self.checkpoints.get_mut(j) {
                *c = d;
            }
        }
    }

    /// Appends as many of `bytes` as fit; returns how many were taken (call
    /// [`Self::next_frame`] until it returns `None`, then push the rest).
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let consumed = core::mem::take(&mut self.consumed);
        self.skip(consumed);
        // Move the undecoded bytes to the front when the new ones would not fit, by whole
        // checkpoint strides (the checkpoints move along unchanged) and by at least MIN_MOVE
        // bytes per move of at most N; a frame start in the first MIN_MOVE bytes has
        // MAX_FRAME bytes of room without a move.
        let shift = self.start / Self::STRIDE * Self::STRIDE;
        if shift >= Self::MIN_MOVE && N - self.end < bytes.len() {
            self.buf.copy_within(shift..self.end, 0);
            self.checkpoints.copy_within(shift / Self::STRIDE..=self.end / Self::STRIDE, 0);
            self.end -= shift;
            self.start -= shift;
        }
        let n = bytes.len().min(N - self.end);
        if let (Some(dst), Some(src)) = (self.buf.get_mut(self.end..self.end + n), bytes.get(..n)) {
            dst.copy_from_slice(src);
            let first = self.end / Self::STRIDE;
            self.end += n;
            self.update_checkpoints(first);
        }
        n
    }

    /// Decodes the whole of a finished input `bytes` (pushed, every frame handed to `frame`,
    /// then [`Self::finish`] and the frames behind it): the host's reading of recorded logs.
    pub fn decode_all(&mut self, mut bytes: &[u8], mut frame: impl FnMut(&[u8])) {
        loop {
            while let Some(f) = self.next_frame() {
                frame(f);
            }
            if bytes.is_empty() {
                break;
            }
            let taken = self.push(bytes);
            bytes = bytes.get(taken..).unwrap_or(&[]);
        }
        self.finish();
        while let Some(f) = self.next_frame() {
            frame(f);
        }
    }

    /// The next verified whole frame in the buffer (sync to checksum), if one is there.
    pub fn next_frame(&mut self) -> Option<&[u8]> {
        let consumed = core::mem::take(&mut self.consumed);
        self.skip(consumed);
        let sync = P::SYNC;
        loop {
            let pending = self.buf.get(self.start..self.end).unwrap_or(&[]);
            match pending.windows(sync.len()).position(|w| w == sync) {
                Some(s) => {
                    self.stats.skipped_bytes = self.stats.skipped_bytes.saturating_add(s as u32);
                    self.skip(s);
                }
                None => {
                    // Keep a tail that may be the beginning of the next sync sequence.
                    let tail = |k: &usize| *k <= pending.len() && pending.get(pending.len() - k..) == sync.get(..*k);
                    let keep = if self.ended { 0 } else { (1..sync.len()).rev().find(tail).unwrap_or(0) };
                    let dropped = pending.len() - keep;
                    self.stats.skipped_bytes = self.stats.skipped_bytes.saturating_add(dropped as u32);
                    self.skip(dropped);
                    return None;
                }
            }
            // The announced length; `None` while the header is incomplete.
            let pending = self.buf.get(self.start..self.end).unwrap_or(&[]);
            let total = match pending.get(..P::HEADER).map(P::frame_len) {
                Some(t) if t > Self::MAX_FRAME || t < P::HEADER => {
                    self.stats.oversize = self.stats.oversize.saturating_add(1);
                    self.skip(1);
                    continue;
                }
                Some(t) if t <= pending.len() => t,
                // Incomplete: wait for more bytes, or after the end of the stream, move on.
                _ if self.ended => {
                    self.stats.truncated = self.stats.truncated.saturating_add(1);
                    self.skip(1);
                    continue;
                }
                _ => return None,
            };
            let frame = self.buf.get(self.start..self.start + total).unwrap_or(&[]);
            if !P::verify(frame, |i| self.digest_at(self.start + i)) {
                self.stats.bad_checksum = self.stats.bad_checksum.saturating_add(1);
                self.skip(1);
                continue;
            }
            self.stats.frames = self.stats.frames.saturating_add(1);
            self.consumed = total;
            return self.buf.get(self.start..self.start + total);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::rtcm::{crc24q, Rtcm3};
    use crate::wire::ubx::{checksum, Ubx};
    use proptest::prelude::*;
    use std::vec::Vec;

    fn ubx_frame(payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0xB5, 0x62, 0x02, 0x15];
        f.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        f.extend_from_slice(payload);
        let ck = checksum(&f[2..]);
        f.extend_from_slice(&ck);
        f
    }

    fn rtcm_frame(payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0xD3, (payload.len() >> 8) as u8, payload.len() as u8];
        f.extend_from_slice(payload);
        f.extend_from_slice(&crc24q(&f).to_be_bytes()[1..]);
        f
    }

    /// The frames of a whole stream by the definition, checking every byte position in turn
    /// with the checksum computed over the frame (quadratic, independent of the digests).
    fn frames_by_definition<P: Protocol>(bytes: &[u8], n: usize, checksum_holds: fn(&[u8]) -> bool) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            let rest = &bytes[i..];
            let total = if rest.starts_with(P::SYNC) && rest.len() >= P::HEADER { P::frame_len(&rest[..P::HEADER]) } else { 0 };
            if total >= P::HEADER && total <= n && total <= rest.len() && checksum_holds(&rest[..total]) {
                out.push(rest[..total].to_vec());
                i += total;
            } else {
                i += 1;
            }
        }
        out
    }

    fn ubx_checksum_holds(f: &[u8]) -> bool {
        f.len() >= 8 && checksum(&f[2..f.len() - 2])[..] == f[f.len() - 2..]
    }

    fn rtcm_checksum_holds(f: &[u8]) -> bool {
        f.len() >= 6 && crc24q(&f[..f.len() - 3]).to_be_bytes()[1..] == f[f.len() - 3..]
    }

    /// Every frame the decoder finds in `bytes` pushed in `chunk`-byte pieces, then finished.
    fn decode<P: Protocol, const N: usize>(bytes: &[u8], chunk: usize) -> (Vec<Vec<u8>>, DecoderStats) {
        let mut d = FrameDecoder::<P, N>::new();
        let mut out = Vec::new();
        for piece in bytes.chunks(chunk.max(1)) {
            let mut rest = piece;
            while !rest.is_empty() {
                rest = &rest[d.push(rest)..];
                while let Some(f) = d.next_frame() {
                    out.push(f.to_vec());
                }
            }
        }
        d.finish();
        while let Some(f) = d.next_frame() {
            out.push(f.to_vec());
        }
        (out, d.stats())
    }

    #[test]
    fn frames_behind_a_corrupt_length_at_the_end_of_a_stream_are_found() {
        // A frame start whose length field now announces 400 bytes, then three whole frames
        // (fewer than 400 bytes) and the end of the stream: the old decoder waited for the
        // announced bytes and lost the three.
        let frames: Vec<Vec<u8>> = (0..3u8).map(|k| ubx_frame(&[k; 40])).collect();
        let mut corrupt = ubx_frame(&[9; 40]);
        corrupt[4..6].copy_from_slice(&400u16.to_le_bytes());
        let (found, stats) = decode::<Ubx, 1024>(&[corrupt, frames.concat()].concat(), 64);
        assert_eq!(found, frames);
        assert_eq!(stats.truncated, 1);
        let frames: Vec<Vec<u8>> = (0..3u8).map(|k| rtcm_frame(&[k; 40])).collect();
        let mut corrupt = rtcm_frame(&[9; 40]);
        corrupt[1] = 0x01; // 296 + 40 bytes announced
        let (found, stats) = decode::<Rtcm3, 2058>(&[corrupt, frames.concat()].concat(), 64);
        assert_eq!(found, frames);
        assert_eq!(stats.truncated, 1);
    }

    #[test]
    fn adversarial_sync_runs_are_decoded_in_linear_time() {
        // `D3 03 FF` repeated: a frame start every 3 bytes announcing 1029 bytes. Each start
        // costs a bounded number of digest steps (counted through a protocol wrapper), not a
        // CRC over 1029 bytes.
        use core::sync::atomic::{AtomicUsize, Ordering};
        static STEPS: AtomicUsize = AtomicUsize::new(0);
        struct Counted;
        impl Protocol for Counted {
            const SYNC: &'static [u8] = Rtcm3::SYNC;
            const HEADER: usize = Rtcm3::HEADER;
            type Digest = u32;
            const EMPTY: u32 = 0;
            fn advance(d: u32, b: u8) -> u32 {
                STEPS.fetch_add(1, Ordering::Relaxed);
                Rtcm3::advance(d, b)
            }
            fn frame_len(h: &[u8]) -> usize {
                Rtcm3::frame_len(h)
            }
            fn verify(f: &[u8], digest_at: impl Fn(usize) -> u32) -> bool {
                Rtcm3::verify(f, digest_at)
            }
        }
        let attack: Vec<u8> = [0xD3, 0x03, 0xFF].iter().copied().cycle().take(300_000).collect();
        let (found, stats) = decode::<Counted, 2058>(&attack, 256);
        assert!(found.is_empty());
        assert!(stats.bad_checksum > 99_000);
        let per_byte = STEPS.load(Ordering::Relaxed) as f64 / attack.len() as f64;
        assert!(per_byte < 30.0, "{per_byte} digest steps per byte");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// Frames, garbage, flipped bytes and rewritten length fields, pushed in random pieces:
        /// the decoder finds exactly the frames of the definition.
        #[test]
        fn the_decoder_finds_the_frames_of_the_definition(
            pieces in proptest::collection::vec((0usize..300, any::<u8>(), 0u8..4), 1..12),
            flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..6),
            chunk in 1usize..300,
        ) {
            for rtcm in [false, true] {
                let mut stream = Vec::new();
                for &(len, fill, kind) in &pieces {
                    let payload: Vec<u8> = (0..len).map(|i| fill.wrapping_add(i as u8)).collect();
                    match kind {
                        0 => stream.extend_from_slice(&payload), // garbage
                        1 => {
                            // A frame whose length field announces another length.
                            let mut f = if rtcm { rtcm_frame(&payload) } else { ubx_frame(&payload) };
                            let at = if rtcm { 2 } else { 4 };
                            f[at] ^= fill | 1;
                            stream.extend_from_slice(&f);
                        }
                        _ => stream.extend_from_slice(&if rtcm { rtcm_frame(&payload) } else { ubx_frame(&payload) }),
                    }
                }
                for &(at, x) in &flips {
                    if !stream.is_empty() {
                        let i = at % stream.len();
                        stream[i] ^= x;
                    }
                }
                if rtcm {
                    prop_assert_eq!(decode::<Rtcm3, 512>(&stream, chunk).0, frames_by_definition::<Rtcm3>(&stream, FrameDecoder::<Rtcm3, 512>::MAX_FRAME, rtcm_checksum_holds));
                } else {
                    prop_assert_eq!(decode::<Ubx, 200>(&stream, chunk).0, frames_by_definition::<Ubx>(&stream, FrameDecoder::<Ubx, 200>::MAX_FRAME, ubx_checksum_holds));
                }
            }
        }
    }
}
