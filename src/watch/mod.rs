//! `afmfit watch`: the bridge on the instrument PC. It watches the folders
//! the instrument's software saves to and publishes every curve of every
//! new file as segments on zenoh, as `afmfit-replay` would, so the
//! streaming fitter fits them while the measurement goes on.
//!
//! ```text
//! notify (or polling) ─▶ Change ─▶ settle: size and mtime stable for the settle time
//!   ─▶ read (registry: the reader by suffix and content) ─▶ curves not sent yet
//!   ─▶ state journal: curve sent ─▶ segments on <prefix>/<instrument>/segments
//! fits on <prefix>/<instrument>/fits/* ─▶ state journal: acknowledged up to the final fit's seq
//! ```
//!
//! One module per concern: [`source`] (notifications, polling, walking
//! folders), [`filter`] (which files), [`settle`] (when a file is
//! complete), [`state`] (what was sent, across restarts), [`publish`]
//! (segments and events out), [`watcher`] (the loop over them).
//!
//! - A file that does not read yet (a zip whose central directory is not
//!   written) is tried again, backing off, and reported only when it
//!   still does not read [`WatchOptions::damaged_after`] after it last
//!   changed: one `unreadable_file` warning on
//!   `<prefix>/<instrument>/events` and one log line naming the file and
//!   the reason. A file whose suffix no reader claims (matched by a
//!   `--glob`) is reported at once.
//! - A file that changes after it was read (a map the instrument writes
//!   curve by curve) is read again and only its curves not sent yet are
//!   sent.
//! - Without a state file, the files already in the folders are taken as
//!   there before the watch and not sent; with one, only what is new or
//!   changed since; with [`WatchOptions::from_start`], everything.
//! - Portable: no platform-specific API (paths are `Path`s, curve ids
//!   their `/`-separated path under the watched folder).

pub mod filter;
pub mod publish;
pub mod settle;
pub mod source;
pub mod state;
pub mod watcher;

pub use watcher::{Summary, Watcher};

use crate::formats::ReadOptions;
use crate::wire::WireEncoding;
use std::path::PathBuf;
use std::time::Duration;

/// Settings of a watcher.
#[derive(Debug, Clone)]
pub struct WatchOptions {
    /// Folders watched, recursively.
    pub dirs: Vec<PathBuf>,
    /// Instrument id of the segments (a valid id: letters, digits, `_`,
    /// `-`, `.`).
    pub instrument: String,
    /// Glob patterns of the files to read, matched against the path under
    /// the watched folder (empty: every file a reader claims by suffix).
    pub globs: Vec<String>,
    /// Poll every this long instead of using the operating system's
    /// notifications (network shares). Default: notifications.
    pub poll: Option<Duration>,
    /// A file counts as complete once its size and modification time have
    /// not changed for this long (default 200 ms) and it reads.
    pub settle: Duration,
    /// A file that still does not read this long after it last changed
    /// is reported as unreadable (default 10 s).
    pub damaged_after: Duration,
    /// Send every file in the folders, ignoring the state file.
    pub from_start: bool,
    /// The state file (JSON; its journal is beside it, `<state>.journal`).
    pub state: PathBuf,
    /// Reader overrides (spring constant, sensitivity).
    pub read: ReadOptions,
    /// Encoding of the segments.
    pub encoding: WireEncoding,
}

impl Default for WatchOptions {
    fn default() -> Self {
        WatchOptions {
            dirs: Vec::new(),
            instrument: "instrument".into(),
            globs: Vec::new(),
            poll: None,
            settle: Duration::from_millis(200),
            damaged_after: Duration::from_secs(10),
            from_start: false,
            state: PathBuf::from("afmfit-watch-state.json"),
            read: ReadOptions::default(),
            encoding: WireEncoding::Cbor,
        }
    }
}

/// Why the watcher could not start or go on.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WatchError {
    /// A watched folder is not a folder (or cannot be read).
    #[error("{path}: {reason}")]
    Folder {
        /// The folder.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The instrument id is not a valid id.
    #[error("instrument id {0:?} must be 1-64 letters, digits, '_', '-' or '.'")]
    Instrument(String),
    /// A `--glob` pattern does not parse.
    #[error("--glob {pattern:?}: {reason}")]
    Glob {
        /// The pattern.
        pattern: String,
        /// What the parser said.
        reason: String,
    },
    /// The state file.
    #[error(transparent)]
    State(#[from] state::StateError),
    /// The file notifications could not be set up.
    #[error("watching {path}: {reason}")]
    Notify {
        /// The folder.
        path: String,
        /// What `notify` said.
        reason: String,
    },
    /// Zenoh.
    #[error(transparent)]
    Zenoh(#[from] crate::daemon::DaemonError),
}
