//! Reading log files back: owns the linear record walk that both the reader
//! and [`super::recover`] use, and the message list and summary that
//! `afmfit log` and the tests need.
//!
//! Everything here reads the data section linearly, in file order, with
//! `mcap::sans_io::LinearReader`: it does not need the summary section, so
//! it works on finished files and on files a crash left unfinished. Reading
//! stops at the data end record, or at the first error (a torn tail), which
//! is reported as text rather than as an `Err`: an unfinished file is an
//! expected input.

use std::collections::hash_map::Entry;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::MAGIC;

use super::LogError;

/// One message read back from a log file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoggedMessage {
    /// MCAP topic, e.g. `"/afm/inst1/segment"`.
    pub topic: String,
    /// Message encoding, e.g. `"json"` or `"cbor"`.
    pub message_encoding: String,
    /// Name of the channel's schema; `None` for schemaless channels.
    pub schema_name: Option<String>,
    /// Log time, ns since the Unix epoch.
    pub log_time_ns: u64,
    /// Publish time, ns since the Unix epoch.
    pub publish_time_ns: u64,
    /// Sequence number as written.
    pub sequence: u32,
    /// The payload, byte for byte.
    pub data: Vec<u8>,
}

/// One item of a log file, for [`for_each_item`].
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum LoggedItem {
    /// A message.
    Message(LoggedMessage),
    /// A metadata record.
    Metadata {
        /// Record name.
        name: String,
        /// Key-value pairs.
        entries: BTreeMap<String, String>,
    },
}

/// Per-channel numbers of a [`LogSummary`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSummary {
    /// MCAP topic.
    pub topic: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Schema name; `None` for schemaless channels.
    pub schema_name: Option<String>,
    /// Messages on this channel.
    pub count: u64,
    /// Smallest log time, ns since the Unix epoch; `None` without messages.
    pub first_log_time_ns: Option<u64>,
    /// Largest log time, ns since the Unix epoch; `None` without messages.
    pub last_log_time_ns: Option<u64>,
}

/// What a log file holds, from [`summarize`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogSummary {
    /// The file.
    pub path: PathBuf,
    /// Whether the file is finished (footer and end magic present).
    pub finished: bool,
    /// Channels in the order their records appear in the file.
    pub channels: Vec<ChannelSummary>,
    /// Metadata records (name, entries), in file order.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Messages in the file (all channels).
    pub message_count: u64,
    /// Why reading stopped before the data end record, for unfinished or
    /// damaged files; `None` when the whole data section was read.
    pub stopped_early: Option<String>,
}

/// Metadata records as (name, entries), in file order.
pub type MetadataList = Vec<(String, BTreeMap<String, String>)>;

/// Reads every message and metadata record of `path`, in file order.
///
/// Works on finished and unfinished files. The third value says why reading
/// stopped early (`None` when the data end record was reached); what was
/// read before is returned. Holds the whole file's messages in memory; use
/// [`for_each_item`] for large files.
///
/// Fails if the file cannot be opened or read, or does not start with the
/// MCAP magic.
pub fn read_messages(
    path: &Path,
) -> Result<(Vec<LoggedMessage>, MetadataList, Option<String>), LogError> {
    let mut messages = Vec::new();
    let mut metadata = Vec::new();
    let stopped = for_each_item(path, |item| match item {
        LoggedItem::Message(m) => messages.push(m),
        LoggedItem::Metadata { name, entries } => metadata.push((name, entries)),
    })?;
    Ok((messages, metadata, stopped))
}

/// Calls `f` with every message and metadata record of `path`, in file
/// order, holding one record at a time. Returns why reading stopped early,
/// as [`read_messages`] does.
pub fn for_each_item(
    path: &Path,
    mut f: impl FnMut(LoggedItem),
) -> Result<Option<String>, LogError> {
    check_magic(path)?;
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, ChannelInfo> = HashMap::new();
    let walk = walk_records(path, |rec| {
        match rec {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let info = channel_info(&schemas, c)?;
                channels.insert(info.0, info.1);
            }
            Record::Message { header, data } => {
                let Some(ch) = channels.get(&header.channel_id) else {
                    return Err(unknown_channel(header.channel_id));
                };
                f(LoggedItem::Message(LoggedMessage {
                    topic: ch.topic.clone(),
                    message_encoding: ch.message_encoding.clone(),
                    schema_name: ch.schema_name.clone(),
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    sequence: header.sequence,
                    data: data.into_owned(),
                }));
            }
            Record::Metadata(m) => f(LoggedItem::Metadata {
                name: m.name,
                entries: m.metadata,
            }),
            _ => {}
        }
        Ok(())
    })?;
    Ok(walk.stopped)
}

/// Counts messages per channel, their log time range and the metadata of
/// `path` (finished or not), reading it linearly once.
///
/// Fails like [`read_messages`].
pub fn summarize(path: &Path) -> Result<LogSummary, LogError> {
    check_magic(path)?;
    let finished = is_finished(path)?;
    let mut schemas: HashMap<u16, String> = HashMap::new();
    // Channel id -> index into `out`.
    let mut index: HashMap<u16, usize> = HashMap::new();
    let mut out: Vec<ChannelSummary> = Vec::new();
    let mut metadata = Vec::new();
    let mut message_count = 0u64;
    let walk = walk_records(path, |rec| {
        match rec {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let (id, info) = channel_info(&schemas, c)?;
                if let Entry::Vacant(slot) = index.entry(id) {
                    slot.insert(out.len());
                    out.push(ChannelSummary {
                        topic: info.topic,
                        message_encoding: info.message_encoding,
                        schema_name: info.schema_name,
                        count: 0,
                        first_log_time_ns: None,
                        last_log_time_ns: None,
                    });
                }
            }
            Record::Message { header, .. } => {
                let Some(&k) = index.get(&header.channel_id) else {
                    return Err(unknown_channel(header.channel_id));
                };
                let ch = &mut out[k];
                let t = header.log_time;
                ch.count += 1;
                ch.first_log_time_ns = Some(ch.first_log_time_ns.map_or(t, |a| a.min(t)));
                ch.last_log_time_ns = Some(ch.last_log_time_ns.map_or(t, |a| a.max(t)));
                message_count += 1;
            }
            Record::Metadata(m) => metadata.push((m.name, m.metadata)),
            _ => {}
        }
        Ok(())
    })?;
    Ok(LogSummary {
        path: path.to_owned(),
        finished,
        channels: out,
        metadata,
        message_count,
        stopped_early: walk.stopped,
    })
}

/// Whether `path` is a finished MCAP file: it starts with the magic and
/// ends with a footer record followed by the magic.
///
/// Fails only if the file cannot be opened or read.
pub fn is_finished(path: &Path) -> Result<bool, LogError> {
    // Footer record: opcode, u64 length = 20, summary_start, summary_offset_start, crc.
    const FOOTER_LEN: u64 = 1 + 8 + 20;
    let io_err = |e| LogError::io("cannot read", path, e);
    let mut file = File::open(path).map_err(io_err)?;
    let len = file.metadata().map_err(io_err)?.len();
    let magic = MAGIC.len() as u64;
    if len < 2 * magic + FOOTER_LEN {
        return Ok(false);
    }
    let mut start = [0u8; 8];
    file.read_exact(&mut start).map_err(io_err)?;
    let mut tail = [0u8; (FOOTER_LEN + 8) as usize];
    file.seek(SeekFrom::Start(len - FOOTER_LEN - magic))
        .map_err(io_err)?;
    file.read_exact(&mut tail).map_err(io_err)?;
    let footer_len = u64::from_le_bytes([
        tail[1], tail[2], tail[3], tail[4], tail[5], tail[6], tail[7], tail[8],
    ]);
    Ok(start == MAGIC
        && tail[0] == op::FOOTER
        && footer_len == 20
        && &tail[FOOTER_LEN as usize..] == MAGIC)
}

/// Fails with [`LogError::NotMcap`] unless `path` starts with the MCAP magic.
fn check_magic(path: &Path) -> Result<(), LogError> {
    let io_err = |e| LogError::io("cannot read", path, e);
    let mut file = File::open(path).map_err(io_err)?;
    let file_len = file.metadata().map_err(io_err)?.len();
    let mut start = [0u8; 8];
    match file.read_exact(&mut start) {
        Ok(()) if start == MAGIC => Ok(()),
        Ok(()) => Err(LogError::NotMcap {
            path: path.to_owned(),
            file_len,
        }),
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => Err(LogError::NotMcap {
            path: path.to_owned(),
            file_len,
        }),
        Err(e) => Err(io_err(e)),
    }
}

/// Topic, encoding and schema name of a channel.
struct ChannelInfo {
    topic: String,
    message_encoding: String,
    schema_name: Option<String>,
}

fn channel_info(
    schemas: &HashMap<u16, String>,
    c: mcap::records::Channel,
) -> Result<(u16, ChannelInfo), Stop> {
    let schema_name = match c.schema_id {
        0 => None,
        id => match schemas.get(&id) {
            Some(name) => Some(name.clone()),
            None => {
                return Err(Stop::Input(format!(
                    "channel {} ({:?}) refers to schema {id}, which was not defined before it",
                    c.id, c.topic
                )))
            }
        },
    };
    Ok((
        c.id,
        ChannelInfo {
            topic: c.topic,
            message_encoding: c.message_encoding,
            schema_name,
        },
    ))
}

fn unknown_channel(id: u16) -> Stop {
    Stop::Input(format!(
        "a message refers to channel {id}, which was not defined before it"
    ))
}

/// Why a record callback of [`walk_records`] ends the walk.
pub(crate) enum Stop {
    /// The input is inconsistent from here on: stop quietly with this reason.
    Input(String),
    /// A real failure (e.g. writing the recovered file): return it.
    Fail(LogError),
}

/// How a [`walk_records`] ended.
pub(crate) struct Walk {
    /// `None` if the data end record was reached, else why the walk stopped.
    pub(crate) stopped: Option<String>,
}

/// Walks the data section of `path` record by record, in file order,
/// descending into chunks, until the data end record or the first error.
///
/// Read errors of the OS are returned as `Err`; malformed or truncated data
/// and [`Stop::Input`] from `f` end the walk with a reason.
pub(crate) fn walk_records(
    path: &Path,
    mut f: impl FnMut(Record<'_>) -> Result<(), Stop>,
) -> Result<Walk, LogError> {
    let io_err = |e| LogError::io("cannot read", path, e);
    let mut file = File::open(path).map_err(io_err)?;
    let file_len = file.metadata().map_err(io_err)?.len();
    // No record can be longer than the file, except a record decompressed
    // from a chunk; allow those 256 MiB. This bounds what a corrupt length
    // field can make the reader allocate.
    let limit = usize::try_from(file_len.max(256 * 1024 * 1024)).unwrap_or(usize::MAX);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_record_length_limit(limit),
    );
    let mut offset = 0u64;
    loop {
        let Some(event) = reader.next_event() else {
            return Ok(Walk {
                stopped: Some(format!(
                    "the file ends after {offset} bytes without a data end record (not finished)"
                )),
            });
        };
        match event {
            Err(err) => {
                return Ok(Walk {
                    stopped: Some(format!("{err} (after {offset} bytes)")),
                })
            }
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = loop {
                    match file.read(reader.insert(need)) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(io_err(e)),
                    }
                };
                offset += n as u64;
                reader.notify_read(n);
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                if opcode == op::DATA_END {
                    return Ok(Walk { stopped: None });
                }
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(err) => {
                        return Ok(Walk {
                            stopped: Some(format!(
                                "cannot parse a record with opcode {opcode:#04x}: {err}"
                            )),
                        })
                    }
                };
                match f(record) {
                    Ok(()) => {}
                    Err(Stop::Input(reason)) => {
                        return Ok(Walk {
                            stopped: Some(reason),
                        })
                    }
                    Err(Stop::Fail(err)) => return Err(err),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn non_mcap_and_empty_files_are_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let empty = tmp.path().join("empty.mcap");
        std::fs::write(&empty, b"").unwrap();
        let text = tmp.path().join("text.mcap");
        std::fs::write(&text, b"hello, this is not an MCAP file").unwrap();
        for p in [&empty, &text] {
            assert!(matches!(read_messages(p), Err(LogError::NotMcap { .. })));
            assert!(matches!(summarize(p), Err(LogError::NotMcap { .. })));
            assert!(!is_finished(p).unwrap());
        }
        assert!(matches!(
            read_messages(&tmp.path().join("missing.mcap")),
            Err(LogError::Io { .. })
        ));
    }

    #[test]
    fn magic_alone_is_not_finished_and_reads_as_empty() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("magic.mcap");
        std::fs::write(&p, MAGIC).unwrap();
        assert!(!is_finished(&p).unwrap());
        let (msgs, meta, stopped) = read_messages(&p).unwrap();
        assert!(msgs.is_empty() && meta.is_empty());
        assert!(stopped.unwrap().contains("not finished"));
    }
}
