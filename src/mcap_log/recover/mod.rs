//! Crash recovery: owns turning MCAP files that were never finished (the
//! writer was killed, the machine lost power) into finished files.
//!
//! An unfinished file has no summary section, footer or end magic, and its
//! last chunk may be torn. [`recover_file`] reads it linearly up to the first
//! error and copies every schema, channel, message, metadata record and
//! attachment into a new, finished file (ids, times and payloads unchanged).
//! [`recover_dir`] does that for every unfinished `*.mcap` in a directory and
//! renames the originals to `*.mcap.unfinished`, so nothing is recovered
//! twice and no tool mistakes them for MCAP files.
//!
//! What is lost is what the writer had not flushed: the open chunk.

use std::collections::HashSet;
use std::ffi::OsString;
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::{Attachment, Compression, McapError, WriteOptions};

use super::reader::{is_finished, walk_records, Stop};
use super::LogError;

/// What [`recover_file`] / [`recover_dir`] did with one file.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub struct RecoveryReport {
    /// The unfinished file, as found.
    pub original: PathBuf,
    /// The finished file written; `None` if the original did not even hold
    /// an MCAP header (e.g. an empty file), so there was nothing to copy.
    pub recovered: Option<PathBuf>,
    /// Where [`recover_dir`] moved the original (`<name>.mcap.unfinished`);
    /// `None` from [`recover_file`], which leaves the original alone.
    pub renamed_to: Option<PathBuf>,
    /// Messages copied.
    pub messages: u64,
    /// Metadata records copied.
    pub metadata_records: u64,
    /// Why reading stopped before the data end record (for an unfinished
    /// file this is expected: the torn tail); `None` if the whole data
    /// section was read.
    pub stopped_because: Option<String>,
}

/// Recovers every unfinished `*.mcap` file of `dir` (see
/// [`super::reader::is_finished`]), oldest name first.
///
/// Each is copied to `<stem>.recovered.mcap` (or `<stem>.recovered-<n>.mcap`
/// if that exists) through a temporary name and a rename, then renamed to
/// `<name>.mcap.unfinished`. Finished files are not touched. Do not run it
/// on a directory a writer is writing into: its open file looks unfinished.
///
/// Originals are kept for [`KEEP_ORIGINALS`] beside their recovered copy
/// (in case a later reader recovers more of them), then removed by the
/// next run of this function; one whose copy is missing is never removed.
///
/// Fails on I/O errors (listing `dir`, writing a recovered file, renaming);
/// damaged input is never an error, only a [`RecoveryReport::stopped_because`].
pub fn recover_dir(dir: &Path) -> Result<Vec<RecoveryReport>, LogError> {
    remove_old_originals(dir, KEEP_ORIGINALS);
    let entries = fs::read_dir(dir).map_err(|e| LogError::io("cannot list", dir, e))?;
    let mut candidates = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| LogError::io("cannot list", dir, e))?;
        let path = entry.path();
        let is_file = entry
            .file_type()
            .map_err(|e| LogError::io("cannot stat", &path, e))?
            .is_file();
        if is_file && path.extension().is_some_and(|e| e == "mcap") {
            candidates.push(path);
        }
    }
    candidates.sort();

    let mut reports = Vec::new();
    for path in candidates {
        if is_finished(&path)? {
            continue;
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let out = free_path(dir, |n| match n {
            0 => format!("{stem}.recovered.mcap"),
            n => format!("{stem}.recovered-{n}.mcap"),
        });
        let mut report = recover_file(&path, &out)?;
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let renamed = free_path(dir, |n| match n {
            0 => format!("{name}.unfinished"),
            n => format!("{name}.unfinished-{n}"),
        });
        fs::rename(&path, &renamed).map_err(|e| LogError::io("cannot rename", &path, e))?;
        report.renamed_to = Some(renamed);
        tracing::warn!(
            file = %path.display(),
            recovered = ?report.recovered.as_ref().map(|p| p.display().to_string()),
            messages = report.messages,
            stopped_because = ?report.stopped_because,
            "recovered an unfinished MCAP log file"
        );
        reports.push(report);
    }
    Ok(reports)
}

/// How long [`recover_dir`] keeps an unfinished original beside its
/// recovered copy: 7 days.
pub const KEEP_ORIGINALS: std::time::Duration = std::time::Duration::from_secs(7 * 24 * 3600);

/// Removes `*.mcap.unfinished*` originals older than `keep` (by
/// modification time) whose recovered copy is beside them. Best effort:
/// errors leave the file.
fn remove_old_originals(dir: &Path, keep: std::time::Duration) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_original = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().contains(".mcap.unfinished"));
        let old = entry
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > keep);
        if is_original
            && old
            && recovered_copy_of(&path).is_some()
            && fs::remove_file(&path).is_ok()
        {
            tracing::info!(file = %path.display(), "removed an unfinished MCAP original kept past its recovery");
        }
    }
}

/// For an original that [`recover_dir`] renamed (`X.mcap.unfinished`,
/// `X.mcap.unfinished-N`), the recovered copy beside it
/// (`X.recovered.mcap` or `X.recovered-N.mcap`, whichever exists first);
/// `None` for any other path or when no copy is there.
///
/// ```
/// let tmp = tempfile::tempdir().unwrap(); // removed when dropped
/// let dir = tmp.path().to_path_buf();
/// std::fs::write(dir.join("run.recovered.mcap"), b"").unwrap();
/// let copy = afmfit::mcap_log::recover::recovered_copy_of(&dir.join("run.mcap.unfinished"));
/// assert_eq!(copy, Some(dir.join("run.recovered.mcap")));
/// ```
pub fn recovered_copy_of(path: &Path) -> Option<PathBuf> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    let (stem, _) = name.split_once(".mcap.unfinished")?;
    let dir = path.parent()?;
    std::iter::once(format!("{stem}.recovered.mcap"))
        .chain((1..100).map(|n| format!("{stem}.recovered-{n}.mcap")))
        .map(|n| dir.join(n))
        .find(|p| p.is_file())
}

/// Copies everything readable of the (finished or unfinished) MCAP file
/// `path` into a new finished file `out`, written as `<out>.tmp` and renamed
/// at the end. The header's profile and library are kept; chunks are
/// recompressed with zstd. `path` is not modified.
///
/// If `path` does not hold an MCAP header (empty, not MCAP, torn inside the
/// header), nothing is written and [`RecoveryReport::recovered`] is `None`.
///
/// Fails only on I/O errors reading `path` or writing `out`.
pub fn recover_file(path: &Path, out: &Path) -> Result<RecoveryReport, LogError> {
    let mut tmp_name = OsString::from(out.as_os_str());
    tmp_name.push(".tmp");
    let tmp = PathBuf::from(tmp_name);

    let mut copy = Copy {
        tmp: &tmp,
        writer: None,
        schemas: HashSet::new(),
        channels: HashSet::new(),
        messages: 0,
        metadata_records: 0,
    };
    let walked = walk_records(path, |rec| copy.record(rec));
    let walk = match walked {
        Ok(walk) => walk,
        Err(err) => {
            copy.abandon();
            return Err(err);
        }
    };
    let mut report = RecoveryReport {
        original: path.to_owned(),
        recovered: None,
        renamed_to: None,
        messages: copy.messages,
        metadata_records: copy.metadata_records,
        stopped_because: walk.stopped,
    };
    let Some(mut writer) = copy.writer.take() else {
        if report.stopped_because.is_none() {
            report.stopped_because = Some("no MCAP header".to_owned());
        }
        return Ok(report);
    };
    let finished = writer
        .finish()
        .map_err(|e| LogError::mcap("cannot finish", &tmp, e))
        .and_then(|_| {
            let file = writer
                .into_inner()
                .into_inner()
                .map_err(|e| LogError::io("cannot write", &tmp, e.into_error()))?;
            file.sync_all()
                .map_err(|e| LogError::io("cannot sync", &tmp, e))
        })
        .and_then(|()| fs::rename(&tmp, out).map_err(|e| LogError::io("cannot rename", &tmp, e)));
    if let Err(err) = finished {
        // Best effort: a stale temporary file would only be overwritten next time.
        let _ = fs::remove_file(&tmp);
        return Err(err);
    }
    report.recovered = Some(out.to_owned());
    Ok(report)
}

/// The copy in progress.
struct Copy<'a> {
    tmp: &'a Path,
    /// Created when the header record is read.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    schemas: HashSet<u16>,
    channels: HashSet<u16>,
    messages: u64,
    metadata_records: u64,
}

impl Copy<'_> {
    fn record(&mut self, rec: Record<'_>) -> Result<(), Stop> {
        if let Record::Header(h) = &rec {
            if self.writer.is_some() {
                return Err(Stop::Input("a second header record".to_owned()));
            }
            let file = File::create(self.tmp)
                .map_err(|e| Stop::Fail(LogError::io("cannot create", self.tmp, e)))?;
            let writer = WriteOptions::new()
                .compression(Some(Compression::Zstd))
                .profile(h.profile.clone())
                .library(h.library.clone())
                .compression_threads(0)
                .create(BufWriter::new(file))
                .map_err(|e| self.fail(e))?;
            self.writer = Some(writer);
            return Ok(());
        }
        let Some(w) = self.writer.as_mut() else {
            return Err(Stop::Input(format!(
                "a record (opcode {:#04x}) before the header",
                rec.opcode()
            )));
        };
        let result = match rec {
            Record::Schema { header, data } => {
                let r = w.add_schema_with_id(header.id, &header.name, &header.encoding, &data);
                self.schemas.insert(header.id);
                r.map(|_| ())
            }
            Record::Channel(c) => {
                if c.schema_id != 0 && !self.schemas.contains(&c.schema_id) {
                    return Err(Stop::Input(format!(
                        "channel {} refers to undefined schema {}",
                        c.id, c.schema_id
                    )));
                }
                let r = w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                );
                self.channels.insert(c.id);
                r.map(|_| ())
            }
            Record::Message { header, data } => {
                if !self.channels.contains(&header.channel_id) {
                    return Err(Stop::Input(format!(
                        "a message refers to undefined channel {}",
                        header.channel_id
                    )));
                }
                self.messages += 1;
                w.write_to_known_channel(&header, &data)
            }
            Record::Metadata(m) => {
                self.metadata_records += 1;
                w.write_metadata(&m)
            }
            Record::Attachment { header, data, .. } => w.attach(&Attachment {
                log_time: header.log_time,
                create_time: header.create_time,
                name: header.name,
                media_type: header.media_type,
                data,
            }),
            // Indexes, statistics, chunks' bookkeeping: rebuilt by the writer.
            _ => Ok(()),
        };
        result.map_err(|e| self.fail(e))
    }

    /// Output I/O errors fail the recovery; anything else the MCAP writer
    /// rejects (conflicting ids) means inconsistent input: stop there.
    fn fail(&self, err: McapError) -> Stop {
        match err {
            McapError::Io(_) => Stop::Fail(LogError::mcap("cannot write", self.tmp, err)),
            other => Stop::Input(format!("inconsistent input: {other}")),
        }
    }

    /// Drops the partial output after a failure.
    fn abandon(&mut self) {
        if let Some(w) = self.writer.take() {
            drop(w.into_inner());
            let _ = fs::remove_file(self.tmp);
        }
    }
}

/// The first `dir/name(n)` for n = 0, 1, ... that does not exist.
fn free_path(dir: &Path, name: impl Fn(u32) -> String) -> PathBuf {
    let mut n = 0;
    loop {
        let p = dir.join(name(n));
        if !p.exists() {
            return p;
        }
        n += 1;
    }
}

#[cfg(test)]
mod tests;
