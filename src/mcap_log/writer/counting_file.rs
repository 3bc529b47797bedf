//! The file under the MCAP writer: buffered, counting its length, and
//! writing behind.
//!
//! Write-behind: every [`WRITE_BEHIND_BYTES`] handed to the kernel, the
//! file asks it to start writing that range to the disk
//! (`sync_file_range(2)` with `SYNC_FILE_RANGE_WRITE`, which does not wait
//! for the disk). Without it the kernel kept the log's pages dirty until
//! the rotation's fsync, which then flushed a whole file at once: at 500
//! curves/s (36 MB/s of log) the dirty pages rose by ~450 MB over the 14 s
//! of a 512 MiB file and were written in one burst of 1–2 s every 14 s
//! (measured on the 2-core AMD EPYC Zen 2 box, BENCHMARKS.md §15), with
//! the kernel's work for it on the cores the fits use. Now the disk gets
//! the log as a steady stream and the fsync at rotation finds little left
//! to write. Linux only (elsewhere the kernel's own write-back applies).

use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Bytes written between two write-behind requests: 8 MiB.
pub(super) const WRITE_BEHIND_BYTES: u64 = 8 * 1024 * 1024;

/// The file under the MCAP writer: buffered, and counting its length.
pub(super) struct CountingFile {
    pub(super) inner: BufWriter<File>,
    /// Current position, bytes.
    pub(super) pos: u64,
    /// Largest position reached = file length, bytes.
    pub(super) len: u64,
    /// `len`, readable by the thread while the writer owns this.
    pub(super) shared_len: Arc<AtomicU64>,
    /// Offset up to which the kernel was asked to write the file out,
    /// bytes.
    pub(super) behind: u64,
}

impl CountingFile {
    /// A new file's writer, with a buffer of `capacity` bytes.
    pub(super) fn new(file: File, capacity: usize, shared_len: Arc<AtomicU64>) -> Self {
        CountingFile {
            inner: BufWriter::with_capacity(capacity, file),
            pos: 0,
            len: 0,
            shared_len,
            behind: 0,
        }
    }

    /// Asks the kernel to start writing out what it holds of the file past
    /// `behind`, once that is at least [`WRITE_BEHIND_BYTES`] (appending
    /// only: after a seek back the file is being finished).
    fn write_behind(&mut self) {
        if self.pos != self.len {
            return;
        }
        let in_kernel = self.pos - self.inner.buffer().len() as u64;
        if in_kernel < self.behind + WRITE_BEHIND_BYTES {
            return;
        }
        start_write_out(self.inner.get_ref(), self.behind, in_kernel - self.behind);
        self.behind = in_kernel;
    }
}

/// Starts writing `len` bytes of `file` from `offset` to the disk without
/// waiting for it. A hint: an error (a file system without it) changes
/// nothing but when the kernel writes.
#[cfg(target_os = "linux")]
fn start_write_out(file: &File, offset: u64, len: u64) {
    use std::os::fd::AsRawFd;
    let (Ok(offset), Ok(len)) = (
        libc::off64_t::try_from(offset),
        libc::off64_t::try_from(len),
    ) else {
        return;
    };
    // SAFETY: a plain system call on an open file descriptor this File
    // owns; it reads no memory of ours.
    let _ = unsafe {
        libc::sync_file_range(file.as_raw_fd(), offset, len, libc::SYNC_FILE_RANGE_WRITE)
    };
}

#[cfg(not(target_os = "linux"))]
fn start_write_out(_file: &File, _offset: u64, _len: u64) {}

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        if self.pos > self.len {
            self.len = self.pos;
            self.shared_len.store(self.len, Ordering::Relaxed);
            self.write_behind();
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn writes_behind_every_8_mib_appended_and_not_while_finishing() {
        let tmp = tempfile::tempdir().unwrap();
        let file = File::create(tmp.path().join("f.mcap")).unwrap();
        let mut f = CountingFile::new(file, 64 * 1024, Arc::default());
        let piece = vec![7u8; 1024 * 1024];
        for _ in 0..7 {
            f.write_all(&piece).unwrap();
        }
        assert_eq!(f.behind, 0, "less than 8 MiB written");
        for _ in 0..13 {
            f.write_all(&piece).unwrap();
        }
        assert_eq!(f.behind, 2 * WRITE_BEHIND_BYTES, "8 and 16 MiB of 20");
        // Small writes through the buffer: what is still buffered is not
        // the kernel's yet, so it is never asked to write it out.
        for _ in 0..(5 * 1024 * 1024 / 100) {
            f.write_all(&[1u8; 100]).unwrap();
        }
        assert!(f.behind > 2 * WRITE_BEHIND_BYTES);
        assert!(f.behind <= f.len - f.inner.buffer().len() as u64);
        // A seek back (the writer patching what it wrote): no write-behind.
        let behind = f.behind;
        f.seek(SeekFrom::Start(0)).unwrap();
        f.write_all(&vec![0u8; 9 * 1024 * 1024]).unwrap();
        assert_eq!(f.behind, behind);
        f.flush().unwrap();
        assert_eq!(f.len, 20 * 1024 * 1024 + 5 * 1024 * 1024 / 100 * 100);
    }
}
