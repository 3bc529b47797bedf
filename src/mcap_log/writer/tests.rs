#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant, UNIX_EPOCH};

use super::super::reader::{is_finished, read_messages, summarize};
use super::super::recover::recover_file;
use super::super::SchemaSpec;
use super::time_format::utc_stamp;
use super::*;

#[test]
fn utc_stamps() {
    let at = |s: u64| utc_stamp(UNIX_EPOCH + Duration::from_secs(s));
    assert_eq!(at(0), "19700101T000000Z");
    assert_eq!(at(951_868_800), "20000301T000000Z");
    assert_eq!(at(946_598_400 + 86_399), "19991231T235959Z");
    assert_eq!(at(1_709_164_800 + 3661), "20240229T010101Z");
    assert_eq!(at(4_107_542_400), "21000301T000000Z");
    // humantime stops at 9999; later clocks print its last second.
    assert_eq!(at(253_402_300_800), "99991231T235959Z");
}

fn json_schema() -> Arc<SchemaSpec> {
    Arc::new(SchemaSpec {
        name: "afmfit.Segment".into(),
        encoding: "jsonschema".into(),
        data: br#"{"type":"object","properties":{"i":{"type":"integer"},"x":{"type":"number"}}}"#
            .to_vec(),
    })
}

/// Deterministic pseudo-random bytes (xorshift), incompressible.
fn noise(seed: u64, n: usize) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

/// Message `i` of a three-channel test stream.
fn message(i: u32, schema: &Arc<SchemaSpec>) -> LogRecord {
    let t = 1_700_000_000_000_000_000 + u64::from(i) * 1_000_000;
    let (topic, enc, schema, data) = match i % 3 {
        0 => (
            "/afm/inst1/segment",
            "json",
            Some(Arc::clone(schema)),
            format!(r#"{{"i":{i},"x":{}}}"#, f64::from(i) * 0.1).into_bytes(),
        ),
        1 => (
            "/afm/inst1/segment_cbor",
            "cbor",
            None,
            noise(u64::from(i), 50 + (i as usize % 200)),
        ),
        _ => (
            "/afm/inst1/event",
            "json",
            None,
            format!(r#"{{"kind":"tick","i":{i}}}"#).into_bytes(),
        ),
    };
    LogRecord::Message {
        topic: topic.into(),
        message_encoding: enc.into(),
        schema,
        log_time_ns: t,
        publish_time_ns: t - 500,
        sequence: i,
        data: data.into(),
    }
}

fn run_metadata() -> LogRecord {
    LogRecord::Metadata {
        name: "afmfit.run".into(),
        entries: BTreeMap::from([
            ("config".into(), r#"{"model":"kvm"}"#.into()),
            ("version".into(), "0.1.0".into()),
        ]),
    }
}

fn opts(dir: &Path) -> LogOptions {
    LogOptions {
        dir: dir.to_owned(),
        library: "afmfit-test 0.1.0".into(),
        ..LogOptions::default()
    }
}

fn data_of(rec: &LogRecord) -> &[u8] {
    match rec {
        LogRecord::Message { data, .. } => &data[..],
        LogRecord::Metadata { .. } => &[],
    }
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    v
}

/// Test 1: three channels, 1000 messages, binary payloads, metadata.
#[test]
fn round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("logs");
    let (log, reports) = LogWriter::start(opts(&dir)).unwrap();
    assert!(reports.is_empty());
    let schema = json_schema();
    log.send(run_metadata()).unwrap();
    let sent: Vec<LogRecord> = (0..1000).map(|i| message(i, &schema)).collect();
    for rec in &sent {
        log.send(rec.clone()).unwrap();
    }
    let status = log.status();
    assert!(status.current_file.is_some());
    let files = log.close().unwrap();
    assert_eq!(files.len(), 1);
    assert_eq!(mcap_files(&dir), files);
    let name = files[0].file_name().unwrap().to_str().unwrap();
    assert!(
        name.starts_with("afmfit-") && name.ends_with("-0000.mcap"),
        "{name}"
    );
    assert_eq!(name.len(), "afmfit-YYYYMMDDTHHMMSSZ-0000.mcap".len());
    assert!(is_finished(&files[0]).unwrap());

    let (got, metadata, stopped) = read_messages(&files[0]).unwrap();
    assert_eq!(stopped, None);
    assert_eq!(metadata.len(), 1);
    let LogRecord::Metadata { name, entries } = run_metadata() else {
        unreachable!()
    };
    assert_eq!(metadata[0], (name, entries));
    assert_eq!(got.len(), sent.len());
    for (g, s) in got.iter().zip(&sent) {
        let LogRecord::Message {
            topic,
            message_encoding,
            schema,
            log_time_ns,
            publish_time_ns,
            sequence,
            data,
        } = s
        else {
            unreachable!()
        };
        assert_eq!(&g.topic, topic);
        assert_eq!(&g.message_encoding, message_encoding);
        assert_eq!(g.schema_name, schema.as_ref().map(|s| s.name.clone()));
        assert_eq!(g.log_time_ns, *log_time_ns);
        assert_eq!(g.publish_time_ns, *publish_time_ns);
        assert_eq!(g.sequence, *sequence);
        assert_eq!(g.data, data[..], "payload of message {sequence}");
    }

    let sum = summarize(&files[0]).unwrap();
    assert!(sum.finished);
    assert_eq!(sum.stopped_early, None);
    assert_eq!(sum.message_count, 1000);
    assert_eq!(sum.metadata.len(), 1);
    assert_eq!(sum.channels.len(), 3);
    let t0 = 1_700_000_000_000_000_000u64;
    for (k, ch) in sum.channels.iter().enumerate() {
        let k = k as u64; // channels in first-seen order: i % 3 == k
        let n = (0..1000u64).filter(|i| i % 3 == k).count() as u64;
        assert_eq!(ch.count, n, "{}", ch.topic);
        assert_eq!(ch.first_log_time_ns, Some(t0 + k * 1_000_000));
        let last = (0..1000u64).filter(|i| i % 3 == k).max().unwrap();
        assert_eq!(ch.last_log_time_ns, Some(t0 + last * 1_000_000));
    }
    assert_eq!(
        sum.channels[0].schema_name.as_deref(),
        Some("afmfit.Segment")
    );
    assert_eq!(sum.channels[1].message_encoding, "cbor");
    assert_eq!(sum.channels[1].schema_name, None);
}

/// Checks the files of a rotation test: finished, metadata in each, every
/// message in exactly one file, in order.
fn check_rotated(files: &[PathBuf], sent: &[LogRecord]) {
    let mut all = Vec::new();
    for f in files {
        assert!(is_finished(f).unwrap(), "{} not finished", f.display());
        let (msgs, metadata, stopped) = read_messages(f).unwrap();
        assert_eq!(stopped, None);
        assert_eq!(metadata.len(), 1, "{}", f.display());
        assert_eq!(metadata[0].0, "afmfit.run");
        all.extend(msgs);
    }
    assert_eq!(all.len(), sent.len());
    for (g, s) in all.iter().zip(sent) {
        assert_eq!(g.data, data_of(s));
    }
}

/// A log in `dir` rotating at 20,000 bytes (4 KiB chunks), fed the run
/// metadata and `n` messages; returns it and the messages.
fn rotating_log(dir: &Path, n: u32) -> (LogWriter, Vec<LogRecord>) {
    let o = LogOptions {
        max_file_bytes: 20_000,
        chunk_size: 4096,
        ..opts(dir)
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let schema = json_schema();
    log.send(run_metadata()).unwrap();
    let sent: Vec<LogRecord> = (0..n).map(|i| message(i, &schema)).collect();
    for rec in &sent {
        log.send(rec.clone()).unwrap();
    }
    (log, sent)
}

/// Test 2a: rotation by size.
#[test]
fn rotation_by_size() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, sent) = rotating_log(tmp.path(), 2000);
    let files = log.close().unwrap();
    assert!(files.len() >= 5, "only {} files", files.len());
    assert_eq!(mcap_files(tmp.path()), files);
    for f in &files {
        // The limit is checked after each message; a file overshoots by
        // at most one chunk plus the summary.
        assert!(fs::metadata(f).unwrap().len() < 20_000 + 4096 + 8192);
    }
    check_rotated(&files, &sent);
}

/// Rotated files are synced off the writer thread and then listed as
/// finished while the writer runs on; they read back complete.
#[test]
fn rotated_files_are_finished_while_writing_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, sent) = rotating_log(tmp.path(), 500);
    log.flush().unwrap();
    let t0 = Instant::now();
    let finished = loop {
        let st = log.status();
        if st.files_finished.len() >= 2 || t0.elapsed() > Duration::from_secs(20) {
            break st.files_finished;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(finished.len() >= 2, "{finished:?}");
    for f in &finished {
        assert!(is_finished(f).unwrap(), "{}", f.display());
    }
    let files = log.close().unwrap();
    assert_eq!(&files[..finished.len()], &finished[..]);
    check_rotated(&files, &sent);
}

/// Test 2b: rotation by age.
#[test]
fn rotation_by_age() {
    let tmp = tempfile::tempdir().unwrap();
    let o = LogOptions {
        max_file_age: Duration::from_millis(200),
        flush_interval: Duration::from_millis(50),
        ..opts(tmp.path())
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let schema = json_schema();
    log.send(run_metadata()).unwrap();
    let sent: Vec<LogRecord> = (0..100).map(|i| message(i, &schema)).collect();
    for burst in sent.chunks(25) {
        for rec in burst {
            log.send(rec.clone()).unwrap();
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let status = log.status();
    let files = log.close().unwrap();
    assert!(files.len() >= 4, "only {} files", files.len());
    assert_eq!(status.error_count, 0);
    check_rotated(&files, &sent);
}

/// Test 3: after the flush interval, a copy of the open file (as a
/// `kill -9` would leave it) recovers every message sent before.
#[test]
fn flush_bounds_crash_loss() {
    let tmp = tempfile::tempdir().unwrap();
    let o = LogOptions {
        flush_interval: Duration::from_millis(200),
        ..opts(&tmp.path().join("logs"))
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let schema = json_schema();
    log.send(run_metadata()).unwrap();
    let sent: Vec<LogRecord> = (0..300).map(|i| message(i, &schema)).collect();
    for rec in &sent {
        log.send(rec.clone()).unwrap();
    }
    std::thread::sleep(Duration::from_millis(700));
    let current = log.status().current_file.unwrap();
    let copy = tmp.path().join("killed.mcap");
    fs::copy(&current, &copy).unwrap();
    assert!(!is_finished(&copy).unwrap());
    // Leave the writer running until the test ends, like a killed process
    // would leave its file.
    let out = tmp.path().join("killed.recovered.mcap");
    let report = recover_file(&copy, &out).unwrap();
    assert_eq!(report.messages, 300);
    assert_eq!(report.metadata_records, 1);
    let (got, metadata, stopped) = read_messages(&out).unwrap();
    assert_eq!(stopped, None);
    assert_eq!(metadata.len(), 1);
    assert_eq!(got.len(), 300);
    for (g, s) in got.iter().zip(&sent) {
        assert_eq!(g.data, data_of(s));
    }
    assert_eq!(got[0].schema_name.as_deref(), Some("afmfit.Segment"));
    assert!(summarize(&out).unwrap().finished);
    drop(log);
}

/// A copy taken while a chunk is open (its header still a placeholder)
/// recovers everything up to the last flush, as a prefix.
#[test]
fn open_chunk_is_lost_but_nothing_before() {
    let tmp = tempfile::tempdir().unwrap();
    let o = LogOptions {
        flush_interval: Duration::from_secs(3600),
        ..opts(&tmp.path().join("logs"))
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let schema = json_schema();
    let sent: Vec<LogRecord> = (0..3000).map(|i| message(i, &schema)).collect();
    for rec in &sent[..1000] {
        log.send(rec.clone()).unwrap();
    }
    log.flush().unwrap();
    for rec in &sent[1000..] {
        log.send(rec.clone()).unwrap();
    }
    // Wait until the thread has taken everything (not flushed).
    while log.status().queue_depth > 0 {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    let copy = tmp.path().join("killed.mcap");
    fs::copy(log.status().current_file.unwrap(), &copy).unwrap();
    let out = tmp.path().join("out.mcap");
    let report = recover_file(&copy, &out).unwrap();
    assert!(report.stopped_because.is_some());
    let (got, _, stopped) = read_messages(&out).unwrap();
    assert_eq!(stopped, None);
    assert!(got.len() >= 1000, "{} < 1000", got.len());
    assert!(got.len() < 3000);
    for (g, s) in got.iter().zip(&sent) {
        assert_eq!(g.data, data_of(s));
    }
    drop(log);
}

/// Test 5: the log directory disappears mid-run; the writer records the
/// error, does not panic, and resumes in a new file once the directory
/// is back.
#[test]
fn survives_removed_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("logs");
    let o = LogOptions {
        flush_interval: Duration::from_millis(50),
        ..opts(&dir)
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let schema = json_schema();
    log.send(run_metadata()).unwrap();
    for i in 0..10 {
        log.send(message(i, &schema)).unwrap();
    }
    log.flush().unwrap();
    let first = log.status().current_file.unwrap();
    fs::remove_dir_all(&dir).unwrap();
    for i in 10..20 {
        log.send(message(i, &schema)).unwrap();
    }
    std::thread::sleep(Duration::from_millis(200));
    let status = log.status();
    assert!(status.error_count >= 1, "{status:?}");
    assert!(
        status.last_error.as_deref().unwrap().contains("removed"),
        "{status:?}"
    );
    assert_eq!(status.current_file, None);
    assert_eq!(status.files_failed, vec![first.clone()]);
    assert_eq!(status.messages_written, 0);
    assert_eq!(status.messages_dropped, 20);
    // While the directory is missing: the timer retries (and fails),
    // records are dropped, no panic.
    let t0 = Instant::now();
    while log.status().error_count < 2 {
        assert!(t0.elapsed() < Duration::from_secs(10), "no retry");
        std::thread::sleep(Duration::from_millis(20));
    }
    for i in 20..30 {
        log.send(message(i, &schema)).unwrap();
    }
    log.flush().unwrap();
    let status = log.status();
    assert!(status.error_count >= 2, "{status:?}");
    assert!(status
        .last_error
        .as_deref()
        .unwrap()
        .contains("cannot create log file"));
    assert_eq!(status.messages_dropped, 30);

    fs::create_dir_all(&dir).unwrap();
    // The timer retries at most once a second and opens a new file.
    let t0 = Instant::now();
    while log.status().current_file.is_none() {
        assert!(t0.elapsed() < Duration::from_secs(10), "no new file");
        std::thread::sleep(Duration::from_millis(20));
    }
    let resumed: Vec<LogRecord> = (30..40).map(|i| message(i, &schema)).collect();
    for rec in &resumed {
        log.send(rec.clone()).unwrap();
    }
    log.flush().unwrap();
    let status = log.status();
    let second = status.current_file.clone().unwrap();
    assert_ne!(second, first);
    assert_eq!(status.messages_written, 10);
    let files = log.close().unwrap();
    assert_eq!(files, vec![second.clone()]);
    let (got, metadata, stopped) = read_messages(&second).unwrap();
    assert_eq!(stopped, None);
    assert_eq!(metadata.len(), 1, "metadata repeated in the new file");
    assert_eq!(got.len(), 10);
    for (g, s) in got.iter().zip(&resumed) {
        assert_eq!(g.data, data_of(s));
    }
}

/// A log whose queue holds one record, in a fresh directory (kept alive by
/// the first value), and a sender of it.
fn queue_of_one() -> (tempfile::TempDir, LogWriter, LogSender) {
    let tmp = tempfile::tempdir().unwrap();
    let o = LogOptions {
        queue_capacity: 1,
        ..opts(tmp.path())
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let sender = log.sender();
    (tmp, log, sender)
}

#[test]
fn try_send_returns_the_record_when_full_and_close_stops_senders() {
    let (_tmp, log, sender) = queue_of_one();
    let schema = json_schema();
    let mut full = 0;
    for i in 0..2000 {
        match sender.try_send(message(i, &schema)) {
            Ok(()) => {}
            Err(e @ TrySendError::Full(_)) => {
                assert_eq!(data_of(&e.into_record()), data_of(&message(i, &schema)));
                full += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert!(full > 0, "a queue of 1 should fill up");
    let files = log.close().unwrap();
    let (got, _, _) = read_messages(&files[0]).unwrap();
    assert_eq!(got.len(), 2000 - full);
    assert!(matches!(
        sender.try_send(message(0, &schema)),
        Err(TrySendError::Closed(_))
    ));
    assert!(matches!(
        sender.send(message(0, &schema)),
        Err(LogError::Closed)
    ));
}

#[test]
fn a_send_that_waits_for_room_is_counted_and_nothing_is_lost() {
    let (_tmp, log, sender) = queue_of_one();
    let schema = json_schema();
    assert_eq!(log.status().waits, 0);
    for i in 0..2000 {
        sender.send(message(i, &schema)).unwrap();
    }
    let waits = log.status().waits;
    assert!(
        waits > 0 && waits <= 2000,
        "a queue of 1 should fill up: {waits}"
    );
    let files = log.close().unwrap();
    let (got, _, _) = read_messages(&files[0]).unwrap();
    assert_eq!(got.len(), 2000, "every record that waited was written");
}

#[test]
fn extreme_options_do_not_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let o = LogOptions {
        flush_interval: Duration::MAX,
        max_file_age: Duration::MAX,
        max_file_bytes: 0,
        queue_capacity: 0,
        chunk_size: 0,
        ..opts(tmp.path())
    };
    let (log, _) = LogWriter::start(o).unwrap();
    let schema = json_schema();
    let sent: Vec<LogRecord> = (0..5).map(|i| message(i, &schema)).collect();
    for rec in &sent {
        log.send(rec.clone()).unwrap();
    }
    let files = log.close().unwrap();
    // max_file_bytes 0: one file per message (the first also holds none).
    assert!(files.len() >= 5, "{files:?}");
    let all: Vec<_> = files
        .iter()
        .flat_map(|f| read_messages(f).unwrap().0)
        .collect();
    assert_eq!(all.len(), 5);
}

#[test]
fn drop_finishes_the_file_and_names_do_not_collide() {
    let tmp = tempfile::tempdir().unwrap();
    for _ in 0..3 {
        let (log, _) = LogWriter::start(opts(tmp.path())).unwrap();
        log.send(message(0, &json_schema())).unwrap();
        drop(log);
    }
    let files = mcap_files(tmp.path());
    assert_eq!(files.len(), 3);
    for f in &files {
        assert!(is_finished(f).unwrap());
        assert_eq!(read_messages(f).unwrap().0.len(), 1);
    }
}

/// Records from several producers, queued faster than single writes would
/// take them (so the thread takes them in batches of up to `MAX_BATCH`),
/// with flushes and a metadata record among them: each producer's records
/// are written in its order, and the status counts every one after a
/// flush, exactly (the batch's counts are added before a flush answers).
#[test]
fn batches_keep_each_producers_order_and_the_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let (log, _) = LogWriter::start(LogOptions {
        queue_capacity: 2 * state::MAX_BATCH,
        ..opts(tmp.path())
    })
    .unwrap();
    let schema = json_schema();
    let (producers, each) = (4u32, 3000u32);
    std::thread::scope(|s| {
        for p in 0..producers {
            let sender = log.sender();
            let schema = Arc::clone(&schema);
            s.spawn(move || {
                for i in 0..each {
                    let mut rec = message(p * each + i, &schema);
                    if let LogRecord::Message { topic, .. } = &mut rec {
                        *topic = format!("/p{p}");
                    }
                    sender.send(rec).unwrap();
                    if p == 0 && i == each / 2 {
                        sender.send(run_metadata()).unwrap();
                    }
                }
            });
        }
        for _ in 0..20 {
            log.flush().unwrap();
        }
    });
    log.flush().unwrap();
    let status = log.status();
    let total = u64::from(producers * each);
    assert_eq!(status.messages_written, total, "{status:?}");
    assert_eq!(status.messages_dropped, 0);
    assert_eq!(status.queue_depth, 0);
    let files = log.close().unwrap();
    assert_eq!(files.len(), 1);
    let (got, metadata, stopped) = read_messages(&files[0]).unwrap();
    assert_eq!(stopped, None);
    assert_eq!(got.len() as u64, total);
    assert_eq!(metadata.len(), 1);
    for p in 0..producers {
        let seqs: Vec<u32> = got
            .iter()
            .filter(|m| m.topic == format!("/p{p}"))
            .map(|m| m.sequence)
            .collect();
        let want: Vec<u32> = (p * each..(p + 1) * each).collect();
        assert_eq!(seqs, want, "producer {p} in order");
    }
}
