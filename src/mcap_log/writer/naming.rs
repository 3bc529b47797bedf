//! Log file names: `<prefix>-<YYYYMMDDTHHMMSSZ>-<nnnn>.mcap`, never reused.

use std::fs::{File, OpenOptions};
use std::io;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use super::super::LogError;
use super::time_format::utc_stamp;

/// Creates `<dir>/<prefix>-<stamp>-<nnnn>.mcap` with a fresh `nnnn`, never
/// replacing an existing file (nor reusing a name whose recovered or
/// unfinished variant exists).
pub(super) fn create_unique_file(
    dir: &Path,
    prefix: &str,
    next_index: &mut u64,
    now: SystemTime,
) -> Result<(PathBuf, File), LogError> {
    let stamp = utc_stamp(now);
    loop {
        let index = *next_index;
        *next_index += 1;
        let stem = format!("{prefix}-{stamp}-{index:04}");
        let path = dir.join(format!("{stem}.mcap"));
        let taken = dir.join(format!("{stem}.recovered.mcap")).exists()
            || dir.join(format!("{stem}.mcap.unfinished")).exists();
        if taken {
            continue;
        }
        match OpenOptions::new().write(true).create_new(true).open(&path) {
            Ok(file) => return Ok((path, file)),
            Err(err) if err.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(err) => return Err(LogError::io("cannot create log file", path, err)),
        }
    }
}
