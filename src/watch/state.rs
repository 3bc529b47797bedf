//! What the watcher has sent, kept across restarts: a JSON snapshot
//! (written atomically: a temporary file, synced, renamed over the old
//! one) and a journal beside it (`<state>.journal`, one JSON line per
//! change, appended before and after each curve is sent). Loading reads
//! the snapshot and replays the journal; [`State::compact`] folds the
//! journal into a new snapshot.
//!
//! Each curve is recorded as sent, with its first sequence number, before
//! its segments go out, and stays unacknowledged until a final fit of it
//! or of a later curve comes back (the fitter answers an instrument's
//! curves in order). A watcher killed meanwhile (a put can be queued in
//! zenoh, not yet on the wire) sends its unacknowledged curves again at
//! its next start, first and with the same sequence numbers: the fitter
//! refuses the segments it already has (`seq_repeat`) and takes the rest,
//! so each curve is fitted once.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A file's size (bytes) and modification time (ns since the Unix
/// epoch): what says it changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stamp {
    /// Size, bytes.
    pub size: u64,
    /// Modification time, ns since the Unix epoch (0 when the file
    /// system gives none).
    pub mtime_ns: u64,
}

impl Stamp {
    /// The stamp of `meta`.
    pub fn of(meta: &std::fs::Metadata) -> Stamp {
        let mtime_ns = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        Stamp {
            size: meta.len(),
            mtime_ns,
        }
    }
}

/// What became of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FileStatus {
    /// Already there when the watcher first started (without
    /// `--from-start`): not read, not sent. If it changes later it is
    /// read and all its curves are sent.
    Existing,
    /// Read; its curves `0..curves` sent, the rest not yet (the watcher
    /// stopped while sending them).
    Sending,
    /// Read; all its curves (`curves`) sent.
    Sent,
    /// Reported as unreadable (one event); read again only if it changes.
    Bad,
}

/// A curve sent and not yet acknowledged by a final fit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SentCurve {
    /// The file (the state's key).
    pub path: String,
    /// Index of the curve in its file.
    pub index: u64,
    /// Sequence number of its first segment.
    pub seq0: u64,
    /// Number of segments.
    pub segments: u64,
}

impl SentCurve {
    /// Sequence number of its last segment (the one its final fit names).
    pub fn last_seq(&self) -> u64 {
        self.seq0 + self.segments.saturating_sub(1)
    }
}

/// At most this many unacknowledged curves are kept (the oldest are
/// dropped beyond: no fitter has answered for that long).
const MAX_UNACKED: usize = 65_536;

/// One file's record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// The file as it was when last read (or seen).
    pub stamp: Stamp,
    /// What became of it.
    pub status: FileStatus,
    /// Curves sent, counted from the file's first (curves `0..curves`).
    pub curves: u64,
}

/// The snapshot file's content.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Snapshot {
    version: u32,
    /// Sequence number of the next segment.
    next_seq: u64,
    /// By path (as the watcher saw it, absolute).
    files: BTreeMap<String, FileEntry>,
    /// Sequence number of the last segment a final fit came back for.
    #[serde(default)]
    acked_seq: Option<u64>,
    /// Curves sent since, in the order sent.
    #[serde(default)]
    unacked: Vec<SentCurve>,
}

/// One journal line: a file's new record (or its removal), a curve sent,
/// an acknowledgement, and the next sequence number.
#[derive(Debug, Default, Serialize, Deserialize)]
struct JournalLine {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    path: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    entry: Option<FileEntry>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    sent: Option<SentCurve>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    acked_seq: Option<u64>,
    next_seq: u64,
}

/// Why the state could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StateError {
    /// Reading or writing failed.
    #[error("state file {path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        error: std::io::Error,
    },
    /// The snapshot is not a state file of this version.
    #[error("state file {path}: {reason} (remove it, or start with --from-start)")]
    Malformed {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

const VERSION: u32 = 1;

/// The watcher's record of what it sent, in memory and on disk.
#[derive(Debug)]
pub struct State {
    path: PathBuf,
    snapshot: Snapshot,
    journal: Option<std::fs::File>,
    journal_lines: u64,
    existed: bool,
}

impl State {
    /// Loads `path` and its journal. With `fresh` (`--from-start`), or
    /// when the file does not exist, starts empty (sequence 0).
    ///
    /// # Errors
    ///
    /// [`StateError`] when the snapshot exists but cannot be read.
    pub fn load(path: &Path, fresh: bool) -> Result<State, StateError> {
        let io = |error| StateError::Io {
            path: path.display().to_string(),
            error,
        };
        let mut state = State {
            path: path.to_path_buf(),
            snapshot: Snapshot {
                version: VERSION,
                ..Snapshot::default()
            },
            journal: None,
            journal_lines: 0,
            existed: false,
        };
        if fresh {
            return Ok(state);
        }
        match std::fs::read(path) {
            Ok(bytes) => {
                state.snapshot =
                    serde_json::from_slice(&bytes).map_err(|e| StateError::Malformed {
                        path: path.display().to_string(),
                        reason: e.to_string(),
                    })?;
                if state.snapshot.version != VERSION {
                    return Err(StateError::Malformed {
                        path: path.display().to_string(),
                        reason: format!(
                            "version {} (this watcher writes {VERSION})",
                            state.snapshot.version
                        ),
                    });
                }
                state.existed = true;
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io(e)),
        }
        match std::fs::read_to_string(journal_path(path)) {
            Ok(text) => {
                state.existed = true;
                // A line cut short by a crash is the last one: skipped.
                for line in text.lines() {
                    if let Ok(j) = serde_json::from_str::<JournalLine>(line) {
                        state.apply(j);
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io(e)),
        }
        Ok(state)
    }

    fn apply(&mut self, j: JournalLine) {
        let snap = &mut self.snapshot;
        if let Some(path) = j.path {
            match j.entry {
                Some(e) => {
                    snap.files.insert(path, e);
                }
                None => {
                    snap.files.remove(&path);
                }
            }
        }
        if let Some(c) = j.sent {
            snap.unacked.push(c);
            if snap.unacked.len() > MAX_UNACKED {
                snap.unacked.remove(0);
            }
        }
        if let Some(a) = j.acked_seq {
            let acked = snap.acked_seq.map_or(a, |b| b.max(a));
            snap.acked_seq = Some(acked);
            snap.unacked.retain(|c| c.last_seq() > acked);
        }
        snap.next_seq = snap.next_seq.max(j.next_seq);
    }

    /// True when a state was found on disk (a restart, not a first start).
    pub fn existed(&self) -> bool {
        self.existed
    }

    /// The sequence number of the next segment.
    pub fn next_seq(&self) -> u64 {
        self.snapshot.next_seq
    }

    /// The record of `path`.
    pub fn get(&self, path: &str) -> Option<&FileEntry> {
        self.snapshot.files.get(path)
    }

    /// The curves sent and not acknowledged, in the order sent.
    pub fn unacked(&self) -> &[SentCurve] {
        &self.snapshot.unacked
    }

    /// Every recorded path.
    pub fn paths(&self) -> Vec<String> {
        self.snapshot.files.keys().cloned().collect()
    }

    /// Number of files recorded.
    pub fn len(&self) -> usize {
        self.snapshot.files.len()
    }

    /// True when no file is recorded.
    pub fn is_empty(&self) -> bool {
        self.snapshot.files.is_empty()
    }

    /// Records `entry` for `path` (or forgets `path`) with `next_seq`, in
    /// memory and, appended in one write, in the journal: when this
    /// returns the change survives the watcher being killed.
    ///
    /// # Errors
    ///
    /// [`StateError::Io`] when the journal cannot be written.
    pub fn set(
        &mut self,
        path: &str,
        entry: Option<FileEntry>,
        next_seq: u64,
    ) -> Result<(), StateError> {
        self.append(JournalLine {
            path: Some(path.to_string()),
            entry,
            next_seq,
            ..JournalLine::default()
        })
    }

    /// Records `entry` for `path` and `curve` as sent (not acknowledged),
    /// with `next_seq`, in one journal line: call it before the curve's
    /// segments go out.
    ///
    /// # Errors
    ///
    /// [`StateError::Io`] when the journal cannot be written.
    pub fn sending(
        &mut self,
        path: &str,
        entry: FileEntry,
        curve: SentCurve,
        next_seq: u64,
    ) -> Result<(), StateError> {
        self.append(JournalLine {
            path: Some(path.to_string()),
            entry: Some(entry),
            sent: Some(curve),
            next_seq,
            ..JournalLine::default()
        })
    }

    /// A final fit came back for the segment numbered `seq`: it and every
    /// curve sent before it are acknowledged. Journaled only when it moves
    /// the acknowledgement on.
    ///
    /// # Errors
    ///
    /// [`StateError::Io`] when the journal cannot be written.
    pub fn ack(&mut self, seq: u64) -> Result<(), StateError> {
        if self.snapshot.acked_seq.is_some_and(|a| a >= seq) {
            return Ok(());
        }
        let next_seq = self.snapshot.next_seq;
        self.append(JournalLine {
            acked_seq: Some(seq),
            next_seq,
            ..JournalLine::default()
        })
    }

    fn append(&mut self, line: JournalLine) -> Result<(), StateError> {
        let jpath = journal_path(&self.path);
        let io = |error| StateError::Io {
            path: jpath.display().to_string(),
            error,
        };
        if self.journal.is_none() {
            let f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&jpath)
                .map_err(io)?;
            self.journal = Some(f);
        }
        let mut text = serde_json::to_string(&line).unwrap_or_default();
        text.push('\n');
        if let Some(f) = self.journal.as_mut() {
            // One write per line: a kill leaves whole lines, or a last
            // line cut short that loading skips.
            f.write_all(text.as_bytes()).map_err(io)?;
        }
        self.journal_lines += 1;
        self.apply(line);
        Ok(())
    }

    /// Records `entry` for `path` (or forgets `path`) in memory only: on
    /// disk at the next [`State::compact`] (for the walk at start, which
    /// compacts when done).
    pub fn record(&mut self, path: &str, entry: Option<FileEntry>) {
        match entry {
            Some(e) => {
                self.snapshot.files.insert(path.to_string(), e);
            }
            None => {
                self.snapshot.files.remove(path);
            }
        }
    }

    /// Lines in the journal since the last snapshot.
    pub fn journal_lines(&self) -> u64 {
        self.journal_lines
    }

    /// Writes the snapshot atomically (temporary file, synced, renamed
    /// over the old one) and empties the journal.
    ///
    /// # Errors
    ///
    /// [`StateError::Io`] when the snapshot cannot be written.
    pub fn compact(&mut self) -> Result<(), StateError> {
        let io = |error| StateError::Io {
            path: self.path.display().to_string(),
            error,
        };
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut tmp = self.path.clone().into_os_string();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        {
            let f = std::fs::File::create(&tmp).map_err(io)?;
            let mut w = std::io::BufWriter::new(f);
            serde_json::to_writer(&mut w, &self.snapshot)
                .map_err(|e| io(std::io::Error::other(e)))?;
            w.write_all(b"\n").map_err(io)?;
            let f = w.into_inner().map_err(|e| io(e.into_error()))?;
            f.sync_all().map_err(io)?;
        }
        // Replaces the old snapshot in one step on every platform (on
        // Windows std uses MoveFileEx with MOVEFILE_REPLACE_EXISTING).
        std::fs::rename(&tmp, &self.path).map_err(io)?;
        // The journal's lines are in the snapshot now. Were the watcher
        // killed before this, replaying them again changes nothing.
        self.journal = None;
        match std::fs::remove_file(journal_path(&self.path)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io(e)),
        }
        self.journal_lines = 0;
        self.existed = true;
        Ok(())
    }
}

/// `<state>.journal`.
pub fn journal_path(state: &Path) -> PathBuf {
    let mut p = state.as_os_str().to_owned();
    p.push(".journal");
    PathBuf::from(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(curves: u64) -> FileEntry {
        FileEntry {
            stamp: Stamp {
                size: 10,
                mtime_ns: 20,
            },
            status: FileStatus::Sent,
            curves,
        }
    }

    fn sent(path: &str, seq0: u64) -> SentCurve {
        SentCurve {
            path: path.into(),
            index: 0,
            seq0,
            segments: 2,
        }
    }

    #[test]
    fn journal_and_snapshot_survive_a_restart() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.json");
        let mut s = State::load(&path, false).unwrap();
        assert!(!s.existed());
        s.sending("a", entry(1), sent("a", 0), 2).unwrap();
        s.compact().unwrap();
        s.sending("b", entry(1), sent("b", 2), 4).unwrap();
        s.sending("c", entry(1), sent("c", 4), 6).unwrap();
        // The final fit of a's last segment came back (not b's, not c's).
        s.ack(1).unwrap();
        s.ack(0).unwrap();
        // Killed here: the snapshot has a, the journal b and c unanswered.
        drop(s);
        let s = State::load(&path, false).unwrap();
        assert!(s.existed());
        assert_eq!(s.next_seq(), 6);
        assert_eq!(s.get("a"), Some(&entry(1)));
        let open: Vec<&str> = s.unacked().iter().map(|c| c.path.as_str()).collect();
        assert_eq!(open, ["b", "c"]);
        // A later curve's final fit answers for the earlier ones too.
        let mut s = s;
        s.ack(5).unwrap();
        assert!(s.unacked().is_empty());
        // --from-start ignores all of it.
        let s = State::load(&path, true).unwrap();
        assert_eq!((s.next_seq(), s.len()), (0, 0));
    }

    #[test]
    fn a_line_cut_short_is_skipped_and_a_bad_snapshot_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.json");
        let mut s = State::load(&path, false).unwrap();
        s.set("a", Some(entry(3)), 6).unwrap();
        drop(s);
        let mut j = std::fs::OpenOptions::new()
            .append(true)
            .open(journal_path(&path))
            .unwrap();
        j.write_all(b"{\"path\":\"b\",\"entr").unwrap();
        let s = State::load(&path, false).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s.next_seq(), 6);
        std::fs::write(&path, "not json").unwrap();
        let e = State::load(&path, false).unwrap_err().to_string();
        assert!(
            e.contains("state.json") && e.contains("--from-start"),
            "{e}"
        );
    }
}
