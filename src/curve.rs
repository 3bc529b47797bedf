//! The data model: a force [`Curve`] made of [`Segment`]s with per-sample
//! columns, and the per-curve [`Metadata`] the fit needs.
//!
//! Everything here is SI: seconds, metres, newtons, N/m, m/V, Pa. Readers
//! convert at the edge (see [`crate::formats`]); nothing downstream converts.

use serde::{Deserialize, Serialize};

/// What a segment of a force curve is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SegmentKind {
    /// Tip moves toward the sample (extend).
    Approach,
    /// Tip moves away from the sample.
    Retract,
    /// Tip is held (constant force or constant height), e.g. creep
    /// compliance or stress relaxation curves.
    Pause,
}

impl std::fmt::Display for SegmentKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SegmentKind::Approach => "approach",
            SegmentKind::Retract => "retract",
            SegmentKind::Pause => "pause",
        })
    }
}

impl std::str::FromStr for SegmentKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "approach" | "extend" => Ok(SegmentKind::Approach),
            "retract" => Ok(SegmentKind::Retract),
            "pause" => Ok(SegmentKind::Pause),
            _ => Err(format!(
                "unknown segment kind {s:?}; expected approach, retract or pause"
            )),
        }
    }
}

/// One segment of a force curve: parallel sample columns of equal length.
///
/// Columns a file does not have are empty vectors. At least one of
/// `force`, `deflection` or `deflection_volts` must be present, and one of
/// `tip_position`, `height_measured` or `height_piezo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Approach, retract or pause.
    pub kind: SegmentKind,
    /// What the source calls the segment, where the kind alone does not
    /// say what happened in it: `modulation` (JPK microrheology, NanoScope
    /// ramp scripts), `oscillation` and `relaxation` (Optics11 DMA),
    /// `hold` (NanoScope holds and script holds). `None` for plain
    /// approach, retract and pause segments. The fits look only at the
    /// kind: a named segment is held ([`SegmentKind::Pause`]) for them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The oscillation of a modulation or oscillation segment, as the
    /// source states it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modulation: Option<Modulation>,
    /// Sample time in s (from curve start unless the source says otherwise).
    pub time: Vec<f64>,
    /// Measured (closed-loop sensor) cantilever base height in m.
    pub height_measured: Vec<f64>,
    /// Piezo (commanded) height in m.
    pub height_piezo: Vec<f64>,
    /// Cantilever deflection in m.
    pub deflection: Vec<f64>,
    /// Cantilever deflection in V (needs the sensitivity in m/V).
    pub deflection_volts: Vec<f64>,
    /// Force in N (= spring constant × deflection).
    pub force: Vec<f64>,
    /// Tip position in m (= height + force / spring constant), if the source
    /// gives it directly.
    pub tip_position: Vec<f64>,
}

impl Segment {
    /// An empty segment of the given kind.
    pub fn new(kind: SegmentKind) -> Self {
        Segment {
            kind,
            name: None,
            modulation: None,
            time: Vec::new(),
            height_measured: Vec::new(),
            height_piezo: Vec::new(),
            deflection: Vec::new(),
            deflection_volts: Vec::new(),
            force: Vec::new(),
            tip_position: Vec::new(),
        }
    }

    /// Number of samples (the length of the longest column).
    pub fn len(&self) -> usize {
        [
            self.time.len(),
            self.height_measured.len(),
            self.height_piezo.len(),
            self.deflection.len(),
            self.deflection_volts.len(),
            self.force.len(),
            self.tip_position.len(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0)
    }

    /// True when the segment holds no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The segment's name if it has one, else its kind (`modulation`,
    /// `approach`).
    pub fn label(&self) -> String {
        self.name.clone().unwrap_or_else(|| self.kind.to_string())
    }
}

/// The oscillation a modulation segment applies, SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Modulation {
    /// Frequency in Hz.
    pub frequency: f64,
    /// Amplitude (zero to peak) in m, of the height or indentation the
    /// instrument modulates; `None` when the source gives none, or gives it
    /// in another unit (a NanoScope script's force or volt amplitudes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<f64>,
}

/// Indenter geometry, with the parameters its force law needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Indenter {
    /// Sphere (or paraboloid) of radius `radius` in m.
    Sphere {
        /// Tip radius in m.
        radius: f64,
    },
    /// Cone with half opening angle `half_angle` in rad.
    Cone {
        /// Half opening angle in rad.
        half_angle: f64,
    },
    /// Three-sided pyramid with face inclination `face_angle` in rad.
    Pyramid3 {
        /// Face inclination angle in rad.
        face_angle: f64,
    },
}

/// Per-curve metadata, SI units. `None` means "not known".
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// Cantilever spring constant in N/m.
    pub spring_constant: Option<f64>,
    /// Deflection sensitivity in m/V.
    pub sensitivity: Option<f64>,
    /// Tip radius in m (spherical indenters).
    pub tip_radius: Option<f64>,
    /// Approach speed in m/s (positive), as the instrument reports it.
    pub speed_approach: Option<f64>,
    /// Retract speed in m/s (positive).
    pub speed_retract: Option<f64>,
    /// Sampling rate in Hz.
    pub sampling_rate: Option<f64>,
    /// Force set point in N.
    pub setpoint: Option<f64>,
    /// Position of the curve in a map, x in m.
    pub position_x: Option<f64>,
    /// Position of the curve in a map, y in m.
    pub position_y: Option<f64>,
    /// Grid index (column, row) in a map.
    pub grid_index: Option<(u32, u32)>,
    /// Instrument name or serial.
    pub instrument: Option<String>,
    /// Acquisition software and version.
    pub software: Option<String>,
    /// Acquisition date and time as the file states it.
    pub date: Option<String>,
    /// File format that produced the curve (reader name).
    pub format: Option<String>,
    /// Effective modulus E/(1−ν²) in Pa that the instrument's own fit
    /// reported (Optics11 `E[eff]`); kept for comparison, never used by the
    /// fits. Left out of serialized metadata when unknown.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modulus_reported: Option<f64>,
}

/// A force curve: segments in acquisition order plus metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// Where the curve came from (path as given, or a stream id).
    pub source: String,
    /// Index of the curve within its source (0-based).
    pub index: usize,
    /// Segments in acquisition order.
    pub segments: Vec<Segment>,
    /// Metadata in SI units.
    pub meta: Metadata,
}

impl Curve {
    /// The first segment of the given kind.
    pub fn segment(&self, kind: SegmentKind) -> Option<&Segment> {
        self.segments.iter().find(|s| s.kind == kind)
    }

    /// A short human-readable name: `source#index`.
    pub fn name(&self) -> String {
        format!("{}#{}", self.source, self.index)
    }
}
