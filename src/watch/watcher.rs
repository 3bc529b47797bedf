//! The watcher's loop: changes in, files settled, read, their new curves
//! sent, what was sent recorded.

use super::filter::{relative, Filter};
use super::publish::Outlet;
use super::settle::{Look, Settle};
use super::source::{self, Change};
use super::state::{journal_path, FileEntry, FileStatus, SentCurve, Stamp, State};
use super::{WatchError, WatchOptions};
use crate::daemon::client::Client;
use crate::formats::{registry, CurveRead, FormatError, ReadOptions};
use std::collections::HashSet;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::UnboundedReceiver;

/// The journal is folded into the snapshot once this many lines long,
/// busy or not.
const JOURNAL_MAX_LINES: u64 = 10_000;

/// ... and once nothing has been written to it for this long.
const JOURNAL_IDLE: Duration = Duration::from_secs(1);

/// A folder that appears is walked again this long after, and again
/// after [`REWALK_LATER`].
const REWALK_SOON: Duration = Duration::from_millis(100);

/// See [`REWALK_SOON`].
const REWALK_LATER: Duration = Duration::from_secs(1);

/// How often acknowledgements are journaled while curves await them.
const ACK_LOOK: Duration = Duration::from_secs(1);

/// What a watcher did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Summary {
    /// Files read and sent (or found to hold nothing new).
    pub files_read: u64,
    /// Curves published.
    pub curves_sent: u64,
    /// Segments published.
    pub segments_sent: u64,
    /// Curves sent again after a restart (those no final fit had answered
    /// for), with their sequence numbers of then.
    pub curves_resent: u64,
    /// Files reported unreadable.
    pub files_unreadable: u64,
    /// Curves of readable files reported unreadable.
    pub curves_unreadable: u64,
}

/// A file as read.
enum Read {
    Curves(Vec<CurveRead>),
    Gone,
    Changed,
    Unknown(FormatError),
    Failed(FormatError),
}

/// Reads `path`, which had `stamp`: gone, changed while read (size or
/// time differ after, or fewer bytes than its size), no reader for it,
/// not readable (yet), or its curves.
fn read_file(path: &Path, stamp: Stamp, opts: &ReadOptions) -> Read {
    let name = path.display().to_string();
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Read::Gone,
        Err(error) => return Read::Failed(FormatError::Io { path: name, error }),
    };
    match std::fs::metadata(path).map(|m| Stamp::of(&m)) {
        Err(_) => return Read::Gone,
        Ok(after) if after != stamp || bytes.len() as u64 != stamp.size => return Read::Changed,
        Ok(_) => {}
    }
    let reader = match registry::reader_for(&name, &bytes) {
        Ok(r) => r,
        Err(e @ FormatError::UnknownFormat { .. }) => return Read::Unknown(e),
        Err(e) => return Read::Failed(e),
    };
    match reader.read_curves(&name, &bytes, opts) {
        Ok(c) => Read::Curves(c),
        Err(e) => Read::Failed(e),
    }
}

/// The state's key of a file: its path as watched (absolute).
fn key_of(path: &Path) -> String {
    path.to_string_lossy().into_owned()
}

/// A folder watcher, started: the folders walked, the state loaded, the
/// notifications on. [`Watcher::run`] sends.
pub struct Watcher<'a> {
    opts: WatchOptions,
    roots: Vec<PathBuf>,
    filter: Filter,
    state: State,
    settle: Settle,
    outlet: Outlet<'a>,
    changes: UnboundedReceiver<Change>,
    _source: source::Running,
    summary: Summary,
    existing: usize,
    last_journal: Instant,
    /// Folders that appeared, walked again at these times: inotify watches
    /// a new folder only after reporting it, so files made in it at once
    /// may come before the watch does.
    rewalks: Vec<(Instant, PathBuf)>,
}

impl<'a> Watcher<'a> {
    /// Checks the options, loads the state, starts the notifications (or
    /// the polling), walks the folders and writes the state: files the
    /// state does not know and that are new, changed or not completely
    /// sent wait to be read.
    ///
    /// # Errors
    ///
    /// [`WatchError`] naming the folder, the state file, the pattern or
    /// the instrument id.
    pub async fn start(opts: WatchOptions, client: &'a Client) -> Result<Watcher<'a>, WatchError> {
        if !crate::wire::valid_id(&opts.instrument) {
            return Err(WatchError::Instrument(opts.instrument.clone()));
        }
        let folder = |d: &Path, reason: String| WatchError::Folder {
            path: d.display().to_string(),
            reason,
        };
        let mut roots = Vec::new();
        for d in &opts.dirs {
            match std::fs::metadata(d) {
                Ok(m) if m.is_dir() => {}
                Ok(_) => return Err(folder(d, "not a folder".into())),
                Err(e) => return Err(folder(d, e.to_string())),
            }
            roots.push(std::path::absolute(d).map_err(|e| folder(d, e.to_string()))?);
        }
        if roots.is_empty() {
            return Err(folder(Path::new(""), "no folder to watch".into()));
        }
        let state_path = std::path::absolute(&opts.state).unwrap_or_else(|_| opts.state.clone());
        let mut tmp = state_path.clone().into_os_string();
        tmp.push(".tmp");
        let filter = Filter::new(
            &opts.globs,
            vec![
                state_path.clone(),
                journal_path(&state_path),
                PathBuf::from(tmp),
            ],
        )?;
        let state = State::load(&state_path, opts.from_start)?;
        let (tx, changes) = tokio::sync::mpsc::unbounded_channel();
        let source = source::start(&roots, opts.poll, tx).map_err(|(d, e)| WatchError::Notify {
            path: d.display().to_string(),
            reason: e.to_string(),
        })?;
        let outlet = Outlet::new(client, &opts.instrument, opts.encoding).await?;
        let mut w = Watcher {
            settle: Settle::new(opts.settle),
            opts,
            roots,
            filter,
            state,
            outlet,
            changes,
            _source: source,
            summary: Summary::default(),
            existing: 0,
            last_journal: Instant::now(),
            rewalks: Vec::new(),
        };
        w.first_walk();
        w.state.compact()?;
        Ok(w)
    }

    /// Files already in the folders at the first start, not sent.
    pub fn existing(&self) -> usize {
        self.existing
    }

    /// Files waiting to be read.
    pub fn pending(&self) -> usize {
        self.settle.len()
    }

    /// The key the segments go to.
    pub fn key(&self) -> &str {
        self.outlet.key()
    }

    /// The watched folder `path` is under, and its path under it.
    fn relative(&self, path: &Path) -> Option<String> {
        self.roots.iter().find_map(|r| relative(r, path))
    }

    fn takes(&self, path: &Path) -> bool {
        self.relative(path)
            .is_some_and(|rel| self.filter.takes(path, &rel))
    }

    /// True when the state says `stamp` of `path` is done with.
    fn known(&self, path: &Path, stamp: Stamp) -> bool {
        self.state
            .get(&key_of(path))
            .is_some_and(|e| e.stamp == stamp && e.status != FileStatus::Sending)
    }

    /// The walk at start: files the state knows unchanged are left alone;
    /// on a first start (no state, no `--from-start`) the others are
    /// recorded as existing; otherwise they wait to be read. Records of
    /// files no longer there are dropped.
    fn first_walk(&mut self) {
        let first = !self.state.existed() && !self.opts.from_start;
        let now = Instant::now();
        let mut seen = HashSet::new();
        for root in self.roots.clone() {
            for (path, meta) in source::walk(&root) {
                if !self.takes(&path) {
                    continue;
                }
                let key = key_of(&path);
                let stamp = Stamp::of(&meta);
                if self.known(&path, stamp) {
                    // Sent (or reported) as it is now: nothing to do.
                } else if first {
                    self.state.record(
                        &key,
                        Some(FileEntry {
                            stamp,
                            status: FileStatus::Existing,
                            curves: 0,
                        }),
                    );
                    self.existing += 1;
                } else {
                    self.settle.touch(&path, now);
                }
                seen.insert(key);
            }
        }
        for p in self.state.paths() {
            if !seen.contains(&p) {
                self.state.record(&p, None);
            }
        }
    }

    /// Sends files as they complete, until `shutdown` resolves; then
    /// writes the state.
    ///
    /// # Errors
    ///
    /// [`WatchError`] when the state cannot be written, zenoh fails or
    /// the notifications stop.
    pub async fn run(mut self, shutdown: impl Future<Output = ()>) -> Result<Summary, WatchError> {
        tokio::pin!(shutdown);
        self.resend_unacked().await?;
        loop {
            self.take_due().await?;
            self.take_acks()?;
            self.rewalk_due(Instant::now());
            self.compact_if_due()?;
            let wake = self.next_wake();
            tokio::select! {
                biased;
                () = &mut shutdown => break,
                c = self.changes.recv() => match c {
                    Some(c) => {
                        let now = Instant::now();
                        self.on_change(c, now);
                        while let Ok(c) = self.changes.try_recv() {
                            self.on_change(c, now);
                        }
                    }
                    None => {
                        return Err(WatchError::Notify {
                            path: String::new(),
                            reason: "the file notifications stopped".into(),
                        })
                    }
                },
                () = sleep_until(wake) => {}
            }
        }
        self.state.compact()?;
        Ok(self.summary)
    }

    /// Sends again, first of all and in the order first sent, each curve
    /// no final fit had answered for when the watcher stopped, with its
    /// sequence numbers of then: the fitter refuses the segments it has
    /// (`seq_repeat`) and takes the rest. Sent after a newer number, it
    /// would refuse them all.
    async fn resend_unacked(&mut self) -> Result<(), WatchError> {
        let unacked = self.state.unacked().to_vec();
        if unacked.is_empty() {
            return Ok(());
        }
        self.outlet.wait_for_fitter().await;
        let mut file: Option<(String, Vec<CurveRead>)> = None;
        for c in unacked {
            if file.as_ref().is_none_or(|(p, _)| *p != c.path) {
                let path = PathBuf::from(&c.path);
                let curves = match std::fs::metadata(&path).map(|m| Stamp::of(&m)) {
                    Ok(stamp) => {
                        let opts = self.opts.read.clone();
                        let p = path.clone();
                        match tokio::task::spawn_blocking(move || read_file(&p, stamp, &opts)).await
                        {
                            Ok(Read::Curves(curves)) => curves,
                            _ => Vec::new(),
                        }
                    }
                    Err(_) => Vec::new(),
                };
                file = Some((c.path.clone(), curves));
            }
            let curve = file
                .as_ref()
                .and_then(|(_, curves)| curves.get(c.index as usize))
                .and_then(|r| r.as_ref().ok());
            let Some(curve) = curve else {
                tracing::warn!(
                    "{}: curve {} was sent but not answered when the watcher stopped, and does not read now: not sent again",
                    c.path,
                    c.index
                );
                continue;
            };
            let rel = self
                .relative(Path::new(&c.path))
                .unwrap_or_else(|| c.path.clone());
            let msgs = self.outlet.messages(
                curve,
                &crate::wire::curve_id(&rel, c.index as usize),
                c.seq0,
            );
            self.outlet.send(&msgs).await?;
            self.summary.curves_resent += 1;
        }
        Ok(())
    }

    /// Takes the acknowledgements that came back meanwhile.
    fn take_acks(&mut self) -> Result<(), WatchError> {
        if let Some(seq) = self.outlet.acked() {
            self.state.ack(seq)?;
            self.last_journal = Instant::now();
        }
        Ok(())
    }

    /// Walks again the folders due.
    fn rewalk_due(&mut self, now: Instant) {
        let (due, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.rewalks)
            .into_iter()
            .partition(|(t, _)| *t <= now);
        self.rewalks = later;
        for (_, dir) in due {
            for (path, meta) in source::walk(&dir) {
                if self.takes(&path) && !self.known(&path, Stamp::of(&meta)) {
                    self.settle.touch(&path, now);
                }
            }
        }
    }

    /// When to wake without a change: the next file due, the journal's
    /// compaction, or in an hour.
    fn next_wake(&self) -> Instant {
        let far = Instant::now() + Duration::from_secs(3600);
        let compact = (self.state.journal_lines() > 0).then(|| self.last_journal + JOURNAL_IDLE);
        let rewalk = self.rewalks.iter().map(|(t, _)| *t).min();
        // While curves await their answer, a look every second journals
        // what came back.
        let acks = (!self.state.unacked().is_empty()).then(|| Instant::now() + ACK_LOOK);
        [self.settle.next_check(), compact, rewalk, acks]
            .into_iter()
            .flatten()
            .min()
            .unwrap_or(far)
    }

    fn compact_if_due(&mut self) -> Result<(), WatchError> {
        let lines = self.state.journal_lines();
        let idle = self.settle.is_empty() && self.last_journal.elapsed() >= JOURNAL_IDLE;
        if lines >= JOURNAL_MAX_LINES || (lines > 0 && idle) {
            self.state.compact()?;
        }
        Ok(())
    }

    fn on_change(&mut self, change: Change, now: Instant) {
        match change {
            Change::Rescan => {
                for root in self.roots.clone() {
                    for (path, meta) in source::walk(&root) {
                        if self.takes(&path) && !self.known(&path, Stamp::of(&meta)) {
                            self.settle.touch(&path, now);
                        }
                    }
                }
            }
            Change::Created(paths) => {
                for p in paths {
                    if std::fs::metadata(&p).is_ok_and(|m| m.is_dir()) {
                        // A folder made or moved in: its files may have
                        // come before its notifications (now, and until
                        // the watch on it is surely in place).
                        for (path, _) in source::walk(&p) {
                            if self.takes(&path) {
                                self.settle.touch(&path, now);
                            }
                        }
                        for after in [REWALK_SOON, REWALK_LATER] {
                            self.rewalks.push((now + after, p.clone()));
                        }
                    } else if self.takes(&p) {
                        self.settle.touch(&p, now);
                    }
                }
            }
            Change::Paths(paths) => {
                for p in paths {
                    if self.takes(&p) {
                        self.settle.touch(&p, now);
                    }
                }
            }
            Change::Renamed(from, to) => {
                if !self.moved(&from, &to) {
                    self.on_change(Change::Paths(vec![from]), now);
                    self.on_change(Change::Created(vec![to]), now);
                }
            }
        }
    }

    /// A file renamed within the folders keeps its record (it is not sent
    /// again); false when there is nothing to keep.
    fn moved(&mut self, from: &Path, to: &Path) -> bool {
        let Some(entry) = self.state.get(&key_of(from)).cloned() else {
            return false;
        };
        let same = std::fs::metadata(to).is_ok_and(|m| m.is_file() && Stamp::of(&m) == entry.stamp);
        if !same || !self.takes(to) || entry.status == FileStatus::Sending {
            return false;
        }
        let seq = self.state.next_seq();
        let moved = self
            .state
            .set(&key_of(from), None, seq)
            .and_then(|()| self.state.set(&key_of(to), Some(entry), seq));
        if let Err(e) = moved {
            tracing::warn!("{e}");
        }
        self.last_journal = Instant::now();
        self.settle.done(from);
        true
    }

    /// Looks at every file due; reads and sends those that settled.
    async fn take_due(&mut self) -> Result<(), WatchError> {
        for path in self.settle.due(Instant::now()) {
            let stamp = std::fs::metadata(&path)
                .ok()
                .filter(|m| m.is_file())
                .map(|m| Stamp::of(&m));
            match self.settle.look(&path, stamp, Instant::now()) {
                Look::Gone | Look::Wait => {}
                Look::Ready(stamp) => self.take(&path, stamp).await?,
            }
        }
        Ok(())
    }

    /// Reads a settled file and sends its curves not sent yet.
    async fn take(&mut self, path: &Path, stamp: Stamp) -> Result<(), WatchError> {
        if self.known(path, stamp) {
            self.settle.done(path);
            return Ok(());
        }
        let read = {
            let p = path.to_path_buf();
            let opts = self.opts.read.clone();
            tokio::task::spawn_blocking(move || read_file(&p, stamp, &opts))
                .await
                .unwrap_or_else(|e| {
                    Read::Failed(FormatError::malformed(
                        &path.display().to_string(),
                        format!("reader stopped: {e}"),
                    ))
                })
        };
        match read {
            Read::Gone => {
                tracing::debug!("{}: gone while read", path.display());
                self.settle.done(path);
            }
            Read::Changed => {
                tracing::debug!("{}: changed while read; looked at again", path.display());
                self.settle.touch(path, Instant::now());
            }
            Read::Unknown(e) => self.unreadable(path, stamp, e).await?,
            Read::Failed(e) => {
                let unchanged = self.settle.retry(path, Instant::now());
                if unchanged >= self.opts.damaged_after {
                    self.unreadable(path, stamp, e).await?;
                } else {
                    tracing::debug!("{e}; trying again (the file may not be complete yet)");
                }
            }
            Read::Curves(curves) => {
                self.settle.done(path);
                self.send_file(path, stamp, curves).await?;
            }
        }
        Ok(())
    }

    /// One event and one log line for a file no reader opens or that stays
    /// damaged; recorded, so it is reported again only if it changes.
    async fn unreadable(
        &mut self,
        path: &Path,
        stamp: Stamp,
        error: FormatError,
    ) -> Result<(), WatchError> {
        let key = key_of(path);
        let curves = self.state.get(&key).map_or(0, |e| e.curves);
        tracing::warn!(
            "{error}; not published (event unreadable_file on {})",
            self.opts.instrument
        );
        self.outlet
            .warn("unreadable_file", None, error.to_string())
            .await;
        let entry = FileEntry {
            stamp,
            status: FileStatus::Bad,
            curves,
        };
        self.state.set(&key, Some(entry), self.state.next_seq())?;
        self.last_journal = Instant::now();
        self.summary.files_unreadable += 1;
        self.settle.done(path);
        Ok(())
    }

    /// Sends the curves of `path` not sent yet, each recorded as sent (and
    /// not acknowledged) in the journal before its segments go out.
    async fn send_file(
        &mut self,
        path: &Path,
        stamp: Stamp,
        curves: Vec<CurveRead>,
    ) -> Result<(), WatchError> {
        let key = key_of(path);
        let rel = self.relative(path).unwrap_or_else(|| key.clone());
        let start = self.state.get(&key).map_or(0, |e| e.curves);
        let n = curves.len() as u64;
        self.summary.files_read += 1;
        let record = |curves, status| FileEntry {
            stamp,
            status,
            curves,
        };
        if start >= n {
            let seq = self.state.next_seq();
            self.state
                .set(&key, Some(record(start, FileStatus::Sent)), seq)?;
            self.last_journal = Instant::now();
            return Ok(());
        }
        self.outlet.wait_for_fitter().await;
        let mut seq = self.state.next_seq();
        for (i, c) in curves.into_iter().enumerate().skip(start as usize) {
            let index = i as u64;
            let status = if index + 1 == n {
                FileStatus::Sent
            } else {
                FileStatus::Sending
            };
            let curve_id = crate::wire::curve_id(&rel, i);
            match c {
                Ok(curve) => {
                    let msgs = self.outlet.messages(&curve, &curve_id, seq);
                    let sent = SentCurve {
                        path: key.clone(),
                        index,
                        seq0: seq,
                        segments: msgs.len() as u64,
                    };
                    seq += msgs.len() as u64;
                    // Recorded before it goes out: a kill from here on
                    // finds it unanswered and sends it again.
                    self.state
                        .sending(&key, record(index + 1, status), sent, seq)?;
                    self.outlet.send(&msgs).await?;
                    self.take_acks()?;
                    self.summary.curves_sent += 1;
                    self.summary.segments_sent += msgs.len() as u64;
                }
                Err(e) => {
                    tracing::warn!("{e}; curve {i} not published (event unreadable_curve)");
                    self.outlet
                        .warn("unreadable_curve", Some(&curve_id), e.to_string())
                        .await;
                    self.state.set(&key, Some(record(index + 1, status)), seq)?;
                    self.summary.curves_unreadable += 1;
                }
            }
        }
        self.last_journal = Instant::now();
        Ok(())
    }
}

async fn sleep_until(t: Instant) {
    tokio::time::sleep_until(tokio::time::Instant::from_std(t)).await;
}
