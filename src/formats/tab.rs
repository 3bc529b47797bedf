//! afmformats' own tab-separated export (`.tab`).
//!
//! Layout (CRLF line ends):
//!
//! ```text
//! # afmformats 0.13.3
//! #
//! # BEGIN METADATA
//! # {  …JSON object, one line per "# " line…  }
//! # END METADATA
//! #
//! # force<TAB>height (measured)<TAB>height (piezo)<TAB>segment<TAB>time
//! -6.8435897e-10<TAB>5.5194395e-05<TAB>3.7871432e-05<TAB>False<TAB>1.125
//! ```
//!
//! The last `#` line is the column header. Columns are already SI:
//! `force` (N), `height (measured)` (m), `height (piezo)` (m), `time` (s),
//! `tip position` (m); `segment` is an integer (`True`/`False` accepted)
//! numbering the segments of the imaging mode: force-distance 0 approach,
//! 1 retract; creep-compliance 0 approach, 1 pause, 2 retract;
//! stress-relaxation 0 pause (before), 1 approach, 2 pause, 3 retract.
//! Other columns (`index`, unknown names) are ignored; `nan` is accepted.
//!
//! Some exports (e.g. afmformats 0.13.3) lack the line break after the
//! header, so the first sample is glued to the last column name
//! (`time-6.7744671e-10<TAB>…`). As afmformats does, that glued row is not
//! read as data (the metadata's `point count` matches the remaining rows);
//! the column name is recovered.
//!
//! Metadata (JSON keys, SI): `spring constant`, `sensitivity`,
//! `speed approach`/`speed retract`, `rate approach` (sampling rate),
//! `setpoint`, `position x`/`position y`, `grid index x`/`grid index y`,
//! `instrument`, `software` + `software version`, `date` + `time`,
//! `enum` (curve index). A [`ReadOptions`] spring constant or sensitivity
//! replaces the file's and, when the file states its own, rescales the
//! force by the ratio (force = deflection voltage · sensitivity · k).
//!
//! Checked: the `# afmformats` first line, valid JSON metadata, a header
//! with `force` and a height column, the field count and numbers of every
//! row, segment numbers valid for the imaging mode, no empty segment.

use super::afmformats_export::{apply_calibration, curve_index, metadata, segment_kinds};
use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Segment};
use serde_json::{Map, Value};

const MAGIC: &str = "# afmformats";

/// True when the file starts with `# afmformats`.
pub fn detect(bytes: &[u8]) -> bool {
    let b = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    b.starts_with(MAGIC.as_bytes())
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Col {
    Force,
    HeightMeasured,
    HeightPiezo,
    Time,
    TipPosition,
    Segment,
    Ignored,
}

const KNOWN: [(&str, Col); 7] = [
    ("force", Col::Force),
    ("height (measured)", Col::HeightMeasured),
    ("height (piezo)", Col::HeightPiezo),
    ("time", Col::Time),
    ("tip position", Col::TipPosition),
    ("segment", Col::Segment),
    ("index", Col::Ignored),
];

fn column_of(name: &str) -> Option<Col> {
    KNOWN.iter().find(|(n, _)| *n == name).map(|&(_, c)| c)
}

/// Reads the curve of an afmformats `.tab` export.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    if !detect(bytes) {
        return Err(FormatError::malformed(
            name,
            format!("first line does not start with {MAGIC:?}; not an afmformats .tab file"),
        ));
    }
    let text = String::from_utf8_lossy(bytes);
    let text = text.trim_start_matches('\u{feff}');
    let mut lines = text
        .lines()
        .map(|l| l.trim_end_matches('\r'))
        .enumerate()
        .peekable();

    // Comment block: metadata JSON and the header (the last '#' line).
    let mut json = String::new();
    let mut in_meta = false;
    let mut saw_meta = false;
    let mut header: Option<&str> = None;
    while let Some((_, line)) = lines.next_if(|(_, l)| l.starts_with('#')) {
        let body = line.strip_prefix('#').unwrap_or(line);
        let body = body.strip_prefix(' ').unwrap_or(body);
        match body.trim() {
            "BEGIN METADATA" => in_meta = true,
            "END METADATA" => {
                in_meta = false;
                saw_meta = true;
            }
            _ if in_meta => {
                json.push_str(body);
                json.push('\n');
            }
            _ => {}
        }
        header = Some(body);
    }
    if in_meta {
        return Err(FormatError::malformed(
            name,
            "metadata block is not closed by \"# END METADATA\"",
        ));
    }
    let meta_json: Map<String, Value> = if saw_meta {
        serde_json::from_str(&json).map_err(|e| {
            FormatError::malformed(name, format!("metadata is not a JSON object ({e})"))
        })?
    } else {
        Map::new()
    };
    let header = header.unwrap_or("");
    let mut cols = Vec::new();
    for field in header.split('\t') {
        let field = field.trim();
        if let Some(c) = column_of(field) {
            cols.push(c);
            continue;
        }
        // A sample glued to the last column name (missing line break).
        let glued = KNOWN.iter().find(|(n, _)| {
            field
                .strip_prefix(n)
                .is_some_and(|rest| rest.trim().parse::<f64>().is_ok())
        });
        match glued {
            Some(&(_, c)) => {
                cols.push(c);
                break;
            }
            None => cols.push(Col::Ignored),
        }
    }
    let find = |c: Col| cols.iter().position(|&x| x == c);
    if find(Col::Force).is_none() {
        return Err(FormatError::malformed(
            name,
            format!(
                "column header {:?} has no \"force\" column",
                truncate(header)
            ),
        ));
    }
    if find(Col::HeightMeasured).is_none()
        && find(Col::HeightPiezo).is_none()
        && find(Col::TipPosition).is_none()
    {
        return Err(FormatError::malformed(
            name,
            "column header has no \"height (measured)\", \"height (piezo)\" or \"tip position\" column",
        ));
    }
    let Some(seg_col) = find(Col::Segment) else {
        return Err(FormatError::malformed(
            name,
            "column header has no \"segment\" column",
        ));
    };

    let mode = meta_json
        .get("imaging mode")
        .and_then(Value::as_str)
        .unwrap_or("force-distance");
    let kinds = segment_kinds(mode).map_err(|e| FormatError::malformed(name, e))?;
    let mut segments: Vec<Segment> = kinds.iter().map(|&k| Segment::new(k)).collect();

    for (no, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split('\t').collect();
        if fields.len() != cols.len() {
            return Err(FormatError::malformed(
                name,
                format!(
                    "line {}: {} fields, the header has {}",
                    no + 1,
                    fields.len(),
                    cols.len()
                ),
            ));
        }
        let seg_field = fields.get(seg_col).map_or("", |f| f.trim());
        let seg = match seg_field {
            "True" | "true" => Some(1),
            "False" | "false" => Some(0),
            s => s.parse::<usize>().ok(),
        };
        let Some(s) = seg.and_then(|i| segments.get_mut(i)) else {
            return Err(FormatError::malformed(
                name,
                format!(
                    "line {}: segment {seg_field:?} is not one of 0..{} ({mode})",
                    no + 1,
                    kinds.len()
                ),
            ));
        };
        for (&c, f) in cols.iter().zip(&fields) {
            let target = match c {
                Col::Force => &mut s.force,
                Col::HeightMeasured => &mut s.height_measured,
                Col::HeightPiezo => &mut s.height_piezo,
                Col::Time => &mut s.time,
                Col::TipPosition => &mut s.tip_position,
                Col::Segment | Col::Ignored => continue,
            };
            let v = f.trim().parse::<f64>().map_err(|_| {
                FormatError::malformed(
                    name,
                    format!("line {}: {:?} is not a number", no + 1, truncate(f)),
                )
            })?;
            target.push(v);
        }
    }
    if let Some(s) = segments.iter().find(|s| s.is_empty()) {
        return Err(FormatError::malformed(
            name,
            format!("no sample in the {} segment", s.kind),
        ));
    }

    let mut meta = metadata(&meta_json, "tab");
    apply_calibration(&mut meta, &mut segments, opts);
    let index = curve_index(&meta_json).unwrap_or(0);
    Ok(vec![Curve {
        source: name.to_string(),
        index,
        segments,
        meta,
    }])
}

fn truncate(s: &str) -> String {
    s.chars().take(60).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curve::SegmentKind;
    #[allow(unused_imports)]
    use crate::formats::test_support::{
        assert_cellhesion_example_meta, assert_detects_only, assert_force_matches_reference,
        cuts_and_flips, data_dir, load, repo_file,
    };

    const FILE: &str = "fmt-tab-fd_version_0.13.3.tab";

    #[test]
    fn reads_the_example() {
        let Some(bytes) = load(FILE) else { return };
        assert!(detect(&bytes));
        let curves = read(FILE, &bytes, &ReadOptions::default()).expect("read");
        assert_eq!(curves.len(), 1);
        let c = &curves[0];
        assert_eq!(c.segments.len(), 2);
        let (a, r) = (&c.segments[0], &c.segments[1]);
        assert_eq!(a.kind, SegmentKind::Approach);
        assert_eq!(r.kind, SegmentKind::Retract);
        assert_eq!(a.len(), 3146);
        assert_eq!(r.len(), 882);
        for s in [a, r] {
            let n = s.len();
            assert_eq!(s.force.len(), n);
            assert_eq!(s.height_measured.len(), n);
            assert_eq!(s.height_piezo.len(), n);
            assert_eq!(s.time.len(), n);
        }
        // First data line (line 27): -6.8435897e-10 5.5194395e-05 3.7871432e-05 False 1.125
        assert_eq!(a.force[0], -6.8435897e-10);
        assert_eq!(a.height_measured[0], 5.5194395e-05);
        assert_eq!(a.height_piezo[0], 3.7871432e-05);
        assert_eq!(a.time[0], 1.125);
        assert_eq!(r.time[881], 3.1385);
        assert_eq!(r.force[881], -8.1882554e-10);
        assert_cellhesion_example_meta(&c.meta, "tab");
        assert_eq!(c.index, 0);
    }

    #[test]
    fn force_matches_reference() {
        let Some(bytes) = load(FILE) else { return };
        let c = &read(FILE, &bytes, &ReadOptions::default()).expect("read")[0];
        assert_force_matches_reference(FILE, c);
    }

    #[test]
    fn override_rescales_force() {
        let Some(bytes) = load(FILE) else { return };
        let base = &read(FILE, &bytes, &ReadOptions::default()).expect("read")[0];
        let k0 = base.meta.spring_constant.expect("k");
        let opts = ReadOptions {
            spring_constant: Some(2.0 * k0),
            sensitivity: None,
        };
        let c = &read(FILE, &bytes, &opts).expect("read")[0];
        assert_eq!(c.meta.spring_constant, Some(2.0 * k0));
        let (f0, f1) = (base.segments[0].force[10], c.segments[0].force[10]);
        assert!((f1 - 2.0 * f0).abs() <= 1e-12 * f0.abs());
    }

    #[test]
    fn synthetic_files() {
        let ok = "# afmformats 0.18.0\r\n#\r\n# BEGIN METADATA\r\n# {\r\n#   \"enum\": 3,\r\n\
                  #   \"imaging mode\": \"creep-compliance\",\r\n#   \"date\": \"2020-01-02\",\r\n\
                  #   \"time\": \"10:11:12.5\"\r\n# }\r\n# END METADATA\r\n#\r\n\
                  # force\theight (measured)\tsegment\r\n1e-9\t1e-6\t0\r\n2e-9\t0.9e-6\t1\r\n\
                  nan\t0.8e-6\t2\r\n";
        let c = &read("x.tab", ok.as_bytes(), &ReadOptions::default()).expect("read")[0];
        assert_eq!(c.index, 3);
        assert_eq!(c.segments.len(), 3);
        assert_eq!(c.segments[1].kind, SegmentKind::Pause);
        assert!(c.segments[2].force[0].is_nan());
        assert_eq!(c.meta.date.as_deref(), Some("2020-01-02 10:11:12.5"));
        for bad in [
            ok.replace("\t2\r\n", "\t3\r\n"),
            ok.replace("# END METADATA\r\n", ""),
            ok.replace("\"enum\": 3,", "\"enum\": 3"),
            ok.replace("nan\t", "x\t"),
            ok.replace("\t0\r\n", "\t0\t7\r\n"),
            ok.replace("# force", "# forc"),
            ok.replace("creep-compliance", "bogus"),
            ok.replace("# afmformats", "# afm"),
        ] {
            assert!(
                read("x.tab", bad.as_bytes(), &ReadOptions::default()).is_err(),
                "{bad}"
            );
        }
    }

    #[test]
    fn detect_rejects_other_formats() {
        assert_detects_only(detect, "fmt-tab");
    }

    #[test]
    fn corrupt_inputs_never_panic() {
        let Some(bytes) = load(FILE) else { return };
        cuts_and_flips(&bytes, 400, 300, 0x1234_5678_9ABC_DEF1, |b, _| {
            let _ = detect(b);
            let _ = read("corrupt", b, &ReadOptions::default());
        });
        // Cuts inside the comment block are errors.
        for cut in [10, 100, 400, 700] {
            assert!(read("cut", &bytes[..cut], &ReadOptions::default()).is_err());
        }
    }
}
