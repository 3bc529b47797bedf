//! Where changes come from: the operating system's notifications
//! (`notify`'s recommended watcher: inotify, ReadDirectoryChangesW,
//! FSEvents), recursive, or, with `--poll`, a scan of the folders every
//! interval (network shares, where notifications do not arrive); and the
//! walk of a folder (at start, for a folder that appears, after the
//! notifications overflowed).
//!
//! The scan is this module's, not `notify`'s `PollWatcher`: that one
//! compares modification times in whole seconds and never sizes, so a
//! file rewritten within the second it was last seen (a map the
//! instrument rewrites with more curves) went unnoticed (seen in
//! `tests/watch.rs`). Here a file changed when its size or its
//! modification time (to the nanosecond the file system keeps) did.

use super::state::Stamp;
use notify::event::{EventKind, ModifyKind, RenameMode};
use notify::{RecursiveMode, Watcher};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::mpsc::UnboundedSender;

/// A change in a watched folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Change {
    /// These paths were made, or moved in (files or folders).
    Created(Vec<PathBuf>),
    /// Something happened to these paths (written, closed, removed, …).
    Paths(Vec<PathBuf>),
    /// A file or folder was renamed from the first path to the second.
    Renamed(PathBuf, PathBuf),
    /// Notifications were lost: every folder must be walked again.
    Rescan,
}

/// Turns a notification into a [`Change`]; `None` for reads and opens.
fn change_of(event: notify::Result<notify::Event>) -> Option<Change> {
    let event = match event {
        Ok(e) => e,
        Err(e) => {
            tracing::warn!("file notifications: {e}; walking the folders again");
            return Some(Change::Rescan);
        }
    };
    if event.need_rescan() {
        return Some(Change::Rescan);
    }
    match event.kind {
        // A writer closing its file is worth a look; reads and opens
        // (including the watcher's own) are not.
        EventKind::Access(notify::event::AccessKind::Close(notify::event::AccessMode::Write)) => {
            Some(Change::Paths(event.paths))
        }
        EventKind::Access(_) => None,
        EventKind::Modify(ModifyKind::Name(RenameMode::Both)) if event.paths.len() == 2 => Some(
            Change::Renamed(event.paths[0].clone(), event.paths[1].clone()),
        ),
        _ if event.paths.is_empty() => None,
        EventKind::Create(_) | EventKind::Modify(ModifyKind::Name(RenameMode::To)) => {
            Some(Change::Created(event.paths))
        }
        _ => Some(Change::Paths(event.paths)),
    }
}

/// What produces changes, for as long as it lives.
pub enum Running {
    /// The operating system's notifications.
    Notify(Box<dyn Watcher + Send>),
    /// The scanning thread (stopped when this is dropped).
    Poll(std::sync::mpsc::Sender<()>),
}

/// Watches `dirs` recursively, sending each change to `tx`; scans every
/// `poll` instead of using notifications when given. Changes go on as
/// long as the returned [`Running`] lives.
///
/// # Errors
///
/// The folder (if any) and `notify`'s error.
pub fn start(
    dirs: &[PathBuf],
    poll: Option<Duration>,
    tx: UnboundedSender<Change>,
) -> Result<Running, (PathBuf, std::io::Error)> {
    if let Some(interval) = poll {
        let (stop, stopped) = std::sync::mpsc::channel();
        let dirs = dirs.to_vec();
        // The first scan before returning, as notifications are set up
        // before the watcher's first walk: a file written just after the
        // start is then a change. (Taken in the thread, it raced the
        // caller: files written before the thread's first scan were never
        // seen.)
        let known = scan(&dirs);
        std::thread::Builder::new()
            .name("afmfit-watch-poll".into())
            .spawn(move || scan_loop(&dirs, interval, known, &tx, &stopped))
            .map_err(|e| (PathBuf::new(), e))?;
        return Ok(Running::Poll(stop));
    }
    let io = |e: notify::Error| std::io::Error::other(e.to_string());
    let handler = move |e: notify::Result<notify::Event>| {
        if let Some(c) = change_of(e) {
            let _ = tx.send(c);
        }
    };
    let mut watcher = notify::recommended_watcher(handler).map_err(|e| (PathBuf::new(), io(e)))?;
    for d in dirs {
        watcher
            .watch(d, RecursiveMode::Recursive)
            .map_err(|e| (d.clone(), io(e)))?;
    }
    Ok(Running::Notify(Box::new(watcher)))
}

/// Every file under `dirs` with its stamp.
fn scan(dirs: &[PathBuf]) -> std::collections::HashMap<PathBuf, Stamp> {
    dirs.iter()
        .flat_map(|d| walk(d))
        .map(|(p, m)| (p, Stamp::of(&m)))
        .collect()
}

/// Every `interval`, the files of `dirs` whose size or modification time
/// changed since the last scan (`known` at first; new files included) go
/// to `tx`, until `stopped` says so (or its sender is gone).
fn scan_loop(
    dirs: &[PathBuf],
    interval: Duration,
    mut known: std::collections::HashMap<PathBuf, Stamp>,
    tx: &UnboundedSender<Change>,
    stopped: &std::sync::mpsc::Receiver<()>,
) {
    loop {
        match stopped.recv_timeout(interval) {
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            _ => return,
        }
        let now = scan(dirs);
        let changed: Vec<PathBuf> = now
            .iter()
            .filter(|(p, s)| known.get(*p) != Some(*s))
            .map(|(p, _)| p.clone())
            .collect();
        if !changed.is_empty() && tx.send(Change::Paths(changed)).is_err() {
            return;
        }
        known = now;
    }
}

/// Every file under `dir` (recursively, symbolic links to folders not
/// followed), with its metadata, in sorted order. Folders that cannot be
/// listed are skipped with a warning.
pub fn walk(dir: &Path) -> Vec<(PathBuf, std::fs::Metadata)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = match std::fs::read_dir(&d) {
            Ok(e) => e,
            Err(e) => {
                tracing::warn!("{}: cannot list: {e}", d.display());
                continue;
            }
        };
        for e in entries.flatten() {
            let Ok(kind) = e.file_type() else { continue };
            if kind.is_dir() {
                stack.push(e.path());
            } else if let Ok(meta) = if kind.is_symlink() {
                // A link to a file: its target's size and time.
                std::fs::metadata(e.path())
            } else {
                // From the listing itself where the platform has it (Windows).
                e.metadata()
            } {
                if meta.is_file() {
                    out.push((e.path(), meta));
                }
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}
