//! Checking analysis settings before any curve is fitted: every front end
//! (command line, profile files, the daemon's TOML and its runtime config
//! patches) refuses the same out-of-range values with the same reason,
//! naming the setting by its path in [`PipelineOptions`] (e.g.
//! `preprocess.tip_radius`, `fits[0].lambda_bounds`). The command line maps
//! those names to its flags; nothing here knows a flag.
//!
//! ```
//! use afmfit::PipelineOptions;
//! let mut opts = PipelineOptions::default();
//! opts.preprocess.poisson = 1.5;
//! let e = opts.validate().unwrap_err();
//! assert_eq!(e.setting, "preprocess.poisson");
//! assert!(e.to_string().contains("1.5"));
//! ```

use crate::pipeline::PipelineOptions;
use crate::preprocess::FitRange;

/// A setting whose value is refused, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{setting} = {value} is {reason}")]
pub struct SettingError {
    /// The setting's path in the pipeline options, e.g.
    /// `preprocess.tip_radius` or `fits[1].weight_cp`.
    pub setting: String,
    /// The refused value as a person reads it, with its unit (`5 m`).
    pub value: String,
    /// What is wrong (`outside (0.1 nm, 1 cm)`).
    pub reason: String,
}

/// A value with an SI prefix chosen so that a person reads it at once:
/// `2.5 µm`, `5 m`, `0.05 N/m`, `-1 µm`. `unit` is the SI unit (`m`,
/// `m/s`, `Pa`, …); an empty unit prints the number alone.
///
/// ```
/// use afmfit::settings::human;
/// assert_eq!(human(2.5e-6, "m"), "2.5 µm");
/// assert_eq!(human(5.0, "m"), "5 m");
/// assert_eq!(human(-1e-6, "m"), "-1 µm");
/// assert_eq!(human(1.5, ""), "1.5");
/// // Beyond the prefixes: the base unit, in scientific notation.
/// assert_eq!(human(1e-30, "m"), "1e-30 m");
/// assert_eq!(human(9.192e-18, "m/s"), "9.192e-18 m/s");
/// assert_eq!(human(1e308, "m"), "1e308 m");
/// ```
pub fn human(v: f64, unit: &str) -> String {
    if !v.is_finite() {
        return format!("{v} {unit}").trim_end().to_string();
    }
    // Prefixes only for the units they are used with here (lengths,
    // speeds, moduli, forces): not for ratios, angles or times.
    let prefixed = matches!(unit, "m" | "m/s" | "Pa" | "N" | "Pa·s");
    let (scaled, prefix) = if prefixed && v != 0.0 {
        let a = v.abs();
        let table: [(f64, &str); 7] = [
            (1e9, "G"),
            (1e6, "M"),
            (1e3, "k"),
            (1.0, ""),
            (1e-3, "m"),
            (1e-6, "µ"),
            (1e-9, "n"),
        ];
        let (s, p) = table
            .iter()
            .find(|(s, _)| a >= *s)
            .copied()
            .unwrap_or((1e-12, "p"));
        // Lengths above 1 m and speeds above 1 m/s stay in the base unit,
        // and so does anything below 1 p (written 1e-15, not 0.001 p).
        if (s > 1.0 && (unit == "m" || unit == "m/s")) || a < 1e-12 {
            (v, "")
        } else {
            (v / s, p)
        }
    } else {
        (v, "")
    };
    let text = sig4(scaled);
    if unit.is_empty() {
        text
    } else {
        format!("{text} {prefix}{unit}")
    }
}

/// `v` with 4 significant digits, trailing zeros dropped (`0.04349`,
/// `2000`, `1.5`); in scientific notation below 0.001 and from a million
/// up (`1.235e6`, `5e-4`).
///
/// ```
/// use afmfit::settings::sig4;
/// assert_eq!(sig4(0.043491), "0.04349");
/// assert_eq!(sig4(2000.0), "2000");
/// assert_eq!(sig4(1234567.0), "1.235e6");
/// assert_eq!(sig4(-0.0005), "-5e-4");
/// ```
pub fn sig4(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 { "0".into() } else { v.to_string() };
    }
    if !(1e-3..1e6).contains(&v.abs()) {
        let text = format!("{v:.3e}");
        return match text.split_once('e') {
            Some((mantissa, exp)) if mantissa.contains('.') => format!(
                "{}e{exp}",
                mantissa.trim_end_matches('0').trim_end_matches('.')
            ),
            _ => text,
        };
    }
    let digits = (3 - v.abs().log10().floor() as i32).max(0) as usize;
    let text = format!("{v:.digits$}");
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    };
    if text == "-0" {
        "0".into()
    } else {
        text
    }
}

/// Checks that `v` lies in the open interval (`lo`, `hi`) (or (`lo`,
/// `hi`] when `hi_closed`).
fn range(
    setting: impl Into<String>,
    v: f64,
    unit: &str,
    lo: f64,
    hi: f64,
    hi_closed: bool,
) -> Result<(), SettingError> {
    let inside = v.is_finite() && v > lo && (v < hi || (hi_closed && v <= hi));
    if inside {
        return Ok(());
    }
    let close = if hi_closed { ']' } else { ')' };
    Err(SettingError {
        setting: setting.into(),
        value: human(v, unit),
        reason: format!("outside ({}, {}{close}", human(lo, unit), human(hi, unit)),
    })
}

impl PipelineOptions {
    /// Checks every setting against its physical range (SI units: lengths
    /// in m, speeds in m/s, angles in rad, times in s).
    ///
    /// # Errors
    ///
    /// The first [`SettingError`] found, naming the setting.
    pub fn validate(&self) -> Result<(), SettingError> {
        let p = &self.preprocess;
        if let Some(r) = p.tip_radius {
            range("preprocess.tip_radius", r, "m", 1e-10, 1e-2, false)?;
        }
        range("preprocess.poisson", p.poisson, "", -1.0, 0.5, true)?;
        if let Some(v) = p.velocity {
            range("preprocess.velocity", v, "m/s", 1e-10, 1.0, false)?;
        }
        let g = &p.geometry;
        if let Some(c) = g.cell_radius {
            range("preprocess.geometry.cell_radius", c, "m", 1e-9, 1.0, false)?;
        }
        if let Some(k) = g.deformation_factor {
            range(
                "preprocess.geometry.deformation_factor",
                k,
                "",
                0.0,
                10.0,
                false,
            )?;
        }
        if let Some(b) = g.bottom_effect {
            range(
                "preprocess.geometry.bottom_effect.thickness",
                b.thickness(),
                "m",
                0.0,
                1.0,
                false,
            )?;
        }
        let right = std::f64::consts::FRAC_PI_2;
        if let Some(a) = g.cone_half_angle {
            range(
                "preprocess.geometry.cone_half_angle",
                a,
                "rad",
                0.0,
                right,
                false,
            )?;
        }
        if let Some(a) = g.pyramid_face_angle {
            range(
                "preprocess.geometry.pyramid_face_angle",
                a,
                "rad",
                0.0,
                right,
                false,
            )?;
        }
        match p.range {
            FitRange::Full => {}
            FitRange::Absolute { min, max } | FitRange::RelativeToContact { min, max } => {
                if !(min.is_finite() && max.is_finite() && min < max) {
                    return Err(SettingError {
                        setting: "preprocess.range".into(),
                        value: format!("{}, {}", human(min, "m"), human(max, "m")),
                        reason: "not a range: need finite MIN < MAX".into(),
                    });
                }
            }
        }
        if self.fits.is_empty() {
            return Err(SettingError {
                setting: "fits".into(),
                value: "[]".into(),
                reason: "empty: at least one model is needed".into(),
            });
        }
        for (i, f) in self.fits.iter().enumerate() {
            let name = |s: &str| format!("fits[{i}].{s}");
            if !(f.weight_cp.is_finite() && f.weight_cp >= 0.0) {
                return Err(SettingError {
                    setting: name("weight_cp"),
                    value: human(f.weight_cp, "m"),
                    reason: "not a width: need 0 (off) or more".into(),
                });
            }
            let (lo, hi) = f.lambda_bounds;
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
                return Err(SettingError {
                    setting: name("lambda_bounds"),
                    value: format!("{}, {}", human(lo, ""), human(hi, "")),
                    reason: "not a range: need 0 < LO < HI (multiples of t_ind)".into(),
                });
            }
            if let Some(t) = f.t_ind {
                range(name("t_ind"), t, "s", 0.0, 1e6, false)?;
            }
            let fx = &f.fixed;
            for (key, v, unit) in [
                ("E", fx.e, "Pa"),
                ("E0", fx.e0, "Pa"),
                ("E1", fx.e1, "Pa"),
                ("eta", fx.eta, "Pa·s"),
                ("lambda", fx.lambda, "s"),
                ("contact_point", fx.contact_point, "m"),
                ("baseline", fx.baseline, "N"),
                ("tilt", fx.tilt, "N/m"),
            ] {
                if let Some(v) = v.filter(|v| !v.is_finite()) {
                    return Err(SettingError {
                        setting: name(&format!("fixed.{key}")),
                        value: human(v, unit),
                        reason: "not a number".into(),
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::FitOptions;
    use crate::models::{BottomEffect, ModelKind};

    #[test]
    fn defaults_pass_and_each_bad_value_is_named() {
        assert_eq!(PipelineOptions::default().validate(), Ok(()));
        type Edit = fn(&mut PipelineOptions);
        let cases: [(Edit, &str, &str); 10] = [
            (|o| o.preprocess.poisson = 1.5, "preprocess.poisson", "1.5"),
            (
                |o| o.preprocess.tip_radius = Some(0.0),
                "preprocess.tip_radius",
                "0 m",
            ),
            (
                |o| o.preprocess.tip_radius = Some(-1e-6),
                "preprocess.tip_radius",
                "-1 µm",
            ),
            (
                |o| o.preprocess.tip_radius = Some(5.0),
                "preprocess.tip_radius",
                "5 m",
            ),
            (
                |o| o.preprocess.velocity = Some(f64::NAN),
                "preprocess.velocity",
                "NaN m/s",
            ),
            (
                |o| {
                    o.preprocess.geometry.bottom_effect =
                        Some(BottomEffect::Dimitriadis2002 { thickness: -1e-6 })
                },
                "preprocess.geometry.bottom_effect.thickness",
                "-1 µm",
            ),
            (
                |o| o.preprocess.geometry.deformation_factor = Some(20.0),
                "preprocess.geometry.deformation_factor",
                "20",
            ),
            (|o| o.fits.clear(), "fits", "[]"),
            (
                |o| o.fits[0].weight_cp = -1e-6,
                "fits[0].weight_cp",
                "-1 µm",
            ),
            (
                |o| o.fits[0].lambda_bounds = (5.0, 1.0),
                "fits[0].lambda_bounds",
                "5, 1",
            ),
        ];
        for (edit, setting, value) in cases {
            let mut o = PipelineOptions::default();
            o.fits.push(FitOptions::for_model(ModelKind::HertzPara));
            edit(&mut o);
            let e = o.validate().unwrap_err();
            assert_eq!(e.setting, setting);
            assert_eq!(e.value, value, "{e}");
            assert!(
                !e.to_string().contains("--"),
                "no flag in a library error: {e}"
            );
        }
    }

    #[test]
    fn human_units() {
        assert_eq!(human(1e-10, "m"), "100 pm");
        assert_eq!(human(1e-2, "m"), "10 mm");
        assert_eq!(human(3000.0, "Pa"), "3 kPa");
        assert_eq!(human(0.043493666407368466, "N/m"), "0.04349 N/m");
        assert_eq!(sig4(2000.0000000000005), "2000");
        assert_eq!(sig4(123456.0), "123456");
        assert_eq!(human(0.0, "m"), "0 m");
    }
}
