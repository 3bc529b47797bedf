//! Quantities on the command line: a number in SI units, or a number with
//! a unit (`2.5um`, `10 um/s`, `0.05N/m`, `50nm/V`, `3kPa`, `0.5Pa*s`).
//! This is the edge where units are converted; everything inside is SI.

/// Which physical dimension a flag takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    Number,
    Length,
    Velocity,
    Stiffness,
    Sensitivity,
    Time,
    Modulus,
    Viscosity,
    Force,
}

fn units(dim: Dim) -> &'static [(&'static str, f64)] {
    match dim {
        Dim::Number => &[],
        Dim::Length => &[
            ("m", 1.0),
            ("mm", 1e-3),
            ("um", 1e-6),
            ("µm", 1e-6),
            ("nm", 1e-9),
            ("pm", 1e-12),
        ],
        Dim::Velocity => &[
            ("m/s", 1.0),
            ("mm/s", 1e-3),
            ("um/s", 1e-6),
            ("µm/s", 1e-6),
            ("nm/s", 1e-9),
        ],
        Dim::Stiffness => &[
            ("N/m", 1.0),
            ("mN/m", 1e-3),
            ("nN/nm", 1.0),
            ("pN/nm", 1e-3),
            ("nN/um", 1e-3),
        ],
        Dim::Sensitivity => &[("m/V", 1.0), ("nm/V", 1e-9), ("um/V", 1e-6), ("µm/V", 1e-6)],
        Dim::Time => &[("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("µs", 1e-6)],
        Dim::Modulus => &[("Pa", 1.0), ("kPa", 1e3), ("MPa", 1e6), ("GPa", 1e9)],
        Dim::Viscosity => &[
            ("Pa*s", 1.0),
            ("Pa.s", 1.0),
            ("Pas", 1.0),
            ("Pa s", 1.0),
            ("mPa*s", 1e-3),
            ("mPa.s", 1e-3),
        ],
        Dim::Force => &[
            ("N", 1.0),
            ("mN", 1e-3),
            ("uN", 1e-6),
            ("µN", 1e-6),
            ("nN", 1e-9),
            ("pN", 1e-12),
        ],
    }
}

/// Parses a quantity of dimension `dim` into SI.
pub fn parse(s: &str, dim: Dim) -> Result<f64, String> {
    let t = s.trim();
    let split = t
        .char_indices()
        .find(|&(i, ch)| {
            !(ch.is_ascii_digit()
                || ch == '.'
                || ch == '-'
                || ch == '+'
                || ((ch == 'e' || ch == 'E')
                    && t[i + 1..]
                        .starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '+')))
        })
        .map(|(i, _)| i)
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let value: f64 = num.parse().map_err(|_| format!("{s:?} is not a number"))?;
    let unit = unit.trim();
    if !value.is_finite() {
        return Err(format!("{s:?} is not finite"));
    }
    if unit.is_empty() {
        return Ok(value);
    }
    units(dim)
        .iter()
        .find(|(u, _)| *u == unit)
        .map(|(_, f)| value * f)
        .ok_or_else(|| {
            let known: Vec<_> = units(dim).iter().map(|(u, _)| *u).collect();
            format!(
                "unknown unit {unit:?} in {s:?}; use SI or one of {}",
                known.join(", ")
            )
        })
}

/// A clap value parser for `dim`.
pub fn parser(dim: Dim) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |s| parse(s, dim)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_units_at_the_edge() {
        assert_eq!(parse("2.5e-6", Dim::Length), Ok(2.5e-6));
        assert!((parse("2.5um", Dim::Length).unwrap() - 2.5e-6).abs() < 1e-20);
        assert!((parse("10 um/s", Dim::Velocity).unwrap() - 1e-5).abs() < 1e-20);
        assert!((parse("3kPa", Dim::Modulus).unwrap() - 3000.0).abs() < 1e-9);
        assert!(parse("3 furlongs", Dim::Length).is_err());
        assert!(parse("abc", Dim::Length).is_err());
    }
}
