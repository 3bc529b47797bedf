//! Every reader behind one trait, in one list. The list is the only place
//! that says which suffixes afmfit reads and which reader a file goes to:
//! the directory walk, `read_bytes` and the error messages all ask it.

use super::{afm_workshop, chiaro, csv, hdf5, igor, jpk, nanoscope, ntmdt, park, tab};
use super::{FormatError, ReadOptions};
use crate::curve::Curve;

/// One curve of a file, or why that curve alone could not be read (the
/// rest of the file may still be fine, e.g. one damaged curve of a map).
pub type CurveRead = Result<Curve, FormatError>;

/// A file format afmfit reads.
///
/// A reader claims file names by suffix ([`Reader::suffixes`]); where
/// several claim a suffix (`.csv`, `.txt`, `.zip`) the first in
/// [`READERS`] whose [`Reader::detect`] accepts the bytes reads the file.
pub trait Reader: Sync {
    /// Short name, e.g. `"jpk"`.
    fn name(&self) -> &'static str;
    /// What the reader reads, for messages and `--help`, e.g.
    /// `"JPK archives"`.
    fn describe(&self) -> &'static str;
    /// Lower-case file-name suffixes it claims, with the dot.
    fn suffixes(&self) -> &'static [&'static str];
    /// True when `lower_name` (a lower-case file name) has a suffix this
    /// reader claims.
    fn claims(&self, lower_name: &str) -> bool {
        self.suffixes().iter().any(|s| lower_name.ends_with(s))
    }
    /// True when the bytes look like this format (only asked when several
    /// readers claim a file's suffix).
    fn detect(&self, bytes: &[u8]) -> bool;
    /// Reads every curve; an error means the whole file is unreadable.
    ///
    /// # Errors
    ///
    /// [`FormatError`] naming the file and the reason.
    fn read(&self, name: &str, bytes: &[u8], opts: &ReadOptions)
        -> Result<Vec<Curve>, FormatError>;
    /// Reads every curve, each as its own result: a reader of multi-curve
    /// files (maps) overrides this so that a damaged curve costs only
    /// itself. The outer error is for a file that cannot be read at all.
    ///
    /// # Errors
    ///
    /// As [`Reader::read`].
    fn read_curves(
        &self,
        name: &str,
        bytes: &[u8],
        opts: &ReadOptions,
    ) -> Result<Vec<CurveRead>, FormatError> {
        Ok(self.read(name, bytes, opts)?.into_iter().map(Ok).collect())
    }
}

macro_rules! reader {
    ($ty:ident, $module:ident, $name:literal, $describe:literal, [$($suffix:literal),+], detect: $detect:expr) => {
        struct $ty;
        impl Reader for $ty {
            fn name(&self) -> &'static str {
                $name
            }
            fn describe(&self) -> &'static str {
                $describe
            }
            fn suffixes(&self) -> &'static [&'static str] {
                &[$($suffix),+]
            }
            fn detect(&self, bytes: &[u8]) -> bool {
                let detect: fn(&[u8]) -> bool = $detect;
                detect(bytes)
            }
            fn read(&self, name: &str, bytes: &[u8], opts: &ReadOptions) -> Result<Vec<Curve>, FormatError> {
                $module::read(name, bytes, opts)
            }
        }
    };
}

struct Jpk;
impl Reader for Jpk {
    fn name(&self) -> &'static str {
        "jpk"
    }
    fn describe(&self) -> &'static str {
        "JPK force archives (single curves, force maps, QI)"
    }
    fn suffixes(&self) -> &'static [&'static str] {
        &[
            ".jpk-force",
            ".jpk-force-map",
            ".jpk-qi-data",
            ".jpk-qi-series",
        ]
    }
    fn detect(&self, bytes: &[u8]) -> bool {
        bytes.starts_with(b"PK")
    }
    fn read(
        &self,
        name: &str,
        bytes: &[u8],
        opts: &ReadOptions,
    ) -> Result<Vec<Curve>, FormatError> {
        jpk::read(name, bytes, opts)
    }
    fn read_curves(
        &self,
        name: &str,
        bytes: &[u8],
        opts: &ReadOptions,
    ) -> Result<Vec<CurveRead>, FormatError> {
        jpk::read_each(name, bytes, opts, |c| c)
    }
}

reader!(Tab, tab, "tab", "afmformats tab-separated exports", [".tab"], detect: tab::detect);
reader!(Igor, igor, "igor", "Asylum Research Igor binary waves", [".ibw"], detect: igor::detect);
reader!(Hdf5, hdf5, "hdf5", "afmformats HDF5 exports", [".h5", ".hdf5"], detect: hdf5::detect);
reader!(AfmWorkshop, afm_workshop, "afm_workshop", "AFM Workshop curves and zipped maps", [".csv", ".zip"], detect: afm_workshop::detect);
reader!(Chiaro, chiaro, "chiaro", "Optics11 Chiaro exports", [".txt", ".zip"], detect: chiaro::detect);
// NT-MDT's check (rows of three numbers, no header) is the broadest of the
// content checks: after Chiaro, before the generic CSV reader.
reader!(Ntmdt, ntmdt, "ntmdt", "NT-MDT Nova exports", [".txt"], detect: ntmdt::detect);
// Any TIFF goes to the Park reader, which checks Park's private tags and
// says what it found otherwise.
reader!(Park, park, "park", "Park Systems spectroscopy TIFF", [".tiff", ".tif"], detect: park::detect);

/// Bruker NanoScope: `.spm`, `.pfc` and the numbered `.000`–`.999`.
struct Nanoscope;
impl Reader for Nanoscope {
    fn name(&self) -> &'static str {
        "nanoscope"
    }
    fn describe(&self) -> &'static str {
        "Bruker NanoScope force files (ramps, force volume, PeakForce capture, holds, scripts)"
    }
    fn suffixes(&self) -> &'static [&'static str] {
        &[".spm", ".pfc", ".000–.999"]
    }
    fn claims(&self, lower_name: &str) -> bool {
        nanoscope::has_suffix(lower_name)
    }
    fn detect(&self, bytes: &[u8]) -> bool {
        nanoscope::detect(bytes)
    }
    fn read(
        &self,
        name: &str,
        bytes: &[u8],
        opts: &ReadOptions,
    ) -> Result<Vec<Curve>, FormatError> {
        nanoscope::read(name, bytes, opts)
    }
}

// The generic reader accepts whatever the others did not: last.
reader!(Csv, csv, "csv", "plain CSV/TSV columns with a header row", [".csv", ".tsv", ".txt"], detect: |_| true);

/// Every reader, in the order content detection tries them.
pub static READERS: &[&dyn Reader] = &[
    &Jpk,
    &Tab,
    &Igor,
    &Hdf5,
    &AfmWorkshop,
    &Chiaro,
    &Ntmdt,
    &Nanoscope,
    &Park,
    &Csv,
];

/// Readers that claim the file name `name`, in detection order.
pub fn claimants(name: &str) -> Vec<&'static dyn Reader> {
    let lower = name.to_ascii_lowercase();
    READERS
        .iter()
        .copied()
        .filter(|r| r.claims(&lower))
        .collect()
}

/// The reader for a file named `name` holding `bytes`: the only one that
/// claims its suffix, or the first claimant whose content check passes.
///
/// # Errors
///
/// [`FormatError::UnknownFormat`] when no reader claims the suffix;
/// [`FormatError::Malformed`] when several do and none recognises the
/// content.
pub fn reader_for(name: &str, bytes: &[u8]) -> Result<&'static dyn Reader, FormatError> {
    let candidates = claimants(name);
    match candidates.as_slice() {
        [] => Err(unknown_format(name)),
        [only] => Ok(*only),
        several => several
            .iter()
            .copied()
            .find(|r| r.detect(bytes))
            .ok_or_else(|| {
                let names: Vec<&str> = several.iter().map(|r| r.describe()).collect();
                FormatError::malformed(
                    name,
                    format!(
                        "content of unknown kind (expected one of: {})",
                        names.join("; ")
                    ),
                )
            }),
    }
}

/// The error for a file whose suffix no reader claims.
pub(crate) fn unknown_format(name: &str) -> FormatError {
    FormatError::UnknownFormat {
        path: name.to_string(),
        suffix: std::path::Path::new(name)
            .extension()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    }
}

/// Every suffix some reader claims, sorted, without repeats.
pub fn known_suffixes() -> Vec<&'static str> {
    let mut all: Vec<&'static str> = READERS
        .iter()
        .flat_map(|r| r.suffixes().iter().copied())
        .collect();
    all.sort_unstable();
    all.dedup();
    all
}
