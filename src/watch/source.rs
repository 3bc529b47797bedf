//! Where changes come from: the operating system's notifications
//! (`notify`'s recommended watcher: inotify, ReadDirectoryChangesW,
//! FSEvents) or, with `--poll`, `notify`'s polling watcher (network
//! shares, where notifications do not arrive), both recursive; and the
//! walk of a folder (at start, for a folder that appears, after the
//! notifications overflowed).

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

/// Watches `dirs` recursively, sending each change to `tx`; polls every
/// `poll` instead of using notifications when given. Changes go on as
/// long as the returned watcher lives.
///
/// # Errors
///
/// `notify`'s, naming nothing: the caller names the folder.
pub fn start(
    dirs: &[PathBuf],
    poll: Option<Duration>,
    tx: UnboundedSender<Change>,
) -> Result<Box<dyn Watcher + Send>, (PathBuf, notify::Error)> {
    let handler = move |e: notify::Result<notify::Event>| {
        if let Some(c) = change_of(e) {
            let _ = tx.send(c);
        }
    };
    let mut watcher: Box<dyn Watcher + Send> = match poll {
        Some(interval) => Box::new(
            notify::PollWatcher::new(
                handler,
                notify::Config::default().with_poll_interval(interval),
            )
            .map_err(|e| (PathBuf::new(), e))?,
        ),
        None => Box::new(notify::recommended_watcher(handler).map_err(|e| (PathBuf::new(), e))?),
    };
    for d in dirs {
        watcher
            .watch(d, RecursiveMode::Recursive)
            .map_err(|e| (d.clone(), e))?;
    }
    Ok(watcher)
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
            } else if let Ok(meta) = std::fs::metadata(e.path()) {
                // Files and links to files (a link's target's size and time).
                if meta.is_file() {
                    out.push((e.path(), meta));
                }
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}
