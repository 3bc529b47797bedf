//! The MCAP log: owns every file the daemon records (received segments, fit
//! results, fitted curves, events and run metadata), from the writer thread
//! through rotation and crash recovery to reading the files back.
//!
//! - [`writer`]: [`LogWriter`], one thread fed by a bounded queue, file
//!   rotation by size and age, periodic flushes, error handling;
//! - [`recover`]: [`recover_dir`] / [`recover_file`], which rewrite files left
//!   unfinished by a crash into finished ones;
//! - [`reader`]: [`read_messages`] and [`summarize`], for `afmfit log` and
//!   tests; both accept finished and unfinished files.
//!
//! # Design goals
//!
//! - **Raw segments byte for byte.** A [`LogRecord::Message`] is written with
//!   exactly the bytes and message encoding it was given; nothing is decoded
//!   or re-encoded on the way. Its payload is a [`Bytes`] (shared, reference
//!   counted): a producer that also needs the bytes (the daemon decodes a
//!   segment, publishes a result) keeps a clone of the handle, not a copy.
//! - **Bounded memory.** Producers talk to the writer through a
//!   [`std::sync::mpsc::sync_channel`] of `queue_capacity` records; a full
//!   queue blocks [`LogWriter::send`] or hands the record back from
//!   [`LogWriter::try_send`]. Besides the queue, the writer holds at most one
//!   open chunk (`chunk_size` bytes uncompressed).
//! - **A crash loses at most the last flush interval.** The writer closes the
//!   open chunk and flushes the file to the OS at least every
//!   `flush_interval`, while messages arrive and on a timer when idle. After a
//!   `kill -9`, [`recover_dir`] (run by [`LogWriter::start`]) turns the torn
//!   file into a finished one holding everything up to the last flush.
//!   (Flushing hands data to the OS; it survives a killed process, not a
//!   power cut: files are `fsync`ed only when they are finished.)
//! - **A clean stop finishes the file.** [`LogWriter::close`] and dropping
//!   the [`LogWriter`] drain the queue, then write the summary, footer and end
//!   magic, so other tools (Foxglove, Python `mcap`) can read the file with
//!   its indexes.
//!
//! # Files
//!
//! Files are named `<dir>/<prefix>-<YYYYMMDDTHHMMSSZ>-<nnnn>.mcap` (UTC time
//! the file was opened, `nnnn` a per-writer counter) and are never
//! overwritten. Each file's chunks are compressed as
//! [`LogOptions::compression`] says (zstd by default, or lz4, or none), carries every channel seen so
//! far and repeats the latest [`LogRecord::Metadata`] record of every name at
//! its start. Recovery writes `<stem>.recovered.mcap` and renames the torn
//! original to `<name>.mcap.unfinished`.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use std::collections::BTreeMap;
//! use afmfit::mcap_log::{LogOptions, LogRecord, LogWriter};
//!
//! let opts = LogOptions { dir: "logs".into(), library: "afmfit 0.1.0".into(), ..LogOptions::default() };
//! let (log, recovered) = LogWriter::start(opts)?;
//! log.send(LogRecord::Metadata { name: "run".into(), entries: BTreeMap::new() })?;
//! log.send(LogRecord::Message {
//!     topic: "/afm/inst1/event".into(),
//!     message_encoding: "json".into(),
//!     schema: None,
//!     log_time_ns: 1,
//!     publish_time_ns: 1,
//!     sequence: 0,
//!     data: br#"{"kind":"start"}"#.to_vec().into(),
//! })?;
//! println!("recovered {} files, wrote {:?}", recovered.len(), log.close()?);
//! # Ok(()) }
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;

pub mod reader;
pub mod recover;
pub mod writer;

/// The payload type of [`LogRecord::Message`] (the `bytes` crate's, as
/// zenoh takes it): `Vec<u8>` and `&'static [u8]` convert into it without a
/// copy.
pub use bytes::Bytes;
pub use reader::{
    for_each_item, is_finished, read_messages, summarize, ChannelSummary, LogSummary, LoggedItem,
    LoggedMessage, MetadataList,
};
pub use recover::{recover_dir, recover_file, RecoveryReport};
pub use writer::{
    utc_from_ns, LogCompression, LogOptions, LogSender, LogStatus, LogWriter, TrySendError,
    UnknownCompression,
};

/// A schema attached to a channel (e.g. name `"afmfit.Segment"`, encoding
/// `"jsonschema"`, data = the JSON Schema bytes).
///
/// Share one `Arc<SchemaSpec>` between all messages of a channel: the writer
/// compares schemas by pointer first and by content only if that fails.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SchemaSpec {
    /// Schema name, e.g. `"afmfit.Segment"`.
    pub name: String,
    /// Schema encoding from the MCAP registry, e.g. `"jsonschema"`.
    pub encoding: String,
    /// The schema itself, e.g. the JSON Schema document as UTF-8 bytes.
    pub data: Vec<u8>,
}

/// One record for the log.
#[derive(Clone, PartialEq, Eq)]
pub enum LogRecord {
    /// A message on `topic`, written byte for byte.
    Message {
        /// MCAP topic, with a leading `/` (e.g. `"/afm/inst1/segment"`).
        topic: String,
        /// Message encoding from the MCAP registry: `"json"` or `"cbor"`.
        message_encoding: String,
        /// Schema of the channel; `None` = schemaless (schema id 0).
        schema: Option<Arc<SchemaSpec>>,
        /// When the message was received/recorded, ns since the Unix epoch
        /// (Foxglove's default time axis).
        log_time_ns: u64,
        /// When the message was produced, ns since the Unix epoch.
        publish_time_ns: u64,
        /// Free-form sequence number (e.g. the sender's counter).
        sequence: u32,
        /// The payload, exactly as received (shared, not copied: see
        /// [`Bytes`]).
        data: Bytes,
    },
    /// A metadata record (e.g. name `"afmfit.run"` with config and versions).
    ///
    /// It is written into the current file and repeated at the start of every
    /// rotated file (the latest record of each name). Writing one closes the
    /// open chunk, so send them rarely.
    Metadata {
        /// Metadata record name.
        name: String,
        /// Key-value pairs.
        entries: BTreeMap<String, String>,
    },
}

impl fmt::Debug for LogRecord {
    /// Shows the payload length instead of the payload.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogRecord::Message {
                topic,
                message_encoding,
                schema,
                log_time_ns,
                publish_time_ns,
                sequence,
                data,
            } => f
                .debug_struct("Message")
                .field("topic", topic)
                .field("message_encoding", message_encoding)
                .field("schema", &schema.as_ref().map(|s| s.name.as_str()))
                .field("log_time_ns", log_time_ns)
                .field("publish_time_ns", publish_time_ns)
                .field("sequence", sequence)
                .field("data_len", &data.len())
                .finish(),
            LogRecord::Metadata { name, entries } => f
                .debug_struct("Metadata")
                .field("name", name)
                .field("entries", entries)
                .finish(),
        }
    }
}

/// Errors of the MCAP log boundary (writing, recovering, reading files).
///
/// Errors while the writer thread runs are not returned here but recorded in
/// [`LogStatus`]; see [`writer`] for what the thread does then.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// A file system operation on `path` failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done, e.g. "cannot create log file".
        action: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library refused or failed an operation on `path`. The
    /// message carries the OS error under an I/O failure ("No space left
    /// on device"), which the MCAP library's own message leaves out.
    #[error("{action} {path}: {}", mcap_detail(.source))]
    Mcap {
        /// What was being done, e.g. "cannot write MCAP header to".
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The MCAP error.
        #[source]
        source: mcap::McapError,
    },
    /// The file does not start with the MCAP magic (or is empty), so it is
    /// not an MCAP file.
    #[error("{path} is not an MCAP file: it does not start with the 8-byte MCAP magic (file length {file_len} bytes)")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Length of the file, bytes.
        file_len: u64,
    },
    /// The writer thread has stopped (closed, or it panicked), so the record
    /// cannot be queued.
    #[error("the MCAP log writer thread has stopped")]
    Closed,
    /// The writer thread could not be spawned.
    #[error("cannot spawn the MCAP log writer thread: {0}")]
    Spawn(#[source] std::io::Error),
    /// The writer thread panicked (a bug); the current file is left
    /// unfinished and will be recovered at the next start.
    #[error("the MCAP log writer thread panicked")]
    Panicked,
}

/// The MCAP error's message, with the I/O error inside it when there is one.
fn mcap_detail(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => format!("{e}: {io}"),
        _ => e.to_string(),
    }
}

impl LogError {
    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: std::io::Error,
    ) -> Self {
        LogError::Io {
            action,
            path: path.into(),
            source,
        }
    }

    pub(crate) fn mcap(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: mcap::McapError,
    ) -> Self {
        LogError::Mcap {
            action,
            path: path.into(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shared_types_are_send_and_sync() {
        fn send_sync<T: Send + Sync>() {}
        send_sync::<LogRecord>();
        send_sync::<LogError>();
        send_sync::<LogSender>();
        send_sync::<LogStatus>();
        send_sync::<LogWriter>();
    }
}
