//! The QEMU board glue: files of the host through ARM semihosting, as embedded-io streams.
//! (A real board reads the receiver and the correction link from USARTs instead; the
//! firmware's logic only sees the `embedded_io` traits.)

use cortex_m_semihosting::{nr, syscall};

/// A host file opened through semihosting.
pub struct HostFile {
    handle: usize,
}

/// Semihosting failed (no such file, I/O error).
#[derive(Debug, Clone, Copy)]
pub struct HostError;

impl embedded_io::Error for HostError {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

impl HostFile {
    /// Opens `path` (NUL-terminated) with a semihosting `mode` (`nr::open::*`).
    pub fn open(path: &[u8], mode: usize) -> Result<HostFile, HostError> {
        let len = path.len().saturating_sub(1);
        if path.last() != Some(&0) {
            return Err(HostError);
        }
        // SAFETY: OPEN reads `len` bytes of the NUL-terminated path, which outlives the call.
        let handle = unsafe { syscall!(OPEN, path.as_ptr(), mode, len) };
        if handle == usize::MAX {
            Err(HostError)
        } else {
            Ok(HostFile { handle })
        }
    }

    /// Opens `path` for reading (binary).
    pub fn read_only(path: &[u8]) -> Result<HostFile, HostError> {
        Self::open(path, nr::open::R_BINARY)
    }

    /// Creates or truncates `path` for writing (binary).
    pub fn create(path: &[u8]) -> Result<HostFile, HostError> {
        Self::open(path, nr::open::W_TRUNC_BINARY)
    }
}

impl Drop for HostFile {
    fn drop(&mut self) {
        // SAFETY: closes the handle this value owns.
        unsafe {
            syscall!(CLOSE, self.handle);
        }
    }
}

impl embedded_io::ErrorType for HostFile {
    type Error = HostError;
}

impl embedded_io::Read for HostFile {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, HostError> {
        // SAFETY: READ writes at most `buf.len()` bytes into `buf`; returns the bytes NOT read.
        let left = unsafe { syscall!(READ, self.handle, buf.as_mut_ptr(), buf.len()) };
        buf.len().checked_sub(left).ok_or(HostError)
    }
}

impl embedded_io::Write for HostFile {
    fn write(&mut self, buf: &[u8]) -> Result<usize, HostError> {
        // SAFETY: WRITE reads `buf.len()` bytes of `buf`; returns the bytes NOT written.
        let left = unsafe { syscall!(WRITE, self.handle, buf.as_ptr(), buf.len()) };
        buf.len().checked_sub(left).ok_or(HostError)
    }
    fn flush(&mut self) -> Result<(), HostError> {
        Ok(())
    }
}
