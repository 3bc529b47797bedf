//! Unit tests of MCAP log recovery: finished, truncated and empty files,
//! names, a killed writer.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use super::super::reader::{read_messages, summarize};
use super::super::{LogOptions, LogRecord, LogWriter, SchemaSpec};
use super::*;

/// A finished file with `n` messages on two channels, small chunks and
/// frequent flushes, and a metadata record; returns it with the payloads.
fn finished_file(dir: &Path, n: u32) -> (PathBuf, Vec<Vec<u8>>) {
    let opts = LogOptions {
        dir: dir.to_owned(),
        chunk_size: 2048,
        library: "afmfit-test".into(),
        ..LogOptions::default()
    };
    let (log, _) = LogWriter::start(opts).unwrap();
    let schema = Arc::new(SchemaSpec {
        name: "afmfit.Fit".into(),
        encoding: "jsonschema".into(),
        data: br#"{"type":"object"}"#.to_vec(),
    });
    log.send(LogRecord::Metadata {
        name: "afmfit.run".into(),
        entries: BTreeMap::from([("model".into(), "hertz".into())]),
    })
    .unwrap();
    let mut payloads = Vec::new();
    for i in 0..n {
        let data = if i % 2 == 0 {
            format!(r#"{{"i":{i},"e_pa":{}}}"#, 1000.0 + f64::from(i)).into_bytes()
        } else {
            (0..(i % 97) as u8)
                .map(|b| b.wrapping_mul(31) ^ i as u8)
                .collect()
        };
        payloads.push(data.clone());
        log.send(LogRecord::Message {
            topic: if i % 2 == 0 { "/afm/fit" } else { "/afm/raw" }.into(),
            message_encoding: if i % 2 == 0 { "json" } else { "cbor" }.into(),
            schema: (i % 2 == 0).then(|| Arc::clone(&schema)),
            log_time_ns: u64::from(i),
            publish_time_ns: u64::from(i),
            sequence: i,
            data: data.into(),
        })
        .unwrap();
        if i % 50 == 49 {
            log.flush().unwrap();
        }
    }
    let files = log.close().unwrap();
    assert_eq!(files.len(), 1);
    (files[0].clone(), payloads)
}

/// Test 4: a directory with one finished, one truncated and one empty
/// file, for many cut points.
#[test]
fn recover_dir_handles_finished_truncated_and_empty_files() {
    let src = tempfile::tempdir().unwrap();
    let (finished, payloads) = finished_file(src.path(), 400);
    let bytes = fs::read(&finished).unwrap();
    let len = bytes.len();
    let cuts = [
        4,
        8,
        12,
        40,
        100,
        len / 7,
        len / 4,
        len / 3,
        len / 2,
        2 * len / 3,
        len - 200,
        len - 37,
        len - 8,
        len - 1,
    ];
    let mut best = 0;
    for cut in cuts {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let fin = dir.join("a-finished.mcap");
        let torn = dir.join("b-torn.mcap");
        let empty = dir.join("c-empty.mcap");
        fs::write(&fin, &bytes).unwrap();
        fs::write(&torn, &bytes[..cut]).unwrap();
        fs::write(&empty, b"").unwrap();

        let reports = recover_dir(dir).unwrap();
        assert_eq!(reports.len(), 2, "cut {cut}: {reports:?}");
        assert_eq!(fs::read(&fin).unwrap(), bytes, "finished file untouched");
        assert!(!torn.exists() && !empty.exists());
        assert!(dir.join("b-torn.mcap.unfinished").exists());
        assert!(dir.join("c-empty.mcap.unfinished").exists());

        let r_torn = &reports[0];
        assert_eq!(r_torn.original, torn);
        let r_empty = &reports[1];
        assert_eq!(r_empty.original, empty);
        assert_eq!(r_empty.messages, 0);
        assert_eq!(r_empty.recovered, None);

        if let Some(out) = &r_torn.recovered {
            assert_eq!(out, &dir.join("b-torn.recovered.mcap"));
            let sum = summarize(out).unwrap();
            assert!(sum.finished, "cut {cut}");
            assert_eq!(sum.message_count, r_torn.messages);
            let (msgs, meta, stopped) = read_messages(out).unwrap();
            assert_eq!(stopped, None);
            assert_eq!(meta.len() as u64, r_torn.metadata_records);
            // A prefix of what was written, byte for byte.
            for (k, m) in msgs.iter().enumerate() {
                assert_eq!(m.data, payloads[k], "cut {cut}, message {k}");
                assert_eq!(m.sequence, k as u32);
            }
            best = best.max(msgs.len());
        } else {
            assert!(cut < 40, "cut {cut} should have a header");
        }
        if cut >= len - 37 {
            // Only the summary/footer was cut: everything is there.
            assert_eq!(r_torn.messages, 400, "cut {cut}");
            assert_eq!(r_torn.metadata_records, 1);
        }
        // Nothing is left to recover.
        assert!(recover_dir(dir).unwrap().is_empty());
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    }
    assert_eq!(best, 400);
}

#[test]
fn old_originals_go_only_beside_their_copy() {
    let tmp = tempfile::tempdir().unwrap();
    fs::write(tmp.path().join("a.mcap.unfinished"), b"orphan").unwrap();
    fs::write(tmp.path().join("b.mcap.unfinished"), b"old").unwrap();
    fs::write(tmp.path().join("b.recovered.mcap"), b"copy").unwrap();
    // Young ones stay whatever is beside them.
    remove_old_originals(tmp.path(), KEEP_ORIGINALS);
    assert!(tmp.path().join("b.mcap.unfinished").exists());
    // Past the age: the one with a copy goes, the orphan stays.
    std::thread::sleep(std::time::Duration::from_millis(20));
    remove_old_originals(tmp.path(), std::time::Duration::from_millis(1));
    assert!(!tmp.path().join("b.mcap.unfinished").exists());
    assert!(tmp.path().join("b.recovered.mcap").exists());
    assert!(tmp.path().join("a.mcap.unfinished").exists());
}

#[test]
fn recovered_names_do_not_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    let (finished, _) = finished_file(tmp.path(), 10);
    let bytes = fs::read(&finished).unwrap();
    let torn = tmp.path().join("x.mcap");
    fs::write(&torn, &bytes[..bytes.len() / 2]).unwrap();
    fs::write(tmp.path().join("x.recovered.mcap"), b"keep").unwrap();
    fs::write(tmp.path().join("x.mcap.unfinished"), b"keep").unwrap();
    // x.recovered.mcap is itself an unfinished *.mcap: it is recovered too.
    let reports = recover_dir(tmp.path()).unwrap();
    let r = reports.iter().find(|r| r.original == torn).unwrap();
    assert_eq!(r.recovered, Some(tmp.path().join("x.recovered-1.mcap")));
    assert_eq!(r.renamed_to, Some(tmp.path().join("x.mcap.unfinished-1")));
    assert_eq!(
        fs::read(tmp.path().join("x.mcap.unfinished")).unwrap(),
        b"keep"
    );
}

#[test]
fn start_recovers_a_killed_file() {
    let tmp = tempfile::tempdir().unwrap();
    let (finished, _) = finished_file(tmp.path(), 100);
    let bytes = fs::read(&finished).unwrap();
    fs::write(&finished, &bytes[..bytes.len() * 3 / 4]).unwrap();
    let opts = LogOptions {
        dir: tmp.path().to_owned(),
        flush_interval: Duration::from_millis(10),
        ..LogOptions::default()
    };
    let (log, reports) = LogWriter::start(opts).unwrap();
    assert_eq!(reports.len(), 1);
    assert!(reports[0].messages > 0);
    let files = log.close().unwrap();
    assert_eq!(files.len(), 1);
    assert_ne!(files[0], finished);
}
