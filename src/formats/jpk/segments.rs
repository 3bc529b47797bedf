//! Reading one segment: its kind, duration and columns in SI units, and
//! the facts the curve's metadata is made of.

use super::archive::Archive;
use super::channels::{count, Conv, FORCE_CHANNEL};
use super::layout::SegNode;
use super::view::View;
use crate::curve::{Modulation, Segment, SegmentKind};
use crate::formats::{FormatError, ReadOptions};

/// Channels accepted for `height_measured` (slot `nominal`, m).
const MEASURED_CHANNELS: [&str; 3] = [
    "strainGaugeHeight",
    "capacitiveSensorHeight",
    "measuredHeight",
];
/// Channels accepted for `height_piezo` (slot `calibrated`, m).
const PIEZO_CHANNELS: [&str; 2] = ["height", "head-height"];

/// Per-segment facts the curve metadata needs.
#[derive(Debug, Clone)]
pub(super) struct SegInfo {
    pub(super) kind: SegmentKind,
    /// Actual duration in s.
    pub(super) duration: f64,
    /// Number of samples.
    pub(super) points: usize,
    /// Planned duration (`settings.segment-settings.duration`) in s.
    pub(super) planned_duration: Option<f64>,
    pub(super) z_start: Option<f64>,
    pub(super) z_end: Option<f64>,
    pub(super) setpoint_volts: Option<f64>,
    pub(super) time_stamp: Option<String>,
    pub(super) spring_constant: Option<f64>,
    pub(super) sensitivity: Option<f64>,
}

/// `linspace(t0, t0 + duration, n, endpoint=False)` as numpy computes it.
fn time_column(t0: f64, duration: f64, n: usize) -> Vec<f64> {
    let stop = t0 + duration;
    let step = (stop - t0) / n as f64;
    (0..n).map(|i| i as f64 * step + t0).collect()
}

pub(super) fn read_segment(
    arc: &mut Archive<'_>,
    view: &View<'_>,
    node: &SegNode,
    opts: &ReadOptions,
    t0: f64,
    ctx: &str,
) -> Result<(Segment, SegInfo), FormatError> {
    let name = arc.name;
    let bad = |reason: String| FormatError::malformed(name, format!("{ctx}: {reason}"));
    let style = view
        .get("force-segment-header.settings.style")
        .or_else(|| view.get("force-segment-header.settings.segment-settings.style"))
        .map(str::trim);
    let kind = match style {
        Some("extend") => SegmentKind::Approach,
        Some("retract") => SegmentKind::Retract,
        Some("pause") => SegmentKind::Pause,
        // Microrheology protocols oscillate the tip about a held position
        // between approach and retract: a held segment for the fitting
        // (the approach and the retract are as in any curve), named, with
        // its frequency and amplitude (below).
        Some("modulation") => SegmentKind::Pause,
        Some(other) => return Err(bad(format!("unknown segment style {other:?}"))),
        None => return Err(bad("no force-segment-header.settings.style".into())),
    };
    let planned_duration = view.get_f64("force-segment-header.settings.segment-settings.duration");
    let duration = view
        .get_f64("force-segment-header.duration")
        .or(planned_duration)
        .ok_or_else(|| bad("no force-segment-header.duration".into()))?;
    if !duration.is_finite() {
        return Err(bad(format!("non-finite duration {duration}")));
    }
    let segment_points = match view.get("force-segment-header.num-points") {
        Some(v) => Some(count(v).ok_or_else(|| bad(format!("invalid num-points {v:?}")))?),
        None => None,
    };
    let sensitivity = opts.sensitivity.or_else(|| {
        view.get_f64("channel.vDeflection.conversion-set.conversion.distance.scaling.multiplier")
    });
    let spring_constant = opts.spring_constant.or_else(|| {
        view.get_f64("channel.vDeflection.conversion-set.conversion.force.scaling.multiplier")
    });

    let conv = Conv {
        view,
        name,
        ctx,
        opts,
    };
    let mut seg = Segment::new(kind);
    if style == Some("modulation") {
        // `sine-z-modulation-segment-settings`: `frequency` in Hz and
        // `amplitude` in m of the z (height) sine, in the segment
        // settings (from shared-data/header.properties in maps).
        seg.name = Some("modulation".into());
        let settings = "force-segment-header.settings.segment-settings";
        seg.modulation = view
            .get_f64(&format!("{settings}.frequency"))
            .filter(|f| f.is_finite() && *f > 0.0)
            .map(|frequency| Modulation {
                frequency,
                amplitude: view
                    .get_f64(&format!("{settings}.amplitude"))
                    .filter(|a| a.is_finite()),
            });
    }
    match node.channels.get(FORCE_CHANNEL) {
        Some(&entry) => {
            if sensitivity.is_none() {
                return Err(missing(name, "sensitivity", "--sensitivity"));
            }
            if spring_constant.is_none() {
                return Err(missing(name, "spring constant", "--spring-constant"));
            }
            seg.force = conv.column(arc, FORCE_CHANNEL, entry, "force", segment_points)?;
        }
        None if segment_points == Some(0) => {}
        None => return Err(bad(format!("no {FORCE_CHANNEL} channel"))),
    }
    let first_of = |names: &[&str]| {
        node.channels
            .iter()
            .find(|(ch, _)| names.contains(&ch.as_str()))
            .map(|(ch, &i)| (ch.clone(), i))
    };
    if let Some((ch, entry)) = first_of(&MEASURED_CHANNELS) {
        seg.height_measured = conv.column(arc, &ch, entry, "nominal", segment_points)?;
    }
    if let Some((ch, entry)) = first_of(&PIEZO_CHANNELS) {
        seg.height_piezo = conv.column(arc, &ch, entry, "calibrated", segment_points)?;
    }
    if seg.height_measured.is_empty() && seg.height_piezo.is_empty() && segment_points != Some(0) {
        return Err(bad(format!(
            "no height channel (one of {} or {})",
            MEASURED_CHANNELS.join(", "),
            PIEZO_CHANNELS.join(", ")
        )));
    }
    let n = segment_points.unwrap_or(seg.force.len());
    for (what, col) in [
        ("force (vDeflection)", &seg.force),
        ("height (measured)", &seg.height_measured),
        ("height (piezo)", &seg.height_piezo),
    ] {
        if !col.is_empty() && col.len() != n {
            return Err(bad(format!(
                "inconsistent lengths: {what} has {} samples, the segment {n}",
                col.len()
            )));
        }
    }
    seg.time = time_column(t0, duration, n);
    let info = SegInfo {
        kind,
        duration,
        points: n,
        planned_duration,
        z_start: view.get_f64("force-segment-header.settings.segment-settings.z-start"),
        z_end: view.get_f64("force-segment-header.settings.segment-settings.z-end"),
        setpoint_volts: view.get_f64("force-segment-header.settings.segment-settings.setpoint"),
        time_stamp: view
            .get("force-segment-header.time-stamp")
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty()),
        spring_constant,
        sensitivity,
    };
    Ok((seg, info))
}

fn missing(name: &str, what: &str, flag: &str) -> FormatError {
    FormatError::MissingMetadata {
        path: name.to_string(),
        what: what.to_string(),
        flag: flag.to_string(),
    }
}
