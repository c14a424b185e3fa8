//! Streaming decoder of checksum-framed byte protocols (UBX, RTCM 3): bytes go in as they
//! arrive, verified frames come out. After garbage, a corrupt or a truncated frame it moves
//! one byte on and searches the next sync sequence, so one bad frame costs only itself; once
//! the stream has ended ([`FrameDecoder::finish`]) a frame start whose announced length runs
//! past the last byte is such a bad frame, so the whole frames behind it are still found. It
//! never panics and holds at most `N` bytes; a frame announcing more than
//! [`FrameDecoder::MAX_FRAME`] bytes is skipped.
//!
//! Time is linear in the input, whatever the bytes. The buffer is a ring, so bytes never move
//! while candidate frame starts fail (only a verified frame that wraps past the ring's end is
//! rotated to the front, once per frame, and few undecoded bytes move to the front before they
//! would wrap). Each candidate costs a few steps however long the frame it announces, because
//! the protocols' checksums over a byte range follow from the stream's running checksum state
//! (its digest) at the range's two ends, and the decoder keeps that digest before every byte
//! of its ring, computed once as the byte arrives; moving on from a failed candidate costs no
//! digest work at all. The candidates of one call are tried in one pass over the ring.

use core::marker::PhantomData;

/// A framed protocol whose checksum over any byte range follows from the running digest of the
/// stream before the range's first and after its last byte.
pub trait Protocol {
    /// First bytes of every frame.
    const SYNC: &'static [u8];
    /// Bytes from the frame start needed to know its length (≥ `SYNC.len()`, ≤ 8).
    const HEADER: usize;
    /// Running checksum state of a byte stream.
    type Digest: Copy;
    /// The digest of the empty stream.
    const EMPTY: Self::Digest;
    /// The digest after one more byte.
    fn step(digest: Self::Digest, byte: u8) -> Self::Digest;
    /// Whole frame length (checksum included) from its first [`Self::HEADER`] bytes; 0 for
    /// a header that cannot start a frame.
    fn frame_len(header: &[u8]) -> usize;
    /// The frame byte the checksummed range starts at.
    const CHECKED_FROM: usize;
    /// Bytes after the checksummed range, at the frame's end (≤ 2): the checksum, where it is
    /// compared rather than run through.
    const TRAILER: usize;
    /// Whether the checksum of a whole frame of `len` bytes (`len ≥ HEADER`) holds, given the
    /// running digests of the stream before frame byte [`Self::CHECKED_FROM`] (`start`) and
    /// before frame byte `len − TRAILER` (`end`), and the frame's last two bytes (`last`).
    fn verify(len: usize, start: Self::Digest, end: Self::Digest, last: [u8; 2]) -> bool;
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

/// Streaming decoder of protocol `P` with an `N`-byte ring and a digest before each ring byte.
#[derive(Debug)]
pub struct FrameDecoder<P: Protocol, const N: usize> {
    ring: [u8; N],
    /// Ring index of the first undecoded byte.
    start: usize,
    /// Undecoded bytes, from `start` on (wrapping at `N`); at most `N`.
    len: usize,
    /// The running digest after the last byte pushed.
    end_digest: P::Digest,
    /// Bytes of a frame already handed out (from `start`), dropped at the next call.
    consumed: usize,
    /// `digests[j]`: the running digest before the byte at ring index `j`, written when that
    /// byte is; meaningful while that byte is undecoded.
    digests: [P::Digest; N],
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
    /// Ring bytes beyond the longest frame: a sixteenth of the ring, at most 64, so that frame
    /// starts announcing the longest frame are verified several at a time, not one per
    /// [`Self::push`].
    const SLACK: usize = if N / 16 < 64 { N / 16 } else { 64 };
    /// The longest frame decoded (checksum included); longer ones are skipped as oversize. A
    /// frame this long lies whole in the ring once rotated to its front.
    pub const MAX_FRAME: usize = N - Self::SLACK;

    /// An empty decoder (`const`, for a firmware `static`). `N` must be at least 64 bytes
    /// (checked at compile time).
    pub const fn new() -> Self {
        const { assert!(N >= 64 && P::HEADER <= 8) };
        FrameDecoder {
            ring: [0; N],
            start: 0,
            len: 0,
            consumed: 0,
            end_digest: P::EMPTY,
            digests: [P::EMPTY; N],
            ended: false,
            stats: DecoderStats { frames: 0, bad_checksum: 0, oversize: 0, truncated: 0, skipped_bytes: 0 },
            protocol: PhantomData,
        }
    }

    /// Forgets every byte and counter (in place), ready for a new stream.
    pub fn reset(&mut self) {
        self.start = 0;
        self.len = 0;
        self.consumed = 0;
        self.end_digest = P::EMPTY;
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

    /// Ring index of the undecoded byte `offset` (`offset ≤ N`) bytes after the first.
    #[inline(always)]
    fn index(&self, offset: usize) -> usize {
        Self::wrap(self.start + offset)
    }

    /// Ring index `i < 2 N`, or `i − N` past the ring's end (a mask where `N` is a power of
    /// two, which lets the compiler drop the bounds checks after it).
    #[inline(always)]
    fn wrap(i: usize) -> usize {
        if N.is_power_of_two() {
            i & (N - 1)
        } else if i >= N {
            i - N
        } else {
            i
        }
    }

    /// The running digest before the undecoded byte `offset` (`offset ≤ len`, at ring index
    /// `i < 2 N` unwrapped).
    #[inline(always)]
    fn digest_at(&self, offset: usize, i: usize) -> P::Digest {
        if offset >= self.len {
            self.end_digest
        } else {
            self.digests.get(Self::wrap(i)).copied().unwrap_or(P::EMPTY)
        }
    }

    /// Moves the first undecoded byte `k` bytes on.
    fn skip(&mut self, k: usize) {
        let k = k.min(self.len);
        self.start = self.index(k);
        self.len -= k;
    }

    /// The ring's free bytes after the undecoded ones, contiguous (at most up to the ring's
    /// end): read new bytes straight into it, then [`Self::commit`] how many. Empty only when
    /// the ring is full, and then [`Self::next_frame`] always makes progress.
    pub fn free_space(&mut self) -> &mut [u8] {
        let consumed = core::mem::take(&mut self.consumed);
        self.skip(consumed);
        self.move_to_front_before_wrapping();
        let at = self.index(self.len);
        let room = (N - self.len).min(N - at);
        self.ring.get_mut(at..at + room).unwrap_or(&mut [])
    }

    /// Takes the first `n` bytes of [`Self::free_space`] (as many of them as there are) as
    /// the next bytes of the stream.
    pub fn commit(&mut self, n: usize) {
        let at = self.index(self.len);
        let end = at + n.min(N - self.len).min(N - at);
        self.len += end - at;
        let mut d = self.end_digest;
        if let (Some(bytes), Some(digests)) = (self.ring.get(at..end), self.digests.get_mut(at..end)) {
            for (&byte, slot) in bytes.iter().zip(digests) {
                *slot = d;
                d = P::step(d, byte);
            }
        }
        self.end_digest = d;
    }

    /// Appends as many of `bytes` as fit; returns how many were taken (call
    /// [`Self::next_frame`] until it returns `None`, then push the rest).
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let mut taken = 0;
        loop {
            let rest = bytes.get(taken..).unwrap_or(&[]);
            let space = self.free_space();
            let n = space.len().min(rest.len());
            if let (Some(dst), Some(src)) = (space.get_mut(..n), rest.get(..n)) {
                dst.copy_from_slice(src);
            }
            if n == 0 {
                return taken;
            }
            self.commit(n);
            taken += n;
        }
    }

    /// Keeps frames contiguous in the common case: when fewer than a quarter of the ring is
    /// left before its end and the undecoded bytes (not wrapped) are at most half the ring,
    /// they move to the front (their digests along).
    fn move_to_front_before_wrapping(&mut self) {
        let end = self.start + self.len;
        if end > N || N - end >= N / 4 || self.len > N / 2 {
            return;
        }
        self.ring.copy_within(self.start..end, 0);
        self.digests.copy_within(self.start..end, 0);
        self.start = 0;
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

    /// The ring byte at index `i` or, past the ring's end (`i < 2 N`), `i − N`.
    #[inline(always)]
    fn ring_at(&self, i: usize) -> u8 {
        self.ring.get(Self::wrap(i)).copied().unwrap_or(0)
    }

    /// What the frame start at undecoded byte `offset` (ring index `i`, whose byte is the
    /// sync sequence's first) is.
    #[inline(always)]
    fn candidate(&self, offset: usize, i: usize) -> Candidate {
        let incomplete = if self.ended { Candidate::Truncated } else { Candidate::Wait };
        for (k, &b) in P::SYNC.iter().enumerate().skip(1) {
            if offset + k >= self.len {
                return if self.ended { Candidate::NoSync } else { Candidate::Wait };
            }
            if self.ring_at(i + k) != b {
                return Candidate::NoSync;
            }
        }
        if offset + P::HEADER > self.len {
            return incomplete;
        }
        let total = match self.ring.get(i..i + P::HEADER) {
            Some(header) => P::frame_len(header),
            None => {
                let mut h = [0u8; 8];
                for (k, slot) in h.iter_mut().enumerate().take(P::HEADER) {
                    *slot = self.ring_at(i + k);
                }
                P::frame_len(h.get(..P::HEADER).unwrap_or(&[]))
            }
        };
        if total > Self::MAX_FRAME || total < P::HEADER {
            return Candidate::Oversize;
        }
        if offset + total > self.len {
            return incomplete;
        }
        if self.checksum_holds(offset, i, total) {
            Candidate::Frame(total)
        } else {
            Candidate::BadChecksum
        }
    }

    /// Whether the checksum of the frame of `total` bytes at undecoded byte `offset` (ring
    /// index `i`) holds.
    #[inline(always)]
    fn checksum_holds(&self, offset: usize, i: usize, total: usize) -> bool {
        let (start, end) = (self.digest_at(offset + P::CHECKED_FROM, i + P::CHECKED_FROM), self.digest_at(offset + total - P::TRAILER, i + total - P::TRAILER));
        P::verify(total, start, end, [self.ring_at(i + total - 2), self.ring_at(i + total - 1)])
    }

    /// Tries the frame starts from the first undecoded byte on, counting what fails in
    /// `tally`: the first verified frame (`Ok`: its offset and length), or `Err(keep)`: the
    /// undecoded bytes before `keep` hold none and the rest must wait for more bytes. Every
    /// byte passed over is a failed frame start or skipped.
    fn search(&self, tally: &mut DecoderStats) -> Result<(usize, usize), usize> {
        let first = P::SYNC.first().copied().unwrap_or(0);
        let (mut bad, mut oversize, mut truncated) = (0u32, 0u32, 0u32);
        let mut found = Err(self.len);
        // The undecoded bytes in at most two pieces: to the ring's end, then from its start.
        let mut offset = 0;
        'pieces: while offset < self.len {
            let i = self.index(offset);
            let piece = self.ring.get(i..N.min(i + self.len - offset)).unwrap_or(&[]);
            let mut k = 0;
            while let Some(p) = piece.get(k..).and_then(|rest| rest.iter().position(|&b| b == first)) {
                k += p;
                let at = k;
                k += 1;
                match self.candidate(offset + at, i + at) {
                    Candidate::NoSync => {}
                    Candidate::Frame(len) => {
                        found = Ok((offset + at, len));
                        break 'pieces;
                    }
                    Candidate::Wait => {
                        found = Err(offset + at);
                        break 'pieces;
                    }
                    Candidate::Oversize => oversize += 1,
                    Candidate::Truncated => truncated += 1,
                    Candidate::BadChecksum => bad += 1,
                }
            }
            offset += piece.len().max(1);
        }
        let passed = match found {
            Ok((at, _)) | Err(at) => at as u32,
        };
        tally.skipped_bytes = passed - bad - oversize - truncated;
        (tally.bad_checksum, tally.oversize, tally.truncated) = (bad, oversize, truncated);
        found
    }

    /// Rotates the ring so that the first undecoded byte comes first (the digests along),
    /// making the undecoded bytes contiguous.
    fn rotate_to_front(&mut self) {
        self.ring.rotate_left(self.start);
        self.digests.rotate_left(self.start);
        self.start = 0;
    }

    /// The next verified whole frame in the buffer (sync to checksum), if one is there.
    /// Frame starts are tried at offsets from the first undecoded byte, which moves once, to
    /// the frame found or to where the search must wait for more bytes.
    pub fn next_frame(&mut self) -> Option<&[u8]> {
        let consumed = core::mem::take(&mut self.consumed);
        self.skip(consumed);
        let mut tally = DecoderStats::default();
        let found = self.search(&mut tally);
        let stats = &mut self.stats;
        stats.skipped_bytes = stats.skipped_bytes.saturating_add(tally.skipped_bytes);
        stats.bad_checksum = stats.bad_checksum.saturating_add(tally.bad_checksum);
        stats.oversize = stats.oversize.saturating_add(tally.oversize);
        stats.truncated = stats.truncated.saturating_add(tally.truncated);
        match found {
            Err(keep) => {
                self.skip(keep);
                None
            }
            Ok((s, total)) => {
                self.skip(s);
                if self.start + total > N {
                    self.rotate_to_front();
                }
                self.stats.frames = self.stats.frames.saturating_add(1);
                self.consumed = total;
                self.ring.get(self.start..self.start + total)
            }
        }
    }
}

/// What a frame start is.
enum Candidate {
    /// The sync sequence's first byte only.
    NoSync,
    /// A frame of this many bytes that passed its checksum.
    Frame(usize),
    /// Its checksum failed.
    BadChecksum,
    /// It announces more than [`FrameDecoder::MAX_FRAME`] bytes or an impossible length.
    Oversize,
    /// Its bytes run past the end of the ended stream.
    Truncated,
    /// Its bytes are not all there yet.
    Wait,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stream::{BaseDecoder, RoverDecoder, BASE_BUFFER, ROVER_BUFFER};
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
    /// with the checksum computed over the frame (quadratic, independent of the digests), and
    /// the counters of what a finished decoder drops on the way.
    fn frames_by_definition<P: Protocol>(bytes: &[u8], n: usize, checksum_holds: fn(&[u8]) -> bool) -> (Vec<Vec<u8>>, DecoderStats) {
        let (mut out, mut stats) = (Vec::new(), DecoderStats::default());
        let mut i = 0;
        while i < bytes.len() {
            let rest = &bytes[i..];
            if !rest.starts_with(P::SYNC) {
                stats.skipped_bytes += 1;
                i += 1;
                continue;
            }
            let total = if rest.len() >= P::HEADER { P::frame_len(&rest[..P::HEADER]) } else { 0 };
            let counter = if rest.len() < P::HEADER {
                &mut stats.truncated
            } else if total < P::HEADER || total > n {
                &mut stats.oversize
            } else if total > rest.len() {
                &mut stats.truncated
            } else if !checksum_holds(&rest[..total]) {
                &mut stats.bad_checksum
            } else {
                out.push(rest[..total].to_vec());
                stats.frames += 1;
                i += total;
                continue;
            };
            *counter += 1;
            i += 1;
        }
        (out, stats)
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
        let (found, stats) = decode::<Rtcm3, BASE_BUFFER>(&[corrupt, frames.concat()].concat(), 64);
        assert_eq!(found, frames);
        assert_eq!(stats.truncated, 1);
    }

    #[test]
    fn adversarial_sync_runs_are_decoded_in_linear_time() {
        // `D3 03 FF` repeated: a frame start every 3 bytes announcing 1029 bytes. Each byte
        // takes one digest step, as it arrives (counted through a protocol wrapper), however
        // many frame starts fail: no start costs a CRC over 1029 bytes.
        use core::sync::atomic::{AtomicUsize, Ordering};
        static STEPS: AtomicUsize = AtomicUsize::new(0);
        struct Counted;
        impl Protocol for Counted {
            const SYNC: &'static [u8] = Rtcm3::SYNC;
            const HEADER: usize = Rtcm3::HEADER;
            type Digest = u32;
            const EMPTY: u32 = 0;
            fn step(d: u32, byte: u8) -> u32 {
                STEPS.fetch_add(1, Ordering::Relaxed);
                Rtcm3::step(d, byte)
            }
            fn frame_len(h: &[u8]) -> usize {
                Rtcm3::frame_len(h)
            }
            const CHECKED_FROM: usize = Rtcm3::CHECKED_FROM;
            const TRAILER: usize = Rtcm3::TRAILER;
            fn verify(n: usize, start: u32, end: u32, last: [u8; 2]) -> bool {
                Rtcm3::verify(n, start, end, last)
            }
        }
        let attack: Vec<u8> = [0xD3, 0x03, 0xFF].iter().copied().cycle().take(300_000).collect();
        let (found, stats) = decode::<Counted, BASE_BUFFER>(&attack, 256);
        assert!(found.is_empty());
        assert!(stats.bad_checksum > 99_000);
        assert_eq!(STEPS.load(Ordering::Relaxed), attack.len());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// Frames, garbage, flipped bytes and rewritten length fields, pushed in random pieces:
        /// the decoder finds exactly the frames of the definition, and counts what it drops as
        /// the definition does.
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
                // Rings small enough that frames wrap and rotate, and the engine's.
                if rtcm {
                    prop_assert_eq!(decode::<Rtcm3, 512>(&stream, chunk), frames_by_definition::<Rtcm3>(&stream, FrameDecoder::<Rtcm3, 512>::MAX_FRAME, rtcm_checksum_holds));
                    prop_assert_eq!(decode::<Rtcm3, BASE_BUFFER>(&stream, chunk), frames_by_definition::<Rtcm3>(&stream, BaseDecoder::MAX_FRAME, rtcm_checksum_holds));
                } else {
                    prop_assert_eq!(decode::<Ubx, 200>(&stream, chunk), frames_by_definition::<Ubx>(&stream, FrameDecoder::<Ubx, 200>::MAX_FRAME, ubx_checksum_holds));
                    prop_assert_eq!(decode::<Ubx, ROVER_BUFFER>(&stream, chunk), frames_by_definition::<Ubx>(&stream, RoverDecoder::MAX_FRAME, ubx_checksum_holds));
                }
            }
        }
    }
}
