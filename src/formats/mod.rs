//! File readers: one module per instrument format, each ending in
//! [`Curve`]s in SI units.
//!
//! | module | suffixes | what |
//! |---|---|---|
//! | [`csv`] | `.csv`, `.tsv`, `.txt` | plain columns with a header row (`time_s`, `height_measured_m`, `force_N`, …) |
//! | [`jpk`] | `.jpk-force`, `.jpk-force-map`, `.jpk-qi-data`, `.jpk-qi-series` | JPK zip archives |
//! | [`afm_workshop`] | `.csv`, `.zip` | AFM Workshop single curves and zipped maps |
//! | [`ntmdt`] | `.txt` | NT-MDT Nova exports (need spring constant and sensitivity) |
//! | [`chiaro`] | `.txt`, `.zip` | Optics11 Chiaro and Piuma exports (indentation, DMA) |
//! | [`tab`] | `.tab` | afmformats' tab-separated export |
//! | [`igor`] | `.ibw` | Asylum Research Igor binary waves |
//! | [`nanoscope`] | `.spm`, `.pfc`, `.000`–`.999` | Bruker NanoScope force files (ramps, force volume, PeakForce capture, holds, scripts) |
//! | [`park`] | `.tiff`, `.tif` | Park Systems spectroscopy TIFF |
//!
//! Every reader implements [`Reader`] and is listed once in
//! [`registry::READERS`]: [`read_bytes`] and [`read_path_each`] pick the
//! reader by suffix and, where a suffix is shared (`.csv`, `.txt`, `.zip`),
//! by content; [`find_files`] walks directories for the suffixes the list
//! claims (`.tiff` files are read as Park spectroscopy, which checks
//! Park's tags). User calibration ([`ReadOptions`]) overrides what the file says.
//!
//! [`csv_export`] writes any curve back as the plain CSV of [`csv`]
//! (`afmfit export`), which reads it back bit for bit.

pub mod afm_workshop;
mod afmformats_export;
pub mod chiaro;
pub mod csv;
pub mod csv_export;
pub mod hdf5;
pub mod igor;
pub mod jpk;
pub mod nanoscope;
pub mod ntmdt;
pub mod park;
pub mod registry;
pub mod tab;
#[cfg(test)]
mod test_support;
mod walk;
mod zipped;

pub use registry::{CurveRead, Reader};
pub use walk::{find_files, find_files_where};

use crate::curve::Curve;
use std::path::Path;

/// Options every reader honours.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadOptions {
    /// Spring constant in N/m; overrides the file's value.
    pub spring_constant: Option<f64>,
    /// Deflection sensitivity in m/V; overrides the file's value.
    pub sensitivity: Option<f64>,
}

/// Why a file could not be read. Each variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The file could not be opened or read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error (in the message, not also as its source: a
        /// printed error chain would say it twice).
        error: std::io::Error,
    },
    /// No reader knows this suffix.
    #[error("{path}: unknown file format (suffix {suffix:?}); known: {}", registry::known_suffixes().join(" "))]
    UnknownFormat {
        /// The file.
        path: String,
        /// Its suffix.
        suffix: String,
    },
    /// The content does not follow the format.
    #[error("{path}: {reason}")]
    Malformed {
        /// The file.
        path: String,
        /// What was expected and what was found.
        reason: String,
    },
    /// A directory holds no file that a reader claims.
    #[error("no curve files found in {dir} (looked for {})", registry::known_suffixes().join(" "))]
    NoCurveFiles {
        /// The directory searched (recursively).
        dir: String,
    },
    /// Calibration the conversion needs is missing.
    #[error("{path}: missing {what}; give it with {flag}")]
    MissingMetadata {
        /// The file.
        path: String,
        /// The missing quantity, e.g. "spring constant".
        what: String,
        /// The command-line flag that supplies it.
        flag: String,
    },
}

impl FormatError {
    /// Shorthand for [`FormatError::Malformed`].
    pub fn malformed(path: &str, reason: impl Into<String>) -> Self {
        FormatError::Malformed {
            path: path.to_string(),
            reason: reason.into(),
        }
    }
}

/// Reads every curve in `path`, choosing the reader by suffix and, where a
/// suffix is shared, by content (see [`registry`]). Fails on the first
/// curve that cannot be read; [`read_path_each`] hands each curve as its
/// own result instead.
///
/// ```no_run
/// use afmfit::formats::{read_path, ReadOptions};
/// let curves = read_path("curve.csv".as_ref(), &ReadOptions::default())?;
/// println!("{} curves", curves.len());
/// # Ok::<(), afmfit::formats::FormatError>(())
/// ```
///
/// # Errors
///
/// [`FormatError`] naming the file and the reason.
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    read_path_each(path, opts, |c| c)?.into_iter().collect()
}

/// Reads every curve in `path` like [`read_path`] and hands each to `f` as
/// its own result (a damaged curve of a map is an `Err` for that curve
/// alone), returning what `f` returns, in curve order: the `i`-th value
/// belongs to curve `i` of the file.
///
/// JPK archives and NanoScope maps are decoded in parallel and `f` runs
/// as each curve is decoded (see [`jpk::read_each`],
/// [`nanoscope::read_each`]), so only the curves in flight are held in
/// memory; other formats are read whole first and `f` then runs on the
/// curves in parallel (rayon).
///
/// ```no_run
/// use afmfit::formats::{read_path_each, ReadOptions};
/// let points = read_path_each("map.jpk-force-map".as_ref(), &ReadOptions::default(), |c| {
///     c.map(|c| c.segments.iter().map(|s| s.len()).sum::<usize>()).unwrap_or(0)
/// })?;
/// println!("{} curves, {} samples", points.len(), points.iter().sum::<usize>());
/// # Ok::<(), afmfit::formats::FormatError>(())
/// ```
///
/// # Errors
///
/// [`FormatError`] when the file as a whole cannot be read.
pub fn read_path_each<T, F>(path: &Path, opts: &ReadOptions, f: F) -> Result<Vec<T>, FormatError>
where
    T: Send,
    F: Fn(CurveRead) -> T + Sync + Send,
{
    read_path_each_mapped_from(path, opts, f, MMAP_MIN_BYTES)
}

/// [`read_path_each`] with JPK files of `mmap_min` bytes or more mapped.
fn read_path_each_mapped_from<T, F>(
    path: &Path,
    opts: &ReadOptions,
    f: F,
    mmap_min: u64,
) -> Result<Vec<T>, FormatError>
where
    T: Send,
    F: Fn(CurveRead) -> T + Sync + Send,
{
    use rayon::prelude::*;
    let name = path.display().to_string();
    let io = |error| FormatError::Io {
        path: name.clone(),
        error,
    };
    // Known suffix first: an unknown one is refused before any read.
    let claimants = registry::claimants(&name);
    if claimants.is_empty() {
        return Err(registry::unknown_format(&name));
    }
    let is_jpk = claimants.iter().any(|r| r.name() == "jpk");
    if is_jpk {
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if len >= mmap_min {
            // SAFETY: the map is read-only and private to this call; the
            // one hazard, another process truncating the file while it is
            // read, is the same as for any reader of a file being rewritten
            // (here it would end the process with SIGBUS). Instrument files
            // are not rewritten in place.
            let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
            return jpk::read_each(&name, &map, opts, f);
        }
    }
    let bytes = std::fs::read(path).map_err(io)?;
    let reader = registry::reader_for(&name, &bytes)?;
    match reader.name() {
        "jpk" => jpk::read_each(&name, &bytes, opts, f),
        "nanoscope" => nanoscope::read_each(&name, &bytes, opts, f),
        // The HDF5 decoder keeps the bytes: handed over, not copied.
        "hdf5" => Ok(hdf5::read_owned(&name, bytes, opts)?
            .into_par_iter()
            .map(|c| f(Ok(c)))
            .collect()),
        _ => Ok(reader
            .read_curves(&name, &bytes, opts)?
            .into_par_iter()
            .map(f)
            .collect()),
    }
}

/// JPK files from this size (bytes) on are memory-mapped rather than read
/// whole (a 1.6 GB map: the read was a serial second before any decoding).
const MMAP_MIN_BYTES: u64 = 64 << 20;

/// True when a reader claims the suffix of `path` (for directory scans).
pub fn is_known_suffix(path: &Path) -> bool {
    !registry::claimants(&path.to_string_lossy()).is_empty()
}

/// Reads every curve from the bytes of a file called `name` (the name
/// chooses the reader and labels the curves). Fails on the first curve
/// that cannot be read.
///
/// # Errors
///
/// [`FormatError`] naming the file and the reason.
pub fn read_bytes(name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
    registry::reader_for(name, bytes)?.read(name, bytes, opts)
}

#[cfg(test)]
mod mapped_tests {
    use super::*;

    #[test]
    fn mapped_and_read_jpk_files_give_the_same_curves() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/fmt-jpk-fd_spot3-0192.jpk-force");
        let opts = ReadOptions::default();
        let summary = |c: Curve| {
            let s: Vec<(usize, f64)> = c
                .segments
                .iter()
                .map(|s| (s.len(), s.force.iter().sum::<f64>()))
                .collect();
            s
        };
        let read =
            read_path_each_mapped_from(&path, &opts, |c| summary(c.unwrap()), u64::MAX).unwrap();
        let mapped = read_path_each_mapped_from(&path, &opts, |c| summary(c.unwrap()), 0).unwrap();
        assert!(!read.is_empty() && !read[0].is_empty());
        assert_eq!(read, mapped);
    }
}
