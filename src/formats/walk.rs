//! Finding the files to read: paths as given, directories searched
//! recursively for the suffixes a reader claims ([`super::registry`]).

use super::FormatError;
use std::path::{Path, PathBuf};

/// The files under `paths`: a file is kept as given (reading it later
/// says what is wrong with it, e.g. that it does not exist); a directory
/// is searched recursively, in sorted order, for files a reader claims.
///
/// ```
/// let tmp = tempfile::tempdir().unwrap(); // removed when dropped
/// let dir = tmp.path().to_path_buf();
/// std::fs::write(dir.join("a.csv"), "force_N\n").unwrap();
/// std::fs::write(dir.join("notes.md"), "not a curve").unwrap();
/// let files = afmfit::formats::find_files(&[dir.clone()]).unwrap();
/// assert_eq!(files, vec![dir.join("a.csv")]);
/// ```
///
/// # Errors
///
/// [`FormatError::Io`] for a directory that cannot be listed;
/// [`FormatError::NoCurveFiles`] for a directory that holds no file a
/// reader claims.
pub fn find_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, FormatError> {
    find_files_where(paths, super::is_known_suffix)
}

/// As [`find_files`], keeping in directories the files for which `keep`
/// is true (e.g. instrument files and MCAP logs, for `afmfit-replay`).
///
/// ```
/// let tmp = tempfile::tempdir().unwrap(); // removed when dropped
/// let dir = tmp.path().to_path_buf();
/// std::fs::write(dir.join("a.csv"), "force_N\n").unwrap();
/// std::fs::write(dir.join("b.mcap"), "").unwrap();
/// let files = afmfit::formats::find_files_where(&[dir.clone()], |p| {
///     afmfit::formats::is_known_suffix(p) || p.extension().is_some_and(|e| e == "mcap")
/// })
/// .unwrap();
/// assert_eq!(files, vec![dir.join("a.csv"), dir.join("b.mcap")]);
/// ```
///
/// # Errors
///
/// As [`find_files`].
pub fn find_files_where(
    paths: &[PathBuf],
    keep: impl Fn(&Path) -> bool,
) -> Result<Vec<PathBuf>, FormatError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let before = out.len();
            walk(p, &keep, &mut out)?;
            if out.len() == before {
                return Err(FormatError::NoCurveFiles {
                    dir: p.display().to_string(),
                });
            }
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn walk(
    dir: &Path,
    keep: &impl Fn(&Path) -> bool,
    out: &mut Vec<PathBuf>,
) -> Result<(), FormatError> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|error| FormatError::Io {
            path: dir.display().to_string(),
            error,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, keep, out)?;
        } else if keep(&p) {
            out.push(p);
        }
    }
    Ok(())
}
