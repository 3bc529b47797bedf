//! Step 6: the fit range on the approach, like nanite's `range_x` /
//! `range_type`.

use super::Trace;
use serde::{Deserialize, Serialize};

/// Which part of the approach is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum FitRange {
    /// The whole approach segment (default).
    #[default]
    Full,
    /// Tip positions in [min, max] (m).
    Absolute {
        /// Lower tip position in m.
        min: f64,
        /// Upper tip position in m.
        max: f64,
    },
    /// Tip positions in contact point + [min, max] (m); the pipeline fits
    /// once on the whole segment for the contact point, then refits (as
    /// nanite does, 4 fits in all).
    RelativeToContact {
        /// Lower offset from the contact point in m (e.g. −2e-6).
        min: f64,
        /// Upper offset in m (e.g. 1e-6).
        max: f64,
    },
}

/// The absolute tip-position interval (m) to fit first, within the
/// approach's span. For [`FitRange::RelativeToContact`] this is the full
/// range; the pipeline narrows it once a contact point is known.
pub fn resolve(range: &FitRange, approach: &Trace) -> (f64, f64) {
    let lo = approach
        .tip_position
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let hi = approach
        .tip_position
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    match *range {
        FitRange::Absolute { min, max } if min < max => (min.max(lo), max.min(hi)),
        _ => (lo, hi),
    }
}
