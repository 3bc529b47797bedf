//! Viscosity from the force jump at the turning point (model.md §3, second
//! estimator). The dashpot force flips sign when the tip reverses, so the
//! force drops by
//!
//! F_jump = α2 · η · (v_approach + v_retract) · √(R · δ_max)
//!
//! plus what the Maxwell arm relaxes during the turnaround (tip held at
//! δ_max for t_hold):
//!
//! ΔF_M = F_D(E1, δ_max) · [exp(−α1 t_ind/λ) − exp(−α1 (t_ind + t_hold)/λ)].
//!
//! Lines are fitted to the last [`N_LINE`] approach points and to the first
//! [`N_LINE`] retract points after the turnaround (force against tip
//! position) and evaluated at the turning point; their difference is the
//! measured jump. Its standard error comes from the two intercepts.

use crate::models::{ding, kvm, Geometry};
use crate::preprocess::Trace;

/// Points in each line fit.
pub const N_LINE: usize = 20;

/// A measured force jump.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jump {
    /// Measured drop in force, N (approach line − retract line at the turn).
    pub force_jump: f64,
    /// Standard error of `force_jump`, N.
    pub force_jump_stderr: f64,
    /// Tip position at the turning point, m.
    pub x_turn: f64,
    /// Time the tip was held at the turning point, s (0 without time stamps).
    pub hold_time: f64,
}

/// Least-squares line y = a + b·(x − x0); returns (a, stderr of a).
fn line_at(x: &[f64], y: &[f64], x0: f64) -> Option<(f64, f64)> {
    if x.len() < 4 {
        return None;
    }
    let line = crate::linefit::Line::fit(x, y)?;
    Some((line.at(x0), line.stderr_at(x, y, x0)))
}

/// Measures the jump between `approach` and `retract` (forces in N, tip
/// positions in m). Errors with a reason when the retract is too short or
/// the turnaround cannot be found.
pub fn measure(approach: &Trace, retract: &Trace) -> Result<Jump, String> {
    let na = approach.len();
    if na < N_LINE {
        return Err(format!(
            "approach has {na} points, {N_LINE} needed for the jump"
        ));
    }
    let xa = &approach.tip_position[na - N_LINE..];
    let fa = &approach.force[na - N_LINE..];
    let Some(&x_turn) = approach.tip_position.last() else {
        return Err("empty approach".into());
    };
    // End of the turnaround: deepest retract point in the first part of
    // the retract (the hold keeps the tip there).
    let early = (retract.len() / 3).max(N_LINE + 1).min(retract.len());
    let x_min_r = retract.tip_position[..early]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let j0 = retract.tip_position[..early]
        .iter()
        .rposition(|x| *x <= x_min_r)
        .ok_or("retract has no points")?;
    let start = j0 + 1;
    if retract.len() < start + N_LINE {
        return Err(format!(
            "retract has {} points after the turnaround, {N_LINE} needed",
            retract.len().saturating_sub(start)
        ));
    }
    let xr = &retract.tip_position[start..start + N_LINE];
    let fr = &retract.force[start..start + N_LINE];
    let (a_app, s_app) =
        line_at(xa, fa, x_turn).ok_or("approach end has no spread in tip position")?;
    let (a_ret, s_ret) =
        line_at(xr, fr, x_turn).ok_or("retract start has no spread in tip position")?;
    let hold_time = match (approach.time.last(), retract.time.get(j0)) {
        (Some(ta), Some(tr)) => (tr - ta).max(0.0),
        _ => 0.0,
    };
    let jump = Jump {
        force_jump: a_app - a_ret,
        force_jump_stderr: (s_app * s_app + s_ret * s_ret).sqrt(),
        x_turn,
        hold_time,
    };
    if !(jump.force_jump.is_finite() && jump.force_jump_stderr.is_finite()) {
        return Err("force jump is not finite".into());
    }
    Ok(jump)
}

/// η (Pa·s) and its standard error from a jump, for contact point `c`
/// (m), approach and retract speeds (m/s), with the Maxwell relaxation
/// during the hold subtracted when `maxwell = Some((E1 Pa, λ s, t_ind s))`.
pub fn viscosity(
    jump: &Jump,
    c: f64,
    v_approach: f64,
    v_retract: f64,
    g: &Geometry,
    maxwell: Option<(f64, f64, f64)>,
) -> Option<(f64, f64)> {
    let delta_max = c - jump.x_turn;
    if delta_max.is_nan() || delta_max <= 0.0 {
        return None;
    }
    let relax = match maxwell {
        Some((e1, lambda, t_ind)) if jump.hold_time > 0.0 && lambda > 0.0 => {
            let fd = e1 * ding::shape(delta_max, g);
            fd * ((-kvm::ALPHA1 * t_ind / lambda).exp()
                - (-kvm::ALPHA1 * (t_ind + jump.hold_time) / lambda).exp())
        }
        _ => 0.0,
    };
    let per_eta = kvm::force_jump(1.0, v_approach, v_retract, delta_max, g);
    let eta = ((jump.force_jump - relax) / per_eta).max(0.0);
    Some((eta, jump.force_jump_stderr / per_eta))
}
