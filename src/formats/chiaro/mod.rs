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
//! [`SegmentKind::Pause`], named `relaxation` and `oscillation`; each
//! oscillation gets the `Freq` (Hz) and `Amp` (nm) of its `Profile:` line
//! `Time t Freq f Periods p Amp a Relaxation r`, in order), then the
//! retract. Load control (`Control mode: … Load …`) and files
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
use crate::curve::{Curve, Metadata, Modulation, Segment, SegmentKind};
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
    let mut dma_profile: Vec<DmaStep> = Vec::new();
    for (_, line) in lines.by_ref() {
        if line.starts_with("Time (") && line.contains("\tLoad") {
            columns = Some(parse_columns(name, line)?);
            break;
        }
        if let Some(step) = DmaStep::parse(line) {
            dma_profile.push(step);
            continue;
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
    let bounds = protocol(&notes, &num_of, &dma_profile)
        .map(|cuts| {
            cuts.into_iter()
                .map(|c| (c.kind, time.partition_point(|&t| t < c.end), c.named))
                .collect::<Vec<_>>()
        })
        .unwrap_or_else(|| {
            vec![
                (SegmentKind::Approach, imax + 1, None),
                (SegmentKind::Retract, time.len(), None),
            ]
        });

    let mut segments = Vec::with_capacity(bounds.len());
    let mut start = 0;
    for (i, &(kind, end, named)) in bounds.iter().enumerate() {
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
        if let Some((label, modulation)) = named {
            s.name = Some(label.to_string());
            s.modulation = modulation;
        }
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

/// One line of a DMA `Profile:`: `Time 5.100 Freq 0.500 Periods 5.000
/// Amp 200.000 Relaxation 2.000` (frequency in Hz, amplitude in nm of the
/// controlled quantity, indentation or displacement; load-controlled
/// files are split at the load maximum and never get here).
#[derive(Debug, Clone, Copy, PartialEq)]
struct DmaStep {
    frequency: f64,
    amplitude: f64,
}

impl DmaStep {
    fn parse(line: &str) -> Option<Self> {
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.first() != Some(&"Time") {
            return None;
        }
        let value = |key: &str| -> Option<f64> {
            let i = words.iter().position(|w| *w == key)?;
            words
                .get(i + 1)?
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
        };
        Some(DmaStep {
            frequency: value("Freq")?,
            amplitude: value("Amp").unwrap_or(f64::NAN),
        })
    }
}

/// A segment's name and oscillation, for the named ones.
type Named = Option<(&'static str, Option<Modulation>)>;

/// One cut of the protocol: the segment's kind, its end time in s from the
/// start of the data, and its name where it has one.
struct Cut {
    kind: SegmentKind,
    end: f64,
    named: Named,
}

/// The segments the measurement protocol in the header implies, as
/// [`Cut`]s; `None` when the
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
///   [`SegmentKind::Pause`], named; the oscillations take the frequency
///   and amplitude of the `profile` steps in order, when there is one
///   step per window), then the retract.
fn protocol(
    notes: &HashMap<String, (String, String)>,
    num: &dyn Fn(&str) -> Option<f64>,
    profile: &[DmaStep],
) -> Option<Vec<Cut>> {
    let text = |key: &str| notes.get(key).map(|(_, v)| v.as_str());
    let list = |key: &str| -> Vec<f64> {
        text(key)
            .unwrap_or("")
            .split(',')
            .filter_map(|v| v.trim().parse().ok())
            .filter(|v: &f64| v.is_finite())
            .collect()
    };
    let increasing = |v: &[Cut]| v.windows(2).all(|w| w[1].end > w[0].end);
    let cut = |kind, end| Cut {
        kind,
        end,
        named: None,
    };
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
        let mut cuts = vec![cut(
            SegmentKind::Approach,
            sm + num("loading / unloading time").unwrap_or(0.0),
        )];
        let steps = (profile.len() == starts.len()).then_some(profile);
        for (i, (s, e)) in starts.iter().zip(&ends).enumerate() {
            cuts.push(Cut {
                kind: SegmentKind::Pause,
                end: *s,
                named: Some(("relaxation", None)),
            });
            let modulation = steps.and_then(|p| p.get(i)).map(|p| Modulation {
                frequency: p.frequency,
                amplitude: p.amplitude.is_finite().then_some(p.amplitude * 1e-9),
            });
            cuts.push(Cut {
                kind: SegmentKind::Pause,
                end: *e,
                named: Some(("oscillation", modulation)),
            });
        }
        cuts.push(cut(SegmentKind::Retract, f64::INFINITY));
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
    let mut cuts: Vec<Cut> = Vec::new();
    for (k, e) in kinds.into_iter().zip(ends) {
        match cuts.last_mut() {
            Some(last) if last.kind == k && k != SegmentKind::Pause => last.end = e,
            _ => cuts.push(cut(k, e)),
        }
    }
    if let Some(last) = cuts.last_mut() {
        last.end = f64::INFINITY;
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
mod tests;

#[cfg(test)]
mod optics11_tests;
