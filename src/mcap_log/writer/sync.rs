//! The fsync of finished files: on the sync thread for rotated files, on
//! the writer thread for the last one.

use std::fs::File;
use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;

use super::super::LogError;
use super::Shared;

/// A finished file waiting for its fsync.
pub(super) struct SyncJob {
    pub(super) path: PathBuf,
    pub(super) messages: u64,
    pub(super) bytes: u64,
    /// Messages of its last chunk (lost if the file fails now).
    pub(super) unflushed: u64,
}

impl SyncJob {
    /// Books the file as finished, or as failed with its last chunk's
    /// messages dropped.
    pub(super) fn record(self, shared: &Shared, result: Result<(), &LogError>) {
        let mut s = shared.lock();
        match result {
            Ok(()) => {
                tracing::info!(file = %self.path.display(), messages = self.messages, bytes = self.bytes, "MCAP log file finished");
                s.files_finished.push(self.path);
            }
            Err(_) => {
                // (A failed file that held nothing was removed: not listed.)
                if self.path.exists() {
                    s.files_failed.push(self.path);
                }
                s.messages_written -= self.unflushed.min(s.messages_written);
                s.messages_dropped += self.unflushed;
            }
        }
    }
}

pub(super) fn sync_and_record(shared: &Shared, job: SyncJob, file: File) -> Result<(), LogError> {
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
pub(super) struct Syncer {
    tx: Option<mpsc::Sender<(SyncJob, File)>>,
    handle: Option<JoinHandle<()>>,
    shared: Arc<Shared>,
}

impl Syncer {
    pub(super) fn new(shared: Arc<Shared>) -> Self {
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
    pub(super) fn send(&mut self, job: SyncJob, file: File) {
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
    pub(super) fn join(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
