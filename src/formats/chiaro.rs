//! Optics11 Chiaro and Piuma nanoindenter text exports (`.txt`,
//! ISO-8859-1), plain or inside a `.zip` (every `.txt` member, sorted by
//! name, is one curve).
//!
//! The file starts with a free-form header of tab-separated `key<TAB>value`
//! pairs (several per line, e.g. `Date<TAB>12/05/2025<TAB>Time<TAB>11:20:38`),
//! `Key: value` lines (`Software version: V3.5.0`), `Key (unit) value` lines
//! (`SMDuration (s) 0.0`) and, from V3.4 on, `Device:<TAB>Chiaro|Piuma`;
//! units sit in parentheses (`k (N/m)`, `Max load (µN)`, `Piezo speed (µm/s)`,
//! `Tip radius (um)`, `X-position (um)`). Lines end in CRLF, LF or CR.
//! A line `Time (s)<TAB>Load (uN)<TAB>Indentation (nm)<TAB>Cantilever (nm)<TAB>Piezo (nm)<TAB>Auxiliary`
//! starts the tab-separated data:
//!
//! | column | becomes |
//! |---|---|
//! | `Time (s)` | `time` (s) |
//! | `Load (uN)` | `force` (N) |
//! | `Cantilever (nm)` | `deflection` (m) |
//! | `Piezo (nm)` | `height_piezo` = −piezo (m): the piezo extends towards the sample |
//! | −Piezo + Cantilever | `tip_position` (m), as afmformats ≥ 0.18.5 |
//!
//! `Indentation` (the instrument's own indentation estimate) and
//! `Auxiliary` are not read. V3.4+ exports end line 3 in a bare LF and
//! start line 4 with a stray CR; lines are split at every CR and LF and
//! blank ones skipped, so header keys are matched by their text, never by
//! line number.
//!
//! Segments follow the protocol the header states (see `protocol`):
//! displacement profiles (`D[Zn]`/`t[n]`, or V3.5's `Step absolute end
//! times`) give approach / pause / retract steps by whether a step raises,
//! keeps or lowers the displacement, with the baseline before the first
//! approach kept in it (NanoPrepare makes it a segment of its own); DMA
//! files (`Measurement: DMA`) give the approach, then a relaxation and an
//! oscillation segment per `DMA absolute start/end times` window (both
//! [`SegmentKind::Pause`], as the data model has no oscillation kind),
//! then the retract. Load control (`Control mode: … Load …`) and files
//! without a usable protocol are split at the (first) maximum of the
//! force: the approach ends with that sample, the retract holds the rest
//! (omitted when empty).
//!
//! Metadata, converted to SI (afmformats keeps max load and piezo speed in
//! the file's units): `k` → spring constant; `Max load` → setpoint;
//! `Piezo speed` → approach and retract speed; `Tip radius`; `X-position`/
//! `Y-position` → position; `X (#)`/`Y (#)` (1-based) → grid index;
//! `Device:` → instrument; `Device` + `Software version` → software;
//! `Date` + `Time` as written; sampling rate from the time column;
//! `E[eff] (Pa)`, the instrument's own fit → `modulus_reported` (Pa).
//! A [`ReadOptions`] spring constant replaces the file's and rescales the
//! force (load = k × cantilever deflection); a missing one is
//! [`FormatError::MissingMetadata`].
//!
//! Checked: the data header is present (older Chiaro exports and Piuma
//! files have no `Device:<TAB>Chiaro` line, which is not required); the
//! header has time, load, cantilever and piezo columns with known units;
//! every data row has the header's field count and numeric fields; at
//! least two rows and a finite load.

use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Metadata, Segment, SegmentKind};
use std::collections::HashMap;

/// How far into the file [`detect`] looks.
const DETECT_BYTES: usize = 16 * 1024;

/// True for an Optics11 Chiaro or Piuma text export (its data header line
/// `Time (s)<TAB>Load (uN)<TAB>Indentation (nm)<TAB>Cantilever (nm)<TAB>Piezo (nm)`,
/// or `Device:<TAB>Chiaro` and a `Time (s)<TAB>Load` header, near the
/// start) or a zip whose first `.txt` member is one.
pub fn detect(bytes: &[u8]) -> bool {
    if bytes.starts_with(b"PK") {
        super::zipped::first_head(bytes, ".txt", DETECT_BYTES as u64)
            .is_some_and(|head| detect_text(&head))
    } else {
        detect_text(bytes)
    }
}

fn detect_text(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(DETECT_BYTES)];
    contains(head, DATA_HEADER)
        || (contains(head, b"Device:\tChiaro") && contains(head, b"Time (s)\tLoad"))
}

/// The data header line every Optics11 export here has (Chiaro 2018–2025,
/// Piuma V3.4–3.5); with it, no `Device:` line is needed.
const DATA_HEADER: &[u8] = b"Time (s)\tLoad (uN)\tIndentation (nm)\tCantilever (nm)\tPiezo (nm)";

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

/// Reads a Chiaro `.txt` export, or every `.txt` member of a `.zip`.
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    if !bytes.starts_with(b"PK") {
        return Ok(vec![parse_curve(name, bytes, opts)?]);
    }
    super::zipped::curves(name, bytes, ".txt", |label, buf| {
        parse_curve(label, buf, opts)
    })
}

/// UTF-8 when valid, else ISO-8859-1 (every byte is its code point).
fn decode(bytes: &[u8]) -> String {
    match std::str::from_utf8(bytes) {
        Ok(s) => s.to_string(),
        Err(_) => bytes.iter().map(|&b| char::from(b)).collect(),
    }
}

/// Splits `Piezo speed  (µm/s)` into (`piezo speed`, `µm/s`).
fn split_key(key: &str) -> (String, String) {
    let key = key.trim().trim_end_matches(':').trim();
    match (key.find('('), key.rfind(')')) {
        (Some(a), Some(b)) if a < b => (
            key[..a].trim().to_lowercase(),
            key[a + 1..b].trim().to_string(),
        ),
        _ => (key.to_lowercase(), String::new()),
    }
}

/// Factor from `unit` to the SI `base` (`N`, `m`, `m/s`, `s`, `N/m`), or
/// `None` for an unknown unit.
fn unit_scale(unit: &str, base: &str) -> Option<f64> {
    let prefix = unit.strip_suffix(base)?;
    Some(match prefix {
        "" => 1.0,
        "m" => 1e-3,
        "u" | "\u{b5}" | "\u{3bc}" => 1e-6,
        "n" => 1e-9,
        "p" => 1e-12,
        _ => return None,
    })
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Col {
    Time,
    Load,
    Cantilever,
    Piezo,
    Other,
}

fn parse_curve(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Curve, FormatError> {
    let text = decode(bytes);
    let mut lines = text
        .split(['\r', '\n'])
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());

    // Header: (key, unit) -> value.
    let mut notes: HashMap<String, (String, String)> = HashMap::new();
    let mut columns: Option<Vec<(Col, f64)>> = None;
    for (_, line) in lines.by_ref() {
        if line.starts_with("Time (") && line.contains("\tLoad") {
            columns = Some(parse_columns(name, line)?);
            break;
        }
        let fields: Vec<&str> = line.split('\t').map(str::trim).collect();
        let mut fields: &[&str] = &fields;
        while fields.last().is_some_and(|f| f.is_empty()) {
            fields = &fields[..fields.len() - 1];
        }
        if fields.len() >= 2 && fields.len().is_multiple_of(2) {
            for pair in fields.chunks(2) {
                if let [k, v] = pair {
                    let (key, unit) = split_key(k);
                    notes.entry(key).or_insert((unit, v.to_string()));
                }
            }
        } else if let [single] = fields {
            if let Some((k, v)) = single.split_once(':') {
                let (key, unit) = split_key(k);
                notes.entry(key).or_insert((unit, v.trim().to_string()));
            } else if let Some(close) = single.rfind(')') {
                // `SMDuration (s) 0.0`, `DMA absolute end times (s) 18.2,…`:
                // the value follows the unit after a space.
                let (key, unit) = split_key(&single[..=close]);
                notes
                    .entry(key)
                    .or_insert((unit, single[close + 1..].trim().to_string()));
            }
        }
    }
    let Some(cols) = columns else {
        return Err(FormatError::malformed(
            name,
            "no data header line \"Time (s)<TAB>Load (uN)<TAB>...\"",
        ));
    };
    let find = |c: Col| cols.iter().position(|&(x, _)| x == c);
    let (Some(it), Some(il), Some(ic), Some(ip)) = (
        find(Col::Time),
        find(Col::Load),
        find(Col::Cantilever),
        find(Col::Piezo),
    ) else {
        return Err(FormatError::malformed(
            name,
            "data header lacks one of the Time, Load, Cantilever and Piezo columns",
        ));
    };
    let scale = |i: usize| cols.get(i).map_or(1.0, |&(_, s)| s);
    let (st, sl, sc, sp) = (scale(it), scale(il), scale(ic), scale(ip));

    let mut time = Vec::new();
    let mut load = Vec::new();
    let mut cant = Vec::new();
    let mut piezo = Vec::new();
    for (no, line) in lines {
        let fields: Vec<&str> = line.split('\t').collect();
        if fields.len() != cols.len() {
            return Err(FormatError::malformed(
                name,
                format!(
                    "line {}: {} fields, the data header has {}",
                    no + 1,
                    fields.len(),
                    cols.len()
                ),
            ));
        }
        let get = |i: usize| -> Result<f64, FormatError> {
            let f = fields.get(i).map_or("", |f| f.trim());
            f.parse::<f64>().map_err(|_| {
                FormatError::malformed(
                    name,
                    format!(
                        "line {}: {:?} is not a number",
                        no + 1,
                        f.chars().take(40).collect::<String>()
                    ),
                )
            })
        };
        time.push(get(it)? * st);
        load.push(get(il)? * sl);
        cant.push(get(ic)? * sc);
        piezo.push(get(ip)? * sp);
    }
    if time.len() < 2 {
        return Err(FormatError::malformed(
            name,
            format!("{} data rows; a force curve needs at least two", time.len()),
        ));
    }

    // Calibration.
    let num = |key: &str, base: &str| -> Option<f64> {
        let (unit, value) = notes.get(key)?;
        let v: f64 = value.parse().ok().filter(|v: &f64| v.is_finite())?;
        Some(v * unit_scale(unit, base)?)
    };
    let file_k = num("k", "N/m").filter(|k| *k > 0.0);
    let Some(k) = opts.spring_constant.or(file_k) else {
        return Err(FormatError::MissingMetadata {
            path: name.to_string(),
            what: "spring constant".into(),
            flag: "--spring-constant".into(),
        });
    };
    let force_scale = match (opts.spring_constant, file_k) {
        (Some(new), Some(old)) => new / old,
        _ => 1.0,
    };

    let Some(imax) = load
        .iter()
        .enumerate()
        .filter(|(_, f)| f.is_finite())
        .fold(None, |best: Option<(usize, f64)>, (i, &f)| match best {
            Some((_, b)) if b >= f => best,
            _ => Some((i, f)),
        })
        .map(|(i, _)| i)
    else {
        return Err(FormatError::malformed(
            name,
            "the load column has no finite value",
        ));
    };
    let num_of = |key: &str| -> Option<f64> {
        notes
            .get(key)?
            .1
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
    };
    let bounds = protocol(&notes, &num_of)
        .map(|cuts| {
            cuts.into_iter()
                .map(|(kind, t_end)| (kind, time.partition_point(|&t| t < t_end)))
                .collect::<Vec<_>>()
        })
        .unwrap_or_else(|| {
            vec![
                (SegmentKind::Approach, imax + 1),
                (SegmentKind::Retract, time.len()),
            ]
        });

    let mut segments = Vec::with_capacity(bounds.len());
    let mut start = 0;
    for (i, &(kind, end)) in bounds.iter().enumerate() {
        let end = if i + 1 == bounds.len() {
            time.len()
        } else {
            end.min(time.len())
        };
        let range = start..end.max(start);
        start = range.end;
        if range.is_empty() {
            continue;
        }
        let (Some(t), Some(f), Some(c), Some(p)) = (
            time.get(range.clone()),
            load.get(range.clone()),
            cant.get(range.clone()),
            piezo.get(range),
        ) else {
            continue;
        };
        let mut s = Segment::new(kind);
        s.time = t.to_vec();
        s.force = f.iter().map(|f| f * force_scale).collect();
        s.deflection = c.to_vec();
        s.height_piezo = p.iter().map(|p| -p).collect();
        s.tip_position = p.iter().zip(c).map(|(p, c)| -p + c).collect();
        segments.push(s);
    }

    let text_of = |key: &str| {
        notes
            .get(key)
            .map(|(_, v)| v.clone())
            .filter(|v| !v.is_empty())
    };
    let device = text_of("device");
    let software = match (device.clone(), text_of("software version")) {
        (Some(d), Some(v)) => Some(format!("{d} {v}")),
        (d, v) => v.or(d),
    };
    let date = match (text_of("date"), text_of("time")) {
        (Some(d), Some(t)) => Some(format!("{d} {t}")),
        (d, t) => d.or(t),
    };
    let index_of = |key: &str| {
        notes
            .get(key)
            .filter(|(u, _)| u == "#")
            .and_then(|(_, v)| v.parse::<u32>().ok())
            .and_then(|v| v.checked_sub(1))
    };
    let span = time.last().copied().unwrap_or(0.0) - time.first().copied().unwrap_or(0.0);
    let sampling_rate = Some((time.len() - 1) as f64 / span).filter(|r| r.is_finite() && *r > 0.0);
    let speed = num("piezo speed", "m/s").filter(|v| *v > 0.0);
    let meta = Metadata {
        spring_constant: Some(k),
        sensitivity: opts.sensitivity,
        tip_radius: num("tip radius", "m").filter(|r| *r > 0.0),
        speed_approach: speed,
        speed_retract: speed,
        sampling_rate,
        setpoint: num("max load", "N"),
        position_x: num("x-position", "m"),
        position_y: num("y-position", "m"),
        grid_index: index_of("x").zip(index_of("y")),
        instrument: device,
        software,
        date,
        format: Some("chiaro-txt".into()),
        modulus_reported: num("e[eff]", "Pa").filter(|e| *e > 0.0),
    };
    Ok(Curve {
        source: name.to_string(),
        index: 0,
        segments,
        meta,
    })
}

/// The segments the measurement protocol in the header implies, as
/// (kind, end time in s from the start of the data); `None` when the
/// header gives no usable protocol (load control: the caller splits at the
/// load maximum).
///
/// * `Step absolute start/end times` (Piuma V3.5) or `D[Zn]`/`t[n]`
///   profile steps (cumulative times after `SMDuration`): a step that
///   raises the displacement `D[Z]` is an approach, one that lowers it a
///   retract, one that keeps it a [`SegmentKind::Pause`]. Steps at the
///   start displacement before the first approach belong to that approach
///   (the baseline before contact), and those after the last retract to it.
/// * DMA (`Measurement: DMA`): the approach until `SMDuration` +
///   `Loading / unloading time`, then for each window of `DMA absolute
///   start/end times` a relaxation and an oscillation segment (both
///   [`SegmentKind::Pause`]), then the retract.
fn protocol(
    notes: &HashMap<String, (String, String)>,
    num: &dyn Fn(&str) -> Option<f64>,
) -> Option<Vec<(SegmentKind, f64)>> {
    let text = |key: &str| notes.get(key).map(|(_, v)| v.as_str());
    let list = |key: &str| -> Vec<f64> {
        text(key)
            .unwrap_or("")
            .split(',')
            .filter_map(|v| v.trim().parse().ok())
            .filter(|v: &f64| v.is_finite())
            .collect()
    };
    let increasing = |v: &[(SegmentKind, f64)]| v.windows(2).all(|w| w[1].1 > w[0].1);
    let control = text("control mode").unwrap_or("").to_ascii_lowercase();
    if control.contains("load") {
        return None;
    }
    let sm = num("smduration").unwrap_or(0.0);
    if text("measurement").is_some_and(|m| m.eq_ignore_ascii_case("DMA")) {
        let (starts, ends) = (
            list("dma absolute start times"),
            list("dma absolute end times"),
        );
        if starts.is_empty() || starts.len() != ends.len() {
            return None;
        }
        let mut cuts = vec![(
            SegmentKind::Approach,
            sm + num("loading / unloading time").unwrap_or(0.0),
        )];
        for (s, e) in starts.iter().zip(&ends) {
            cuts.push((SegmentKind::Pause, *s));
            cuts.push((SegmentKind::Pause, *e));
        }
        cuts.push((SegmentKind::Retract, f64::INFINITY));
        return increasing(&cuts).then_some(cuts);
    }
    let depths: Vec<f64> = (1..).map_while(|n| num(&format!("d[z{n}]"))).collect();
    if depths.is_empty() {
        return None;
    }
    let ends = list("step absolute end times");
    let ends: Vec<f64> = if ends.len() == depths.len() {
        ends
    } else {
        let times: Vec<f64> = (1..=depths.len())
            .map_while(|n| num(&format!("t[{n}]")))
            .collect();
        if times.len() != depths.len() {
            return None;
        }
        times
            .iter()
            .scan(sm, |t, d| {
                *t += d;
                Some(*t)
            })
            .collect()
    };
    let mut prev = 0.0;
    let mut kinds: Vec<SegmentKind> = depths
        .iter()
        .map(|&d| {
            let k = if d > prev {
                SegmentKind::Approach
            } else if d < prev {
                SegmentKind::Retract
            } else {
                SegmentKind::Pause
            };
            prev = d;
            k
        })
        .collect();
    if let Some(first) = kinds.iter().position(|k| *k == SegmentKind::Approach) {
        kinds[..first].fill(SegmentKind::Approach);
    }
    if let Some(last) = kinds.iter().rposition(|k| *k == SegmentKind::Retract) {
        kinds[last..].fill(SegmentKind::Retract);
    }
    // Merge neighbours of one kind (the merged baseline and tail).
    let mut cuts: Vec<(SegmentKind, f64)> = Vec::new();
    for (k, e) in kinds.into_iter().zip(ends) {
        match cuts.last_mut() {
            Some((lk, le)) if *lk == k && k != SegmentKind::Pause => *le = e,
            _ => cuts.push((k, e)),
        }
    }
    if let Some(last) = cuts.last_mut() {
        last.1 = f64::INFINITY;
    }
    increasing(&cuts).then_some(cuts)
}

fn parse_columns(name: &str, line: &str) -> Result<Vec<(Col, f64)>, FormatError> {
    line.split('\t')
        .map(|field| {
            let (key, unit) = split_key(field);
            let (col, base) = match key.as_str() {
                "time" => (Col::Time, "s"),
                "load" => (Col::Load, "N"),
                "cantilever" => (Col::Cantilever, "m"),
                "piezo" => (Col::Piezo, "m"),
                _ => return Ok((Col::Other, 1.0)),
            };
            let scale = unit_scale(&unit, base).ok_or_else(|| {
                FormatError::malformed(name, format!("column {field:?}: unknown unit {unit:?}"))
            })?;
            Ok((col, scale))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    #[allow(unused_imports)]
    use crate::formats::test_support::{
        approx, assert_detects_only, cuts_and_flips, data_dir, load, repo_file,
    };

    const FILE: &str = "fmt-chiaro-txt_AEBP1_Indentation_002.zip";
    const MEMBER: &str = "fmt-chiaro-txt_AEBP1_Indentation_002.txt";

    /// The `.txt` inside the shared zip.
    fn member(zip_bytes: &[u8]) -> Vec<u8> {
        let mut zip = zip::ZipArchive::new(std::io::Cursor::new(zip_bytes)).expect("zip");
        use std::io::Read;
        let mut f = zip.by_name(MEMBER).expect("member");
        let mut buf = Vec::new();
        f.read_to_end(&mut buf).expect("read member");
        buf
    }

    #[test]
    fn reads_the_example() {
        let Some(bytes) = load(FILE) else { return };
        assert!(detect(&bytes));
        let curves = read(FILE, &bytes, &ReadOptions::default()).expect("read");
        assert_eq!(curves.len(), 1);
        let c = &curves[0];
        assert_eq!(c.source, FILE);
        assert_eq!(c.segments.len(), 2);
        let (a, r) = (&c.segments[0], &c.segments[1]);
        assert_eq!(a.kind, SegmentKind::Approach);
        assert_eq!(r.kind, SegmentKind::Retract);
        assert_eq!(a.len(), 12664);
        assert_eq!(r.len(), 1163);
        for s in [a, r] {
            let n = s.len();
            for col in [
                &s.time,
                &s.force,
                &s.deflection,
                &s.height_piezo,
                &s.tip_position,
            ] {
                assert_eq!(col.len(), n);
            }
        }
        // 0.000000 -0.000308 0.000000 -16.214418 64.971622 -0.003091
        assert_eq!(a.time[0], 0.0);
        assert!((a.force[0] + 0.000308e-6).abs() < 1e-20);
        assert!((a.deflection[0] + 16.214418e-9).abs() < 1e-20);
        assert!((a.height_piezo[0] + 64.971622e-9).abs() < 1e-20);
        assert!((a.tip_position[0] - (-64.971622e-9 - 16.214418e-9)).abs() < 1e-20);
        // The maximum load (0.049240 uN) ends the approach.
        assert!((a.force[12663] - 0.049240e-6).abs() < 1e-18);
        assert!(a.force.iter().chain(&r.force).all(|&f| f <= a.force[12663]));
        assert!((r.time[1162] - 13.826).abs() < 1e-12);
        let m = &c.meta;
        assert!(approx(m.spring_constant, 0.019));
        assert!(approx(m.setpoint, 0.05e-6));
        assert!(approx(m.speed_approach, 7e-6));
        assert!(approx(m.speed_retract, 7e-6));
        assert!(approx(m.tip_radius, 27.5e-6));
        assert!(approx(m.position_x, 5314.32e-6));
        assert!(approx(m.position_y, 5500.88e-6));
        assert!(m.sampling_rate.is_some_and(|r| (r - 1000.0).abs() < 1e-6));
        assert_eq!(m.grid_index, Some((0, 0)));
        assert_eq!(m.instrument.as_deref(), Some("Chiaro"));
        assert_eq!(m.software.as_deref(), Some("Chiaro V3.5.0"));
        assert_eq!(m.date.as_deref(), Some("12/05/2025 11:20:38"));
        assert_eq!(m.format.as_deref(), Some("chiaro-txt"));
        assert_eq!(m.sensitivity, None);

        // The bare .txt reads the same.
        let txt = member(&bytes);
        assert!(detect(&txt));
        let plain = read(MEMBER, &txt, &ReadOptions::default()).expect("txt");
        assert_eq!(plain[0].segments, c.segments);
    }

    #[test]
    fn force_and_tip_match_reference() {
        let Some(dir) = data_dir() else { return };
        let Some(bytes) = load(FILE) else { return };
        let c = &read(FILE, &bytes, &ReadOptions::default()).expect("read")[0];
        let path = dir
            .join("../reference/preprocessed")
            .join(format!("{FILE}_{MEMBER}_000.csv"));
        let Ok(text) = std::fs::read_to_string(&path) else {
            crate::testing::skip(
                "chiaro reference",
                &format!("no reference {}", path.display()),
            );
            return;
        };
        let rows: Vec<(f64, f64)> = text
            .lines()
            .skip(1)
            .filter_map(|l| {
                let mut it = l.split(',').skip(1);
                Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
            })
            .collect();
        let force: Vec<f64> = c.segments.iter().flat_map(|s| s.force.clone()).collect();
        let tip: Vec<f64> = c
            .segments
            .iter()
            .flat_map(|s| s.tip_position.clone())
            .collect();
        assert_eq!(force.len(), rows.len());
        let f_off = force[0] - rows[0].1;
        let x_off = tip[0] - rows[0].0;
        for (i, ((f, x), (rx, rf))) in force.iter().zip(&tip).zip(&rows).enumerate() {
            assert!((f - f_off - rf).abs() <= 1e-15, "force {i}: {f} vs {rf}");
            assert!((x - x_off - rx).abs() <= 1e-14, "tip {i}: {x} vs {rx}");
        }
    }

    #[test]
    fn spring_constant_override_and_missing() {
        let Some(bytes) = load(FILE) else { return };
        let txt = member(&bytes);
        let base = &read(MEMBER, &txt, &ReadOptions::default()).expect("read")[0];
        let opts = ReadOptions {
            spring_constant: Some(0.038),
            sensitivity: None,
        };
        let c = &read(MEMBER, &txt, &opts).expect("read")[0];
        assert_eq!(c.meta.spring_constant, Some(0.038));
        let (f0, f1) = (base.segments[0].force[5000], c.segments[0].force[5000]);
        assert!((f1 - 2.0 * f0).abs() <= 1e-12 * f0.abs());
        assert_eq!(c.segments[0].tip_position, base.segments[0].tip_position);

        let text = String::from_utf8_lossy(&txt).replace("k (N/m)\t0.019", "kk\t0.019");
        match read(MEMBER, text.as_bytes(), &ReadOptions::default()) {
            Err(FormatError::MissingMetadata { what, flag, .. }) => {
                assert_eq!(what, "spring constant");
                assert_eq!(flag, "--spring-constant");
            }
            other => panic!("expected MissingMetadata, got {other:?}"),
        }
    }

    #[test]
    fn detect_rejects_other_formats() {
        assert_detects_only(detect, "fmt-chiaro-txt");
    }

    #[test]
    fn corrupt_inputs_never_panic() {
        let Some(zipped) = load(FILE) else { return };
        let txt = member(&zipped);
        for bytes in [&txt, &zipped] {
            cuts_and_flips(bytes, 300, 60, 0x0DDB_1A5E_5BAD_5EED, |b, _| {
                let _ = detect(b);
                let _ = read("corrupt", b, &ReadOptions::default());
            });
        }
        // Header only, no data; cut before the data header.
        assert!(read("cut", &txt[..1000], &ReadOptions::default()).is_err());
        assert!(read(
            "x",
            b"Device:\tChiaro\nTime (s)\tLoad (uN)\n",
            &ReadOptions::default()
        )
        .is_err());
    }
}

#[cfg(test)]
mod optics11_tests {
    //! Pins on the Optics11 exports of `../shared/data/formats` (the MIT one
    //! is also in `tests/data/`). Segment boundaries come from the header's
    //! protocol; where another reader agrees it is named.
    use super::*;
    use crate::formats::test_support::{cuts_and_flips, load_format, repo_file};

    fn curve(name: &str, bytes: &[u8]) -> Curve {
        match read(name, bytes, &ReadOptions::default()) {
            Ok(mut c) => c.remove(0),
            Err(e) => panic!("{e}"),
        }
    }

    fn kinds(c: &Curve) -> Vec<(SegmentKind, usize)> {
        c.segments.iter().map(|s| (s.kind, s.len())).collect()
    }

    use SegmentKind::{Approach, Pause, Retract};

    #[test]
    fn chiaro_v3_4_displacement_control_without_chiaro_device_check() {
        let name = "softmech_optics11_new_new.txt";
        let Some(b) = repo_file(&format!("tests/data/{name}")) else {
            panic!("tests/data/{name} missing")
        };
        assert!(detect(&b));
        let c = curve(name, &b);
        // Profile D[Z] 0, 10000, 10000, 0, 0 nm over 0.5, 2, 1, 2, 0.5 s at
        // 1 kHz: the 0.5 s baseline joins the approach, the 10 µm hold is a
        // pause, the unloading and the tail are the retract.
        assert_eq!(
            kinds(&c),
            [(Approach, 2500), (Pause, 1000), (Retract, 2682)]
        );
        let a = &c.segments[0];
        // First data row: 0.000000 -0.020499 0.000000 -60.290531 -1.539604.
        assert_eq!(a.time[0], 0.0);
        assert!((a.force[0] + 0.020499e-6).abs() < 1e-18);
        assert!((a.height_piezo[0] - 1.539604e-9).abs() < 1e-20);
        // The displacement ramp ends at ≈ 10 µm of piezo travel.
        assert!((a.height_piezo[2499] + 9.73095134e-6).abs() < 1e-15);
        let m = &c.meta;
        assert_eq!(m.spring_constant, Some(0.34));
        assert_eq!(m.instrument.as_deref(), Some("Chiaro"));
        assert_eq!(m.software.as_deref(), Some("Chiaro V3.4.1"));
        // The instrument's own fit: E[eff] (Pa) 13816.533.
        assert_eq!(m.modulus_reported, Some(13816.533));
        assert!(m.tip_radius.is_some_and(|r| (r - 22e-6).abs() < 1e-18));
    }

    #[test]
    fn piuma_v3_4_old_matches_nanoprepare() {
        let Some(b) = load_format("nanoprepare_piuma_old.txt") else {
            return;
        };
        // afmformats and python-chiaro reject this Piuma file.
        assert!(detect(&b));
        let c = curve("old.txt", &b);
        // NanoPrepare cuts 500/2000/1000/2000/500 at the protocol nodes;
        // here the baseline joins the approach and the tail the retract.
        assert_eq!(
            kinds(&c),
            [(Approach, 2500), (Pause, 1000), (Retract, 2717)]
        );
        // NanoPrepare's approach segment ends on 1.21179e-07 N at 2.499 s.
        let a = &c.segments[0];
        assert!((a.force[2499] - 1.21179e-7).abs() < 1e-18);
        assert!((a.time[2499] - 2.499).abs() < 1e-12);
        // NanoPrepare: k 0.027, tip radius 30.5 µm, x 0.9 mm, y 0.1 mm.
        let m = &c.meta;
        assert_eq!(m.spring_constant, Some(0.027));
        assert!(m.tip_radius.is_some_and(|r| (r - 3.05e-5).abs() < 1e-18));
        assert!(m.position_x.is_some_and(|x| (x - 9e-4).abs() < 1e-15));
        assert_eq!(m.instrument.as_deref(), Some("Piuma"));
        assert_eq!(m.modulus_reported, Some(16715.981));
    }

    #[test]
    fn piuma_v3_5_step_times() {
        let Some(b) = load_format("nanoprepare_piuma_new.txt") else {
            return;
        };
        let c = curve("new.txt", &b);
        // `Step absolute end times (s) 1.071,2.074,3.084` cut the steps
        // D[Z] 10000, 10000, 0 nm.
        assert_eq!(
            kinds(&c),
            [(Approach, 1071), (Pause, 1003), (Retract, 1155)]
        );
        assert!((c.segments[1].time[0] - 1.071).abs() < 1e-12);
        assert!((c.segments[2].time[0] - 2.074).abs() < 1e-12);
        assert_eq!(c.meta.spring_constant, Some(0.24));
        assert_eq!(c.meta.modulus_reported, Some(450.795));
    }

    #[test]
    fn chiaro_2020_layout_without_device_line() {
        let Some(b) = load_format("nanoprepare_10_wv_pc_PEGFN_S-1_X-1_Y-1_I-1.txt") else {
            return;
        };
        assert!(detect(&b));
        let c = curve("2020.txt", &b);
        // `Piezo Indentation Sweep Settings` D[Z] 0, 10000, 10000, 0, 0.
        assert_eq!(
            kinds(&c),
            [(Approach, 2500), (Pause, 1000), (Retract, 2816)]
        );
        assert_eq!(c.meta.instrument, None);
        assert_eq!(c.meta.spring_constant, Some(0.032));
        assert_eq!(c.meta.modulus_reported, Some(26567.836));
    }

    #[test]
    fn dma_oscillations_are_their_own_segments() {
        let Some(b) = load_format("cellmechdma_sample1_dma_S-1_X-1_Y-1_I-1.txt") else {
            return;
        };
        let c = curve("dma.txt", &b);
        // CellMechLab's dma reader: 35798 samples, oscillation windows
        // starting 8.178, 20.233, 27.240, 30.256 s and ending 18.230,
        // 25.239, 28.244, 30.760 s; the load reaches 1 µm depth by
        // SMDuration 3.1 s + loading 0.1 s.
        let n: usize = c.segments.iter().map(Segment::len).sum();
        assert_eq!(n, 35798);
        let k = kinds(&c);
        assert_eq!(k.len(), 10);
        assert_eq!(k[0], (Approach, 3200));
        assert!(k[1..9].iter().all(|(kind, _)| *kind == Pause));
        assert_eq!(k[9].0, Retract);
        for (seg, start) in [
            (2, 8.178),
            (4, 20.233),
            (6, 27.240),
            (8, 30.256),
            (9, 30.760),
        ] {
            assert!(
                (c.segments[seg].time[0] - start).abs() < 1e-9,
                "segment {seg}"
            );
        }
        assert_eq!(c.meta.spring_constant, Some(3.6));
        assert_eq!(c.meta.modulus_reported, Some(1011699.784));
    }

    #[test]
    fn corrupt_piuma_exports_never_panic() {
        let name = "softmech_optics11_new_new.txt";
        let Some(b) = repo_file(&format!("tests/data/{name}")) else {
            return;
        };
        cuts_and_flips(&b, 80, 80, 41, |bytes, _| {
            match read("bad.txt", bytes, &ReadOptions::default()) {
                Ok(c) => assert!(!c.is_empty()),
                Err(FormatError::Malformed { path, .. })
                | Err(FormatError::MissingMetadata { path, .. }) => assert_eq!(path, "bad.txt"),
                Err(e) => panic!("{e}"),
            }
        });
    }
}
