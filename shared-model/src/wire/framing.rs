//! Streaming decoder of checksum-framed byte protocols (UBX, RTCM 3): bytes go in as they
//! arrive, verified frames come out. After garbage, a corrupt or a truncated frame it drops
//! one byte and searches the next sync sequence, so one bad frame costs only itself. It never
//! panics and holds at most `N` bytes; a frame announcing more than `N` bytes is skipped.

use core::marker::PhantomData;

/// A framed protocol.
pub trait Protocol {
    /// First bytes of every frame.
    const SYNC: &'static [u8];
    /// Bytes from the frame start needed to know its length (≥ `SYNC.len()`).
    const HEADER: usize;
    /// Whole frame length (checksum included) from its first [`Self::HEADER`] bytes; 0 for
    /// a header that cannot start a frame.
    fn frame_len(header: &[u8]) -> usize;
    /// Whether a whole frame's checksum holds.
    fn verify(frame: &[u8]) -> bool;
}

/// Counters of what the decoder dropped.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DecoderStats {
    /// Frames that passed the checksum.
    pub frames: u32,
    /// Frames whose checksum failed.
    pub bad_checksum: u32,
    /// Frames announcing more bytes than the decoder holds (or an impossible length).
    pub oversize: u32,
    /// Bytes skipped while searching for a frame start.
    pub skipped_bytes: u32,
}

/// Streaming decoder of protocol `P` with an `N`-byte buffer.
#[derive(Debug)]
pub struct FrameDecoder<P: Protocol, const N: usize> {
    buf: [u8; N],
    len: usize,
    /// Bytes of a frame already handed out, dropped at the next call.
    consumed: usize,
    stats: DecoderStats,
    protocol: PhantomData<P>,
}

impl<P: Protocol, const N: usize> Default for FrameDecoder<P, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<P: Protocol, const N: usize> FrameDecoder<P, N> {
    /// An empty decoder (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        FrameDecoder {
            buf: [0; N],
            len: 0,
            consumed: 0,
            stats: DecoderStats { frames: 0, bad_checksum: 0, oversize: 0, skipped_bytes: 0 },
            protocol: PhantomData,
        }
    }

    /// Forgets every byte and counter (in place).
    pub fn reset(&mut self) {
        self.len = 0;
        self.consumed = 0;
        self.stats = DecoderStats::default();
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    fn drop_front(&mut self, n: usize) {
        let n = n.min(self.len);
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    /// Appends as many of `bytes` as fit; returns how many were taken (call
    /// [`Self::next_frame`] until it returns `None`, then push the rest).
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let done = core::mem::take(&mut self.consumed);
        self.drop_front(done);
        let n = bytes.len().min(N - self.len);
        if let (Some(dst), Some(src)) = (self.buf.get_mut(self.len..self.len + n), bytes.get(..n)) {
            dst.copy_from_slice(src);
            self.len += n;
        }
        n
    }

    /// The next verified whole frame in the buffer (sync to checksum), if one is there.
    pub fn next_frame(&mut self) -> Option<&[u8]> {
        let done = core::mem::take(&mut self.consumed);
        self.drop_front(done);
        let sync = P::SYNC;
        loop {
            let start = (0..(self.len + 1).saturating_sub(sync.len())).find(|&i| self.buf.get(i..i + sync.len()) == Some(sync));
            match start {
                Some(s) => {
                    self.stats.skipped_bytes = self.stats.skipped_bytes.saturating_add(s as u32);
                    self.drop_front(s);
                }
                None => {
                    // Keep a tail that may be the beginning of the next sync sequence.
                    let keep = (1..sync.len()).rev().find(|&k| k <= self.len && self.buf.get(self.len - k..self.len) == sync.get(..k)).unwrap_or(0);
                    self.stats.skipped_bytes = self.stats.skipped_bytes.saturating_add((self.len - keep) as u32);
                    self.drop_front(self.len - keep);
                    return None;
                }
            }
            if self.len < P::HEADER {
                return None;
            }
            let total = P::frame_len(self.buf.get(..P::HEADER).unwrap_or(&[]));
            if total > N || total < P::HEADER {
                self.stats.oversize = self.stats.oversize.saturating_add(1);
                self.drop_front(1);
                continue;
            }
            if self.len < total {
                return None;
            }
            if !P::verify(self.buf.get(..total).unwrap_or(&[])) {
                self.stats.bad_checksum = self.stats.bad_checksum.saturating_add(1);
                self.drop_front(1);
                continue;
            }
            self.stats.frames = self.stats.frames.saturating_add(1);
            self.consumed = total;
            return self.buf.get(..total);
        }
    }
}
