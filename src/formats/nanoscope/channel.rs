//! Channel sections (`\*Ciao force image list`) and the decisions made
//! from their data: which deflection section, the ×256 divisor, fill
//! samples and the height sign (rules in the parent module's doc).

use super::header::{Header, Scaled, Section};
use super::layout::SegPlan;
use crate::curve::SegmentKind;

/// The stored fill value of a 16-bit sample.
pub(super) const FILL: i32 = -32768;

/// What a channel section records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Signal {
    Deflection,
    ZSensor,
    Height,
    Other,
}

/// One `\*Ciao force image list` section.
#[derive(Debug)]
pub(super) struct Channel<'a> {
    pub(super) section: &'a Section,
    pub(super) signal: Signal,
    pub(super) offset: usize,
    pub(super) length: usize,
    pub(super) bytes_per_pixel: usize,
    /// Hard scale per stored step (V/LSB).
    pub(super) per_lsb: f64,
    /// Soft-scale name (`Sens. DeflSens`).
    pub(super) soft: Option<String>,
    pub(super) spring_constant: Option<f64>,
}

impl<'a> Channel<'a> {
    pub(super) fn parse(section: &'a Section) -> Option<Channel<'a>> {
        let image = section.get("@4:Image Data").unwrap_or("");
        let signal = if image.contains("[DeflectionError]") || image.contains("[Deflection]") {
            Signal::Deflection
        } else if image.contains("[ZSensor]") {
            Signal::ZSensor
        } else if image.contains("[Height]") {
            Signal::Height
        } else {
            Signal::Other
        };
        let scale = Scaled::parse(section.get("@4:Z scale").unwrap_or(""));
        Some(Channel {
            section,
            signal,
            offset: count(section.number("Data offset")?)?,
            length: count(section.number("Data length")?)?,
            bytes_per_pixel: section.number("Bytes/pixel").and_then(count).unwrap_or(2),
            per_lsb: scale.per_lsb.filter(|v| v.is_finite()).unwrap_or(f64::NAN),
            soft: scale.soft,
            spring_constant: section
                .number("Spring Constant")
                .filter(|k| k.is_finite() && *k > 0.0),
        })
    }

    /// The stored sample `i` of curve `curve` (no bounds beyond the file's).
    /// Every stored sample of curve `curve` (`per_curve` samples of
    /// `width` bytes) as integers, in storage order; `None` when the block
    /// is not in `bytes`. One pass over the block: the decoding loop then
    /// indexes words instead of checking and converting bytes per sample.
    pub(super) fn words(
        &self,
        bytes: &[u8],
        width: usize,
        per_curve: usize,
        curve: usize,
    ) -> Option<Vec<i32>> {
        let len = per_curve.checked_mul(width)?;
        let start = self.offset.checked_add(curve.checked_mul(len)?)?;
        let block = bytes.get(start..start.checked_add(len)?)?;
        Some(match width {
            2 => block
                .chunks_exact(2)
                .map(|b| i32::from(i16::from_le_bytes([b[0], b[1]])))
                .collect(),
            _ => block
                .chunks_exact(4)
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
        })
    }

    pub(super) fn raw(
        &self,
        bytes: &[u8],
        width: usize,
        per_curve: usize,
        curve: usize,
        i: usize,
    ) -> Option<i32> {
        let at = self.offset + (curve * per_curve + i) * width;
        let b = bytes.get(at..at + width)?;
        Some(match width {
            2 => i32::from(i16::from_le_bytes([b[0], b[1]])),
            _ => i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        })
    }
}

/// A non-negative integer count from a header number.
pub(super) fn count(v: f64) -> Option<usize> {
    (v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 1e15).then_some(v as usize)
}

/// The deflection channel whose spring constant the format implies (see
/// the module doc): the deflection section whose k is nearest
/// `@Sens. ForceDeflSens` ÷ `@Sens. DeflSens` when that is in nN/V, else
/// the first deflection section.
pub(super) fn choose_deflection<'c, 'a>(
    h: &Header,
    channels: &'c [Channel<'a>],
) -> Option<&'c Channel<'a>> {
    let defl: Vec<&Channel> = channels
        .iter()
        .filter(|c| c.signal == Signal::Deflection)
        .collect();
    let k_ctrl = h.soft_scale("Sens. ForceDeflSens").and_then(|(f, unit)| {
        let s = h.length_per_volt("Sens. DeflSens")?;
        (unit.trim() == "nN/V").then(|| f * 1e-9 / s)
    });
    match k_ctrl {
        Some(kc) if kc.is_finite() && kc > 0.0 && defl.len() > 1 => defl
            .iter()
            .filter(|c| c.spring_constant.is_some())
            .min_by(|a, b| {
                let d = |c: &Channel| {
                    c.spring_constant
                        .map_or(f64::INFINITY, |k| (k / kc).ln().abs())
                };
                d(a).total_cmp(&d(b))
            })
            .or(defl.first())
            .copied(),
        _ => defl.first().copied(),
    }
}

/// The one stored word besides `i32::MIN` that is a fill value of channel
/// `c` read with divisor `div`: −32768 (× `div`) for 16-bit counts, none
/// (`i32::MIN` again) otherwise; see [`is_fill`].
pub(super) fn fill_word(c: &Channel, div: f64) -> i32 {
    if c.bytes_per_pixel == 2 {
        // −32768 × 1 or × 256: exact in i32 (any other product is not a
        // whole number, which no stored word equals).
        let w = f64::from(FILL) * div;
        if w.fract() == 0.0 && w >= f64::from(i32::MIN) && w <= f64::from(i32::MAX) {
            return w as i32;
        }
    }
    i32::MIN
}

/// True for a fill sample: `i32::MIN`, or the channel's [`fill_word`].
/// Two integer compares, for the decoding loop.
pub(super) fn is_fill(raw: i32, fill: i32) -> bool {
    raw == i32::MIN || raw == fill
}

/// The divisor of a channel's counts: 256 for 16-bit counts stored × 256
/// in 4-byte words, else 1 (rule in the module doc).
pub(super) fn divisor(
    c: &Channel,
    bytes: &[u8],
    width: usize,
    per_curve: usize,
    n_curves: usize,
    plan: &[SegPlan],
    trigger: Option<(f64, bool)>,
) -> f64 {
    if width != 4 || c.bytes_per_pixel != 2 {
        return 1.0;
    }
    let Some(approach) = plan.iter().find(|s| s.kind == SegmentKind::Approach) else {
        return 1.0;
    };
    let valid = |curve: usize| -> Vec<i32> {
        approach
            .samples
            .iter()
            .filter_map(|s| c.raw(bytes, width, per_curve, curve, s.pos))
            .filter(|&r| r != i32::MIN && r != FILL && r != FILL * 256)
            .collect()
    };
    if let Some((thr, relative)) = trigger {
        let mut ratios: Vec<f64> = (0..n_curves.min(16))
            .filter_map(|curve| {
                let v = valid(curve);
                let peak = *v.iter().max()?;
                let mut head: Vec<i32> = v[..(v.len() / 10).max(1)].to_vec();
                head.sort_unstable();
                let base = if relative {
                    f64::from(head[head.len() / 2])
                } else {
                    0.0
                };
                let r = (f64::from(peak) - base) * c.per_lsb / thr;
                (r.is_finite() && r > 0.0).then_some(r)
            })
            .collect();
        if !ratios.is_empty() {
            ratios.sort_by(f64::total_cmp);
            return if ratios[ratios.len() / 2] > 16.0 {
                256.0
            } else {
                1.0
            };
        }
    }
    let out_of_range = (0..n_curves.min(16)).any(|curve| {
        valid(curve)
            .iter()
            .any(|&r| r > i32::from(i16::MAX) || r < i32::from(i16::MIN))
    });
    if out_of_range {
        256.0
    } else {
        1.0
    }
}

/// −1 when the height channel rises during the approach of curve 0 (the
/// sensor counts up towards the sample), else 1.
pub(super) fn approach_sign(
    c: &Channel,
    bytes: &[u8],
    width: usize,
    per_curve: usize,
    plan: &[SegPlan],
    scale: f64,
    div: f64,
) -> f64 {
    let Some(approach) = plan.iter().find(|s| s.kind == SegmentKind::Approach) else {
        return 1.0;
    };
    let fill = fill_word(c, div);
    let v: Vec<i32> = approach
        .samples
        .iter()
        .filter_map(|s| c.raw(bytes, width, per_curve, 0, s.pos))
        .filter(|&r| !is_fill(r, fill))
        .collect();
    match (v.first(), v.last()) {
        (Some(&a), Some(&b)) if (f64::from(b) - f64::from(a)) * scale > 0.0 => -1.0,
        _ => 1.0,
    }
}
