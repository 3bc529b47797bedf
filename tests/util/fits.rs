//! Collecting final fits from a [`FitStream`], with a bound on the wait.

use afmfit::daemon::client::FitStream;
use afmfit::wire::{FitMsg, Stage};
use std::collections::HashMap;
use std::hash::Hash;
use std::time::{Duration, Instant};

/// How often a read without a quiet bound looks at its deadline.
const POLL: Duration = Duration::from_secs(1);

/// When to stop waiting for fits: once none has come for `quiet` (if
/// set), or once `within` has passed since the start (if set).
#[derive(Clone, Copy, Debug)]
pub struct Wait {
    quiet: Option<Duration>,
    within: Option<Duration>,
}

impl Wait {
    /// Until no fit arrives for `t`.
    pub fn quiet(t: Duration) -> Wait {
        Wait {
            quiet: Some(t),
            within: None,
        }
    }

    /// Until `t` has passed since the start, through quiet spells (the
    /// stream is polled every second).
    pub fn within(t: Duration) -> Wait {
        Wait {
            quiet: None,
            within: Some(t),
        }
    }

    /// And never longer than `t` since the start.
    pub fn at_most(self, t: Duration) -> Wait {
        Wait {
            within: Some(t),
            ..self
        }
    }
}

/// Reads `fits` into `state` with `take` until `enough(state)` or `wait`
/// ends.
async fn read<S>(
    fits: &FitStream,
    wait: Wait,
    state: &mut S,
    enough: impl Fn(&S) -> bool,
    mut take: impl FnMut(&mut S, FitMsg),
) {
    let t0 = Instant::now();
    while !enough(state) {
        if wait.within.is_some_and(|w| t0.elapsed() >= w) {
            break;
        }
        match fits.next(wait.quiet.unwrap_or(POLL)).await {
            Some(f) => take(state, f),
            None if wait.quiet.is_some() => break,
            None => {}
        }
    }
}

/// What a read gave: the final fits in arrival order, and every message
/// read (approach-stage previews and finals not kept included).
#[derive(Debug, Default)]
pub struct Fits {
    pub finals: Vec<FitMsg>,
    pub all: Vec<FitMsg>,
}

/// Reads until `want` final fits that `keep` accepts have arrived (or
/// `wait` ends); a repeated final counts again.
pub async fn collect_finals_where(
    fits: &FitStream,
    want: usize,
    wait: Wait,
    keep: impl Fn(&FitMsg) -> bool,
) -> Fits {
    let mut got = Fits::default();
    read(
        fits,
        wait,
        &mut got,
        |g| g.finals.len() >= want,
        |g, f| {
            if f.stage == Stage::Final && keep(&f) {
                g.finals.push(f.clone());
            }
            g.all.push(f);
        },
    )
    .await;
    got
}

/// Reads until `want` final fits have arrived (or `wait` ends).
pub async fn collect_finals(fits: &FitStream, want: usize, wait: Wait) -> Fits {
    collect_finals_where(fits, want, wait, |_| true).await
}

/// The final fits by `key`, read until `want` distinct keys have one (or
/// `wait` ends), a repeated key's final replacing the earlier one; and
/// every message read.
pub async fn collect_finals_by<K: Eq + Hash>(
    fits: &FitStream,
    want: usize,
    wait: Wait,
    key: impl Fn(&FitMsg) -> K,
) -> (HashMap<K, FitMsg>, Vec<FitMsg>) {
    let mut got = (HashMap::new(), Vec::new());
    read(
        fits,
        wait,
        &mut got,
        |(finals, _)| finals.len() >= want,
        |(finals, all), f| {
            if f.stage == Stage::Final {
                finals.insert(key(&f), f.clone());
            }
            all.push(f);
        },
    )
    .await;
    got
}

/// The final fits per (curve id, model), read until `want` pairs have one
/// (or `wait` ends).
pub async fn finals_per_curve(
    fits: &FitStream,
    want: usize,
    wait: Wait,
) -> HashMap<(String, String), FitMsg> {
    collect_finals_by(fits, want, wait, |f| {
        (f.curve_id.clone(), f.result.model.clone())
    })
    .await
    .0
}
