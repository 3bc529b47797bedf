//! The daemon's events, typed. Each [`Event`] knows its code (the
//! `code` of the published [`EventMsg`]), its level and the counter it
//! bumps; [`emit`] is the one place that bumps the counter, traces the
//! event, keeps a warning for the status's `last_errors`, and makes the
//! message that is logged and published.
//!
//! Counters of queues (a segment that waited for room, a curve shed) are
//! bumped where it happens; the `backpressure` and `overload` events only
//! report them, at most once a second.

use super::status::{Counter, Status};
use crate::wire::{EventLevel, EventMsg, SCHEMA_VERSION};

/// Why a segment was refused before it reached the assembler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// An encoding other than JSON or CBOR (`unknown_encoding`).
    UnknownEncoding,
    /// More than `max_message_bytes` (`too_large`).
    TooLarge,
    /// It did not decode or did not validate; `code` is the wire error's
    /// ([`crate::wire::WireError::code`]: `malformed`, `schema_version`,
    /// `invalid_segment`).
    Decode {
        /// The wire error's code.
        code: &'static str,
    },
    /// Published on another instrument's key (`key_mismatch`).
    KeyMismatch,
}

/// Something the fitter tells its clients about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// The fitter is up (`started`).
    Started,
    /// The fitter is stopping (`stopping`).
    Stopping,
    /// An unfinished log from an earlier run was recovered
    /// (`log_recovered`).
    LogRecovered,
    /// A segment was refused before assembly (counted in
    /// `segments_rejected`).
    Rejected(Rejection),
    /// Segments are missing from an instrument's sequence (`seq_gap`,
    /// counted in `seq_gaps` by the number missing).
    SeqGap {
        /// Segments missing.
        missing: u64,
    },
    /// A sequence number too far from the last one: a new run
    /// (`seq_restart`).
    SeqRestart,
    /// A duplicate or out-of-order segment, refused (`seq_repeat`, counted
    /// in `segments_rejected`).
    SeqRepeat,
    /// A segment of a curve that has no approach here, refused
    /// (`orphan_segment`, counted in `segments_rejected`).
    OrphanSegment,
    /// A segment out of order within its curve; the curve is dropped
    /// (`segment_order`, counted in `segments_rejected`).
    SegmentOrder,
    /// An unfinished curve was dropped (`incomplete_curve`).
    IncompleteCurve,
    /// A segment changed the instrument's calibration for its later
    /// curves (`calibration_changed`).
    CalibrationChanged,
    /// The intake queue was full: segments waited, instruments were
    /// slowed down (`backpressure`; each wait is counted in
    /// `intake_backpressure` when it happens).
    Backpressure,
    /// The fit queue was full: curves were shed (`overload`; each shed
    /// curve is counted in `curves_shed` when it is shed).
    Overload,
    /// A final fit failed on its input (`fit_failed`; the fits are counted
    /// in `fits_failed` when they are published).
    FitFailed,
    /// The pipeline was changed (`config_changed`).
    ConfigChanged,
    /// A configuration change was refused (`config_rejected`).
    ConfigRejected,
}

impl Event {
    /// The published code.
    pub fn code(&self) -> &'static str {
        match self {
            Event::Started => "started",
            Event::Stopping => "stopping",
            Event::LogRecovered => "log_recovered",
            Event::Rejected(r) => match r {
                Rejection::UnknownEncoding => "unknown_encoding",
                Rejection::TooLarge => "too_large",
                Rejection::Decode { code } => code,
                Rejection::KeyMismatch => "key_mismatch",
            },
            Event::SeqGap { .. } => "seq_gap",
            Event::SeqRestart => "seq_restart",
            Event::SeqRepeat => "seq_repeat",
            Event::OrphanSegment => "orphan_segment",
            Event::SegmentOrder => "segment_order",
            Event::IncompleteCurve => "incomplete_curve",
            Event::CalibrationChanged => "calibration_changed",
            Event::Backpressure => "backpressure",
            Event::Overload => "overload",
            Event::FitFailed => "fit_failed",
            Event::ConfigChanged => "config_changed",
            Event::ConfigRejected => "config_rejected",
        }
    }

    /// How serious it is: changes the fitter made or was asked for are
    /// `info`; everything about input it refused, lost or could not keep
    /// up with is a `warning`.
    pub fn level(&self) -> EventLevel {
        match self {
            Event::Started | Event::Stopping | Event::CalibrationChanged | Event::ConfigChanged => {
                EventLevel::Info
            }
            Event::LogRecovered
            | Event::Rejected(_)
            | Event::SeqGap { .. }
            | Event::SeqRestart
            | Event::SeqRepeat
            | Event::OrphanSegment
            | Event::SegmentOrder
            | Event::IncompleteCurve
            | Event::Backpressure
            | Event::Overload
            | Event::FitFailed
            | Event::ConfigRejected => EventLevel::Warning,
        }
    }

    /// The counter emitting it bumps, and by how much.
    pub fn counter(&self) -> Option<(Counter, u64)> {
        match self {
            Event::Rejected(_) | Event::SeqRepeat | Event::OrphanSegment | Event::SegmentOrder => {
                Some((Counter::SegmentsRejected, 1))
            }
            Event::SeqGap { missing } => Some((Counter::SeqGaps, *missing)),
            _ => None,
        }
    }
}

/// Emits `event`: bumps its counter, traces it (at most
/// [`LINES_PER_CODE_PER_S`](super::line_limit::LINES_PER_CODE_PER_S)
/// lines per code and second, the rest summed up; a warning is also kept
/// for the status's `last_errors`), and returns the message to put out
/// (the caller logs and publishes it; the outbox counts it in `events`).
pub fn emit(
    status: &Status,
    fitter: &str,
    event: Event,
    instrument: Option<&str>,
    curve_id: Option<&str>,
    seq: Option<u64>,
    message: String,
) -> EventMsg {
    if let Some((counter, n)) = event.counter() {
        status.counters.bump(counter, n);
    }
    let (code, level) = (event.code(), event.level());
    // The printed lines are limited per code (a flood of junk must not
    // fill the journal); the event itself always goes out and to the log.
    let admit = status.lines.admit(code, std::time::Instant::now());
    if let Some(held) = admit.held_before {
        held.warn();
    }
    match level {
        EventLevel::Info if admit.print => tracing::info!(code, "{message}"),
        EventLevel::Info => {}
        _ => {
            if admit.print {
                tracing::warn!(code, "{message}");
            }
            status.error(format!("{code}: {message}"));
        }
    }
    EventMsg {
        schema_version: SCHEMA_VERSION,
        fitter: fitter.to_string(),
        time_ns: super::now_ns(),
        level,
        code: code.to_string(),
        instrument: instrument.map(str::to_string),
        curve_id: curve_id.map(str::to_string),
        seq,
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;

    /// Every code is one the published schema documents (or one the
    /// daemon has always sent), each event says which counter it bumps,
    /// and emitting bumps it once.
    #[test]
    fn events_know_their_code_level_and_counter() {
        let documented = include_str!("../wire/messages.rs");
        let extra = [
            "seq_restart",
            "segment_order",
            "calibration_changed",
            "too_large",
            "log_recovered",
            "backpressure",
        ];
        for e in [
            Event::Started,
            Event::Stopping,
            Event::LogRecovered,
            Event::Rejected(Rejection::UnknownEncoding),
            Event::Rejected(Rejection::TooLarge),
            Event::Rejected(Rejection::Decode { code: "malformed" }),
            Event::Rejected(Rejection::KeyMismatch),
            Event::SeqGap { missing: 3 },
            Event::SeqRestart,
            Event::SeqRepeat,
            Event::OrphanSegment,
            Event::SegmentOrder,
            Event::IncompleteCurve,
            Event::CalibrationChanged,
            Event::Backpressure,
            Event::Overload,
            Event::FitFailed,
            Event::ConfigChanged,
            Event::ConfigRejected,
        ] {
            let code = e.code();
            assert!(
                documented.contains(&format!("`{code}`")) || extra.contains(&code),
                "{code}"
            );
            let status = Status::default();
            let msg = emit(&status, "f", e, Some("i"), None, Some(1), "m".into());
            assert_eq!((msg.code.as_str(), msg.level), (code, e.level()));
            let c = &status.counters;
            let (rejected, gaps) = (
                c.segments_rejected.load(Ordering::Relaxed),
                c.seq_gaps.load(Ordering::Relaxed),
            );
            match e.counter() {
                Some((Counter::SegmentsRejected, 1)) => assert_eq!((rejected, gaps), (1, 0)),
                Some((Counter::SeqGaps, 3)) => assert_eq!((rejected, gaps), (0, 3)),
                None => assert_eq!((rejected, gaps), (0, 0)),
                other => panic!("{code}: {other:?}"),
            }
            let warned = !status
                .message("f", Default::default())
                .last_errors
                .is_empty();
            assert_eq!(warned, e.level() != EventLevel::Info, "{code}");
        }
        assert_eq!(
            Event::Rejected(Rejection::Decode {
                code: "schema_version"
            })
            .code(),
            "schema_version"
        );
    }
}
