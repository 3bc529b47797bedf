//! The file under the MCAP writer: buffered, and counting its length.

use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The file under the MCAP writer: buffered, and counting its length.
pub(super) struct CountingFile {
    pub(super) inner: BufWriter<File>,
    /// Current position, bytes.
    pub(super) pos: u64,
    /// Largest position reached = file length, bytes.
    pub(super) len: u64,
    /// `len`, readable by the thread while the writer owns this.
    pub(super) shared_len: Arc<AtomicU64>,
}

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        if self.pos > self.len {
            self.len = self.pos;
            self.shared_len.store(self.len, Ordering::Relaxed);
        }
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for CountingFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.pos = self.inner.seek(pos)?;
        Ok(self.pos)
    }

    /// Without flushing the buffer (the default would seek).
    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.pos)
    }
}
