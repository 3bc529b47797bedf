//! The wire contract: the messages afmfit receives and sends, and their
//! two encodings. Bytes ↔ types only; no transport (that is
//! [`crate::daemon`]).
//!
//! | message | direction | key (default prefix `afm`) |
//! |---|---|---|
//! | [`SegmentMsg`] | in | `afm/<instrument>/segments` |
//! | [`FitMsg`] | out | `afm/<instrument>/fits/<model>` |
//! | [`FittedCurveMsg`] | out | `afm/<instrument>/fitted/<model>` |
//! | [`EventMsg`] | out | `afm/<instrument>/events`, `afm/fitter/<id>/events` |
//! | [`StatusMsg`] | query reply | `afm/fitter/<id>/status` |
//!
//! Every message carries `schema_version` ([`SCHEMA_VERSION`]). The JSON
//! Schemas in `schemas/` are generated from these types ([`schema`]) and a
//! test fails when the committed files and the types disagree.
//!
//! Encodings, named in zenoh's `encoding` field ([`WireEncoding`]):
//! `application/json` (any language, any zenoh client) and
//! `application/cbor` (RFC 8949), where sample arrays may be RFC 8746
//! typed arrays (tag 86, float64 little endian; also 82, 81, 85) or plain
//! CBOR arrays of numbers. Both decode to the same [`SegmentMsg`].
//!
//! ```
//! use afmfit::wire::{SegmentMsg, WireEncoding};
//! let mut seg = SegmentMsg::new("inst1", "c0", 0, "approach".parse().unwrap(), 1);
//! seg.height_measured_m = Some(vec![2e-6, 1e-6, 0.0]);
//! seg.force_N = Some(vec![0.0, 0.0, 1e-9]);
//! seg.spring_constant_N_per_m = Some(0.05);
//! for enc in [WireEncoding::Json, WireEncoding::Cbor] {
//!     let bytes = seg.encode(enc);
//!     assert_eq!(SegmentMsg::decode(&bytes, enc).unwrap(), seg);
//! }
//! ```

mod cbor;
mod messages;
pub mod schema;

pub use messages::{
    Counters, EventLevel, EventMsg, FitMsg, FittedCurveMsg, LatencyStats, LogState, Stage,
    StatusMsg,
};

use crate::curve::{Curve, Metadata, Modulation, Segment, SegmentKind};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Version of the message schemas. A message with another version is
/// rejected with a reason naming both.
pub const SCHEMA_VERSION: u32 = 1;

/// How a payload is encoded; the zenoh `encoding` of the sample says it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WireEncoding {
    /// `application/json`: UTF-8 JSON, one object.
    Json,
    /// `application/cbor`: one CBOR map with the same keys as the JSON.
    Cbor,
}

impl WireEncoding {
    /// From a zenoh encoding string (`application/json`, `application/cbor`,
    /// optionally with a `;schema` suffix). `None` for anything else.
    pub fn from_mime(mime: &str) -> Option<Self> {
        let base = mime.split(';').next().unwrap_or("").trim();
        match base {
            "application/json" | "text/json" => Some(WireEncoding::Json),
            "application/cbor" => Some(WireEncoding::Cbor),
            _ => None,
        }
    }

    /// The zenoh encoding string.
    pub fn mime(self) -> &'static str {
        match self {
            WireEncoding::Json => "application/json",
            WireEncoding::Cbor => "application/cbor",
        }
    }

    /// The MCAP message encoding (`json`, `cbor`).
    pub fn mcap(self) -> &'static str {
        match self {
            WireEncoding::Json => "json",
            WireEncoding::Cbor => "cbor",
        }
    }

    /// From an MCAP message encoding.
    pub fn from_mcap(s: &str) -> Option<Self> {
        match s {
            "json" => Some(WireEncoding::Json),
            "cbor" => Some(WireEncoding::Cbor),
            _ => None,
        }
    }
}

/// Why a message could not be decoded or is not acceptable. The message
/// says what was expected and what was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    /// Not valid JSON/CBOR, or the wrong fields or types.
    #[error("malformed {encoding} message: {reason}")]
    Malformed {
        /// `json` or `cbor`.
        encoding: &'static str,
        /// What the decoder found.
        reason: String,
    },
    /// `schema_version` is not [`SCHEMA_VERSION`].
    #[error("schema_version {found} is not supported (this fitter speaks {expected})")]
    SchemaVersion {
        /// Version in the message.
        found: u32,
        /// Version this build speaks.
        expected: u32,
    },
    /// The message decodes but its content is not usable (lengths, NaN…).
    #[error("{0}")]
    Invalid(String),
}

impl WireError {
    /// Short machine-readable code for events and counters.
    pub fn code(&self) -> &'static str {
        match self {
            WireError::Malformed { .. } => "malformed",
            WireError::SchemaVersion { .. } => "schema_version",
            WireError::Invalid(_) => "invalid_segment",
        }
    }
}

/// One segment of a force curve as an instrument publishes it: approach
/// first, then (pause and) retract, each as soon as it completes. SI units;
/// unit in every field name.
///
/// Columns are parallel arrays of equal length. At least one of `force_N`,
/// `deflection_m`, `deflection_V` and one of `tip_position_m`,
/// `height_measured_m`, `height_piezo_m` must be given. The spring constant
/// and sensitivity, when left out, are those of the last segment of the
/// same instrument that had them (publish calibration once per run); the
/// other metadata belong to the curve and are taken from its own segments.
#[allow(non_snake_case)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "afmfit.Segment")]
pub struct SegmentMsg {
    /// Schema version, must be 1.
    pub schema_version: u32,
    /// Instrument id (also the second chunk of the key expression); letters,
    /// digits, `_`, `-`, `.`.
    pub instrument: String,
    /// Curve id, unique per instrument and run (e.g. `map3/0042`).
    pub curve_id: String,
    /// Index of the curve in its run or map (0-based).
    pub curve_index: u64,
    /// Index of this segment within the curve (0 = approach).
    pub segment_index: u32,
    /// Segment kind.
    pub kind: SegmentKind,
    /// What the instrument calls the segment where the kind alone does
    /// not say it (`modulation`, `oscillation`, `relaxation`, `hold`);
    /// such a segment is usually a `pause`. Optional: added within
    /// schema_version 1, so a fitter built before it refuses a message
    /// that carries it (unknown field), and takes one without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Frequency of the oscillation a modulation segment applies, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub modulation_frequency_Hz: Option<f64>,
    /// Amplitude (zero to peak) of that oscillation, m (height or
    /// indentation); only with `modulation_frequency_Hz`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub modulation_amplitude_m: Option<f64>,
    /// Sequence number, per instrument, +1 for each segment published; gaps
    /// and repeats are reported as events.
    pub seq: u64,
    /// True when this segment completes the curve. When absent, a retract
    /// completes the curve. Give `false` on a retract that more segments
    /// of the same curve follow (a stepped ramp script's first retract, a
    /// hold after the retract): segments after the one that completed a
    /// curve are refused (`orphan_segment`). Give `true` on a last segment
    /// that is not a retract.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last: Option<bool>,
    /// Instrument time of the first sample, ns since the Unix epoch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestamp_ns: Option<u64>,
    /// Sampling rate, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub sampling_rate_Hz: Option<f64>,
    /// Sample time, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub time_s: Option<Vec<f64>>,
    /// Measured (sensor) cantilever base height, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub height_measured_m: Option<Vec<f64>>,
    /// Piezo (commanded) height, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub height_piezo_m: Option<Vec<f64>>,
    /// Cantilever deflection, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub deflection_m: Option<Vec<f64>>,
    /// Cantilever deflection, V (needs `sensitivity_m_per_V`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub deflection_V: Option<Vec<f64>>,
    /// Force, N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub force_N: Option<Vec<f64>>,
    /// Tip position, m (height + deflection), if the instrument computes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::column")]
    #[schemars(with = "Option<Vec<f64>>")]
    pub tip_position_m: Option<Vec<f64>>,
    /// Cantilever spring constant, N/m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub spring_constant_N_per_m: Option<f64>,
    /// Deflection sensitivity, m/V.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub sensitivity_m_per_V: Option<f64>,
    /// Tip radius, m (spherical indenters).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub tip_radius_m: Option<f64>,
    /// Piezo speed of this segment, m/s (positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub speed_m_per_s: Option<f64>,
    /// Map position x, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub position_x_m: Option<f64>,
    /// Map position y, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(with = "cbor::number")]
    #[schemars(with = "Option<f64>")]
    pub position_y_m: Option<f64>,
    /// Map grid index `[column, row]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_index: Option<[u32; 2]>,
    /// Where the curve came from (a file path when replayed), free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// The sample columns of a [`SegmentMsg`], in field order. The checks walk
/// this list.
pub(crate) const COLUMN_FIELDS: [&str; 7] = [
    "time_s",
    "height_measured_m",
    "height_piezo_m",
    "deflection_m",
    "deflection_V",
    "force_N",
    "tip_position_m",
];

impl SegmentMsg {
    /// A segment with only its identity set; columns and calibration empty.
    pub fn new(
        instrument: &str,
        curve_id: &str,
        curve_index: u64,
        kind: SegmentKind,
        seq: u64,
    ) -> Self {
        SegmentMsg {
            schema_version: SCHEMA_VERSION,
            instrument: instrument.to_string(),
            curve_id: curve_id.to_string(),
            curve_index,
            segment_index: 0,
            kind,
            name: None,
            modulation_frequency_Hz: None,
            modulation_amplitude_m: None,
            seq,
            last: None,
            timestamp_ns: None,
            sampling_rate_Hz: None,
            time_s: None,
            height_measured_m: None,
            height_piezo_m: None,
            deflection_m: None,
            deflection_V: None,
            force_N: None,
            tip_position_m: None,
            spring_constant_N_per_m: None,
            sensitivity_m_per_V: None,
            tip_radius_m: None,
            speed_m_per_s: None,
            position_x_m: None,
            position_y_m: None,
            grid_index: None,
            source: None,
        }
    }

    /// The column called `name`, if present.
    pub fn column(&self, name: &str) -> Option<&Vec<f64>> {
        match name {
            "time_s" => self.time_s.as_ref(),
            "height_measured_m" => self.height_measured_m.as_ref(),
            "height_piezo_m" => self.height_piezo_m.as_ref(),
            "deflection_m" => self.deflection_m.as_ref(),
            "deflection_V" => self.deflection_V.as_ref(),
            "force_N" => self.force_N.as_ref(),
            "tip_position_m" => self.tip_position_m.as_ref(),
            _ => None,
        }
    }

    /// Encodes the message. JSON keeps every f64 exactly (shortest
    /// round-trip form); CBOR writes columns as RFC 8746 float64-LE typed
    /// arrays.
    pub fn encode(&self, enc: WireEncoding) -> Vec<u8> {
        match enc {
            // Serialising plain data with string keys cannot fail.
            WireEncoding::Json => serde_json::to_vec(self).unwrap_or_default(),
            WireEncoding::Cbor => cbor::encode_segment(self),
        }
    }

    /// Decodes and checks the schema version and the column lengths. The
    /// physical checks (NaN, calibration, contact) come later, in the
    /// pipeline, which names the curve.
    pub fn decode(bytes: &[u8], enc: WireEncoding) -> Result<Self, WireError> {
        let msg: SegmentMsg = match enc {
            // The version is looked at separately only when the message
            // does not parse (a newer schema may have new fields), so good
            // messages are parsed once.
            WireEncoding::Json => serde_json::from_slice(bytes).map_err(|e| {
                check_version_json(bytes)
                    .err()
                    .unwrap_or(WireError::Malformed {
                        encoding: "json",
                        reason: e.to_string(),
                    })
            })?,
            WireEncoding::Cbor => cbor::decode_segment(bytes)?,
        };
        msg.check()?;
        Ok(msg)
    }

    /// Structural checks every decoded segment must pass.
    fn check(&self) -> Result<(), WireError> {
        if self.schema_version != SCHEMA_VERSION {
            return Err(WireError::SchemaVersion {
                found: self.schema_version,
                expected: SCHEMA_VERSION,
            });
        }
        let name = format!(
            "{}/{} segment {}",
            self.instrument, self.curve_id, self.segment_index
        );
        if !valid_id(&self.instrument) {
            return Err(WireError::Invalid(format!(
                "{name}: instrument id {:?} must be 1-64 letters, digits, '_', '-' or '.'",
                self.instrument
            )));
        }
        if self.curve_id.is_empty() || self.curve_id.len() > 256 {
            return Err(WireError::Invalid(format!(
                "{name}: curve_id must be 1-256 characters"
            )));
        }
        let mut len = None;
        for field in COLUMN_FIELDS {
            if let Some(c) = self.column(field) {
                match len {
                    None => len = Some((field, c.len())),
                    Some((first, n)) if n != c.len() => {
                        return Err(WireError::Invalid(format!(
                            "{name}: column {field} has {} samples but {first} has {n}",
                            c.len()
                        )))
                    }
                    Some(_) => {}
                }
            }
        }
        if self.force_N.is_none() && self.deflection_m.is_none() && self.deflection_V.is_none() {
            return Err(WireError::Invalid(format!(
                "{name}: no force column (one of force_N, deflection_m, deflection_V is needed)"
            )));
        }
        if self.tip_position_m.is_none()
            && self.height_measured_m.is_none()
            && self.height_piezo_m.is_none()
        {
            return Err(WireError::Invalid(format!(
                "{name}: no position column (one of tip_position_m, height_measured_m, height_piezo_m is needed)"
            )));
        }
        Ok(())
    }

    /// Number of samples (length of the columns).
    pub fn len(&self) -> usize {
        COLUMN_FIELDS
            .iter()
            .find_map(|f| self.column(f).map(Vec::len))
            .unwrap_or(0)
    }

    /// True when the segment has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// True when this segment completes its curve (`last`, else a retract).
    pub fn completes_curve(&self) -> bool {
        self.last.unwrap_or(self.kind == SegmentKind::Retract)
    }

    /// The columns as a [`Segment`] of the data model.
    pub fn to_segment(&self) -> Segment {
        let take = |c: &Option<Vec<f64>>| c.clone().unwrap_or_default();
        Segment {
            kind: self.kind,
            name: self.name.clone(),
            modulation: self.modulation_frequency_Hz.map(|frequency| Modulation {
                frequency,
                amplitude: self.modulation_amplitude_m,
            }),
            time: take(&self.time_s),
            height_measured: take(&self.height_measured_m),
            height_piezo: take(&self.height_piezo_m),
            deflection: take(&self.deflection_m),
            deflection_volts: take(&self.deflection_V),
            force: take(&self.force_N),
            tip_position: take(&self.tip_position_m),
        }
    }

    /// The segments of `curve` as messages, in order, with the curve's
    /// calibration and position on each. `seq` is the sequence number of
    /// the first one; the rest count up.
    pub fn from_curve(
        curve: &Curve,
        instrument: &str,
        curve_id: &str,
        seq: u64,
    ) -> Vec<SegmentMsg> {
        let n = curve.segments.len();
        curve
            .segments
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let mut m = SegmentMsg::new(
                    instrument,
                    curve_id,
                    curve.index as u64,
                    s.kind,
                    // Wraps past u64::MAX (a run restarted by the fitter's
                    // sequence rules), never panics.
                    seq.wrapping_add(i as u64),
                );
                m.segment_index = i as u32;
                m.name.clone_from(&s.name);
                m.modulation_frequency_Hz = s.modulation.map(|x| x.frequency);
                m.modulation_amplitude_m = s.modulation.and_then(|x| x.amplitude);
                let col = |v: &Vec<f64>| (!v.is_empty()).then(|| v.clone());
                m.time_s = col(&s.time);
                m.height_measured_m = col(&s.height_measured);
                m.height_piezo_m = col(&s.height_piezo);
                m.deflection_m = col(&s.deflection);
                m.deflection_V = col(&s.deflection_volts);
                m.force_N = col(&s.force);
                m.tip_position_m = col(&s.tip_position);
                let meta = &curve.meta;
                m.spring_constant_N_per_m = meta.spring_constant;
                m.sensitivity_m_per_V = meta.sensitivity;
                m.tip_radius_m = meta.tip_radius;
                m.sampling_rate_Hz = meta.sampling_rate;
                m.speed_m_per_s = match s.kind {
                    SegmentKind::Approach => meta.speed_approach,
                    SegmentKind::Retract => meta.speed_retract,
                    SegmentKind::Pause => None,
                };
                m.position_x_m = meta.position_x;
                m.position_y_m = meta.position_y;
                m.grid_index = meta.grid_index.map(|(a, b)| [a, b]);
                m.source = Some(curve.source.clone());
                // Say where the curve ends when its kind alone would not:
                // a curve that ends without a retract still completes, and
                // a retract with more segments after it (a ramp script's
                // stepped retract, a hold after it) does not.
                let last = i + 1 == n;
                if last != (s.kind == SegmentKind::Retract) {
                    m.last = Some(last);
                }
                m
            })
            .collect()
    }

    /// Fills `meta` with the calibration and position this segment carries
    /// (fields it leaves out are kept).
    pub fn apply_metadata(&self, meta: &mut Metadata) {
        let set = |dst: &mut Option<f64>, v: Option<f64>| {
            if v.is_some() {
                *dst = v;
            }
        };
        set(&mut meta.spring_constant, self.spring_constant_N_per_m);
        set(&mut meta.sensitivity, self.sensitivity_m_per_V);
        set(&mut meta.tip_radius, self.tip_radius_m);
        set(&mut meta.sampling_rate, self.sampling_rate_Hz);
        set(&mut meta.position_x, self.position_x_m);
        set(&mut meta.position_y, self.position_y_m);
        match self.kind {
            SegmentKind::Approach => set(&mut meta.speed_approach, self.speed_m_per_s),
            SegmentKind::Retract => set(&mut meta.speed_retract, self.speed_m_per_s),
            SegmentKind::Pause => {}
        }
        if let Some([a, b]) = self.grid_index {
            meta.grid_index = Some((a, b));
        }
        meta.instrument = Some(self.instrument.clone());
    }
}

/// The curve id of curve `index` of the file `source`: `source#index`, as
/// `afmfit-replay`, `afmfit demo` and `afmfit watch` send it, kept within
/// the 256 bytes a curve id may have (a longer `source` keeps its end,
/// after `…`).
///
/// ```
/// assert_eq!(afmfit::wire::curve_id("map 1/ü.csv", 3), "map 1/ü.csv#3");
/// let long = "d/".repeat(200) + "x.jpk-force";
/// let id = afmfit::wire::curve_id(&long, 12);
/// assert!(id.len() <= 256 && id.starts_with('…') && id.ends_with("x.jpk-force#12"));
/// ```
pub fn curve_id(source: &str, index: usize) -> String {
    const MAX: usize = 256;
    let suffix = format!("#{index}");
    if source.len() + suffix.len() <= MAX {
        return format!("{source}{suffix}");
    }
    let ellipsis = "…";
    let mut start = source.len() - (MAX - suffix.len() - ellipsis.len());
    while !source.is_char_boundary(start) {
        start += 1;
    }
    format!("{ellipsis}{}{suffix}", &source[start..])
}

/// Instrument and fitter ids: 1-64 of `[A-Za-z0-9_.-]`, so they are one
/// key-expression chunk.
pub fn valid_id(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
}

/// A wrong `schema_version` gets its own error even when the rest of the
/// message would not parse (a newer schema may have new fields).
fn check_version_json(bytes: &[u8]) -> Result<(), WireError> {
    #[derive(Deserialize)]
    struct Version {
        schema_version: Option<u32>,
    }
    if let Ok(Version {
        schema_version: Some(v),
    }) = serde_json::from_slice::<Version>(bytes)
    {
        if v != SCHEMA_VERSION {
            return Err(WireError::SchemaVersion {
                found: v,
                expected: SCHEMA_VERSION,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
