//! The log writer: owns the one thread that writes MCAP files, the bounded
//! queue that feeds it, file naming, rotation, flushing and the handling of
//! write errors.
//!
//! # Threads and queue
//!
//! All writes go through one thread ("afmfit-mcap-log") so that the MCAP
//! writer (blocking file I/O and zstd compression) never runs on a zenoh or
//! tokio thread and records keep their order. Producers hold a
//! [`LogSender`] on a [`std::sync::mpsc::sync_channel`] of
//! [`LogOptions::queue_capacity`] records: the bound is what keeps memory
//! bounded when the disk is slower than the input. [`LogSender::send`]
//! blocks while the queue is full; [`LogSender::try_send`] returns the record
//! instead, so the caller can count an overload.
//!
//! # Flushing
//!
//! The thread calls `mcap::Writer::flush` (closes the open chunk, flushes the
//! buffers to the OS) at least every [`LogOptions::flush_interval`]: after a
//! message when the interval has passed, and on a timer (`recv_timeout`)
//! when no record arrives. A killed process therefore loses at most the
//! records of the last interval; [`super::recover_dir`] restores the rest.
//!
//! # Rotation
//!
//! A file is finished and the next one started when it reaches
//! [`LogOptions::max_file_bytes`] bytes (bytes handed to the file, checked
//! after each message; the open chunk counts once it is closed) or is older
//! than [`LogOptions::max_file_age`] (checked per message and on the timer,
//! the timer only rotating files that hold messages). A rotated file's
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

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};

use super::recover::{recover_dir, RecoveryReport};
use super::{LogError, LogRecord, SchemaSpec};

/// How often the thread tries to open a new file after an error.
const RETRY_INTERVAL: Duration = Duration::from_secs(1);
/// Buffer between the MCAP writer and the file, bytes.
const FILE_BUFFER_BYTES: usize = 64 * 1024;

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
    /// Target chunk size, bytes uncompressed (zstd-compressed chunks).
    /// Default 1 MiB.
    pub chunk_size: u64,
    /// Library string in the MCAP header, e.g. `"afmfit 0.1.0"`.
    /// Default `"afmfit"`.
    pub library: String,
    /// zstd level of the chunks; negative levels are zstd's fast levels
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
        status
    }

    /// Queues `rec`, blocking while the queue is full.
    /// Fails with [`LogError::Closed`] if the writer thread has stopped.
    pub fn send(&self, rec: LogRecord) -> Result<(), LogError> {
        self.shared.queued.fetch_add(1, Ordering::Relaxed);
        self.tx.send(Command::Record(rec)).map_err(|_| {
            self.shared.queued.fetch_sub(1, Ordering::Relaxed);
            LogError::Closed
        })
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
        let reports = recover_dir(&opts.dir)?;

        let shared = Arc::new(Shared {
            status: Mutex::new(LogStatus::default()),
            queued: AtomicUsize::new(0),
        });
        let (tx, rx) = mpsc::sync_channel(opts.queue_capacity.max(1));
        let mut state = State::new(opts, Arc::clone(&shared));
        state.open_file()?;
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

/// A channel as the producer names it: topic, message encoding, schema.
#[derive(Clone)]
struct ChannelKey {
    topic: String,
    message_encoding: String,
    schema: Option<Arc<SchemaSpec>>,
}

fn same_schema(a: &Option<Arc<SchemaSpec>>, b: &Option<Arc<SchemaSpec>>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => Arc::ptr_eq(a, b) || **a == **b,
        _ => false,
    }
}

/// One channel of the open file.
struct ChannelSlot {
    message_encoding: String,
    schema: Option<Arc<SchemaSpec>>,
    id: u16,
}

/// The file being written.
struct OpenFile {
    path: PathBuf,
    writer: mcap::Writer<CountingFile>,
    /// Bytes handed to the file (shared with its [`CountingFile`]).
    bytes: Arc<AtomicU64>,
    opened_at: Instant,
    /// Channel ids by topic (a topic can have several encodings/schemas).
    channels: HashMap<String, Vec<ChannelSlot>>,
    /// Messages written into this file.
    messages: u64,
    /// Messages written since the last successful flush.
    unflushed: u64,
    /// Anything written since the last flush (messages or metadata).
    dirty: bool,
    last_flush: Instant,
}

/// The writer thread's state.
struct State {
    opts: LogOptions,
    shared: Arc<Shared>,
    file: Option<OpenFile>,
    /// Next `nnnn` in file names.
    next_index: u64,
    /// All channels seen, in first-seen order (re-created in every file).
    known_channels: Vec<ChannelKey>,
    /// Latest metadata record of every name (repeated in every file).
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// After an error: no new file before this instant.
    retry_at: Option<Instant>,
    /// Whether the current streak of errors has been logged at WARN.
    failing: bool,
    /// Bytes of finished or abandoned files.
    closed_bytes: u64,
    /// Syncs rotated files off this thread.
    syncer: Syncer,
}

impl State {
    fn new(opts: LogOptions, shared: Arc<Shared>) -> Self {
        State {
            syncer: Syncer::new(Arc::clone(&shared)),
            opts,
            shared,
            file: None,
            next_index: 0,
            known_channels: Vec::new(),
            metadata: BTreeMap::new(),
            retry_at: None,
            failing: false,
            closed_bytes: 0,
        }
    }

    /// The thread's main loop; returns the finished files.
    fn run(mut self, rx: Receiver<Command>) -> Result<Vec<PathBuf>, LogError> {
        loop {
            let timeout = self.next_timeout(Instant::now());
            match rx.recv_timeout(timeout) {
                Ok(Command::Record(rec)) => {
                    self.shared.queued.fetch_sub(1, Ordering::Relaxed);
                    self.handle_record(rec);
                }
                Ok(Command::Flush(reply)) => {
                    self.flush_now();
                    // The caller may have given up waiting; nothing to do then.
                    let _ = reply.send(());
                }
                Ok(Command::Close) => break,
                Err(RecvTimeoutError::Timeout) => self.tick(),
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        // Drain what was queued before the close, but do not wait for more.
        while let Ok(cmd) = rx.try_recv() {
            match cmd {
                Command::Record(rec) => {
                    self.shared.queued.fetch_sub(1, Ordering::Relaxed);
                    self.handle_record(rec);
                }
                Command::Flush(reply) => {
                    let _ = reply.send(());
                }
                Command::Close => {}
            }
        }
        // Earlier files first, so `files_finished` stays in file order.
        self.syncer.join();
        let last = self.finish_file(true);
        let status = self.shared.lock();
        tracing::info!(
            files = status.files_finished.len(),
            messages_written = status.messages_written,
            messages_dropped = status.messages_dropped,
            errors = status.error_count,
            "MCAP log closed"
        );
        last.map(|()| status.files_finished.clone())
    }

    /// How long to wait for the next record before [`State::tick`].
    fn next_timeout(&self, now: Instant) -> Duration {
        let interval = self.opts.flush_interval.max(Duration::from_millis(1));
        // Wake at least hourly, so a huge interval cannot overflow Instant.
        let mut deadline = now + interval.min(Duration::from_secs(3600));
        let mut earlier = |t: Option<Instant>| {
            if let Some(t) = t {
                deadline = deadline.min(t);
            }
        };
        if let Some(f) = &self.file {
            if f.dirty {
                earlier(f.last_flush.checked_add(interval));
            }
            if f.messages > 0 {
                earlier(f.opened_at.checked_add(self.opts.max_file_age));
            }
        }
        earlier(self.retry_at);
        deadline
            .saturating_duration_since(now)
            .max(Duration::from_millis(1))
    }

    /// Timer work when no record arrived: flush, check the file, rotate by
    /// age, retry after an error.
    fn tick(&mut self) {
        let now = Instant::now();
        if let Some(f) = &self.file {
            if f.messages > 0 && now.duration_since(f.opened_at) >= self.opts.max_file_age {
                // The error, if any, is recorded in the status.
                let _ = self.finish_file(false);
                return;
            }
            if now.duration_since(f.last_flush) >= self.opts.flush_interval {
                self.flush_now();
            }
        } else if self.retry_at.is_some_and(|t| now >= t) {
            self.ensure_file(now);
        }
    }

    fn handle_record(&mut self, rec: LogRecord) {
        match rec {
            LogRecord::Message {
                topic,
                message_encoding,
                schema,
                log_time_ns,
                publish_time_ns,
                sequence,
                data,
            } => {
                let header = MessageHeader {
                    channel_id: 0,
                    sequence,
                    log_time: log_time_ns,
                    publish_time: publish_time_ns,
                };
                self.write_message(&topic, &message_encoding, schema, header, &data);
            }
            LogRecord::Metadata { name, entries } => self.write_metadata(name, entries),
        }
    }

    fn write_message(
        &mut self,
        topic: &str,
        message_encoding: &str,
        schema: Option<Arc<SchemaSpec>>,
        mut header: MessageHeader,
        data: &[u8],
    ) {
        let now = Instant::now();
        if let Some(f) = &self.file {
            if now.duration_since(f.opened_at) >= self.opts.max_file_age {
                let _ = self.finish_file(false);
            }
        }
        if !self.ensure_file(now) {
            self.shared.lock().messages_dropped += 1;
            return;
        }
        let Some(f) = self.file.as_mut() else {
            // ensure_file returned true, so a file is open.
            return;
        };
        let id = match channel_id(f, &mut self.known_channels, topic, message_encoding, schema) {
            Ok(id) => id,
            Err(err) => {
                let path = f.path.clone();
                self.fail_file(
                    LogError::mcap("cannot add a channel to", path, err),
                    1,
                    false,
                );
                return;
            }
        };
        header.channel_id = id;
        if let Err(err) = f.writer.write_to_known_channel(&header, data) {
            let path = f.path.clone();
            self.fail_file(
                LogError::mcap("cannot write a message to", path, err),
                1,
                false,
            );
            return;
        }
        f.messages += 1;
        f.unflushed += 1;
        f.dirty = true;
        let bytes = f.bytes.load(Ordering::Relaxed);
        let flush_due = now.duration_since(f.last_flush) >= self.opts.flush_interval;
        {
            let mut s = self.shared.lock();
            s.messages_written += 1;
            s.current_file_bytes = bytes;
            s.bytes_written = self.closed_bytes + bytes;
        }
        if bytes >= self.opts.max_file_bytes {
            let _ = self.finish_file(false);
        } else if flush_due {
            self.flush_now();
        }
    }

    fn write_metadata(&mut self, name: String, entries: BTreeMap<String, String>) {
        self.metadata.insert(name.clone(), entries.clone());
        let now = Instant::now();
        if self.file.is_none() {
            // A newly opened file gets every metadata record, this one included.
            self.ensure_file(now);
            return;
        }
        let Some(f) = self.file.as_mut() else { return };
        let record = Metadata {
            name,
            metadata: entries,
        };
        match f.writer.write_metadata(&record) {
            Ok(()) => f.dirty = true,
            Err(err) => {
                let path = f.path.clone();
                self.fail_file(
                    LogError::mcap("cannot write metadata to", path, err),
                    0,
                    false,
                );
            }
        }
    }

    /// Makes sure a file is open, opening one unless an error happened less
    /// than [`RETRY_INTERVAL`] ago. Returns whether a file is open.
    fn ensure_file(&mut self, now: Instant) -> bool {
        if self.file.is_some() {
            return true;
        }
        if self.retry_at.is_some_and(|t| now < t) {
            return false;
        }
        match self.open_file() {
            Ok(()) => {
                if self.failing {
                    if let Some(f) = &self.file {
                        tracing::info!(file = %f.path.display(), "MCAP log resumed");
                    }
                }
                self.failing = false;
                self.retry_at = None;
                true
            }
            Err(err) => {
                self.record_error(&err);
                self.retry_at = Some(now + RETRY_INTERVAL);
                false
            }
        }
    }

    /// Opens a new file and writes metadata, schemas and channels into it.
    fn open_file(&mut self) -> Result<(), LogError> {
        let (path, file) = create_unique_file(
            &self.opts.dir,
            &self.opts.file_prefix,
            &mut self.next_index,
            SystemTime::now(),
        )?;
        match self.init_file(&path, file) {
            Ok(open) => {
                tracing::info!(file = %path.display(), "MCAP log file opened");
                self.shared.lock().current_file = Some(path);
                self.file = Some(open);
                Ok(())
            }
            Err(err) => {
                // The file holds nothing of value yet; do not leave it for
                // recovery. If removing fails too, recovery will handle it.
                let _ = fs::remove_file(&path);
                Err(err)
            }
        }
    }

    fn init_file(&mut self, path: &Path, file: File) -> Result<OpenFile, LogError> {
        let bytes = Arc::new(AtomicU64::new(0));
        let sink = CountingFile {
            inner: BufWriter::with_capacity(FILE_BUFFER_BYTES, file),
            pos: 0,
            len: 0,
            shared_len: Arc::clone(&bytes),
        };
        let mcap_err = |err| LogError::mcap("cannot write MCAP data to", path, err);
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(self.opts.chunk_size.max(1)))
            // The mcap crate takes the level as u32 and hands it to zstd as
            // `level as i32`: the round trip keeps negative levels.
            .compression_level(self.opts.compression_level as u32)
            .profile("")
            .library(self.opts.library.clone())
            // Compress on this thread only: one writer thread by design, and
            // the cores belong to the fits.
            .compression_threads(0)
            .create(sink)
            .map_err(mcap_err)?;
        for (name, entries) in &self.metadata {
            writer
                .write_metadata(&Metadata {
                    name: name.clone(),
                    metadata: entries.clone(),
                })
                .map_err(mcap_err)?;
        }
        let mut open = OpenFile {
            path: path.to_owned(),
            writer,
            bytes,
            opened_at: Instant::now(),
            channels: HashMap::new(),
            messages: 0,
            unflushed: 0,
            dirty: true,
            last_flush: Instant::now(),
        };
        for key in &self.known_channels {
            let id = add_channel(&mut open.writer, key).map_err(mcap_err)?;
            open.channels
                .entry(key.topic.clone())
                .or_default()
                .push(ChannelSlot {
                    message_encoding: key.message_encoding.clone(),
                    schema: key.schema.clone(),
                    id,
                });
        }
        Ok(open)
    }

    /// Flushes the open file and checks that it still exists.
    fn flush_now(&mut self) {
        let Some(f) = self.file.as_mut() else { return };
        if let Err(err) = f.writer.flush() {
            let path = f.path.clone();
            self.fail_file(LogError::mcap("cannot flush", path, err), 0, false);
            return;
        }
        f.unflushed = 0;
        f.dirty = false;
        f.last_flush = Instant::now();
        let bytes = f.bytes.load(Ordering::Relaxed);
        {
            let mut s = self.shared.lock();
            s.current_file_bytes = bytes;
            s.bytes_written = self.closed_bytes + bytes;
        }
        match fs::symlink_metadata(&f.path) {
            Err(err) if err.kind() == io::ErrorKind::NotFound => {
                let path = f.path.clone();
                self.fail_file(
                    LogError::io("log file was removed while open:", path, err),
                    0,
                    true,
                );
            }
            // Another error (e.g. permissions) says nothing about the file.
            _ => {}
        }
    }

    /// Finishes the open file, if any (summary, footer, end magic, fsync).
    /// At rotation (`last` false) the fsync is handed to the [`Syncer`] and
    /// the file counts as finished once it is synced; the last file at a
    /// close is synced here, after every earlier one, so its error is the
    /// close's.
    fn finish_file(&mut self, last: bool) -> Result<(), LogError> {
        let Some(mut f) = self.file.take() else {
            return Ok(());
        };
        let written = f
            .writer
            .finish()
            .map_err(|err| LogError::mcap("cannot finish", &f.path, err))
            .and_then(|_summary| {
                // finish() wrote everything into the CountingFile; the
                // buffer goes to the OS here, to the disk at the sync.
                let sink = f.writer.into_inner();
                sink.inner
                    .into_inner()
                    .map_err(|e| LogError::io("cannot write", &f.path, e.into_error()))
            });
        let bytes = f.bytes.load(Ordering::Relaxed);
        self.closed_bytes += bytes;
        {
            let mut s = self.shared.lock();
            s.current_file = None;
            s.current_file_bytes = 0;
            s.bytes_written = self.closed_bytes;
        }
        let job = SyncJob {
            path: f.path,
            messages: f.messages,
            bytes,
            unflushed: f.unflushed,
        };
        let result = match written {
            Ok(file) if !last => {
                self.syncer.send(job, file);
                Ok(())
            }
            Ok(file) => sync_and_record(&self.shared, job, file),
            Err(err) => {
                job.record(&self.shared, Err(&err));
                Err(err)
            }
        };
        if let Err(err) = &result {
            self.record_error(err);
            self.retry_at = Some(Instant::now() + RETRY_INTERVAL);
        }
        result
    }

    /// Abandons the open file after `err`. The messages of the open chunk
    /// (or, if `whole_file_lost`, all messages of the file) move from the
    /// written to the dropped count, and `dropped_now` more are dropped.
    fn fail_file(&mut self, err: LogError, dropped_now: u64, whole_file_lost: bool) {
        self.record_error(&err);
        self.retry_at = Some(Instant::now() + RETRY_INTERVAL);
        let Some(f) = self.file.take() else { return };
        let bytes = f.bytes.load(Ordering::Relaxed);
        self.closed_bytes += bytes;
        let lost = if whole_file_lost {
            f.messages
        } else {
            f.unflushed
        };
        {
            let mut s = self.shared.lock();
            s.current_file = None;
            s.current_file_bytes = 0;
            s.bytes_written = self.closed_bytes;
            if f.messages == 0 {
                // Nothing of value (metadata is repeated in every file): do
                // not leave one junk file per retry while the disk is full.
                let _ = fs::remove_file(&f.path);
            } else {
                s.files_failed.push(f.path.clone());
            }
            s.messages_written -= lost.min(s.messages_written);
            s.messages_dropped += lost + dropped_now;
        }
        // Drop without finish(): the MCAP writer is in a failed state, and a
        // vanished file is not worth finishing. into_inner() avoids the
        // finish() that Drop would attempt.
        drop(f.writer.into_inner());
    }

    fn record_error(&mut self, err: &LogError) {
        if self.failing {
            tracing::debug!(error = %err, "MCAP log still failing");
        } else {
            tracing::warn!(error = %err, "MCAP log error; will retry with a new file");
            self.failing = true;
        }
        let mut s = self.shared.lock();
        s.last_error = Some(err.to_string());
        s.error_count += 1;
    }
}

/// A finished file waiting for its fsync.
struct SyncJob {
    path: PathBuf,
    messages: u64,
    bytes: u64,
    /// Messages of its last chunk (lost if the file fails now).
    unflushed: u64,
}

impl SyncJob {
    /// Books the file as finished, or as failed with its last chunk's
    /// messages dropped.
    fn record(self, shared: &Shared, result: Result<(), &LogError>) {
        let mut s = shared.lock();
        match result {
            Ok(()) => {
                tracing::info!(file = %self.path.display(), messages = self.messages, bytes = self.bytes, "MCAP log file finished");
                s.files_finished.push(self.path);
            }
            Err(_) => {
                s.files_failed.push(self.path);
                s.messages_written -= self.unflushed.min(s.messages_written);
                s.messages_dropped += self.unflushed;
            }
        }
    }
}

fn sync_and_record(shared: &Shared, job: SyncJob, file: File) -> Result<(), LogError> {
    let result = file
        .sync_all()
        .map_err(|e| LogError::io("cannot sync", &job.path, e));
    job.record(shared, result.as_ref().map(|_| ()));
    result
}

/// [`sync_and_record`] for a rotated file, its error recorded as the
/// writer records its own.
fn sync_rotated(shared: &Shared, job: SyncJob, file: File) {
    if let Err(err) = sync_and_record(shared, job, file) {
        tracing::warn!(error = %err, "MCAP log file could not be synced");
        let mut s = shared.lock();
        s.last_error = Some(err.to_string());
        s.error_count += 1;
    }
}

/// The fsync of rotated files, on its own thread ("afmfit-mcap-sync").
/// Syncing a 512 MiB file kept the writer away from its queue for up to
/// half a second; at 2,000 curves/s the queue filled, the intake waited on
/// it, and the burst that followed every rotation overflowed the fit queue
/// (fits shed). Files are synced in the order they were finished.
struct Syncer {
    tx: Option<mpsc::Sender<(SyncJob, File)>>,
    handle: Option<JoinHandle<()>>,
    shared: Arc<Shared>,
}

impl Syncer {
    fn new(shared: Arc<Shared>) -> Self {
        let (tx, rx) = mpsc::channel::<(SyncJob, File)>();
        let sh = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("afmfit-mcap-sync".to_owned())
            .spawn(move || {
                for (job, file) in rx {
                    sync_rotated(&sh, job, file);
                }
            })
            .ok();
        Syncer {
            tx: handle.is_some().then_some(tx),
            handle,
            shared,
        }
    }

    /// Queues `file` for its fsync (synced here when no thread could be
    /// started).
    fn send(&mut self, job: SyncJob, file: File) {
        let job = match &self.tx {
            Some(tx) => match tx.send((job, file)) {
                Ok(()) => return,
                Err(mpsc::SendError(back)) => back,
            },
            None => (job, file),
        };
        sync_rotated(&self.shared, job.0, job.1);
    }

    /// Waits until every queued file is synced.
    fn join(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The channel id for (topic, encoding, schema) in `f`, adding the channel
/// (to the file and to `known`) the first time.
fn channel_id(
    f: &mut OpenFile,
    known: &mut Vec<ChannelKey>,
    topic: &str,
    message_encoding: &str,
    schema: Option<Arc<SchemaSpec>>,
) -> Result<u16, mcap::McapError> {
    if let Some(slots) = f.channels.get(topic) {
        if let Some(slot) = slots
            .iter()
            .find(|s| s.message_encoding == message_encoding && same_schema(&s.schema, &schema))
        {
            return Ok(slot.id);
        }
    }
    let key = ChannelKey {
        topic: topic.to_owned(),
        message_encoding: message_encoding.to_owned(),
        schema,
    };
    let id = add_channel(&mut f.writer, &key)?;
    f.channels
        .entry(key.topic.clone())
        .or_default()
        .push(ChannelSlot {
            message_encoding: key.message_encoding.clone(),
            schema: key.schema.clone(),
            id,
        });
    known.push(key);
    Ok(id)
}

fn add_channel<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    key: &ChannelKey,
) -> Result<u16, mcap::McapError> {
    let schema_id = match &key.schema {
        Some(s) => w.add_schema(&s.name, &s.encoding, &s.data)?,
        None => 0,
    };
    w.add_channel(
        schema_id,
        &key.topic,
        &key.message_encoding,
        &BTreeMap::new(),
    )
}

/// Creates `<dir>/<prefix>-<stamp>-<nnnn>.mcap` with a fresh `nnnn`, never
/// replacing an existing file (nor reusing a name whose recovered or
/// unfinished variant exists).
fn create_unique_file(
    dir: &Path,
    prefix: &str,
    next_index: &mut u64,
    now: SystemTime,
) -> Result<(PathBuf, File), LogError> {
    let stamp = utc_stamp(now);
    loop {
        let index = *next_index;
        *next_index += 1;
        let stem = format!("{prefix}-{stamp}-{index:04}");
        let path = dir.join(format!("{stem}.mcap"));
        let taken = dir.join(format!("{stem}.recovered.mcap")).exists()
            || dir.join(format!("{stem}.mcap.unfinished")).exists();
        if taken {
            continue;
        }
        match OpenOptions::new().write(true).create_new(true).open(&path) {
            Ok(file) => return Ok((path, file)),
            Err(err) if err.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(err) => return Err(LogError::io("cannot create log file", path, err)),
        }
    }
}

/// `YYYYMMDDTHHMMSSZ` for `t` in UTC (times before 1970 print as 1970).
fn utc_stamp(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let days = secs / 86_400;
    let sod = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    )
}

/// ISO 8601 UTC time of `ns` nanoseconds since the Unix epoch, to the
/// millisecond: `2026-12-13T09:34:36.015Z`.
///
/// ```
/// assert_eq!(afmfit::mcap_log::utc_from_ns(1_797_154_476_015_000_000), "2026-12-13T09:34:36.015Z");
/// ```
pub fn utc_from_ns(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let ms = ns % 1_000_000_000 / 1_000_000;
    let (y, m, d) = civil_from_days(secs / 86_400);
    let sod = secs % 86_400;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    )
}

/// (year, month 1-12, day 1-31) of the day `days` after 1970-01-01, from
/// Howard Hinnant's `civil_from_days` (proleptic Gregorian calendar).
fn civil_from_days(days: u64) -> (u64, u64, u64) {
    let z = days + 719_468; // days since 0000-03-01
    let era = z / 146_097;
    let doe = z - era * 146_097; // [0, 146096]
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365; // [0, 399]
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // [0, 365], from March 1
    let mp = (5 * doy + 2) / 153; // [0, 11], March = 0
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + u64::from(m <= 2);
    (y, m, d)
}

/// The file under the MCAP writer: buffered, and counting its length.
struct CountingFile {
    inner: BufWriter<File>,
    /// Current position, bytes.
    pos: u64,
    /// Largest position reached = file length, bytes.
    len: u64,
    /// `len`, readable by the thread while the writer owns this.
    shared_len: Arc<AtomicU64>,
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::super::reader::{is_finished, read_messages, summarize};
    use super::super::recover::recover_file;
    use super::*;

    #[test]
    fn utc_stamps() {
        let at = |s: u64| utc_stamp(UNIX_EPOCH + Duration::from_secs(s));
        assert_eq!(at(0), "19700101T000000Z");
        assert_eq!(at(951_868_800), "20000301T000000Z");
        assert_eq!(at(946_598_400 + 86_399), "19991231T235959Z");
        assert_eq!(at(1_709_164_800 + 3661), "20240229T010101Z");
        assert_eq!(at(4_107_542_400), "21000301T000000Z");
    }

    fn json_schema() -> Arc<SchemaSpec> {
        Arc::new(SchemaSpec {
            name: "afmfit.Segment".into(),
            encoding: "jsonschema".into(),
            data:
                br#"{"type":"object","properties":{"i":{"type":"integer"},"x":{"type":"number"}}}"#
                    .to_vec(),
        })
    }

    /// Deterministic pseudo-random bytes (xorshift), incompressible.
    fn noise(seed: u64, n: usize) -> Vec<u8> {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 24) as u8
            })
            .collect()
    }

    /// Message `i` of a three-channel test stream.
    fn message(i: u32, schema: &Arc<SchemaSpec>) -> LogRecord {
        let t = 1_700_000_000_000_000_000 + u64::from(i) * 1_000_000;
        let (topic, enc, schema, data) = match i % 3 {
            0 => (
                "/afm/inst1/segment",
                "json",
                Some(Arc::clone(schema)),
                format!(r#"{{"i":{i},"x":{}}}"#, f64::from(i) * 0.1).into_bytes(),
            ),
            1 => (
                "/afm/inst1/segment_cbor",
                "cbor",
                None,
                noise(u64::from(i), 50 + (i as usize % 200)),
            ),
            _ => (
                "/afm/inst1/event",
                "json",
                None,
                format!(r#"{{"kind":"tick","i":{i}}}"#).into_bytes(),
            ),
        };
        LogRecord::Message {
            topic: topic.into(),
            message_encoding: enc.into(),
            schema,
            log_time_ns: t,
            publish_time_ns: t - 500,
            sequence: i,
            data,
        }
    }

    fn run_metadata() -> LogRecord {
        LogRecord::Metadata {
            name: "afmfit.run".into(),
            entries: BTreeMap::from([
                ("config".into(), r#"{"model":"kvm"}"#.into()),
                ("version".into(), "0.1.0".into()),
            ]),
        }
    }

    fn opts(dir: &Path) -> LogOptions {
        LogOptions {
            dir: dir.to_owned(),
            library: "afmfit-test 0.1.0".into(),
            ..LogOptions::default()
        }
    }

    fn data_of(rec: &LogRecord) -> &[u8] {
        match rec {
            LogRecord::Message { data, .. } => data,
            LogRecord::Metadata { .. } => &[],
        }
    }

    fn mcap_files(dir: &Path) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        v.sort();
        v
    }

    /// Test 1: three channels, 1000 messages, binary payloads, metadata.
    #[test]
    fn round_trip() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("logs");
        let (log, reports) = LogWriter::start(opts(&dir)).unwrap();
        assert!(reports.is_empty());
        let schema = json_schema();
        log.send(run_metadata()).unwrap();
        let sent: Vec<LogRecord> = (0..1000).map(|i| message(i, &schema)).collect();
        for rec in &sent {
            log.send(rec.clone()).unwrap();
        }
        let status = log.status();
        assert!(status.current_file.is_some());
        let files = log.close().unwrap();
        assert_eq!(files.len(), 1);
        assert_eq!(mcap_files(&dir), files);
        let name = files[0].file_name().unwrap().to_str().unwrap();
        assert!(
            name.starts_with("afmfit-") && name.ends_with("-0000.mcap"),
            "{name}"
        );
        assert_eq!(name.len(), "afmfit-YYYYMMDDTHHMMSSZ-0000.mcap".len());
        assert!(is_finished(&files[0]).unwrap());

        let (got, metadata, stopped) = read_messages(&files[0]).unwrap();
        assert_eq!(stopped, None);
        assert_eq!(metadata.len(), 1);
        let LogRecord::Metadata { name, entries } = run_metadata() else {
            unreachable!()
        };
        assert_eq!(metadata[0], (name, entries));
        assert_eq!(got.len(), sent.len());
        for (g, s) in got.iter().zip(&sent) {
            let LogRecord::Message {
                topic,
                message_encoding,
                schema,
                log_time_ns,
                publish_time_ns,
                sequence,
                data,
            } = s
            else {
                unreachable!()
            };
            assert_eq!(&g.topic, topic);
            assert_eq!(&g.message_encoding, message_encoding);
            assert_eq!(g.schema_name, schema.as_ref().map(|s| s.name.clone()));
            assert_eq!(g.log_time_ns, *log_time_ns);
            assert_eq!(g.publish_time_ns, *publish_time_ns);
            assert_eq!(g.sequence, *sequence);
            assert_eq!(&g.data, data, "payload of message {sequence}");
        }

        let sum = summarize(&files[0]).unwrap();
        assert!(sum.finished);
        assert_eq!(sum.stopped_early, None);
        assert_eq!(sum.message_count, 1000);
        assert_eq!(sum.metadata.len(), 1);
        assert_eq!(sum.channels.len(), 3);
        let t0 = 1_700_000_000_000_000_000u64;
        for (k, ch) in sum.channels.iter().enumerate() {
            let k = k as u64; // channels in first-seen order: i % 3 == k
            let n = (0..1000u64).filter(|i| i % 3 == k).count() as u64;
            assert_eq!(ch.count, n, "{}", ch.topic);
            assert_eq!(ch.first_log_time_ns, Some(t0 + k * 1_000_000));
            let last = (0..1000u64).filter(|i| i % 3 == k).max().unwrap();
            assert_eq!(ch.last_log_time_ns, Some(t0 + last * 1_000_000));
        }
        assert_eq!(
            sum.channels[0].schema_name.as_deref(),
            Some("afmfit.Segment")
        );
        assert_eq!(sum.channels[1].message_encoding, "cbor");
        assert_eq!(sum.channels[1].schema_name, None);
    }

    /// Checks the files of a rotation test: finished, metadata in each, every
    /// message in exactly one file, in order.
    fn check_rotated(files: &[PathBuf], sent: &[LogRecord]) {
        let mut all = Vec::new();
        for f in files {
            assert!(is_finished(f).unwrap(), "{} not finished", f.display());
            let (msgs, metadata, stopped) = read_messages(f).unwrap();
            assert_eq!(stopped, None);
            assert_eq!(metadata.len(), 1, "{}", f.display());
            assert_eq!(metadata[0].0, "afmfit.run");
            all.extend(msgs);
        }
        assert_eq!(all.len(), sent.len());
        for (g, s) in all.iter().zip(sent) {
            assert_eq!(g.data, data_of(s));
        }
    }

    /// A log in `dir` rotating at 20,000 bytes (4 KiB chunks), fed the run
    /// metadata and `n` messages; returns it and the messages.
    fn rotating_log(dir: &Path, n: u32) -> (LogWriter, Vec<LogRecord>) {
        let o = LogOptions {
            max_file_bytes: 20_000,
            chunk_size: 4096,
            ..opts(dir)
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        log.send(run_metadata()).unwrap();
        let sent: Vec<LogRecord> = (0..n).map(|i| message(i, &schema)).collect();
        for rec in &sent {
            log.send(rec.clone()).unwrap();
        }
        (log, sent)
    }

    /// Test 2a: rotation by size.
    #[test]
    fn rotation_by_size() {
        let tmp = tempfile::tempdir().unwrap();
        let (log, sent) = rotating_log(tmp.path(), 2000);
        let files = log.close().unwrap();
        assert!(files.len() >= 5, "only {} files", files.len());
        assert_eq!(mcap_files(tmp.path()), files);
        for f in &files {
            // The limit is checked after each message; a file overshoots by
            // at most one chunk plus the summary.
            assert!(fs::metadata(f).unwrap().len() < 20_000 + 4096 + 8192);
        }
        check_rotated(&files, &sent);
    }

    /// Rotated files are synced off the writer thread and then listed as
    /// finished while the writer runs on; they read back complete.
    #[test]
    fn rotated_files_are_finished_while_writing_goes_on() {
        let tmp = tempfile::tempdir().unwrap();
        let (log, sent) = rotating_log(tmp.path(), 500);
        log.flush().unwrap();
        let t0 = Instant::now();
        let finished = loop {
            let st = log.status();
            if st.files_finished.len() >= 2 || t0.elapsed() > Duration::from_secs(20) {
                break st.files_finished;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        assert!(finished.len() >= 2, "{finished:?}");
        for f in &finished {
            assert!(is_finished(f).unwrap(), "{}", f.display());
        }
        let files = log.close().unwrap();
        assert_eq!(&files[..finished.len()], &finished[..]);
        check_rotated(&files, &sent);
    }

    /// Test 2b: rotation by age.
    #[test]
    fn rotation_by_age() {
        let tmp = tempfile::tempdir().unwrap();
        let o = LogOptions {
            max_file_age: Duration::from_millis(200),
            flush_interval: Duration::from_millis(50),
            ..opts(tmp.path())
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        log.send(run_metadata()).unwrap();
        let sent: Vec<LogRecord> = (0..100).map(|i| message(i, &schema)).collect();
        for burst in sent.chunks(25) {
            for rec in burst {
                log.send(rec.clone()).unwrap();
            }
            std::thread::sleep(Duration::from_millis(300));
        }
        let status = log.status();
        let files = log.close().unwrap();
        assert!(files.len() >= 4, "only {} files", files.len());
        assert_eq!(status.error_count, 0);
        check_rotated(&files, &sent);
    }

    /// Test 3: after the flush interval, a copy of the open file (as a
    /// `kill -9` would leave it) recovers every message sent before.
    #[test]
    fn flush_bounds_crash_loss() {
        let tmp = tempfile::tempdir().unwrap();
        let o = LogOptions {
            flush_interval: Duration::from_millis(200),
            ..opts(&tmp.path().join("logs"))
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        log.send(run_metadata()).unwrap();
        let sent: Vec<LogRecord> = (0..300).map(|i| message(i, &schema)).collect();
        for rec in &sent {
            log.send(rec.clone()).unwrap();
        }
        std::thread::sleep(Duration::from_millis(700));
        let current = log.status().current_file.unwrap();
        let copy = tmp.path().join("killed.mcap");
        fs::copy(&current, &copy).unwrap();
        assert!(!is_finished(&copy).unwrap());
        // Leave the writer running until the test ends, like a killed process
        // would leave its file.
        let out = tmp.path().join("killed.recovered.mcap");
        let report = recover_file(&copy, &out).unwrap();
        assert_eq!(report.messages, 300);
        assert_eq!(report.metadata_records, 1);
        let (got, metadata, stopped) = read_messages(&out).unwrap();
        assert_eq!(stopped, None);
        assert_eq!(metadata.len(), 1);
        assert_eq!(got.len(), 300);
        for (g, s) in got.iter().zip(&sent) {
            assert_eq!(g.data, data_of(s));
        }
        assert_eq!(got[0].schema_name.as_deref(), Some("afmfit.Segment"));
        assert!(summarize(&out).unwrap().finished);
        drop(log);
    }

    /// A copy taken while a chunk is open (its header still a placeholder)
    /// recovers everything up to the last flush, as a prefix.
    #[test]
    fn open_chunk_is_lost_but_nothing_before() {
        let tmp = tempfile::tempdir().unwrap();
        let o = LogOptions {
            flush_interval: Duration::from_secs(3600),
            ..opts(&tmp.path().join("logs"))
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        let sent: Vec<LogRecord> = (0..3000).map(|i| message(i, &schema)).collect();
        for rec in &sent[..1000] {
            log.send(rec.clone()).unwrap();
        }
        log.flush().unwrap();
        for rec in &sent[1000..] {
            log.send(rec.clone()).unwrap();
        }
        // Wait until the thread has taken everything (not flushed).
        while log.status().queue_depth > 0 {
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(50));
        let copy = tmp.path().join("killed.mcap");
        fs::copy(log.status().current_file.unwrap(), &copy).unwrap();
        let out = tmp.path().join("out.mcap");
        let report = recover_file(&copy, &out).unwrap();
        assert!(report.stopped_because.is_some());
        let (got, _, stopped) = read_messages(&out).unwrap();
        assert_eq!(stopped, None);
        assert!(got.len() >= 1000, "{} < 1000", got.len());
        assert!(got.len() < 3000);
        for (g, s) in got.iter().zip(&sent) {
            assert_eq!(g.data, data_of(s));
        }
        drop(log);
    }

    /// Test 5: the log directory disappears mid-run; the writer records the
    /// error, does not panic, and resumes in a new file once the directory
    /// is back.
    #[test]
    fn survives_removed_directory() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("logs");
        let o = LogOptions {
            flush_interval: Duration::from_millis(50),
            ..opts(&dir)
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        log.send(run_metadata()).unwrap();
        for i in 0..10 {
            log.send(message(i, &schema)).unwrap();
        }
        log.flush().unwrap();
        let first = log.status().current_file.unwrap();
        fs::remove_dir_all(&dir).unwrap();
        for i in 10..20 {
            log.send(message(i, &schema)).unwrap();
        }
        std::thread::sleep(Duration::from_millis(200));
        let status = log.status();
        assert!(status.error_count >= 1, "{status:?}");
        assert!(
            status.last_error.as_deref().unwrap().contains("removed"),
            "{status:?}"
        );
        assert_eq!(status.current_file, None);
        assert_eq!(status.files_failed, vec![first.clone()]);
        assert_eq!(status.messages_written, 0);
        assert_eq!(status.messages_dropped, 20);
        // While the directory is missing: the timer retries (and fails),
        // records are dropped, no panic.
        let t0 = Instant::now();
        while log.status().error_count < 2 {
            assert!(t0.elapsed() < Duration::from_secs(10), "no retry");
            std::thread::sleep(Duration::from_millis(20));
        }
        for i in 20..30 {
            log.send(message(i, &schema)).unwrap();
        }
        log.flush().unwrap();
        let status = log.status();
        assert!(status.error_count >= 2, "{status:?}");
        assert!(status
            .last_error
            .as_deref()
            .unwrap()
            .contains("cannot create log file"));
        assert_eq!(status.messages_dropped, 30);

        fs::create_dir_all(&dir).unwrap();
        // The timer retries at most once a second and opens a new file.
        let t0 = Instant::now();
        while log.status().current_file.is_none() {
            assert!(t0.elapsed() < Duration::from_secs(10), "no new file");
            std::thread::sleep(Duration::from_millis(20));
        }
        let resumed: Vec<LogRecord> = (30..40).map(|i| message(i, &schema)).collect();
        for rec in &resumed {
            log.send(rec.clone()).unwrap();
        }
        log.flush().unwrap();
        let status = log.status();
        let second = status.current_file.clone().unwrap();
        assert_ne!(second, first);
        assert_eq!(status.messages_written, 10);
        let files = log.close().unwrap();
        assert_eq!(files, vec![second.clone()]);
        let (got, metadata, stopped) = read_messages(&second).unwrap();
        assert_eq!(stopped, None);
        assert_eq!(metadata.len(), 1, "metadata repeated in the new file");
        assert_eq!(got.len(), 10);
        for (g, s) in got.iter().zip(&resumed) {
            assert_eq!(g.data, data_of(s));
        }
    }

    #[test]
    fn try_send_returns_the_record_when_full_and_close_stops_senders() {
        let tmp = tempfile::tempdir().unwrap();
        let o = LogOptions {
            queue_capacity: 1,
            ..opts(tmp.path())
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        let sender = log.sender();
        let mut full = 0;
        for i in 0..2000 {
            match sender.try_send(message(i, &schema)) {
                Ok(()) => {}
                Err(e @ TrySendError::Full(_)) => {
                    assert_eq!(data_of(&e.into_record()), data_of(&message(i, &schema)));
                    full += 1;
                }
                Err(e) => panic!("{e}"),
            }
        }
        assert!(full > 0, "a queue of 1 should fill up");
        let files = log.close().unwrap();
        let (got, _, _) = read_messages(&files[0]).unwrap();
        assert_eq!(got.len(), 2000 - full);
        assert!(matches!(
            sender.try_send(message(0, &schema)),
            Err(TrySendError::Closed(_))
        ));
        assert!(matches!(
            sender.send(message(0, &schema)),
            Err(LogError::Closed)
        ));
    }

    #[test]
    fn extreme_options_do_not_panic() {
        let tmp = tempfile::tempdir().unwrap();
        let o = LogOptions {
            flush_interval: Duration::MAX,
            max_file_age: Duration::MAX,
            max_file_bytes: 0,
            queue_capacity: 0,
            chunk_size: 0,
            ..opts(tmp.path())
        };
        let (log, _) = LogWriter::start(o).unwrap();
        let schema = json_schema();
        let sent: Vec<LogRecord> = (0..5).map(|i| message(i, &schema)).collect();
        for rec in &sent {
            log.send(rec.clone()).unwrap();
        }
        let files = log.close().unwrap();
        // max_file_bytes 0: one file per message (the first also holds none).
        assert!(files.len() >= 5, "{files:?}");
        let all: Vec<_> = files
            .iter()
            .flat_map(|f| read_messages(f).unwrap().0)
            .collect();
        assert_eq!(all.len(), 5);
    }

    #[test]
    fn drop_finishes_the_file_and_names_do_not_collide() {
        let tmp = tempfile::tempdir().unwrap();
        for _ in 0..3 {
            let (log, _) = LogWriter::start(opts(tmp.path())).unwrap();
            log.send(message(0, &json_schema())).unwrap();
            drop(log);
        }
        let files = mcap_files(tmp.path());
        assert_eq!(files.len(), 3);
        for f in &files {
            assert!(is_finished(f).unwrap());
            assert_eq!(read_messages(f).unwrap().0.len(), 1);
        }
    }
}
