//! Counters, rates and latency percentiles shared by the daemon's threads,
//! and the [`StatusMsg`] built from them.

use super::line_limit::LineLimit;
use crate::wire::{Counters, LatencyStats, LogState, StatusMsg, SCHEMA_VERSION};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Latencies kept for the percentiles.
const LATENCY_WINDOW: usize = 10_000;
/// Errors kept for `last_errors`.
const ERRORS_KEPT: usize = 10;

/// Lock-free counters (one per [`Counters`] field).
#[derive(Default)]
pub struct AtomicCounters {
    /// See [`Counters::segments_received`].
    pub segments_received: AtomicU64,
    /// See [`Counters::bytes_received`].
    pub bytes_received: AtomicU64,
    /// See [`Counters::segments_rejected`].
    pub segments_rejected: AtomicU64,
    /// See [`Counters::segments_dropped`].
    pub segments_dropped: AtomicU64,
    /// See [`Counters::curves_shed`].
    pub curves_shed: AtomicU64,
    /// See [`Counters::curves_completed`].
    pub curves_completed: AtomicU64,
    /// See [`Counters::fits_published`].
    pub fits_published: AtomicU64,
    /// See [`Counters::fits_failed`].
    pub fits_failed: AtomicU64,
    /// See [`Counters::approach_fits_coalesced`].
    pub approach_fits_coalesced: AtomicU64,
    /// See [`Counters::seq_gaps`].
    pub seq_gaps: AtomicU64,
    /// See [`Counters::events`].
    pub events: AtomicU64,
    /// See [`Counters::intake_backpressure`].
    pub intake_backpressure: AtomicU64,
    /// See [`Counters::publish_dropped`].
    pub publish_dropped: AtomicU64,
    /// Messages waiting for the publisher thread.
    pub queue_publish: AtomicU64,
    /// Instruments tracked by the assembler.
    pub instruments: AtomicU64,
    /// Curves started but not complete.
    pub open_curves: AtomicU64,
    /// Bytes of samples held by open curves.
    pub open_curve_bytes: AtomicU64,
    /// Segments waiting in the intake queue.
    pub queue_intake: AtomicU64,
    /// Jobs waiting for a fitting thread.
    pub queue_fit: AtomicU64,
}

/// One of the status counters (a [`Counters`] field), as events and
/// queue policies name the counter they bump.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Counter {
    /// [`Counters::segments_received`].
    SegmentsReceived,
    /// [`Counters::bytes_received`].
    BytesReceived,
    /// [`Counters::segments_rejected`].
    SegmentsRejected,
    /// [`Counters::segments_dropped`].
    SegmentsDropped,
    /// [`Counters::curves_completed`].
    CurvesCompleted,
    /// [`Counters::curves_shed`].
    CurvesShed,
    /// [`Counters::fits_published`].
    FitsPublished,
    /// [`Counters::fits_failed`].
    FitsFailed,
    /// [`Counters::approach_fits_coalesced`].
    ApproachFitsCoalesced,
    /// [`Counters::seq_gaps`].
    SeqGaps,
    /// [`Counters::events`].
    Events,
    /// [`Counters::intake_backpressure`].
    IntakeBackpressure,
    /// [`Counters::publish_dropped`].
    PublishDropped,
}

impl Counter {
    /// Every counter, in the order of [`Counters`]' fields.
    pub const ALL: [Counter; 13] = [
        Counter::SegmentsReceived,
        Counter::BytesReceived,
        Counter::SegmentsRejected,
        Counter::SegmentsDropped,
        Counter::CurvesCompleted,
        Counter::CurvesShed,
        Counter::FitsPublished,
        Counter::FitsFailed,
        Counter::ApproachFitsCoalesced,
        Counter::SeqGaps,
        Counter::Events,
        Counter::IntakeBackpressure,
        Counter::PublishDropped,
    ];

    /// Its name in the status message.
    pub fn name(self) -> &'static str {
        match self {
            Counter::SegmentsReceived => "segments_received",
            Counter::BytesReceived => "bytes_received",
            Counter::SegmentsRejected => "segments_rejected",
            Counter::SegmentsDropped => "segments_dropped",
            Counter::CurvesShed => "curves_shed",
            Counter::CurvesCompleted => "curves_completed",
            Counter::FitsPublished => "fits_published",
            Counter::FitsFailed => "fits_failed",
            Counter::ApproachFitsCoalesced => "approach_fits_coalesced",
            Counter::SeqGaps => "seq_gaps",
            Counter::Events => "events",
            Counter::IntakeBackpressure => "intake_backpressure",
            Counter::PublishDropped => "publish_dropped",
        }
    }
}

impl AtomicCounters {
    /// Adds `n` to a counter, saturating at `u64::MAX` (a counter never
    /// wraps, whatever a message claims).
    pub fn add(c: &AtomicU64, n: u64) {
        let _ = c.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |v| {
            Some(v.saturating_add(n))
        });
    }

    /// The atomic behind `c`.
    pub fn get(&self, c: Counter) -> &AtomicU64 {
        match c {
            Counter::SegmentsReceived => &self.segments_received,
            Counter::BytesReceived => &self.bytes_received,
            Counter::SegmentsRejected => &self.segments_rejected,
            Counter::SegmentsDropped => &self.segments_dropped,
            Counter::CurvesShed => &self.curves_shed,
            Counter::CurvesCompleted => &self.curves_completed,
            Counter::FitsPublished => &self.fits_published,
            Counter::FitsFailed => &self.fits_failed,
            Counter::ApproachFitsCoalesced => &self.approach_fits_coalesced,
            Counter::SeqGaps => &self.seq_gaps,
            Counter::Events => &self.events,
            Counter::IntakeBackpressure => &self.intake_backpressure,
            Counter::PublishDropped => &self.publish_dropped,
        }
    }

    /// Adds `n` to counter `c` (saturating).
    pub fn bump(&self, c: Counter, n: u64) {
        Self::add(self.get(c), n);
    }

    fn snapshot(&self) -> Counters {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Counters {
            segments_received: g(&self.segments_received),
            bytes_received: g(&self.bytes_received),
            segments_rejected: g(&self.segments_rejected),
            segments_dropped: g(&self.segments_dropped),
            curves_shed: g(&self.curves_shed),
            curves_completed: g(&self.curves_completed),
            fits_published: g(&self.fits_published),
            fits_failed: g(&self.fits_failed),
            approach_fits_coalesced: g(&self.approach_fits_coalesced),
            seq_gaps: g(&self.seq_gaps),
            events: g(&self.events),
            intake_backpressure: g(&self.intake_backpressure),
            publish_dropped: g(&self.publish_dropped),
        }
    }
}

/// Everything the status queryable reports.
pub struct Status {
    started: Instant,
    /// The counters.
    pub counters: AtomicCounters,
    latencies: Mutex<VecDeque<f64>>,
    errors: Mutex<VecDeque<String>>,
    rates: Mutex<VecDeque<(Instant, u64, u64)>>,
    /// The limit on printed event lines (see [`LineLimit`]).
    pub lines: LineLimit,
}

impl Default for Status {
    fn default() -> Self {
        Status {
            started: Instant::now(),
            counters: AtomicCounters::default(),
            latencies: Mutex::new(VecDeque::with_capacity(LATENCY_WINDOW)),
            errors: Mutex::new(VecDeque::new()),
            rates: Mutex::new(VecDeque::new()),
            lines: LineLimit::default(),
        }
    }
}

/// The p50, p90 and p99 (nearest rank, index `round((n - 1) p)` of the
/// sorted values) and the maximum of `v`, ms, found by selection rather
/// than a sort: the status queryable answers in O(n), so that a peer
/// asking for the status as fast as it can costs the fitter little (a full
/// sort of the 10,000 latencies took most of a query's 0.5 ms).
fn latency_stats(mut v: Vec<f64>) -> LatencyStats {
    let n = v.len();
    let mut stats = LatencyStats {
        count: n as u64,
        ..LatencyStats::default()
    };
    if n == 0 {
        return stats;
    }
    let rank = |p: f64| (((n - 1) as f64 * p).round() as usize).min(n - 1);
    let (i50, i90, i99) = (rank(0.5), rank(0.9), rank(0.99));
    // Each selection leaves the smaller values before its index, so the
    // next (lower) rank is searched in that part only.
    let (_, p99, _) = v.select_nth_unstable_by(i99, f64::total_cmp);
    stats.p99_ms = *p99;
    let (_, p90, _) = v[..=i99].select_nth_unstable_by(i90, f64::total_cmp);
    stats.p90_ms = *p90;
    let (_, p50, _) = v[..=i90].select_nth_unstable_by(i50, f64::total_cmp);
    stats.p50_ms = *p50;
    stats.max_ms = v.iter().copied().max_by(f64::total_cmp).unwrap_or(0.0);
    stats
}

impl Status {
    /// Records one publish latency, s.
    pub fn latency(&self, seconds: f64) {
        if let Ok(mut l) = self.latencies.lock() {
            if l.len() == LATENCY_WINDOW {
                l.pop_front();
            }
            l.push_back(seconds * 1e3);
        }
    }

    /// Records an error text for `last_errors`.
    pub fn error(&self, text: String) {
        if let Ok(mut e) = self.errors.lock() {
            if e.len() == ERRORS_KEPT {
                e.pop_front();
            }
            e.push_back(text);
        }
    }

    /// Samples the counters for the rates, and prints the summaries of
    /// event lines held back (see [`LineLimit::flush`]); call about once a
    /// second.
    pub fn tick(&self) {
        for held in self.lines.flush(Instant::now()) {
            held.warn();
        }
        let c = self.counters.snapshot();
        if let Ok(mut r) = self.rates.lock() {
            let now = Instant::now();
            r.push_back((now, c.segments_received, c.fits_published));
            while r.len() > 2 && now.duration_since(r[0].0) > Duration::from_secs(10) {
                r.pop_front();
            }
        }
    }

    /// The status message.
    pub fn message(&self, fitter: &str, log: LogState) -> StatusMsg {
        let counters = self.counters.snapshot();
        let latency = latency_stats(
            self.latencies
                .lock()
                .map(|l| l.iter().copied().collect())
                .unwrap_or_default(),
        );
        let (segments_per_s, fits_per_s) = self
            .rates
            .lock()
            .ok()
            .and_then(|r| {
                let (a, b) = (r.front()?, r.back()?);
                let dt = b.0.duration_since(a.0).as_secs_f64();
                (dt > 0.0).then(|| ((b.1 - a.1) as f64 / dt, (b.2 - a.2) as f64 / dt))
            })
            .unwrap_or((0.0, 0.0));
        StatusMsg {
            schema_version: SCHEMA_VERSION,
            fitter: fitter.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            queue_intake: self.counters.queue_intake.load(Ordering::Relaxed),
            queue_fit: self.counters.queue_fit.load(Ordering::Relaxed),
            queue_publish: self.counters.queue_publish.load(Ordering::Relaxed),
            instruments: self.counters.instruments.load(Ordering::Relaxed),
            open_curves: self.counters.open_curves.load(Ordering::Relaxed),
            open_curve_bytes: self.counters.open_curve_bytes.load(Ordering::Relaxed),
            counters,
            segments_per_s,
            fits_per_s,
            latency,
            log,
            last_errors: self
                .errors
                .lock()
                .map(|e| e.iter().cloned().collect())
                .unwrap_or_default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The percentiles found by selection are those of the sorted values
    /// (nearest rank), for sizes around the ranks' rounding and for ties.
    #[test]
    fn latency_percentiles_by_selection_equal_the_sorted_ones() {
        let sorted_stats = |v: &[f64]| {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            let at = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
            (at(0.5), at(0.9), at(0.99), s[s.len() - 1])
        };
        let mut x = 12345u64;
        for n in [1usize, 2, 3, 10, 99, 100, 101, 1000, 10_000] {
            let v: Vec<f64> = (0..n)
                .map(|_| {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((x >> 40) % 500) as f64 / 7.0
                })
                .collect();
            let got = latency_stats(v.clone());
            assert_eq!(got.count, n as u64);
            assert_eq!(
                (got.p50_ms, got.p90_ms, got.p99_ms, got.max_ms),
                sorted_stats(&v),
                "n = {n}"
            );
        }
        let empty = latency_stats(Vec::new());
        assert_eq!((empty.count, empty.p99_ms, empty.max_ms), (0, 0.0, 0.0));
    }

    /// Each counter's name is its field in the status message, and bumps
    /// only it.
    #[test]
    fn counters_are_named_as_published() {
        let published = serde_json::to_value(Counters::default()).unwrap();
        let fields: Vec<&str> = published
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let names: Vec<&str> = Counter::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(names, fields);
        for (i, c) in Counter::ALL.into_iter().enumerate() {
            let a = AtomicCounters::default();
            a.bump(c, (i + 1) as u64);
            let snap = serde_json::to_value(a.snapshot()).unwrap();
            assert_eq!(snap[c.name()], (i + 1) as u64);
            let total: u64 = snap
                .as_object()
                .unwrap()
                .values()
                .filter_map(serde_json::Value::as_u64)
                .sum();
            assert_eq!(total, (i + 1) as u64, "{}", c.name());
        }
    }
}
