//! The writer thread's state and main loop: records in, files opened,
//! flushed, rotated, finished or abandoned.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use mcap::records::{MessageHeader, Metadata};
use mcap::WriteOptions;

use super::super::{LogError, LogRecord, SchemaSpec};
use super::channels::{channel_id, register, ChannelKey, ChannelSlot};
use super::counting_file::CountingFile;
use super::naming::create_unique_file;
use super::sync::{sync_and_record, SyncJob, Syncer};
use super::{Command, LogCompression, LogOptions, Shared};

/// How often the thread tries to open a new file after an error.
const RETRY_INTERVAL: Duration = Duration::from_secs(1);
/// Buffer between the MCAP writer and the file, bytes.
const FILE_BUFFER_BYTES: usize = 64 * 1024;
/// Commands handled per batch at most: after a blocking receive the thread
/// takes up to this many, counting the first, of those already queued
/// (without waiting for more), writes them, then updates the status and
/// checks the flush interval once. Bounds how long the status lags behind
/// under a steady load; the queue's bound is unchanged (records).
pub(super) const MAX_BATCH: usize = 256;

/// The file being written.
pub(super) struct OpenFile {
    pub(super) path: PathBuf,
    pub(super) writer: mcap::Writer<CountingFile>,
    /// Bytes handed to the file (shared with its [`CountingFile`]).
    pub(super) bytes: Arc<AtomicU64>,
    pub(super) opened_at: Instant,
    /// Channel ids by topic (a topic can have several encodings/schemas).
    pub(super) channels: HashMap<String, Vec<ChannelSlot>>,
    /// Messages written into this file.
    pub(super) messages: u64,
    /// Messages written since the last successful flush.
    pub(super) unflushed: u64,
    /// Anything written since the last flush (messages or metadata).
    pub(super) dirty: bool,
    pub(super) last_flush: Instant,
}

/// The writer thread's state.
pub(super) struct State {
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
    /// Messages written since [`State::commit_status`] last added them to
    /// the status (the status is updated once per batch).
    pending_written: u64,
    /// Recovery of the directory's unfinished files failed at start (e.g.
    /// the disk was full): tried again before the next file is opened.
    pub(super) pending_recovery: bool,
}

impl State {
    pub(super) fn new(opts: LogOptions, shared: Arc<Shared>) -> Self {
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
            pending_written: 0,
            pending_recovery: false,
        }
    }

    /// The thread's main loop; returns the finished files.
    pub(super) fn run(mut self, rx: Receiver<Command>) -> Result<Vec<PathBuf>, LogError> {
        loop {
            let timeout = self.next_timeout(Instant::now());
            match rx.recv_timeout(timeout) {
                Ok(first) => {
                    if self.batch(first, &rx) {
                        break;
                    }
                }
                Err(RecvTimeoutError::Timeout) => self.tick(),
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        // Drain what was queued before the close, but do not wait for more.
        let now = Instant::now();
        while let Ok(cmd) = rx.try_recv() {
            match cmd {
                Command::Record(rec) => {
                    self.shared.queued.fetch_sub(1, Ordering::Relaxed);
                    self.handle_record(rec, now);
                }
                Command::Flush(reply) => {
                    let _ = reply.send(());
                }
                Command::Close => {}
            }
        }
        self.commit_status();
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

    /// Handles `first` and up to [`MAX_BATCH`] − 1 more commands already
    /// queued, in order; then updates the status and flushes if the
    /// interval has passed. Returns true at a [`Command::Close`] (the
    /// commands after it are left to the caller's drain).
    fn batch(&mut self, first: Command, rx: &Receiver<Command>) -> bool {
        // One clock reading for the batch's age checks and retries.
        let now = Instant::now();
        if let Some(f) = &self.file {
            if now.duration_since(f.opened_at) >= self.opts.max_file_age {
                let _ = self.finish_file(false);
            }
        }
        let mut next = Some(first);
        let mut taken = 0;
        let mut closed = false;
        while let Some(cmd) = next.take() {
            taken += 1;
            match cmd {
                Command::Record(rec) => {
                    self.shared.queued.fetch_sub(1, Ordering::Relaxed);
                    self.handle_record(rec, now);
                }
                Command::Flush(reply) => {
                    self.flush_now();
                    // The caller may have given up waiting; nothing to do then.
                    let _ = reply.send(());
                }
                Command::Close => {
                    closed = true;
                    break;
                }
            }
            if taken < MAX_BATCH {
                next = rx.try_recv().ok();
            }
        }
        self.commit_status();
        if let Some(f) = &self.file {
            if f.dirty && f.last_flush.elapsed() >= self.opts.flush_interval {
                self.flush_now();
            }
        }
        closed
    }

    /// Adds the messages written since the last call to the status, with
    /// the current file's size. Called once per batch, and before anything
    /// that reads or corrects the status's counts (a flush, finishing or
    /// abandoning a file).
    fn commit_status(&mut self) {
        let bytes = self.file.as_ref().map(|f| f.bytes.load(Ordering::Relaxed));
        let mut s = self.shared.lock();
        s.messages_written += std::mem::take(&mut self.pending_written);
        if let Some(bytes) = bytes {
            s.current_file_bytes = bytes;
            s.bytes_written = self.closed_bytes + bytes;
        }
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

    /// Writes one record; `now` is the batch's clock reading.
    fn handle_record(&mut self, rec: LogRecord, now: Instant) {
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
                self.write_message(&topic, &message_encoding, schema, header, &data, now);
            }
            LogRecord::Metadata { name, entries } => self.write_metadata(name, entries, now),
        }
    }

    fn write_message(
        &mut self,
        topic: &str,
        message_encoding: &str,
        schema: Option<Arc<SchemaSpec>>,
        mut header: MessageHeader,
        data: &[u8],
        now: Instant,
    ) {
        // The file's age was checked at the start of the batch.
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
        self.pending_written += 1;
        // The size is checked after each message; the flush interval once
        // per batch.
        if f.bytes.load(Ordering::Relaxed) >= self.opts.max_file_bytes {
            let _ = self.finish_file(false);
        }
    }

    fn write_metadata(&mut self, name: String, entries: BTreeMap<String, String>, now: Instant) {
        self.metadata.insert(name.clone(), entries.clone());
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
        if self.pending_recovery {
            // No file of this writer is open here, so every unfinished file
            // in the directory is one a crash left.
            match super::super::recover::recover_dir(&self.opts.dir) {
                Ok(_) => self.pending_recovery = false,
                Err(err) => {
                    self.record_error(&err);
                    self.retry_at = Some(now + RETRY_INTERVAL);
                    return false;
                }
            }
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
    pub(super) fn open_file(&mut self) -> Result<(), LogError> {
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
        let sink = CountingFile::new(file, FILE_BUFFER_BYTES, Arc::clone(&bytes));
        let mcap_err = |err| LogError::mcap("cannot write MCAP data to", path, err);
        let compression = self.opts.compression;
        let level = match compression {
            // The mcap crate takes the level as u32 and hands it to zstd as
            // `level as i32`: the round trip keeps negative levels.
            LogCompression::Zstd => self.opts.compression_level as u32,
            // lz4's default (fast, not HC); no level without compression.
            LogCompression::Lz4 | LogCompression::None => 0,
        };
        let mut writer = WriteOptions::new()
            .compression(compression.mcap())
            .chunk_size(Some(self.opts.chunk_size.max(1)))
            .compression_level(level)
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
            register(&mut open, key).map_err(mcap_err)?;
        }
        Ok(open)
    }

    /// Flushes the open file and checks that it still exists.
    fn flush_now(&mut self) {
        self.commit_status();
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
        self.commit_status();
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
                // A file that could not be finished and holds nothing (a
                // full disk from its start) is not left behind.
                if empty_on_disk(&job.path) {
                    let _ = fs::remove_file(&job.path);
                }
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
        self.commit_status();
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
            if f.messages == 0 || empty_on_disk(&f.path) {
                // Nothing of value (metadata is repeated in every file; a
                // file still empty on disk holds none of the messages
                // counted into it): do not leave one junk file per retry
                // while the disk is full.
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

/// True when `path` exists and is zero bytes long.
fn empty_on_disk(path: &std::path::Path) -> bool {
    fs::metadata(path).is_ok_and(|m| m.len() == 0)
}
