//! What afmformats' own exports (`.tab` text, `.h5` HDF5) share: the
//! metadata keys (SI already), how the `segment` column numbers the
//! segments of each imaging mode, and how a calibration override rescales
//! the stored force.

use super::ReadOptions;
use crate::curve::{Metadata, Segment, SegmentKind};
use serde_json::{Map, Value};

/// The segments numbered 0, 1, … by the `segment` column of an export in
/// imaging mode `mode`: force-distance approach, retract; creep-compliance
/// approach, pause, retract; stress-relaxation pause, approach, pause,
/// retract. Errors name an unknown mode.
pub(super) fn segment_kinds(mode: &str) -> Result<&'static [SegmentKind], String> {
    match mode {
        "force-distance" => Ok(&[SegmentKind::Approach, SegmentKind::Retract]),
        "creep-compliance" => Ok(&[
            SegmentKind::Approach,
            SegmentKind::Pause,
            SegmentKind::Retract,
        ]),
        "stress-relaxation" => Ok(&[
            SegmentKind::Pause,
            SegmentKind::Approach,
            SegmentKind::Pause,
            SegmentKind::Retract,
        ]),
        other => Err(format!("unknown imaging mode {other:?}")),
    }
}

/// Curve metadata from afmformats' keys (`spring constant` N/m,
/// `sensitivity` m/V, `speed approach`/`speed retract` m/s, `rate approach`
/// Hz, `setpoint` N, `position x`/`position y` m, `grid index x`/`y`,
/// `instrument`, `software` + `software version`, `date` + `time`);
/// `format` names the export.
pub(super) fn metadata(m: &Map<String, Value>, format: &str) -> Metadata {
    let num = |k: &str| m.get(k).and_then(Value::as_f64).filter(|v| v.is_finite());
    let text = |k: &str| m.get(k).and_then(Value::as_str).map(str::to_string);
    let grid = |k: &str| {
        m.get(k)
            .and_then(Value::as_u64)
            .and_then(|v| u32::try_from(v).ok())
    };
    let software = match (text("software"), text("software version")) {
        (Some(s), Some(v)) => Some(format!("{s} {v}")),
        (s, v) => s.or(v),
    };
    let date = match (text("date"), text("time")) {
        (Some(d), Some(t)) => Some(format!("{d} {t}")),
        (d, t) => d.or(t),
    };
    Metadata {
        spring_constant: num("spring constant"),
        sensitivity: num("sensitivity"),
        tip_radius: None,
        speed_approach: num("speed approach"),
        speed_retract: num("speed retract"),
        sampling_rate: num("rate approach"),
        setpoint: num("setpoint"),
        position_x: num("position x"),
        position_y: num("position y"),
        grid_index: grid("grid index x").zip(grid("grid index y")),
        instrument: text("instrument"),
        software,
        date,
        format: Some(format.into()),
        modulus_reported: None,
    }
}

/// The curve index an export stores (`enum`), if any.
pub(super) fn curve_index(m: &Map<String, Value>) -> Option<usize> {
    m.get("enum")
        .and_then(Value::as_u64)
        .and_then(|i| usize::try_from(i).ok())
}

/// Applies a [`ReadOptions`] spring constant or sensitivity: it replaces
/// the file's and, when the file states its own, rescales the stored force
/// by the ratio (force = deflection voltage · sensitivity · k).
pub(super) fn apply_calibration(meta: &mut Metadata, segments: &mut [Segment], opts: &ReadOptions) {
    let mut scale = 1.0;
    if let Some(k) = opts.spring_constant {
        if let Some(old) = meta.spring_constant.filter(|v| *v != 0.0) {
            scale *= k / old;
        }
        meta.spring_constant = Some(k);
    }
    if let Some(sens) = opts.sensitivity {
        if let Some(old) = meta.sensitivity.filter(|v| *v != 0.0) {
            scale *= sens / old;
        }
        meta.sensitivity = Some(sens);
    }
    if scale != 1.0 {
        for s in segments {
            s.force.iter_mut().for_each(|f| *f *= scale);
        }
    }
}
