//! Reader for JPK Instruments force archives: `.jpk-force` (single curves,
//! including creep-compliance and stress-relaxation curves with pause
//! segments), `.jpk-force-map`, `.jpk-qi-data` and `.jpk-qi-series`.
//!
//! This module owns everything JPK-specific, from the bytes of the archive
//! to [`Curve`]s in SI units:
//!
//! - the ZIP container layout, derived from entry paths alone (archives may
//!   lack directory entries): the "single" hierarchy `segments/<s>/…` and the
//!   "indexed" hierarchy `index/<N>/segments/<s>/…`, with numeric (not
//!   lexical) ordering of `N` and `s` (`layout.rs`; entries are read by
//!   `archive.rs`);
//! - a Java `.properties` parser (`Props`), hand-written for speed: one
//!   pass over the bytes, no regular expressions, no per-line allocation;
//!   each file is parsed once and the top-level and shared headers are shared
//!   by every curve of the archive (`properties.rs`);
//! - the property merging of a (curve, segment): index header, segment
//!   header, `shared-data/header.properties` substitution for keys ending in
//!   `.*` (`channel.X.lcd-info.*=N`, `force-segment-header.force-segment-header-info.*=N`),
//!   top-level header last, NaN-valued keys dropped (`view.rs`);
//! - the big-endian channel decoding (`signedshort` … `signedlong`, and
//!   `float-data` channels, which are IEEE `f32` already in the base unit)
//!   and the conversion chain that walks `base-calibration-slot` from the
//!   target slot (`force`, `nominal`, `calibrated`) down to the base slot
//!   (`channels.rs`);
//! - the metadata (spring constant, sensitivity, speeds, rate, set point,
//!   position, grid index, instrument, software, date), gathered while the
//!   segments (`segments.rs`) and curves (`curves.rs`) are read, the grid
//!   index from the map's grid (`grid.rs`).
//!
//! User calibration from [`ReadOptions`] replaces the file's spring constant
//! (`vDeflection` slot `force`) and sensitivity (slot `distance`) inside the
//! conversion chain, so forces are recomputed with the user's values.

mod archive;
mod channels;
mod curves;
mod grid;
mod layout;
mod properties;
mod segments;
#[cfg(test)]
mod tests;
mod view;

use std::io::Cursor;

use rayon::prelude::*;
use zip::ZipArchive;

use super::{FormatError, ReadOptions};
use crate::curve::Curve;
use archive::Archive;
use curves::FileCtx;
use grid::Grid;
use layout::{CurveNode, Layout};
use properties::Props;

/// Archives with at least this many curves are decoded in parallel.
const PARALLEL_MIN_CURVES: usize = 8;

/// Reads every curve of a JPK archive (.jpk-force, .jpk-force-map, .jpk-qi-data, .jpk-qi-series).
///
/// `name` labels the curves ([`Curve::source`]) and the errors, and its
/// suffix sets [`Metadata::format`]. Each curve has one [`Segment`] per
/// archive segment in acquisition order, with `time` (s, from curve start),
/// `height_measured` (m), `height_piezo` (m) and `force` (N); other columns
/// are empty. Curves are numbered 0.. in the numeric order of `index/<N>/`.
///
/// # Errors
///
/// [`FormatError::Malformed`] for a truncated or corrupted archive, missing
/// segments or channels, unsupported encodings and inconsistent lengths;
/// [`FormatError::MissingMetadata`] when the spring constant or the
/// sensitivity is neither in the file nor in `opts`.
///
/// [`Metadata::format`]: crate::curve::Metadata::format
/// [`Segment`]: crate::curve::Segment
pub fn read(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    read_each(name, bytes, opts, |c| c)?.into_iter().collect()
}

/// Reads every curve of a JPK archive like [`read`] and hands each to `f`
/// as soon as it is decoded, as its own result (a damaged curve of a map
/// is an `Err` for that curve alone), returning what `f` returns, in curve
/// order.
///
/// Archives of eight curves or more are decoded in parallel (rayon, one
/// zip reader per worker) and `f` runs on the worker that decoded the
/// curve, so a force map is decoded and, say, fitted in one pass, holding
/// only the curves in flight rather than the whole map (a 256 × 256 map of
/// 1,000-point segments is about 4 GB of samples).
///
/// # Errors
///
/// [`FormatError::Malformed`] when the archive as a whole cannot be read
/// (not a zip, no curve, unreadable shared headers); errors of single
/// curves go to `f`.
pub fn read_each<T, F>(
    name: &str,
    bytes: &[u8],
    opts: &ReadOptions,
    f: F,
) -> Result<Vec<T>, FormatError>
where
    T: Send,
    F: Fn(Result<Curve, FormatError>) -> T + Sync,
{
    let zip = ZipArchive::new(Cursor::new(bytes)).map_err(|e| {
        FormatError::malformed(
            name,
            format!("the file looks truncated, or is not a JPK archive (its zip directory cannot be read: {e})"),
        )
    })?;
    let layout = Layout::scan(&zip, name)?;
    let mut arc = Archive {
        zip,
        name,
        scratch: Vec::new(),
    };

    let top = match layout.top {
        Some(i) => arc.props(i, "header.properties")?,
        None => Props::default(),
    };
    let shared = match layout.shared {
        Some(i) => Some(arc.props(i, "shared-data/header.properties")?),
        None => None,
    };
    let format = format_name(name, top.get("type"));
    let grid = Grid::from_top(&top);
    let file = FileCtx {
        opts,
        top: &top,
        shared: shared.as_ref(),
        grid: grid.as_ref(),
        indexed: layout.indexed,
    };
    let finish = |index: usize, result: Result<Curve, FormatError>| {
        f(result.map(|mut curve| {
            curve.source = name.to_string();
            curve.index = index;
            curve.meta.format = Some(format.clone());
            curve
        }))
    };

    let jobs: Vec<(u64, &CurveNode)> = layout.curves.iter().map(|(n, c)| (*n, c)).collect();
    if jobs.is_empty() {
        return Err(FormatError::malformed(
            name,
            "the archive holds no force curve",
        ));
    }
    let results: Vec<T> = if jobs.len() >= PARALLEL_MIN_CURVES {
        // Maps: curves are independent; each worker has its own reader.
        let zip = &arc.zip;
        jobs.par_iter()
            .enumerate()
            .map_init(
                || Archive {
                    zip: zip.clone(),
                    name,
                    scratch: Vec::new(),
                },
                |arc, (index, &(number, node))| finish(index, file.curve(arc, number, node)),
            )
            .collect()
    } else {
        jobs.iter()
            .enumerate()
            .map(|(index, &(number, node))| finish(index, file.curve(&mut arc, number, node)))
            .collect()
    };
    Ok(results)
}

/// The `format` metadata: from the suffix of `name`, else from `type`.
fn format_name(name: &str, kind: Option<&str>) -> String {
    let lower = name.to_ascii_lowercase();
    for suffix in ["jpk-force-map", "jpk-qi-data", "jpk-qi-series", "jpk-force"] {
        if lower.ends_with(&format!(".{suffix}")) {
            return suffix.to_string();
        }
    }
    match kind.map(str::trim) {
        Some("force-scan-map") => "jpk-force-map",
        Some("quantitative-imaging-map") => "jpk-qi-data",
        Some("quantitative-imaging-series") => "jpk-qi-series",
        _ => "jpk-force",
    }
    .to_string()
}
