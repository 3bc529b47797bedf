//! NT-MDT force curves as exported to text by the NT-MDT Nova software
//! (`.txt`).
//!
//! The file has no header and no metadata: one row per sample with three
//! whitespace (tab) separated numbers written with a decimal comma
//! (`-7999,9482<TAB>1,4726<TAB>1,4711`):
//!
//! | column | unit | meaning |
//! |---|---|---|
//! | 1 | nm | height (piezo), shared by both segments |
//! | 2 | nA | deflection during approach |
//! | 3 | nA | deflection during retract |
//!
//! As in afmformats, constant-value padding at the start of each
//! deflection column (an export artefact) is cropped per segment, keeping
//! the last padded sample; the approach rows are then reversed (the file
//! lists them from the far end), so both segments run in acquisition
//! order. `height_measured` = height·1e-9 m,
//! `deflection` = d·1e-9·sensitivity m and `force` = deflection·k N, where
//! the sensitivity is in m/A (the deflection signal is a photodiode
//! current; the value goes to [`Metadata::sensitivity`] unchanged).
//!
//! Because the format carries no calibration, both
//! [`ReadOptions::spring_constant`] and [`ReadOptions::sensitivity`] are
//! required; a missing one is [`FormatError::MissingMetadata`].
//!
//! Checked: exactly three numeric fields on every non-empty row, at least
//! two rows, and a deflection column that is not constant throughout.

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};

/// How many leading rows [`detect`] looks at.
const DETECT_ROWS: usize = 10;

/// True when the first non-empty rows (up to ten) each hold exactly three
/// numbers (decimal comma or point) and nothing else.
pub fn detect(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(4096)];
    let text = String::from_utf8_lossy(head);
    let mut lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    // The last line of a cut-off prefix may be partial.
    if head.len() < bytes.len() {
        lines.pop();
    }
    let rows: Vec<&str> = lines.into_iter().take(DETECT_ROWS).collect();
    !rows.is_empty() && rows.iter().all(|l| parse_row(l).is_some())
}

/// Three numbers with a decimal comma (or point).
fn parse_row(line: &str) -> Option<[f64; 3]> {
    let mut it = line.split_whitespace().map(number);
    let row = [it.next()??, it.next()??, it.next()??];
    if it.next().is_some() {
        return None;
    }
    Some(row)
}

fn number(field: &str) -> Option<f64> {
    if field.contains('.') && field.contains(',') {
        return None;
    }
    field
        .replace(',', ".")
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
}

/// Reads the single curve of an NT-MDT Nova text export.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    let text = String::from_utf8_lossy(bytes);
    let mut height = Vec::new();
    let mut appr = Vec::new();
    let mut retr = Vec::new();
    for (no, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let Some([h, a, r]) = parse_row(line) else {
            return Err(FormatError::malformed(
                name,
                format!(
                    "line {}: expected three numbers (height nm, approach and retract deflection nA), found {:?}",
                    no + 1,
                    truncate(line)
                ),
            ));
        };
        height.push(h);
        appr.push(a);
        retr.push(r);
    }
    if height.len() < 2 {
        return Err(FormatError::malformed(
            name,
            format!(
                "{} data rows; a force curve needs at least two",
                height.len()
            ),
        ));
    }
    let Some(k) = opts.spring_constant else {
        return Err(missing(name, "spring constant", "--spring-constant"));
    };
    let Some(sens) = opts.sensitivity else {
        return Err(missing(name, "sensitivity", "--sensitivity"));
    };
    let a0 = padding_end(&appr).ok_or_else(|| {
        FormatError::malformed(name, "approach deflection is constant throughout")
    })?;
    let r0 = padding_end(&retr)
        .ok_or_else(|| FormatError::malformed(name, "retract deflection is constant throughout"))?;

    let make = |kind, rows: Vec<(f64, f64)>| {
        let mut s = Segment::new(kind);
        s.height_measured = rows.iter().map(|(h, _)| h / 1e9).collect();
        s.deflection = rows.iter().map(|(_, d)| d / 1e9 * sens).collect();
        s.force = rows.iter().map(|(_, d)| d / 1e9 * sens * k).collect();
        s
    };
    let approach: Vec<(f64, f64)> = height
        .iter()
        .zip(&appr)
        .skip(a0)
        .rev()
        .map(|(&h, &d)| (h, d))
        .collect();
    let retract: Vec<(f64, f64)> = height
        .iter()
        .zip(&retr)
        .skip(r0)
        .map(|(&h, &d)| (h, d))
        .collect();
    let meta = Metadata {
        spring_constant: Some(k),
        sensitivity: Some(sens),
        format: Some("ntmdt-txt".into()),
        ..Metadata::default()
    };
    Ok(vec![Curve {
        source: name.to_string(),
        index: 0,
        segments: vec![
            make(SegmentKind::Approach, approach),
            make(SegmentKind::Retract, retract),
        ],
        meta,
    }])
}

/// Index of the first sample to keep: the last one of the constant run
/// at the start (0 when there is no padding); `None` when all are equal.
fn padding_end(values: &[f64]) -> Option<usize> {
    let first = *values.first()?;
    let change = values.iter().position(|&v| v != first)?;
    Some(change.saturating_sub(1))
}

fn truncate(line: &str) -> String {
    line.chars().take(60).collect()
}

fn missing(name: &str, what: &str, flag: &str) -> FormatError {
    FormatError::MissingMetadata {
        path: name.to_string(),
        what: what.to_string(),
        flag: flag.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[allow(unused_imports)]
    use crate::formats::test_support::{
        assert_detects_only, assert_force_matches_reference, cuts_and_flips, data_dir, load,
        repo_file,
    };

    const FILE: &str = "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt";

    fn placeholder() -> ReadOptions {
        ReadOptions {
            spring_constant: Some(0.055),
            sensitivity: Some(61.0),
        }
    }

    #[test]
    fn reads_the_example() {
        let Some(bytes) = load(FILE) else { return };
        assert!(detect(&bytes));
        let curves = read(FILE, &bytes, &placeholder()).expect("read");
        assert_eq!(curves.len(), 1);
        let c = &curves[0];
        assert_eq!(c.segments.len(), 2);
        let (a, r) = (&c.segments[0], &c.segments[1]);
        assert_eq!(a.kind, SegmentKind::Approach);
        assert_eq!(r.kind, SegmentKind::Retract);
        assert_eq!(a.len(), 822);
        assert_eq!(r.len(), 822);
        assert_eq!(a.force.len(), 822);
        assert_eq!(a.height_measured.len(), 822);
        // Last file row: -0,0006  -1,1033  -1,0926 → first approach sample.
        assert!((a.height_measured[0] + 0.0006e-9).abs() < 1e-18);
        assert!((a.force[0] + 1.1033e-9 * 61.0 * 0.055).abs() < 1e-18);
        assert!((a.deflection[0] + 1.1033e-9 * 61.0).abs() < 1e-18);
        // Row 179 (the last padded one) ends the approach, starts the retract.
        assert!((a.height_measured[821] + 6574.5322e-9).abs() < 1e-15);
        assert!((a.force[821] - 1.4726e-9 * 61.0 * 0.055).abs() < 1e-18);
        assert!((r.height_measured[0] + 6574.5322e-9).abs() < 1e-15);
        assert!((r.force[0] - 1.4711e-9 * 61.0 * 0.055).abs() < 1e-18);
        assert!((r.force[821] + 1.0926e-9 * 61.0 * 0.055).abs() < 1e-18);
        assert_eq!(c.meta.spring_constant, Some(0.055));
        assert_eq!(c.meta.sensitivity, Some(61.0));
        assert_eq!(c.meta.format.as_deref(), Some("ntmdt-txt"));
    }

    #[test]
    fn force_matches_reference() {
        let Some(bytes) = load(FILE) else { return };
        let c = &read(FILE, &bytes, &placeholder()).expect("read")[0];
        assert_force_matches_reference(FILE, c);
    }

    #[test]
    fn needs_calibration() {
        let Some(bytes) = load(FILE) else { return };
        for (opts, what, flag) in [
            (
                ReadOptions::default(),
                "spring constant",
                "--spring-constant",
            ),
            (
                ReadOptions {
                    spring_constant: None,
                    sensitivity: Some(61.0),
                },
                "spring constant",
                "--spring-constant",
            ),
            (
                ReadOptions {
                    spring_constant: Some(0.055),
                    sensitivity: None,
                },
                "sensitivity",
                "--sensitivity",
            ),
        ] {
            match read(FILE, &bytes, &opts) {
                Err(FormatError::MissingMetadata {
                    what: w, flag: f, ..
                }) => {
                    assert_eq!(w, what);
                    assert_eq!(f, flag);
                }
                other => panic!("expected MissingMetadata, got {other:?}"),
            }
        }
    }

    #[test]
    fn padding_and_errors() {
        let c = &read(
            "x.txt",
            b"0,0\t1\t5\n1,0\t1\t6\n2,0\t2\t7\n",
            &placeholder(),
        )
        .expect("read")[0];
        // Approach: padding rows 0-1 → keep from row 1, reversed.
        assert_eq!(c.segments[0].len(), 2);
        assert!((c.segments[0].height_measured[0] - 2e-9).abs() < 1e-20);
        assert_eq!(c.segments[1].len(), 3);
        assert!(read("x.txt", b"0\t1\t1\n1\t1\t2\n", &placeholder()).is_err());
        assert!(read("x.txt", b"0\t1\t1\n", &placeholder()).is_err());
        assert!(read("x.txt", b"0\t1\n1\t2\n", &placeholder()).is_err());
        assert!(read("x.txt", b"", &placeholder()).is_err());
        assert!(!detect(b""));
        assert!(!detect(b"time_s\tforce_N\theight_m\n0\t1\t2\n"));
    }

    #[test]
    fn detect_rejects_other_formats() {
        assert_detects_only(detect, "fmt-ntmdt-txt");
    }

    #[test]
    fn corrupt_inputs_never_panic() {
        let Some(bytes) = load(FILE) else { return };
        cuts_and_flips(&bytes, 400, 300, 0x2545_F491_4F6C_DD1D, |b, _| {
            let _ = detect(b);
            let _ = read("corrupt", b, &placeholder());
        });
    }
}
