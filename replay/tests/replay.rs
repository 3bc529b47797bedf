//! `afmfit-replay` as its own process against a fitter in this process,
//! over zenoh on loopback: it publishes files, receives the fits itself
//! and checks them against the batch pipeline's table; then the fitter's
//! MCAP log is replayed byte for byte into a second fitter.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::formats::{read_path, ReadOptions};
use afmfit::mcap_log::read_messages;
use afmfit::output::{Provenance, Row, TableFormat, TableWriter};
use afmfit::pipeline::run_curve;
use std::path::{Path, PathBuf};
use std::process::Command;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The batch table (`afmfit fit -o x.jsonl`) of `files`, as given.
fn batch_table(files: &[String], cfg: &ServeConfig, out: &Path) {
    let mut w = TableWriter::new(std::fs::File::create(out).unwrap(), TableFormat::JsonLines);
    for f in files {
        for c in read_path(Path::new(f), &ReadOptions::default()).unwrap() {
            for fit in run_curve(&c, &cfg.pipeline) {
                w.write(&Row {
                    source: f.clone(),
                    curve: c.index,
                    fit,
                    provenance: Provenance::default(),
                })
                .unwrap();
            }
        }
    }
    w.flush().unwrap();
}

fn replay(args: &[&str]) -> (bool, serde_json::Value, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_afmfit-replay"))
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let report = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or(serde_json::Value::Null);
    let text = format!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    (out.status.success(), report, text)
}

#[test]
fn files_then_log_replayed_and_checked_by_a_separate_process() {
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<String> = [
        "tests/data/fmt-jpk-fd_spot3-0192.jpk-force",
        "examples/data/synth_001.csv",
        "examples/data/synth_002.csv",
        "examples/data/synth_003.csv",
        "examples/data/synth_004.csv",
    ]
    .iter()
    .map(|f| root().join(f).display().to_string())
    .collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let mut logs = Vec::new();
    for (run, encoding) in ["cbor", "json"].iter().enumerate() {
        let port = free_port();
        let cfg = ServeConfig {
            fitter_id: format!("r{run}"),
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            log_dir: dir.path().join(format!("logs{run}")),
            ..ServeConfig::default()
        };
        let table = dir.path().join("batch.jsonl");
        batch_table(&files, &cfg, &table);
        let daemon = rt.block_on(Daemon::start(cfg)).unwrap();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut args = vec![
            "--connect",
            &endpoint,
            "--speed",
            "max",
            "--encoding",
            encoding,
            "-q",
            "--expect",
            table.to_str().unwrap(),
        ];
        // Second run: the first fitter's log, byte for byte.
        let log0 = logs.first().map(|p: &PathBuf| p.display().to_string());
        match &log0 {
            Some(l) => args.push(l),
            None => args.extend(files.iter().map(String::as_str)),
        }
        let (ok, report, text) = replay(&args);
        assert!(ok, "replay failed:\n{text}");
        assert_eq!(report["curves_sent"], 5, "{report}");
        assert_eq!(report["expect_checked"], 10, "{report}");
        assert_eq!(report["expect_differences"], 0, "{report}");
        assert_eq!(report["curves_missing"], 0, "{report}");
        assert_eq!(report["fitter_seq_gaps"], 0, "{report}");
        let stopped = rt.block_on(daemon.stop()).unwrap();
        logs.extend(stopped.log_files);
    }
    let segments = |p: &Path| -> Vec<Vec<u8>> {
        read_messages(p)
            .unwrap()
            .0
            .into_iter()
            .filter(|m| m.topic.ends_with("/segments"))
            .map(|m| m.data)
            .collect()
    };
    assert_eq!(logs.len(), 2);
    let (a, b) = (segments(&logs[0]), segments(&logs[1]));
    assert_eq!(a.len(), 10);
    assert_eq!(a, b, "the replayed log's segments are byte-identical");
}

/// Connection from a zenoh configuration file (the way TLS or
/// credentials are given): its endpoint is used when `--connect` is not,
/// and `--zenoh-set` applies on top.
#[test]
fn zenoh_config_file_gives_the_endpoint() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = ServeConfig {
        fitter_id: "zc".into(),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        log_enabled: false,
        ..ServeConfig::default()
    };
    let file = dir.path().join("peer.json5");
    std::fs::write(
        &file,
        format!(
            "{{ mode: \"peer\", connect: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }}, \
             listen: {{ endpoints: [] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"
        ),
    )
    .unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let daemon = rt.block_on(Daemon::start(cfg)).unwrap();
    let f = file.to_str().unwrap();
    let (ok, report, text) = replay(&[
        "--zenoh-config",
        f,
        "--zenoh-set",
        "scouting/gossip/enabled=false",
        "--wait",
        "-q",
        "synth:2",
    ]);
    assert!(ok, "replay failed:\n{text}");
    assert_eq!(report["curves_sent"], 2, "{report}");
    assert_eq!(report["curves_missing"], 0, "{report}");
    let (ok, _, text) = replay(&["--zenoh-config", f, "--zenoh-set", "nonsense", "synth:1"]);
    assert!(!ok);
    assert!(text.contains("KEY=JSON5"), "{text}");
    rt.block_on(daemon.stop()).unwrap();
}

#[test]
fn bad_arguments_are_explained() {
    let (ok, _, text) = replay(&["--speed", "warp", "synth:1"]);
    assert!(!ok);
    assert!(text.contains("--speed"), "{text}");
    let (ok, _, text) = replay(&["--curves", "5-2", "synth:1"]);
    assert!(!ok);
    assert!(text.contains("5-2"), "{text}");
}

/// A folder is searched for instrument files and MCAP logs: the files in
/// it are sent in sorted order, a file that cannot be read is skipped
/// and named (exit status 1, the rest sent and answered), other files
/// are ignored; the fitter's folder of logs then replays as a session.
#[test]
fn folders_of_files_and_of_logs_are_replayed_and_unreadable_files_named() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    std::fs::create_dir_all(session.join("a")).unwrap();
    std::fs::create_dir_all(session.join("b")).unwrap();
    for (from, to) in [("synth_001.csv", "a/1.csv"), ("synth_002.csv", "b/2.csv")] {
        std::fs::copy(root().join("examples/data").join(from), session.join(to)).unwrap();
    }
    std::fs::write(session.join("z_broken.csv"), "time_s,force_N\n").unwrap();
    std::fs::write(session.join("notes.md"), "not a curve").unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let start = |id: &str, logs: &Path| {
        let port = free_port();
        let cfg = ServeConfig {
            fitter_id: id.into(),
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            log_dir: logs.to_path_buf(),
            ..ServeConfig::default()
        };
        (
            rt.block_on(Daemon::start(cfg)).unwrap(),
            format!("tcp/127.0.0.1:{port}"),
        )
    };
    let logs = dir.path().join("logs");
    let (daemon, endpoint) = start("f1", &logs);
    let folder = session.to_str().unwrap();
    let (ok, report, text) = replay(&["--connect", &endpoint, "--speed", "max", "--wait", folder]);
    assert!(
        !ok,
        "an unreadable file in the folder did not fail the run:\n{text}"
    );
    assert_eq!(report["curves_sent"], 2, "{report}\n{text}");
    assert_eq!(report["files_unreadable"], 1, "{report}");
    assert_eq!(report["curves_missing"], 0, "{report}");
    assert!(
        text.contains("z_broken.csv") && text.contains("could not be read"),
        "{text}"
    );
    let stopped = rt.block_on(daemon.stop()).unwrap();
    assert!(!stopped.log_files.is_empty());
    // Sent in sorted order: the log's first segment is a/1.csv's.
    let first_segment = read_messages(&stopped.log_files[0])
        .unwrap()
        .0
        .into_iter()
        .find(|m| m.topic.ends_with("/segments"))
        .unwrap();
    let has = |needle: &[u8]| {
        first_segment
            .data
            .windows(needle.len())
            .any(|w| w == needle)
    };
    assert!(
        has(b"a/1.csv") && !has(b"b/2.csv"),
        "the first segment sent is not a/1.csv's"
    );
    // The fitter's log folder, replayed into a second fitter.
    let (daemon, endpoint) = start("f2", &dir.path().join("logs2"));
    let (ok, report, text) = replay(&[
        "--connect",
        &endpoint,
        "--speed",
        "max",
        "--wait",
        "-q",
        logs.to_str().unwrap(),
    ]);
    assert!(ok, "replaying the log folder failed:\n{text}");
    assert_eq!(report["curves_sent"], 2, "{report}");
    assert_eq!(report["files_unreadable"], 0, "{report}");
    assert_eq!(report["curves_missing"], 0, "{report}");
    rt.block_on(daemon.stop()).unwrap();
}
