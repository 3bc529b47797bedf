//! A limit on the lines the daemon prints per event code, so that a flood
//! of bad input (a peer publishing junk as fast as it can) cannot fill the
//! terminal, the journal or the disk under them with warnings, nor slow
//! the intake by writing them.
//!
//! Only the *printed* lines are limited. Every event is still counted in
//! the status, published on the fitter's events topic and written to the
//! MCAP log; the lines held back are summed up in one line per code and
//! second ("1234 more `malformed` events in the last 1.0 s not printed").

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Lines printed per event code and second at most; the rest of that
/// second's events of that code are summed up in one line.
pub const LINES_PER_CODE_PER_S: u32 = 10;

/// The window the limit counts in.
const WINDOW: Duration = Duration::from_secs(1);

/// Lines of one code in the current window.
struct Window {
    start: Instant,
    printed: u32,
    held: u64,
}

/// Lines held back in a window that has ended: print them as a summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// The event code.
    pub code: &'static str,
    /// Events of that code not printed.
    pub events: u64,
    /// Length of the window they fell in, s.
    pub over_s: f64,
}

impl Held {
    /// Prints [`Held::line`] as a warning with the code and the count.
    pub fn warn(&self) {
        tracing::warn!(code = self.code, held = self.events, "{}", self.line());
    }

    /// The summary line.
    pub fn line(&self) -> String {
        format!(
            "{} more `{}` events in the last {:.1} s not printed (all are counted in the status, \
             published on the events topic and written to the log)",
            self.events, self.code, self.over_s
        )
    }
}

/// Whether a line may be printed now, and what an ended window held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Admit {
    /// Print this event's line.
    pub print: bool,
    /// Lines of the same code held back in the window that just ended.
    pub held_before: Option<Held>,
}

/// Per-code line limit, shared by the daemon's threads.
///
/// ```
/// use afmfit::daemon::line_limit::LineLimit;
/// use std::time::{Duration, Instant};
///
/// let limit = LineLimit::new(2);
/// let t0 = Instant::now();
/// let printed = (0..5).filter(|_| limit.admit("malformed", t0).print).count();
/// assert_eq!(printed, 2);
/// // Another code has its own allowance.
/// assert!(limit.admit("too_large", t0).print);
/// // A second later the three held back are summed up.
/// let next = limit.admit("malformed", t0 + Duration::from_millis(1100));
/// assert!(next.print);
/// assert_eq!(next.held_before.map(|h| h.events), Some(3));
/// ```
pub struct LineLimit {
    per_window: u32,
    codes: Mutex<HashMap<&'static str, Window>>,
}

impl Default for LineLimit {
    fn default() -> Self {
        LineLimit::new(LINES_PER_CODE_PER_S)
    }
}

impl LineLimit {
    /// At most `per_s` lines per code and second.
    pub fn new(per_s: u32) -> Self {
        LineLimit {
            per_window: per_s,
            codes: Mutex::new(HashMap::new()),
        }
    }

    /// One event of `code` at `now`: whether to print its line, and the
    /// summary of the window of that code that ended, if it held lines.
    pub fn admit(&self, code: &'static str, now: Instant) -> Admit {
        let Ok(mut codes) = self.codes.lock() else {
            return Admit {
                print: true,
                held_before: None,
            };
        };
        let w = codes.entry(code).or_insert(Window {
            start: now,
            printed: 0,
            held: 0,
        });
        let mut held_before = None;
        let age = now.saturating_duration_since(w.start);
        if age >= WINDOW {
            if w.held > 0 {
                held_before = Some(Held {
                    code,
                    events: w.held,
                    over_s: age.as_secs_f64(),
                });
            }
            *w = Window {
                start: now,
                printed: 0,
                held: 0,
            };
        }
        let print = w.printed < self.per_window;
        if print {
            w.printed += 1;
        } else {
            w.held = w.held.saturating_add(1);
        }
        Admit { print, held_before }
    }

    /// Summaries of the windows that ended by `now` with lines held back
    /// (so that the last second of a flood is summed up even when no event
    /// of its code follows); those windows are forgotten. Call about once
    /// a second.
    pub fn flush(&self, now: Instant) -> Vec<Held> {
        let Ok(mut codes) = self.codes.lock() else {
            return Vec::new();
        };
        let mut out = Vec::new();
        codes.retain(|&code, w| {
            let age = now.saturating_duration_since(w.start);
            if age < WINDOW {
                return true;
            }
            if w.held > 0 {
                out.push(Held {
                    code,
                    events: w.held,
                    over_s: age.as_secs_f64(),
                });
            }
            false
        });
        out.sort_by_key(|h| h.code);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t0: Instant, n: u64) -> Instant {
        t0 + Duration::from_millis(n)
    }

    /// A flood of one code prints the allowance each second and sums up
    /// the rest once, in the next line of that code or at the flush.
    #[test]
    fn a_flood_prints_its_allowance_and_a_count_of_the_rest() {
        let limit = LineLimit::new(10);
        let t0 = Instant::now();
        let first: Vec<Admit> = (0..1000)
            .map(|i| limit.admit("malformed", ms(t0, i / 2)))
            .collect();
        assert_eq!(first.iter().filter(|a| a.print).count(), 10);
        assert!(first.iter().all(|a| a.held_before.is_none()));
        let next = limit.admit("malformed", ms(t0, 1000));
        assert!(next.print);
        assert_eq!(next.held_before.map(|h| h.events), Some(990));
        // Nine more print in the new window, the rest are held, and the
        // flush a second later sums them up and forgets the code.
        let printed = (0..100)
            .filter(|i| limit.admit("malformed", ms(t0, 1001 + i)).print)
            .count();
        assert_eq!(printed, 9);
        assert!(limit.flush(ms(t0, 1500)).is_empty(), "window not ended");
        let held = limit.flush(ms(t0, 2000));
        assert_eq!(held.len(), 1);
        assert_eq!((held[0].code, held[0].events), ("malformed", 91));
        assert!(held[0].line().starts_with("91 more `malformed` events"));
        assert!(limit.flush(ms(t0, 3000)).is_empty(), "told once");
        assert!(limit.admit("malformed", ms(t0, 3000)).print);
    }

    /// Codes are limited apart: a flood of one does not silence another,
    /// and a code under its allowance is never held.
    #[test]
    fn each_code_has_its_own_allowance() {
        let limit = LineLimit::new(3);
        let t0 = Instant::now();
        for _ in 0..50 {
            limit.admit("malformed", t0);
        }
        for i in 0..3 {
            assert!(limit.admit("seq_gap", ms(t0, i)).print);
        }
        assert!(!limit.admit("seq_gap", ms(t0, 5)).print);
        let held = limit.flush(ms(t0, 1000));
        let counts: Vec<(&str, u64)> = held.iter().map(|h| (h.code, h.events)).collect();
        assert_eq!(counts, vec![("malformed", 47), ("seq_gap", 1)]);
        // Few lines a second are all printed.
        for s in 0..5 {
            assert!(limit.admit("fit_failed", ms(t0, 2000 + 1000 * s)).print);
        }
        assert!(limit.flush(ms(t0, 9000)).is_empty());
    }
}
