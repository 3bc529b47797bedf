//! The log writer: owns the one thread that writes MCAP files, the bounded
//! queue that feeds it, file naming, rotation, flushing and the handling of
//! write errors.
//!
//! # Threads and queue
//!
//! All writes go through one thread ("afmfit-mcap-log") so that the MCAP
//! writer (blocking file I/O and chunk compression, see
//! [`LogOptions::compression`]) never runs on a zenoh or
//! tokio thread and records keep their order. Producers hold a
//! [`LogSender`] on a [`std::sync::mpsc::sync_channel`] of
//! [`LogOptions::queue_capacity`] records: the bound is what keeps memory
//! bounded when the disk is slower than the input. [`LogSender::send`]
//! blocks while the queue is full; [`LogSender::try_send`] returns the record
//! instead, so the caller can count an overload.
//!
//! The thread takes records in batches: after a blocking receive it takes
//! what is already queued, up to 256 commands, writes them in order, then
//! updates [`LogStatus`] and checks the flush interval once (the status's
//! counts may lag by one batch). The bound still counts single records: a
//! batch is only what the thread takes off the queue at once.
//!
//! # Flushing
//!
//! The thread calls `mcap::Writer::flush` (closes the open chunk, flushes the
//! buffers to the OS) at least every [`LogOptions::flush_interval`]: after a
//! batch of records when the interval has passed, and on a timer
//! (`recv_timeout`) when no record arrives. A killed process therefore loses at most the
//! records of the last interval; [`super::recover_dir`] restores the rest.
//!
//! # Rotation
//!
//! A file is finished and the next one started when it reaches
//! [`LogOptions::max_file_bytes`] bytes (bytes handed to the file, checked
//! after each message; the open chunk counts once it is closed) or is older
//! than [`LogOptions::max_file_age`] (checked per batch of records and on the
//! timer, the timer only rotating files that hold messages). A rotated file's
//! fsync runs on a second thread ("afmfit-mcap-sync"), so the writer goes
//! on with the next file at once; the file is listed as finished once it
//! is synced. At a close, every file is synced before `close` returns. The next file is
//! opened with the next record. Every file gets all channels seen so far
//! (same ids in every file) and the latest metadata record of every name.
//!
//! # Errors while running
//!
//! A write error (disk full, I/O error) or a file that disappeared (its
//! directory was removed; checked at each flush and at least every flush
//! interval) never panics and never stops the thread. The thread records it
//! in [`LogStatus`] (`last_error`, `error_count`), drops the failing file
//! without finishing it (it stays on disk unfinished and is recovered at the
//! next start; one without messages is deleted), and opens a NEW file on the next
//! record or timer tick, at most once per second. Messages that could not be
//! written (no file could be opened, the write failed, or they were in the
//! open chunk or in the vanished file when it failed) are counted in
//! [`LogStatus::messages_dropped`] and subtracted from
//! [`LogStatus::messages_written`]. The writer does not re-create a removed
//! log directory: logging resumes once someone re-creates it. The first
//! error of a streak is logged at WARN (later ones at DEBUG) and resuming at
//! INFO.
//!
//! # Where things are
//!
//! This file holds the writer's public face ([`LogWriter`], [`LogSender`],
//! [`LogOptions`], [`LogStatus`]) and the queue's commands; `state` the
//! writer thread's state and main loop; `sync` the fsync thread; `naming`
//! the file names; `time_format` the UTC stamps; `channels` the channel ids
//! of a file; `counting_file` the byte-counting file under the MCAP writer.

use std::fs;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, SyncSender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use super::recover::{recover_dir, RecoveryReport};
use super::{LogError, LogRecord};

mod channels;
mod compression;
mod counting_file;
mod naming;
mod state;
mod sync;
mod time_format;

#[cfg(test)]
mod tests;

pub use compression::{LogCompression, UnknownCompression};
use state::State;
pub use time_format::utc_from_ns;

/// Settings of a [`LogWriter`]; frozen once it starts.
#[derive(Debug, Clone)]
pub struct LogOptions {
    /// Directory of the log files; created (with parents) if missing.
    /// Default `"."`.
    pub dir: PathBuf,
    /// File name prefix: `<prefix>-<YYYYMMDDTHHMMSSZ>-<nnnn>.mcap`.
    /// Default `"afmfit"`.
    pub file_prefix: String,
    /// Rotate when the file has reached this many bytes. Default 512 MiB.
    pub max_file_bytes: u64,
    /// Rotate when the file is this old. Default 1 h.
    pub max_file_age: Duration,
    /// Flush (close the chunk, hand the data to the OS) at least this often;
    /// bounds what a crash loses. Default 1 s.
    pub flush_interval: Duration,
    /// Capacity of the bounded queue, records (at least 1). Default 4096.
    pub queue_capacity: usize,
    /// Target chunk size, bytes uncompressed. Default 1 MiB.
    pub chunk_size: u64,
    /// Compression of the chunks. Default [`LogCompression::Zstd`].
    pub compression: LogCompression,
    /// Library string in the MCAP header, e.g. `"afmfit 0.1.0"`.
    /// Default `"afmfit"`.
    pub library: String,
    /// zstd level of the chunks (with [`LogCompression::Zstd`]; the other
    /// choices have no level); negative levels are zstd's fast levels
    /// (no entropy coding of literals). Default −3: raw float samples
    /// barely compress at any level, and the writer thread shares the
    /// cores with the fits (measured: at level 1 it was the busiest thread
    /// of the daemon at 2,000 curves/s, 60 % of it in zstd; BENCHMARKS.md).
    pub compression_level: i32,
}

impl Default for LogOptions {
    fn default() -> Self {
        LogOptions {
            dir: PathBuf::from("."),
            file_prefix: "afmfit".to_owned(),
            max_file_bytes: 512 * 1024 * 1024,
            max_file_age: Duration::from_secs(3600),
            flush_interval: Duration::from_secs(1),
            queue_capacity: 4096,
            chunk_size: 1024 * 1024,
            compression: LogCompression::Zstd,
            library: "afmfit".to_owned(),
            compression_level: -3,
        }
    }
}

/// A snapshot of the writer's state, from [`LogWriter::status`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct LogStatus {
    /// The file being written, if one is open.
    pub current_file: Option<PathBuf>,
    /// Bytes handed to the current file so far.
    pub current_file_bytes: u64,
    /// Files finished (summary, footer and end magic written), oldest first.
    pub files_finished: Vec<PathBuf>,
    /// Files abandoned after a write error (left unfinished for recovery at
    /// the next start), oldest first. Failed files without messages are
    /// deleted instead.
    pub files_failed: Vec<PathBuf>,
    /// Messages written (in finished files, flushed, or in the open chunk).
    pub messages_written: u64,
    /// Messages that could not be written or were lost with a failing file.
    pub messages_dropped: u64,
    /// Bytes written to all files (finished and current).
    pub bytes_written: u64,
    /// Records waiting in the queue (approximate).
    pub queue_depth: usize,
    /// Records whose [`LogSender::send`] found the queue full and waited
    /// for room (the writer was behind, e.g. on a slow disk): each such
    /// wait held up the thread that logged.
    pub waits: u64,
    /// The most recent error, as text.
    pub last_error: Option<String>,
    /// Number of errors so far.
    pub error_count: u64,
}

/// Error of [`LogWriter::try_send`] / [`LogSender::try_send`]; holds the
/// record that was not queued.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrySendError {
    /// The queue is full (the writer is behind); the record is handed back.
    #[error("the MCAP log queue is full")]
    Full(LogRecord),
    /// The writer thread has stopped; the record is handed back.
    #[error("the MCAP log writer thread has stopped")]
    Closed(LogRecord),
}

impl TrySendError {
    /// The record that was not queued.
    pub fn into_record(self) -> LogRecord {
        match self {
            TrySendError::Full(rec) | TrySendError::Closed(rec) => rec,
        }
    }
}

/// What travels on the queue.
enum Command {
    Record(LogRecord),
    /// Flush now, then answer.
    Flush(SyncSender<()>),
    /// Drain what is queued, finish the file, end the thread.
    Close,
}

/// State shared between the handles and the thread.
struct Shared {
    /// Written by the thread, read by `status()`. A std mutex: sections are
    /// short and never block on I/O.
    status: Mutex<LogStatus>,
    /// Records queued and not yet taken by the thread. Incremented before a
    /// send, so the thread's decrement never underflows.
    queued: AtomicUsize,
    /// [`LogStatus::waits`].
    waits: AtomicU64,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, LogStatus> {
        // A poisoned lock only means a panic while holding it; the status is
        // plain counters, still usable.
        self.status.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A cheap, clonable handle that queues records for the writer thread.
#[derive(Clone)]
pub struct LogSender {
    tx: SyncSender<Command>,
    shared: Arc<Shared>,
}

impl LogSender {
    /// A snapshot of the writer's state (as [`LogWriter::status`]).
    pub fn status(&self) -> LogStatus {
        let mut status = self.shared.lock().clone();
        status.queue_depth = self.shared.queued.load(Ordering::Relaxed);
        status.waits = self.shared.waits.load(Ordering::Relaxed);
        status
    }

    /// Queues `rec`, blocking while the queue is full (counted in
    /// [`LogStatus::waits`]).
    /// Fails with [`LogError::Closed`] if the writer thread has stopped.
    pub fn send(&self, rec: LogRecord) -> Result<(), LogError> {
        self.shared.queued.fetch_add(1, Ordering::Relaxed);
        let closed = || {
            self.shared.queued.fetch_sub(1, Ordering::Relaxed);
            LogError::Closed
        };
        match self.tx.try_send(Command::Record(rec)) {
            Ok(()) => Ok(()),
            Err(mpsc::TrySendError::Full(cmd)) => {
                self.shared.waits.fetch_add(1, Ordering::Relaxed);
                self.tx.send(cmd).map_err(|_| closed())
            }
            Err(mpsc::TrySendError::Disconnected(_)) => Err(closed()),
        }
    }

    /// Queues `rec` without blocking; returns it in the error if the queue is
    /// full or the thread has stopped.
    pub fn try_send(&self, rec: LogRecord) -> Result<(), TrySendError> {
        self.shared.queued.fetch_add(1, Ordering::Relaxed);
        self.tx.try_send(Command::Record(rec)).map_err(|e| {
            self.shared.queued.fetch_sub(1, Ordering::Relaxed);
            match e {
                mpsc::TrySendError::Full(Command::Record(rec)) => TrySendError::Full(rec),
                mpsc::TrySendError::Disconnected(Command::Record(rec)) => TrySendError::Closed(rec),
                // Only records are sent above; these arms cannot be reached.
                mpsc::TrySendError::Full(_) | mpsc::TrySendError::Disconnected(_) => {
                    unreachable!("try_send only sends Command::Record")
                }
            }
        })
    }
}

/// The MCAP log: a writer thread, its queue and its status.
///
/// [`LogWriter::close`] (or dropping it) drains the queue, finishes the
/// current file and joins the thread, even while [`LogSender`] clones are
/// alive; their later sends fail with [`LogError::Closed`].
pub struct LogWriter {
    sender: LogSender,
    handle: Option<JoinHandle<Result<Vec<PathBuf>, LogError>>>,
}

impl LogWriter {
    /// Creates `opts.dir` if missing, runs [`recover_dir`] on it (so files a
    /// crash left unfinished become readable), opens the first file and
    /// starts the writer thread. Returns the recovery reports.
    ///
    /// Fails if the directory cannot be created or read, recovery cannot
    /// write, or the first file cannot be opened.
    pub fn start(opts: LogOptions) -> Result<(LogWriter, Vec<RecoveryReport>), LogError> {
        fs::create_dir_all(&opts.dir)
            .map_err(|e| LogError::io("cannot create log directory", &opts.dir, e))?;
        let shared = Arc::new(Shared {
            status: Mutex::new(LogStatus::default()),
            queued: AtomicUsize::new(0),
            waits: AtomicU64::new(0),
        });
        let (tx, rx) = mpsc::sync_channel(opts.queue_capacity.max(1));
        let mut state = State::new(opts.clone(), Arc::clone(&shared));
        // A full disk must not stop the fitter from starting: a failed
        // recovery, or a first file that cannot be written, is recorded in
        // the status and tried again (recovery first) when space returns.
        let reports = match recover_dir(&opts.dir) {
            Ok(r) => r,
            Err(err) => {
                tracing::warn!(error = %err, "recovering unfinished MCAP files failed; will retry");
                state.pending_recovery = true;
                let mut s = shared.status.lock().unwrap_or_else(|e| e.into_inner());
                s.last_error = Some(err.to_string());
                s.error_count += 1;
                Vec::new()
            }
        };
        if !state.pending_recovery {
            if let Err(err) = state.open_file() {
                tracing::warn!(error = %err, "cannot open the first MCAP file; will retry");
                let mut s = shared.status.lock().unwrap_or_else(|e| e.into_inner());
                s.last_error = Some(err.to_string());
                s.error_count += 1;
            }
        }
        let handle = std::thread::Builder::new()
            .name("afmfit-mcap-log".to_owned())
            .spawn(move || state.run(rx))
            .map_err(LogError::Spawn)?;
        Ok((
            LogWriter {
                sender: LogSender { tx, shared },
                handle: Some(handle),
            },
            reports,
        ))
    }

    /// Queues `rec`, blocking while the queue is full (call it from a normal
    /// thread, never from a zenoh callback).
    /// Fails with [`LogError::Closed`] if the writer thread has stopped.
    pub fn send(&self, rec: LogRecord) -> Result<(), LogError> {
        self.sender.send(rec)
    }

    /// Queues `rec` without blocking; returns it in the error if the queue is
    /// full or the thread has stopped.
    pub fn try_send(&self, rec: LogRecord) -> Result<(), TrySendError> {
        self.sender.try_send(rec)
    }

    /// A clonable sender for other threads.
    pub fn sender(&self) -> LogSender {
        self.sender.clone()
    }

    /// Waits until everything queued before this call is written and flushed
    /// to the OS (errors go to [`LogStatus`], as always).
    pub fn flush(&self) -> Result<(), LogError> {
        let (reply_tx, reply_rx) = mpsc::sync_channel(1);
        self.sender
            .tx
            .send(Command::Flush(reply_tx))
            .map_err(|_| LogError::Closed)?;
        reply_rx.recv().map_err(|_| LogError::Closed)
    }

    /// A snapshot of the writer's state.
    pub fn status(&self) -> LogStatus {
        self.sender.status()
    }

    /// Drains the queue, finishes the current file (summary, footer, end
    /// magic, fsync) and joins the thread. Returns every file finished,
    /// oldest first. Fails if the last file could not be finished (it is then
    /// left unfinished for recovery) or the thread panicked.
    pub fn close(mut self) -> Result<Vec<PathBuf>, LogError> {
        self.stop()
    }

    fn stop(&mut self) -> Result<Vec<PathBuf>, LogError> {
        let Some(handle) = self.handle.take() else {
            return Err(LogError::Closed);
        };
        // A send error means the thread is already gone; join tells why.
        let _ = self.sender.tx.send(Command::Close);
        handle.join().unwrap_or(Err(LogError::Panicked))
    }
}

impl Drop for LogWriter {
    /// Same as [`LogWriter::close`], with the error logged.
    fn drop(&mut self) {
        if self.handle.is_some() {
            if let Err(err) = self.stop() {
                tracing::error!(error = %err, "MCAP log did not close cleanly");
            }
        }
    }
}
