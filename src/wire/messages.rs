//! The messages afmfit sends: fits, fitted curves, events, status. Always
//! JSON (they are small, and every tool can plot JSON).

#[allow(unused_imports)] // named by the doc link the schema's description quotes
use crate::fit::{FitResult, FitRow};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Which part of the curve a result is based on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Approach only, published as soon as the approach arrived (η from the
    /// approach, flagged `eta_jump_unavailable`, for the KVM model).
    Approach,
    /// The complete curve; equal to `afmfit fit` on the same curve.
    Final,
}

/// One fit of one model to one curve, as published on
/// `<prefix>/<instrument>/fits/<model>`: the curve's identity, then every
/// field of the batch table (`model`, `status`, `E_Pa`, …, see
/// [`FitResult`]), with units in the names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "afmfit.Fit")]
pub struct FitMsg {
    /// Schema version, 1.
    pub schema_version: u32,
    /// Id of the fitter that produced it.
    pub fitter: String,
    /// Instrument id from the segments.
    pub instrument: String,
    /// Curve id from the segments.
    pub curve_id: String,
    /// Curve index from the segments.
    pub curve_index: u64,
    /// `source` of the segments, if they carried one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Map grid index `[column, row]` of the curve, from its segments
    /// (absent for single curves); what a live map places the fit by.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_index: Option<[u32; 2]>,
    /// Stage position `[x, y]` of the curve, m, from its segments
    /// (`position_x_m`, `position_y_m`; absent unless both are given);
    /// what a live map over stage position places the fit by.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<[f64; 2]>,
    /// `approach` (early result) or `final` (whole curve).
    pub stage: Stage,
    /// Sequence number of the segment that triggered this fit.
    pub seq: u64,
    /// Fitter wall clock when that segment arrived, ns since the Unix epoch.
    pub received_ns: u64,
    /// Fitter wall clock when the fit finished, ns since the Unix epoch.
    pub fitted_ns: u64,
    /// The result (flattened: `model`, `status`, `reason`, parameters…).
    #[serde(flatten)]
    pub result: FitRow,
}

/// The measured curve and the fitted model, decimated for plotting
/// (`fitted_curve_points`, default 100), on
/// `<prefix>/<instrument>/fitted/<model>`. In Foxglove: an XY plot of
/// `force_N` and `model_force_N` against `indentation_m`.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "afmfit.FittedCurve")]
pub struct FittedCurveMsg {
    /// Schema version, 1.
    pub schema_version: u32,
    /// Instrument id.
    pub instrument: String,
    /// Curve id.
    pub curve_id: String,
    /// Curve index.
    pub curve_index: u64,
    /// Model key.
    pub model: String,
    /// Stage of the fit drawn.
    pub stage: Stage,
    /// Indentation `contact_point - tip_position`, m (negative before contact).
    pub indentation_m: Vec<f64>,
    /// Measured force after baseline correction, N.
    pub force_N: Vec<f64>,
    /// Fitted model force at the same points, N.
    pub model_force_N: Vec<f64>,
}

/// How serious an event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventLevel {
    /// Something changed (config, log file rotated).
    Info,
    /// Input was rejected or a fit was shed; the fitter goes on.
    Warning,
    /// The fitter itself has a problem (log not writable…).
    Error,
}

/// Something the fitter wants clients to know, on
/// `<prefix>/<instrument>/events` (about an instrument's input) or
/// `<prefix>/fitter/<id>/events` (about the fitter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "afmfit.Event")]
pub struct EventMsg {
    /// Schema version, 1.
    pub schema_version: u32,
    /// Fitter id.
    pub fitter: String,
    /// Fitter wall clock, ns since the Unix epoch.
    pub time_ns: u64,
    /// Severity.
    pub level: EventLevel,
    /// Short code: `malformed`, `schema_version`, `invalid_segment`,
    /// `unknown_encoding`, `key_mismatch`, `seq_gap`, `seq_repeat`,
    /// `orphan_segment`, `incomplete_curve`, `fit_failed`, `config_changed`,
    /// `config_rejected`, `log_error`, `overload`, `started`, `stopping`;
    /// from `afmfit watch` (`fitter` = `afmfit-watch`): `unreadable_file`,
    /// `unreadable_curve`.
    pub code: String,
    /// Instrument concerned, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instrument: Option<String>,
    /// Curve concerned, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve_id: Option<String>,
    /// Sequence number concerned, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// Human-readable reason.
    pub message: String,
}

/// Counters since start.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Counters {
    /// Segment samples received (good or bad).
    pub segments_received: u64,
    /// Bytes of segment payload received.
    pub bytes_received: u64,
    /// Segments rejected (see events).
    pub segments_rejected: u64,
    /// Segments dropped before they were logged. Always 0: a full intake
    /// queue applies backpressure instead (see `intake_backpressure`);
    /// kept so that clients reading it go on working.
    pub segments_dropped: u64,
    /// Curves completed (final stage published, fitted or shed).
    pub curves_completed: u64,
    /// Curves not fitted because the fitter was behind (published with
    /// status `shed`; their raw segments are logged).
    pub curves_shed: u64,
    /// Fit messages published.
    pub fits_published: u64,
    /// Fits whose status is not `ok`.
    pub fits_failed: u64,
    /// Approach-stage fits skipped or dropped because the curve's final
    /// fit was queued or published first.
    pub approach_fits_coalesced: u64,
    /// Sequence gaps seen (segments missing).
    pub seq_gaps: u64,
    /// Events published.
    pub events: u64,
    /// Segments that found the intake queue full and waited for room: the
    /// fitter then holds zenoh's receive thread, so the instruments'
    /// publishers (congestion control `Block`) slow down. Nothing received
    /// is dropped before it is logged.
    pub intake_backpressure: u64,
    /// Messages (fits, fitted curves, events) logged but not sent to zenoh
    /// because the publisher's queue was full (`publish_queue_bytes`), e.g.
    /// behind a stalled subscriber.
    pub publish_dropped: u64,
}

/// Publish-to-result latency, ms: from the arrival of the segment that
/// completes a fit's input to the fit being published.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LatencyStats {
    /// Fits measured (last 10,000 kept).
    pub count: u64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 90th percentile, ms.
    pub p90_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Maximum, ms.
    pub max_ms: f64,
}

/// State of the MCAP log.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LogState {
    /// File being written, if any.
    pub file: Option<String>,
    /// Messages written since start.
    pub messages_written: u64,
    /// Messages that could not be written.
    pub messages_dropped: u64,
    /// Write errors since start.
    pub errors: u64,
    /// Last write error.
    pub last_error: Option<String>,
    /// Messages waiting in the log's queue for the writer (approximate).
    #[serde(default)]
    pub queue_depth: u64,
    /// Messages that found the log's queue full since start: the thread
    /// that logged them (intake or publisher) waited for the writer, so the
    /// fits behind them waited too. Non-zero means the disk under the log
    /// is too slow for the curve rate at times.
    #[serde(default)]
    pub queue_waits: u64,
}

/// Reply of the status queryable `<prefix>/fitter/<id>/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "afmfit.Status")]
pub struct StatusMsg {
    /// Schema version, 1.
    pub schema_version: u32,
    /// Fitter id.
    pub fitter: String,
    /// afmfit version.
    pub version: String,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Counters since start.
    pub counters: Counters,
    /// Segments waiting to be assembled and fitted.
    pub queue_intake: u64,
    /// Curves waiting for a fitter thread.
    pub queue_fit: u64,
    /// Messages waiting for the publisher thread.
    pub queue_publish: u64,
    /// Instruments the fitter tracks now (at most `max_instruments`; idle
    /// ones are forgotten after `instrument_idle_s`).
    pub instruments: u64,
    /// Curves started but not complete.
    pub open_curves: u64,
    /// Bytes of samples held by open curves (at most
    /// `max_open_curve_bytes`).
    pub open_curve_bytes: u64,
    /// Segments per second over the last 10 s.
    pub segments_per_s: f64,
    /// Fits published per second over the last 10 s.
    pub fits_per_s: f64,
    /// Latency percentiles.
    pub latency: LatencyStats,
    /// MCAP log.
    pub log: LogState,
    /// The last (up to 10) errors, newest last.
    pub last_errors: Vec<String>,
}
