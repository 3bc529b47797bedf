//! AFM Workshop force curves: single-curve `.csv` exports and force maps
//! stored as a `.zip` of such CSVs (one curve per file).
//!
//! A single-curve file is text (CRLF line ends) starting with the line
//! `Force-Distance Curve`, followed by `key:<TAB>value` header lines
//! (`Date`, `Time`, `Mode`, `Point`, `X, um`, `Y, um`, and in newer
//! software `Software Version`, `Light Lever Gain, mV/nm`,
//! `Force Constant, nN/nm`, `Z Rate, nm/s`, …), a blank line, one
//! comma-separated column header row and comma-separated sample rows.
//! Columns (names matched case-insensitively):
//!
//! | column | unit | becomes |
//! |---|---|---|
//! | `Extend Z-Sense(nm)` / `Retract Z-Sense(nm)` | nm | `height_measured` = −z·1e-9 m |
//! | `Extend T-B(V)` / `Retract T-B(V)` | V | `deflection_volts`; `deflection` = V·sensitivity; `force` = V·sensitivity·k |
//! | `Extend Force(nN)` / `Retract Force(nN)` | nN | `force` = F·1e-9 N |
//!
//! Each row holds one extend (approach) and one retract sample; an empty
//! field means that segment has no sample in that row. The Z sensor is
//! negated so that height decreases towards the sample (as afmformats).
//!
//! Calibration: `Light Lever Gain, mV/nm` g gives the sensitivity
//! 1/(g·1e6) m/V and `Force Constant, nN/nm` the spring constant in N/m;
//! both are ignored when they are exactly 1 (the software's unset default).
//! [`ReadOptions`] values override the file's. Converting `T-B(V)` needs
//! both; a missing one is [`FormatError::MissingMetadata`]. Force files
//! need neither. `Z Rate, nm/s` is reported as approach and retract speed
//! (afmformats does not map it). `X, um`/`Y, um` give the position; the
//! date is normalised to `YYYY-MM-DD HH:MM:SS` when it parses (else kept
//! as written).
//!
//! Maps: every `.csv` member of the zip, sorted by name, is one curve with
//! index = its rank; the grid index is the rank of the curve's X (column)
//! and Y (row) among the distinct positions of the map.
//!
//! Checked: the first line, a known column header, equal field counts per
//! row, numeric fields, non-empty segments, finite calibration values.

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};

const MAGIC: &str = "Force-Distance Curve";

/// True for an AFM Workshop curve (`Force-Distance Curve` first line) or a
/// zip whose first `.csv` member is one.
pub fn detect(bytes: &[u8]) -> bool {
    if bytes.starts_with(b"PK") {
        detect_zip(bytes)
    } else {
        detect_text(bytes)
    }
}

fn detect_text(bytes: &[u8]) -> bool {
    let b = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let start = b
        .iter()
        .position(|c| !c.is_ascii_whitespace())
        .unwrap_or(b.len());
    b[start..].starts_with(MAGIC.as_bytes())
}

fn detect_zip(bytes: &[u8]) -> bool {
    super::zipped::first_head(bytes, ".csv", 256).is_some_and(|head| detect_text(&head))
}

/// Reads a single-curve `.csv` or a zipped map of them.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    if bytes.starts_with(b"PK") {
        read_map(name, bytes, opts)
    } else {
        let mut curve = parse_curve(name, bytes, opts)?;
        curve.meta.format = Some("afm-workshop".into());
        Ok(vec![curve])
    }
}

fn read_map(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    let mut curves = super::zipped::curves(name, bytes, ".csv", |label, buf| {
        let mut curve = parse_curve(label, buf, opts)?;
        curve.meta.format = Some("afm-workshop-map".into());
        Ok(curve)
    })?;
    let xs = distinct(curves.iter().filter_map(|c| c.meta.position_x));
    let ys = distinct(curves.iter().filter_map(|c| c.meta.position_y));
    for c in &mut curves {
        if let (Some(x), Some(y)) = (c.meta.position_x, c.meta.position_y) {
            if let (Some(ix), Some(iy)) = (rank(&xs, x), rank(&ys, y)) {
                c.meta.grid_index = Some((ix, iy));
            }
        }
    }
    Ok(curves)
}

/// Sorted distinct values (equal within 1e-9 relative).
fn distinct(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| close(*a, *b));
    v
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-12)
}

fn rank(sorted: &[f64], x: f64) -> Option<u32> {
    sorted
        .iter()
        .position(|&v| close(v, x))
        .and_then(|i| u32::try_from(i).ok())
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Col {
    ExtendZ,
    RetractZ,
    ExtendVolts,
    RetractVolts,
    ExtendForce,
    RetractForce,
}

fn column_of(name: &str) -> Option<Col> {
    let n: String = name
        .chars()
        .filter(|c| !c.is_whitespace())
        .collect::<String>()
        .to_ascii_lowercase();
    Some(match n.as_str() {
        "extendz-sense(nm)" => Col::ExtendZ,
        "retractz-sense(nm)" => Col::RetractZ,
        "extendt-b(v)" => Col::ExtendVolts,
        "retractt-b(v)" => Col::RetractVolts,
        "extendforce(nn)" => Col::ExtendForce,
        "retractforce(nn)" => Col::RetractForce,
        _ => return None,
    })
}

/// Header values of interest.
#[derive(Default)]
struct Header {
    date: Option<String>,
    time: Option<String>,
    point: Option<u32>,
    x_um: Option<f64>,
    y_um: Option<f64>,
    software: Option<String>,
    gain_mv_per_nm: Option<f64>,
    k_nn_per_nm: Option<f64>,
    z_rate_nm_s: Option<f64>,
}

fn parse_curve(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Curve, FormatError> {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text.lines().map(|l| l.trim_end_matches('\r')).enumerate();
    // First non-empty line: the magic.
    let first = lines.by_ref().find(|(_, l)| !l.trim().is_empty());
    match first {
        Some((_, l)) if l.trim().trim_start_matches('\u{feff}') == MAGIC => {}
        _ => {
            return Err(FormatError::malformed(
                name,
                format!("first line is not {MAGIC:?}; not an AFM Workshop curve"),
            ))
        }
    }
    // Header until the column row.
    let mut head = Header::default();
    let mut columns: Option<(usize, Vec<Option<Col>>)> = None;
    for (no, line) in lines.by_ref() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        if t.contains(',') && t.split(',').any(|f| column_of(f).is_some()) {
            columns = Some((no, t.split(',').map(column_of).collect()));
            break;
        }
        if let Some((key, value)) = t.split_once(':') {
            parse_header_line(&mut head, key.trim(), value.trim());
        }
    }
    let Some((header_line, cols)) = columns else {
        return Err(FormatError::malformed(
            name,
            "no column header row (e.g. \"Extend Z-Sense(nm),Extend T-B(V),...\") found",
        ));
    };
    let find = |c: Col| cols.iter().position(|&x| x == Some(c));
    let (Some(ez), Some(rz)) = (find(Col::ExtendZ), find(Col::RetractZ)) else {
        return Err(FormatError::malformed(
            name,
            "column header lacks \"Extend Z-Sense(nm)\" or \"Retract Z-Sense(nm)\"",
        ));
    };
    let force_cols = (find(Col::ExtendForce), find(Col::RetractForce));
    let volt_cols = (find(Col::ExtendVolts), find(Col::RetractVolts));
    let (ed, rd, is_force) =
        match (force_cols, volt_cols) {
            ((Some(e), Some(r)), _) => (e, r, true),
            (_, (Some(e), Some(r))) => (e, r, false),
            _ => return Err(FormatError::malformed(
                name,
                "column header lacks an Extend/Retract pair of \"Force(nN)\" or \"T-B(V)\" columns",
            )),
        };

    // Data rows.
    let mut ext: (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    let mut ret: (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    for (no, line) in lines {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        let fields: Vec<&str> = t.split(',').map(str::trim).collect();
        if fields.len() != cols.len() {
            return Err(FormatError::malformed(
                name,
                format!(
                    "line {}: {} fields, the header row (line {}) has {}",
                    no + 1,
                    fields.len(),
                    header_line + 1,
                    cols.len()
                ),
            ));
        }
        let get = |i: usize| -> Result<Option<f64>, FormatError> {
            let f = fields.get(i).copied().unwrap_or("");
            if f.is_empty() {
                return Ok(None);
            }
            f.parse::<f64>().map(Some).map_err(|_| {
                FormatError::malformed(name, format!("line {}: {f:?} is not a number", no + 1))
            })
        };
        for (zc, dc, seg) in [(ez, ed, &mut ext), (rz, rd, &mut ret)] {
            match (get(zc)?, get(dc)?) {
                (Some(z), Some(d)) => {
                    seg.0.push(z);
                    seg.1.push(d);
                }
                (None, None) => {}
                _ => {
                    return Err(FormatError::malformed(
                        name,
                        format!(
                            "line {}: a Z-Sense value without its partner or vice versa",
                            no + 1
                        ),
                    ))
                }
            }
        }
    }
    if ext.0.is_empty() || ret.0.is_empty() {
        return Err(FormatError::malformed(
            name,
            format!(
                "empty segment: {} extend and {} retract samples",
                ext.0.len(),
                ret.0.len()
            ),
        ));
    }

    // Calibration: the options override; the file's 1.0 means "unset".
    let file_k = head
        .k_nn_per_nm
        .filter(|&k| k != 1.0 && k.is_finite() && k > 0.0);
    let file_sens = head
        .gain_mv_per_nm
        .filter(|&g| g != 1.0 && g.is_finite() && g > 0.0)
        .map(|g| 1.0 / (g * 1e6));
    let k = opts.spring_constant.or(file_k);
    let sens = opts.sensitivity.or(file_sens);

    let mut meta = Metadata {
        spring_constant: k,
        sensitivity: sens,
        position_x: head.x_um.map(|x| x / 1e6),
        position_y: head.y_um.map(|y| y / 1e6),
        software: head.software.clone(),
        date: date_time(head.date.as_deref(), head.time.as_deref()),
        ..Metadata::default()
    };
    if let Some(rate) = head.z_rate_nm_s.filter(|r| r.is_finite() && *r > 0.0) {
        meta.speed_approach = Some(rate / 1e9);
        meta.speed_retract = Some(rate / 1e9);
    }

    let mut segments = Vec::with_capacity(2);
    for (kind, (z, d)) in [(SegmentKind::Approach, ext), (SegmentKind::Retract, ret)] {
        let mut s = Segment::new(kind);
        s.height_measured = z.iter().map(|z| -z / 1e9).collect();
        if is_force {
            s.force = d.iter().map(|f| f / 1e9).collect();
        } else {
            let Some(k) = k else {
                return Err(missing(name, "spring constant", "--spring-constant"));
            };
            let Some(sens) = sens else {
                return Err(missing(name, "sensitivity", "--sensitivity"));
            };
            s.deflection = d.iter().map(|v| v * sens).collect();
            s.force = d.iter().map(|v| v * sens * k).collect();
            s.deflection_volts = d;
        }
        segments.push(s);
    }
    let index = head.point.and_then(|p| p.checked_sub(1)).unwrap_or(0) as usize;
    Ok(Curve {
        source: name.to_string(),
        index,
        segments,
        meta,
    })
}

fn missing(name: &str, what: &str, flag: &str) -> FormatError {
    FormatError::MissingMetadata {
        path: name.to_string(),
        what: what.to_string(),
        flag: flag.to_string(),
    }
}

fn parse_header_line(head: &mut Header, key: &str, value: &str) {
    let num = || value.parse::<f64>().ok().filter(|v| v.is_finite());
    match key.to_ascii_lowercase().as_str() {
        "date" => head.date = Some(value.to_string()),
        "time" => head.time = Some(value.to_string()),
        "point" => head.point = value.parse().ok(),
        "x, um" => head.x_um = num(),
        "y, um" => head.y_um = num(),
        "software version" => head.software = Some(value.to_string()).filter(|s| !s.is_empty()),
        "light lever gain, mv/nm" => head.gain_mv_per_nm = num(),
        "force constant, nn/nm" => head.k_nn_per_nm = num(),
        "z rate, nm/s" => head.z_rate_nm_s = num(),
        _ => {}
    }
}

/// `YYYY-MM-DD HH:MM:SS` from the file's date ("Wednesday, August 1, 2018"
/// or "15 January 2021") and time ("1:06:09 PM" or "13:11:45"); the raw
/// text when either does not parse.
fn date_time(date: Option<&str>, time: Option<&str>) -> Option<String> {
    let raw = match (date, time) {
        (Some(d), Some(t)) => format!("{d} {t}"),
        (Some(d), None) => d.to_string(),
        (None, Some(t)) => t.to_string(),
        (None, None) => return None,
    };
    let iso_date = date.and_then(parse_date);
    let iso_time = time.and_then(parse_time);
    match (iso_date, iso_time, time) {
        (Some(d), Some(t), _) => Some(format!("{d} {t}")),
        (Some(d), None, None) => Some(d),
        _ => Some(raw),
    }
}

fn parse_date(s: &str) -> Option<String> {
    const MONTHS: [&str; 12] = [
        "january",
        "february",
        "march",
        "april",
        "may",
        "june",
        "july",
        "august",
        "september",
        "october",
        "november",
        "december",
    ];
    let mut month = None;
    let mut year = None;
    let mut day = None;
    for tok in s
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
    {
        let lower = tok.to_ascii_lowercase();
        if let Some(m) = MONTHS.iter().position(|m| *m == lower) {
            month = Some(m + 1);
        } else if let Ok(n) = tok.parse::<u32>() {
            if tok.len() == 4 {
                year = Some(n);
            } else if (1..=31).contains(&n) {
                day = Some(n);
            } else {
                return None;
            }
        }
    }
    Some(format!("{:04}-{:02}-{:02}", year?, month?, day?))
}

fn parse_time(s: &str) -> Option<String> {
    let s = s.trim();
    let (clock, pm) = if let Some(c) = s.strip_suffix("PM").or_else(|| s.strip_suffix("pm")) {
        (c.trim(), Some(true))
    } else if let Some(c) = s.strip_suffix("AM").or_else(|| s.strip_suffix("am")) {
        (c.trim(), Some(false))
    } else {
        (s, None)
    };
    let parts: Vec<u32> = clock
        .split(':')
        .map(|p| p.parse::<u32>().ok())
        .collect::<Option<Vec<_>>>()?;
    let (&h, &m) = (parts.first()?, parts.get(1)?);
    let sec = parts.get(2).copied().unwrap_or(0);
    if parts.len() > 3 || m > 59 || sec > 60 {
        return None;
    }
    let h = match pm {
        Some(true) if (1..=12).contains(&h) => h % 12 + 12,
        Some(false) if (1..=12).contains(&h) => h % 12,
        None if h < 24 => h,
        _ => return None,
    };
    Some(format!("{h:02}:{m:02}:{sec:02}"))
}

#[cfg(test)]
mod tests;
