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

/// Units per dimension with their power of ten (all SI multiples).
fn units(dim: Dim) -> &'static [(&'static str, i32)] {
    match dim {
        Dim::Number => &[],
        Dim::Length => &[
            ("m", 0),
            ("mm", -3),
            ("um", -6),
            ("µm", -6),
            ("nm", -9),
            ("pm", -12),
        ],
        Dim::Velocity => &[
            ("m/s", 0),
            ("mm/s", -3),
            ("um/s", -6),
            ("µm/s", -6),
            ("nm/s", -9),
        ],
        Dim::Stiffness => &[
            ("N/m", 0),
            ("mN/m", -3),
            ("nN/nm", 0),
            ("pN/nm", -3),
            ("nN/um", -3),
        ],
        Dim::Sensitivity => &[("m/V", 0), ("nm/V", -9), ("um/V", -6), ("µm/V", -6)],
        Dim::Time => &[("s", 0), ("ms", -3), ("us", -6), ("µs", -6)],
        Dim::Modulus => &[("Pa", 0), ("kPa", 3), ("MPa", 6), ("GPa", 9)],
        Dim::Viscosity => &[
            ("Pa*s", 0),
            ("Pa.s", 0),
            ("Pas", 0),
            ("Pa s", 0),
            ("mPa*s", -3),
            ("mPa.s", -3),
        ],
        Dim::Force => &[
            ("N", 0),
            ("mN", -3),
            ("uN", -6),
            ("µN", -6),
            ("nN", -9),
            ("pN", -12),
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
    // Scale by re-parsing "<number>e<exponent>": exact where the decimal
    // is (2.5um is 2.5e-6, not 2.5 × 1e-6 = 2.4999999999999998e-6).
    units(dim)
        .iter()
        .find(|(u, _)| *u == unit)
        .map(|(_, e)| {
            format!("{num}e{e}")
                .parse::<f64>()
                .unwrap_or(value * 10f64.powi(*e))
        })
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
        assert_eq!(parse("2.5um", Dim::Length), Ok(2.5e-6));
        assert!((parse("10 um/s", Dim::Velocity).unwrap() - 1e-5).abs() < 1e-20);
        assert!((parse("3kPa", Dim::Modulus).unwrap() - 3000.0).abs() < 1e-9);
        assert!(parse("3 furlongs", Dim::Length).is_err());
        assert!(parse("abc", Dim::Length).is_err());
    }
}
