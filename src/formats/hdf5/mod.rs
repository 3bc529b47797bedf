//! afmformats' HDF5 export (`.h5`), the format PyJibe and afmformats save
//! curves in.
//!
//! Layout: root attributes `software` = `afmformats` and `software
//! version`; one group per curve named `0`, `1`, … (the curve index), its
//! attributes the curve's metadata under afmformats' keys (SI, as in the
//! `.tab` export: `spring constant`, `sensitivity`, `speed approach`,
//! `rate approach`, `position x`, `imaging mode`, …) and one 1-D dataset
//! per column, each with a `unit` attribute: `force` (N), `height
//! (measured)` (m), `height (piezo)` (m), `time` (s), `tip position` (m),
//! `segment` (uint8, the segment number of the imaging mode: force-distance
//! 0 approach, 1 retract). afmformats writes the datasets chunked with gzip
//! and Fletcher-32; the decoding (superblock, B-trees, filters, checksums)
//! is the `hdf5-reader` crate's, pure Rust.
//!
//! Checked: the root attributes (nanite's rating containers, also HDF5,
//! are named as such), group names, the imaging mode, a `force` and a
//! position column, float64 data of equal length, each unit as above,
//! segment numbers valid for the mode, no empty segment. A
//! [`ReadOptions`] spring constant or sensitivity replaces the file's and
//! rescales the force (as for `.tab`).

use super::afmformats_export::{apply_calibration, curve_index, metadata, segment_kinds};
use super::{FormatError, ReadOptions};
use crate::curve::{Curve, Segment};
use hdf5_reader::{Attribute, Dataset, Datatype, Hdf5File};
use serde_json::{Map, Value};

/// The HDF5 signature; a file may start with it at 0, 512, 1024, 2048, …
const SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// True when an HDF5 signature is where the format allows it.
pub fn detect(bytes: &[u8]) -> bool {
    std::iter::once(0usize)
        .chain((9..32).map(|p| 1usize << p))
        .take_while(|&at| at < bytes.len())
        .any(|at| bytes[at..].starts_with(SIGNATURE))
}

/// The float64 columns afmformats exports besides `force` (N): name, unit.
const COLUMNS: [(&str, &str); 4] = [
    ("height (measured)", "m"),
    ("height (piezo)", "m"),
    ("time", "s"),
    ("tip position", "m"),
];

/// Reads every curve of an afmformats HDF5 export (the bytes are copied
/// once for the decoder; [`read_owned`] takes them without a copy).
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    read_owned(name, bytes.to_vec(), opts)
}

/// [`read`] on bytes the decoder may keep (a file read whole).
///
/// A panic inside the HDF5 decoder becomes this file's error rather than
/// the end of the batch: fuzzing (`fuzz/`, target `hdf5`) found integer
/// overflows in `hdf5-reader`'s heap parsing on malformed files — panics
/// where overflow checks are on (debug builds), caught by its own bounds
/// checks where they are off (release).
pub fn read_owned(
    name: &str,
    bytes: Vec<u8>,
    opts: &ReadOptions,
) -> Result<Vec<Curve>, FormatError> {
    let decoded =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decode(name, bytes, opts)));
    decoded.unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        Err(FormatError::malformed(
            name,
            format!(
                "the HDF5 decoder failed on this file ({what}); \
                 it is damaged or not an afmformats export"
            ),
        ))
    })
}

/// The reading behind [`read_owned`].
fn decode(name: &str, bytes: Vec<u8>, opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    let bad = |reason: String| FormatError::malformed(name, reason);
    if !detect(&bytes) {
        return Err(bad("no HDF5 signature; not an HDF5 file".into()));
    }
    let file_len = bytes.len() as u64;
    let file =
        Hdf5File::from_vec(bytes).map_err(|e| bad(format!("not a readable HDF5 file ({e})")))?;
    let root = file
        .root_group()
        .map_err(|e| bad(format!("HDF5 root group: {e}")))?;
    let root_attrs = attributes(
        &root
            .attributes()
            .map_err(|e| bad(format!("HDF5 root attributes: {e}")))?,
    );
    let (groups, _) = root
        .members()
        .map_err(|e| bad(format!("HDF5 root group members: {e}")))?;
    match root_attrs.get("software").and_then(Value::as_str) {
        Some("afmformats") => {}
        other => {
            let names: Vec<&str> = groups.iter().map(|g| g.name()).collect();
            let what = if names.contains(&"analysis") && names.contains(&"data") {
                " (a nanite rating container, not a curve file)".to_string()
            } else {
                String::new()
            };
            return Err(bad(format!(
                "HDF5 file not written by afmformats{what}: root attribute software = {other:?}; \
                 only afmformats' HDF5 export is read"
            )));
        }
    }
    let mut numbered = Vec::with_capacity(groups.len());
    for g in groups {
        let Ok(no) = g.name().parse::<usize>() else {
            return Err(bad(format!(
                "group {:?} is not a curve number (afmformats names them 0, 1, …)",
                g.name()
            )));
        };
        numbered.push((no, g));
    }
    numbered.sort_by_key(|(no, _)| *no);
    if numbered.is_empty() {
        return Err(bad("no curve groups (0, 1, …) in the file".into()));
    }
    let mut curves = Vec::with_capacity(numbered.len());
    for (no, g) in numbered {
        let at = |reason: String| bad(format!("curve {no}: {reason}"));
        let attrs = attributes(&g.attributes().map_err(|e| at(format!("attributes: {e}")))?);
        let mode = attrs
            .get("imaging mode")
            .and_then(Value::as_str)
            .ok_or_else(|| at("no \"imaging mode\" attribute".into()))?;
        let kinds = segment_kinds(mode).map_err(at)?;
        let datasets = g.datasets().map_err(|e| at(format!("datasets: {e}")))?;
        let find = |col: &str| datasets.iter().find(|d| d.name() == col);
        // Sizes are checked before anything is read: a dataset's shape is
        // only a claim (HDF5 leaves unwritten chunks to a fill value), and
        // a damaged header claimed 268 million samples in a 100 KB file
        // (fuzzing). Every column must have the force column's length,
        // which must fit the file (float64 measurements do not compress
        // below ~1/2 with gzip; the bound allows 1/16).
        let force_set = find("force").ok_or_else(|| at("no \"force\" dataset".into()))?;
        let n = force_set
            .num_elements()
            .map_err(|e| at(format!("dataset \"force\": {e}")))?;
        let most = (16 * file_len).max(1 << 16);
        if n > most {
            return Err(at(format!(
                "dataset \"force\" claims {n} samples, more than a file of {file_len} bytes can hold"
            )));
        }
        let sized = |d: &Dataset, col: &str| -> Result<(), FormatError> {
            let len = d
                .num_elements()
                .map_err(|e| at(format!("dataset {col:?}: {e}")))?;
            if len == n {
                Ok(())
            } else {
                Err(at(format!(
                    "dataset {col:?} has {len} values, \"force\" has {n}"
                )))
            }
        };
        let segment_set = find("segment").ok_or_else(|| at("no \"segment\" dataset".into()))?;
        sized(segment_set, "segment")?;
        let segment = segment_column(segment_set).map_err(at)?;
        let mut columns: [Option<Vec<f64>>; 4] = Default::default();
        for (spec, slot) in COLUMNS.iter().zip(&mut columns) {
            if let Some(d) = find(spec.0) {
                sized(d, spec.0)?;
                *slot = Some(column(d, *spec).map_err(at)?);
            }
        }
        let [height_measured, height_piezo, time, tip_position] = columns;
        if height_measured.is_none() && height_piezo.is_none() && tip_position.is_none() {
            return Err(at(
                "no \"height (measured)\", \"height (piezo)\" or \"tip position\" dataset".into(),
            ));
        }
        let force = column(force_set, ("force", "N")).map_err(at)?;
        if let Some(row) = segment.iter().position(|&s| usize::from(s) >= kinds.len()) {
            return Err(at(format!(
                "sample {row}: segment {} is not one of 0..{} ({mode})",
                segment[row],
                kinds.len()
            )));
        }
        // Each column's samples to the segment their row names.
        let mut segments: Vec<Segment> = kinds.iter().map(|&k| Segment::new(k)).collect();
        let named: [(Option<Vec<f64>>, ColumnOf); 5] = [
            (Some(force), |s| &mut s.force),
            (height_measured, |s| &mut s.height_measured),
            (height_piezo, |s| &mut s.height_piezo),
            (time, |s| &mut s.time),
            (tip_position, |s| &mut s.tip_position),
        ];
        for (values, pick) in named {
            for (&s, &v) in segment.iter().zip(values.iter().flatten()) {
                pick(&mut segments[usize::from(s)]).push(v);
            }
        }
        if let Some(s) = segments.iter().find(|s| s.is_empty()) {
            return Err(at(format!("no sample in the {} segment", s.kind)));
        }
        let mut meta = metadata(&attrs, "hdf5");
        apply_calibration(&mut meta, &mut segments, opts);
        curves.push(Curve {
            source: name.to_string(),
            index: curve_index(&attrs).unwrap_or(no),
            segments,
            meta,
        });
    }
    Ok(curves)
}

/// Which column of a segment a dataset fills.
type ColumnOf = fn(&mut Segment) -> &mut Vec<f64>;

/// Numeric and text attributes as a JSON object (what the shared
/// afmformats metadata mapping reads); others are left out.
fn attributes(attrs: &[Attribute]) -> Map<String, Value> {
    let mut m = Map::new();
    for a in attrs {
        let v = match &a.datatype {
            Datatype::FloatingPoint { .. } => a
                .read_as_f64()
                .ok()
                .and_then(serde_json::Number::from_f64)
                .map(Value::Number),
            Datatype::FixedPoint { signed: true, .. } => {
                a.read_scalar::<i64>().ok().map(Value::from)
            }
            Datatype::FixedPoint { signed: false, .. } => {
                a.read_scalar::<u64>().ok().map(Value::from)
            }
            _ => a.read_string().ok().map(Value::String),
        };
        if let Some(v) = v {
            m.insert(a.name.clone(), v);
        }
    }
    m
}

/// Checks that dataset `col` is one-dimensional and, where it says its
/// unit, that the unit is `unit`.
fn unit_is(d: &Dataset, col: &str, unit: &str) -> Result<(), String> {
    if d.ndim() != 1 {
        return Err(format!(
            "dataset {col:?} has shape {:?}, expected one dimension",
            d.shape()
        ));
    }
    match d.attribute("unit") {
        Ok(a) => {
            let found = a.read_string().unwrap_or_default();
            if found == unit {
                Ok(())
            } else {
                Err(format!(
                    "dataset {col:?} has unit {found:?}, expected {unit:?}"
                ))
            }
        }
        Err(_) => Ok(()),
    }
}

/// The values of a float64 column dataset, checked for shape, type and
/// unit.
fn column(d: &Dataset, (col, unit): (&str, &str)) -> Result<Vec<f64>, String> {
    unit_is(d, col, unit)?;
    match d.dtype() {
        Datatype::FloatingPoint { size: 8, .. } => Ok(d
            .read_array::<f64>()
            .map_err(|e| format!("dataset {col:?}: {e}"))?
            .iter()
            .copied()
            .collect()),
        other => Err(format!("dataset {col:?} holds {other:?}, expected float64")),
    }
}

/// The `segment` column (uint8 segment numbers), checked like [`column`].
fn segment_column(d: &Dataset) -> Result<Vec<u8>, String> {
    match d.dtype() {
        Datatype::FixedPoint {
            size: 1,
            signed: false,
            ..
        } => {
            unit_is(d, "segment", "")?;
            Ok(d.read_array::<u8>()
                .map_err(|e| format!("dataset \"segment\": {e}"))?
                .iter()
                .copied()
                .collect())
        }
        other => Err(format!(
            "dataset \"segment\" holds {other:?}, expected uint8"
        )),
    }
}

#[cfg(test)]
mod tests;
