//! Step 3: subtract the force baseline measured on the non-contact part of
//! the approach (nanite's `correct_force_offset`: the part before the
//! deviation-from-baseline contact estimate), optionally with a linear tilt
//! in tip position fitted on the same part. Applied to approach and retract.

use super::Trace;

/// Corrects `approach` and `retract` in place. Returns the removed
/// (offset N, slope N/m).
pub fn correct(approach: &mut Trace, retract: Option<&mut Trace>, tilt: bool) -> (f64, f64) {
    // nanite estimates the contact on the whole curve (approach, then
    // retract), which clips at the force maximum (after a piezo lag the
    // maximum can lie just past the nominal turn).
    let whole = super::whole_force(approach, retract.as_deref());
    let idp = super::contact_point::deviation_from_baseline(&whole)
        .map(|d| d.0)
        .unwrap_or(0)
        .min(approach.len());
    let (offset, slope, x_ref) = if idp == 0 {
        (approach.force.first().copied().unwrap_or(0.0), 0.0, 0.0)
    } else {
        let f = &approach.force[..idp];
        let x = &approach.tip_position[..idp];
        let n = idp as f64;
        let mf = f.iter().sum::<f64>() / n;
        let mx = x.iter().sum::<f64>() / n;
        let slope = if tilt && idp >= 3 {
            crate::linefit::Line::fit(x, f).map_or(0.0, |l| l.slope)
        } else {
            0.0
        };
        (mf, slope, mx)
    };
    for t in std::iter::once(approach).chain(retract) {
        for (f, x) in t.force.iter_mut().zip(&t.tip_position) {
            *f -= offset + slope * (x - x_ref);
        }
    }
    (offset, slope)
}
