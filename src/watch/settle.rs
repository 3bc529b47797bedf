//! When a file is complete: its size and modification time have not
//! changed for the settle time. Pure bookkeeping over the stamps the
//! watcher reads (no I/O here), so it is tested with made-up clocks.

use super::state::Stamp;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Retries of a file that does not read yet (a zip whose central
/// directory is not written yet) back off up to this.
const MAX_RETRY: Duration = Duration::from_secs(2);

#[derive(Debug)]
struct Track {
    stamp: Option<Stamp>,
    changed_at: Instant,
    check_at: Instant,
    retry: Duration,
}

/// What a look at a file found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Look {
    /// It is gone (deleted, or renamed away): forgotten.
    Gone,
    /// It changed, or not for long enough: looked at again later.
    Wait,
    /// Stable for the settle time: read it.
    Ready(Stamp),
}

/// The files that changed and are not read yet.
#[derive(Debug)]
pub struct Settle {
    settle: Duration,
    files: HashMap<PathBuf, Track>,
}

impl Settle {
    /// Files count as complete once unchanged for `settle`.
    pub fn new(settle: Duration) -> Settle {
        Settle {
            settle,
            files: HashMap::new(),
        }
    }

    /// Something happened to `path` at `now` (a notification, a scan):
    /// it is looked at at once, and is ready `settle` after `now` at the
    /// earliest. (Not put off by `settle` itself: one rename comes as
    /// several notifications, and a file not looked at yet would then wait
    /// twice.)
    pub fn touch(&mut self, path: &Path, now: Instant) {
        match self.files.get_mut(path) {
            Some(t) => {
                t.changed_at = now;
                t.check_at = now;
                t.retry = Duration::ZERO;
            }
            None => {
                self.files.insert(
                    path.to_path_buf(),
                    Track {
                        stamp: None,
                        changed_at: now,
                        check_at: now,
                        retry: Duration::ZERO,
                    },
                );
            }
        }
    }

    /// When the next file is due, if any is waiting.
    pub fn next_check(&self) -> Option<Instant> {
        self.files.values().map(|t| t.check_at).min()
    }

    /// The files due at `now`, in path order.
    pub fn due(&self, now: Instant) -> Vec<PathBuf> {
        let mut due: Vec<PathBuf> = self
            .files
            .iter()
            .filter(|(_, t)| t.check_at <= now)
            .map(|(p, _)| p.clone())
            .collect();
        due.sort();
        due
    }

    /// Files waiting.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// True when no file waits.
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// Takes the stamp of `path` read at `now` (`None`: the file is gone).
    pub fn look(&mut self, path: &Path, stamp: Option<Stamp>, now: Instant) -> Look {
        let Some(stamp) = stamp else {
            self.files.remove(path);
            return Look::Gone;
        };
        let settle = self.settle;
        let t = self.files.entry(path.to_path_buf()).or_insert(Track {
            stamp: None,
            changed_at: now,
            check_at: now,
            retry: Duration::ZERO,
        });
        if t.stamp != Some(stamp) {
            t.stamp = Some(stamp);
            t.changed_at = now;
            t.check_at = now + settle;
            t.retry = Duration::ZERO;
            return Look::Wait;
        }
        let ready_at = t.changed_at + settle;
        if now >= ready_at {
            Look::Ready(stamp)
        } else {
            t.check_at = ready_at;
            Look::Wait
        }
    }

    /// `path` was ready but did not read (or changed while read): tried
    /// again later, backing off. Returns how long it has been unchanged.
    pub fn retry(&mut self, path: &Path, now: Instant) -> Duration {
        let settle = self.settle;
        match self.files.get_mut(path) {
            Some(t) => {
                t.retry = (t.retry * 2).clamp(settle.max(Duration::from_millis(50)), MAX_RETRY);
                t.check_at = now + t.retry;
                now.saturating_duration_since(t.changed_at)
            }
            None => Duration::ZERO,
        }
    }

    /// `path` was read (or given up on): forgotten until it changes.
    pub fn done(&mut self, path: &Path) {
        self.files.remove(path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_millis(200);

    fn stamp(size: u64) -> Option<Stamp> {
        Some(Stamp {
            size,
            mtime_ns: size * 7,
        })
    }

    #[test]
    fn a_file_is_ready_once_unchanged_for_the_settle_time() {
        let t0 = Instant::now();
        let p = Path::new("a.csv");
        let mut s = Settle::new(S);
        s.touch(p, t0);
        assert_eq!(s.due(t0), vec![p.to_path_buf()]);
        assert_eq!(s.look(p, stamp(10), t0), Look::Wait);
        assert_eq!(s.next_check(), Some(t0 + S));
        // Grew meanwhile: the settle time starts again.
        assert_eq!(s.look(p, stamp(20), t0 + S), Look::Wait);
        assert!(s.due(t0 + S + S / 2).is_empty());
        assert_eq!(
            s.look(p, stamp(20), t0 + 2 * S),
            Look::Ready(stamp(20).unwrap())
        );
        // A notification while it is settling puts the reading off, and
        // a second one at once does not put it off further.
        s.touch(p, t0 + 2 * S);
        s.touch(p, t0 + 2 * S);
        assert_eq!(s.due(t0 + 2 * S), vec![p.to_path_buf()]);
        assert_eq!(s.look(p, stamp(20), t0 + 2 * S + S / 2), Look::Wait);
        assert_eq!(s.next_check(), Some(t0 + 3 * S));
        assert!(matches!(s.look(p, stamp(20), t0 + 3 * S), Look::Ready(_)));
        s.done(p);
        assert!(s.is_empty());
    }

    #[test]
    fn a_file_gone_is_forgotten_and_retries_back_off() {
        let t0 = Instant::now();
        let p = Path::new("m.jpk-force-map");
        let mut s = Settle::new(S);
        s.touch(p, t0);
        s.look(p, stamp(5), t0);
        assert!(matches!(s.look(p, stamp(5), t0 + S), Look::Ready(_)));
        assert_eq!(s.retry(p, t0 + S), S);
        let first = s.next_check().unwrap();
        s.retry(p, first);
        assert!(s.next_check().unwrap() - first > S);
        assert_eq!(s.look(p, None, first), Look::Gone);
        assert_eq!(s.next_check(), None);
    }
}
