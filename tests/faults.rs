//! Faults the fitter must live through (issue 5 item 4), each with real
//! parts: a full file system (a size-limited tmpfs), a zenoh router that
//! goes away and comes back, SIGTERM while curves pour in.

use super::util::{
    cbor_publisher, collect_finals_where, connected, fitter_config, free_port, runtime, Serve, Wait,
};
use afmfit::daemon::client::Client;
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::mcap_log::{read_messages, summarize};
use afmfit::wire::{EventMsg, SegmentMsg, WireEncoding};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);

/// Waits (at most [`T`], through quiet spells) for `n` final fits of
/// `curve_id`s starting with `prefix`, each a success; their number.
async fn finals(fits: &afmfit::daemon::client::FitStream, prefix: &str, n: usize) -> usize {
    let got = collect_finals_where(fits, n, Wait::within(T), |f| f.curve_id.starts_with(prefix))
        .await
        .finals;
    for f in &got {
        assert!(f.result.is_ok(), "{}: {:?}", f.curve_id, f.result);
    }
    got.len()
}

/// Segments of `topic` in the log files of `dir`, by curve id.
fn logged_curve_ids(dir: &Path, topic: &str) -> Vec<String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let mut ids = Vec::new();
    for f in files {
        let Ok((messages, _, _)) = read_messages(&f) else {
            continue;
        };
        for m in messages.iter().filter(|m| m.topic == topic) {
            ids.push(
                SegmentMsg::decode(&m.data, WireEncoding::Cbor)
                    .unwrap()
                    .curve_id,
            );
        }
    }
    ids
}

/// A tmpfs of `size` mounted at `dir` for the test's lifetime.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output();
        match out {
            Ok(o) if o.status.success() => Some(Tmpfs(dir.to_path_buf())),
            Ok(o) => {
                afmfit::testing::skip(
                    "disk_full",
                    &format!(
                        "cannot mount a tmpfs (needs root): {}",
                        String::from_utf8_lossy(&o.stderr).trim()
                    ),
                );
                None
            }
            Err(e) => {
                afmfit::testing::skip("disk_full", &format!("no mount command: {e}"));
                None
            }
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// A log directory on a tmpfs of 4 MB of its own (kept while the three
/// are), or `None` (the skip printed) where no tmpfs can be mounted.
fn small_log_dir() -> Option<(tempfile::TempDir, PathBuf, Tmpfs)> {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let mount = Tmpfs::mount(&logs, "4m")?;
    Some((dir, logs, mount))
}

/// The `.mcap` files of `dir` that are zero bytes long.
fn zero_byte_logs(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .filter(|e| e.metadata().is_ok_and(|m| m.len() == 0))
        .map(|e| e.path())
        .collect()
}

/// Fills the file system holding `dir` with one file; returns its path.
fn fill(dir: &Path) -> PathBuf {
    use std::io::Write;
    let path = dir.join("filler.bin");
    let mut f = std::fs::File::create(&path).unwrap();
    let block = vec![0xA5u8; 64 * 1024];
    loop {
        match f.write(&block) {
            Ok(0) => break,
            Ok(_) => {}
            Err(e) => {
                assert_eq!(e.raw_os_error(), Some(28), "ENOSPC expected: {e}");
                break;
            }
        }
    }
    // Small writes take the last partial blocks.
    while f.write(&block[..512]).is_ok_and(|n| n > 0) {}
    path
}

/// The log's file system fills up while curves arrive: fitting and
/// publishing go on, the status names the error, and logging resumes in a
/// new file once space is back, with the curves that came after.
#[test]
fn disk_full_then_space_returns() {
    let Some((_dir, logs, _mount)) = small_log_dir() else {
        return;
    };
    let port = free_port();
    let cfg = fitter_config(port, &logs, "full");
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 5);
    let rt = runtime();
    rt.block_on(async {
        let daemon = Daemon::start(cfg).await.unwrap();
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "disk", T).await;
        let mut seq = 0;
        let mut send_curves = |id: &str, n: usize| {
            let mut out = Vec::new();
            for i in 0..n {
                for m in SegmentMsg::from_curve(&curve, "disk", &format!("{id}{i}"), seq) {
                    seq += 1;
                    out.push(m);
                }
            }
            out
        };
        for m in send_curves("before", 3) {
            p.send(&m).await.unwrap();
        }
        assert_eq!(finals(&fits, "before", 3).await, 3);
        tokio::time::sleep(Duration::from_millis(1500)).await; // flushed

        let filler = fill(&logs);
        for m in send_curves("full", 20) {
            p.send(&m).await.unwrap();
        }
        assert_eq!(
            finals(&fits, "full", 20).await,
            20,
            "fitting and publishing go on with the disk full"
        );
        let t0 = Instant::now();
        let st = loop {
            let st = client.status("full").await.unwrap();
            if st.log.errors > 0 || t0.elapsed() > T {
                break st;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        let err = st.log.last_error.clone().unwrap_or_default();
        assert!(
            err.contains("No space left on device"),
            "status names the error: {:?}",
            st.log
        );
        assert_eq!(st.counters.fits_failed, 0);

        std::fs::remove_file(&filler).unwrap();
        tokio::time::sleep(Duration::from_millis(2500)).await; // a retry
        for m in send_curves("after", 3) {
            p.send(&m).await.unwrap();
        }
        assert_eq!(finals(&fits, "after", 3).await, 3);
        client.close().await;
        let report = daemon.stop().await.unwrap();
        let last = report.log_files.last().unwrap();
        assert!(summarize(last).unwrap().finished, "{last:?}");
    });
    let ids = logged_curve_ids(&logs, "/afm/disk/segments");
    for i in 0..3 {
        for id in [format!("before{i}"), format!("after{i}")] {
            assert_eq!(
                ids.iter().filter(|x| **x == id).count(),
                2,
                "{id}: both segments logged ({} segments in the logs)",
                ids.len()
            );
        }
    }
}

/// A fitter that crashed leaves an unfinished log; it is restarted on a
/// full disk: it starts, fits and publishes anyway (the status names the
/// error, no zero-byte file is left), and once space returns it recovers
/// the unfinished file and logs again.
#[test]
fn restart_on_a_full_disk_then_recovery_when_space_returns() {
    let Some((_dir, logs, _mount)) = small_log_dir() else {
        return;
    };
    // The crashed run's file: a finished log cut in half.
    let first = {
        let cfg = fitter_config(free_port(), &logs, "crash");
        let rt = runtime();
        rt.block_on(async { Daemon::start(cfg).await.unwrap().stop().await.unwrap() })
            .log_files
            .remove(0)
    };
    let bytes = std::fs::read(&first).unwrap();
    std::fs::write(&first, &bytes[..bytes.len() / 2]).unwrap();
    let filler = fill(&logs);
    let port = free_port();
    let cfg = fitter_config(port, &logs, "full2");
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 5);
    let rt = runtime();
    rt.block_on(async {
        let daemon = Daemon::start(cfg).await.expect("starts on a full disk");
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "disk", T).await;
        let mut seq = 0;
        for i in 0..3 {
            for m in SegmentMsg::from_curve(&curve, "disk", &format!("full{i}"), seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
        }
        assert_eq!(finals(&fits, "full", 3).await, 3, "fits with the disk full");
        let st = client.status("full2").await.unwrap();
        assert!(st.log.errors > 0, "{:?}", st.log);
        let zero = zero_byte_logs(&logs);
        assert!(zero.is_empty(), "zero-byte logs left: {zero:?}");
        std::fs::remove_file(&filler).unwrap();
        tokio::time::sleep(Duration::from_millis(2500)).await; // a retry
        for i in 0..3 {
            for m in SegmentMsg::from_curve(&curve, "disk", &format!("after{i}"), seq) {
                seq += 1;
                p.send(&m).await.unwrap();
            }
        }
        assert_eq!(finals(&fits, "after", 3).await, 3);
        client.close().await;
        let report = daemon.stop().await.unwrap();
        let last = report.log_files.last().expect("a log once space returned");
        assert!(summarize(last).unwrap().finished, "{last:?}");
    });
    let names: Vec<String> = std::fs::read_dir(&logs)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().any(|n| n.contains(".recovered")),
        "the crashed run's file was recovered once space returned: {names:?}"
    );
    let ids = logged_curve_ids(&logs, "/afm/disk/segments");
    for i in 0..3 {
        let id = format!("after{i}");
        assert_eq!(ids.iter().filter(|x| **x == id).count(), 2, "{id} logged");
    }
}

/// zenoh config of a session in `mode` connected to (or, for the router,
/// listening on) `endpoint`, multicast scouting off.
fn zenoh_config(mode: &str, endpoint: &str) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    let (listen, connect) = if mode == "router" {
        (format!("[\"{endpoint}\"]"), "[]".to_string())
    } else {
        ("[]".to_string(), format!("[\"{endpoint}\"]"))
    };
    for (k, v) in [
        ("mode", format!("\"{mode}\"")),
        ("listen/endpoints", listen),
        ("connect/endpoints", connect),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    c
}

/// The fitter and the instrument are zenoh clients of a router. The router
/// goes away while the instrument keeps publishing, then comes back on the
/// same endpoint: both reconnect by themselves, the fitter never stops,
/// reports the curves it missed as a sequence gap with their number, and
/// fits what comes after.
#[test]
fn router_goes_away_and_comes_back() {
    let dir = tempfile::tempdir().unwrap();
    let router_ep = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = ServeConfig {
        fitter_id: "r".into(),
        mode: "client".into(),
        listen: vec![],
        connect: vec![router_ep.clone()],
        log_dir: dir.path().to_path_buf(),
        ..ServeConfig::default()
    };
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 6);
    let rt = runtime();
    rt.block_on(async {
        let router = zenoh::open(zenoh_config("router", &router_ep))
            .await
            .unwrap();
        let daemon = Daemon::start(cfg).await.unwrap();
        let client = Client::open(zenoh_config("client", &router_ep), "afm")
            .await
            .unwrap();
        client.wait_for_fitter(T).await.unwrap();
        let fits = client.fits("*").await.unwrap();
        let events = client.events("*").await.unwrap();
        let p = cbor_publisher(&client, "rt", T).await;
        let mut seq = 0;
        let mut next = |id: &str| {
            let m = SegmentMsg::from_curve(&curve, "rt", id, seq);
            seq += m.len() as u64;
            m
        };
        for m in next("a") {
            p.send(&m).await.unwrap();
        }
        assert_eq!(finals(&fits, "a", 1).await, 1);

        router.close().await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        // Published while nobody routes them: lost on the way.
        let lost = next("lost");
        for m in &lost {
            let _ = p.send(m).await; // may fail or vanish; neither may crash anything
        }
        tokio::time::sleep(Duration::from_millis(500)).await;

        let router = zenoh::open(zenoh_config("router", &router_ep))
            .await
            .unwrap();
        client.wait_for_fitter(T).await.unwrap();
        p.wait_matching(T).await.unwrap();
        let t0 = Instant::now();
        let mut got = 0;
        let mut i = 0;
        // Subscriptions are re-declared on reconnection; send until the
        // fitter answers.
        while got == 0 && t0.elapsed() < T {
            for m in next(&format!("b{i}")) {
                p.send(&m).await.unwrap();
            }
            i += 1;
            got = finals(&fits, "b", 1).await;
        }
        assert!(got > 0, "no fit after the router came back");
        let t1 = Instant::now();
        let mut gap: Option<EventMsg> = None;
        while gap.is_none() && t1.elapsed() < T {
            if let Some(e) = events.next(Duration::from_secs(1)).await {
                if e.code == "seq_gap" {
                    gap = Some(e);
                }
            }
        }
        let gap = gap.expect("a seq_gap event");
        assert!(
            gap.message
                .contains(&format!("{} segment(s) missing", lost.len())),
            "the gap counts the lost segments: {}",
            gap.message
        );
        let st = client.status("r").await.unwrap();
        assert!(st.counters.segments_received >= 4, "{:?}", st.counters);
        client.close().await;
        daemon.stop().await.unwrap();
        router.close().await.unwrap();
    });
}

/// SIGTERM while segments pour in: `afmfit serve` stops within bounds and
/// leaves a finished, readable log whose segments are all intact and none
/// twice.
#[test]
fn sigterm_under_load_finishes_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let child = Serve::on(port).id("term").log_dir(dir.path()).spawn();
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 7);
    let rt = runtime();
    let sent = rt.block_on(async {
        let client = connected(port, T).await;
        let p = cbor_publisher(&client, "load", T).await;
        let t0 = Instant::now();
        let mut seq = 0;
        let mut sent = 0;
        let mut termed = false;
        // Flat out for 2 s, SIGTERM, and keep publishing for 0.5 s more.
        while t0.elapsed() < Duration::from_millis(2500) {
            for m in SegmentMsg::from_curve(&curve, "load", &format!("c{sent}"), seq) {
                seq += 1;
                if p.send(&m).await.is_err() {
                    break;
                }
            }
            sent += 1;
            if !termed && t0.elapsed() > Duration::from_secs(2) {
                child.signal("-TERM");
                termed = true;
            }
            tokio::task::yield_now().await;
        }
        client.close().await;
        sent
    });
    let exit = child.wait_within(T);
    assert!(exit.status.success(), "{}", exit.status);
    let file = exit.log_file();
    let s = summarize(&file).unwrap();
    assert!(s.finished, "{file:?}");
    let ids = logged_curve_ids(dir.path(), "/afm/load/segments");
    assert!(
        ids.len() > 20,
        "only {} segments logged of {sent} curves",
        ids.len()
    );
    let mut seen = std::collections::HashMap::new();
    for id in &ids {
        *seen.entry(id.clone()).or_insert(0) += 1;
    }
    assert!(
        seen.values().all(|n| *n <= 2),
        "a segment logged twice: {seen:?}"
    );
}

/// `afmfit serve` with its standard error redirected into the log's own
/// file system, which fills up: the warning it cannot write must not stop
/// it (tracing-subscriber reported failed writes with `eprintln!`, which
/// panics, and the fitter aborted), fitting and publishing go on, it stops
/// cleanly, and no zero-byte `.mcap` is left from the retries.
#[test]
fn a_fitter_whose_stderr_is_on_the_full_disk_keeps_fitting() {
    use std::process::Stdio;
    let Some((_dir, logs, _mount)) = small_log_dir() else {
        return;
    };
    let port = free_port();
    let stderr = std::fs::File::create(logs.join("serve.err")).unwrap();
    let child = Serve::on(port)
        .id("errfull")
        .log_dir(&logs)
        .command()
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let mut fitter = super::util::Proc(child);
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 6);
    let rt = runtime();
    rt.block_on(async {
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "errdisk", T).await;
        // Full from here to the end (the stop's finishing write fails too).
        fill(&logs);
        let mut seq = 0;
        for round in 0..3 {
            for i in 0..10 {
                let id = format!("r{round}c{i}");
                for m in SegmentMsg::from_curve(&curve, "errdisk", &id, seq) {
                    seq += 1;
                    p.send(&m).await.unwrap();
                }
            }
            assert_eq!(
                finals(&fits, &format!("r{round}"), 10).await,
                10,
                "round {round}: fitting goes on with stderr and the log on a full disk"
            );
            // Let the log writer fail, warn and retry (every second).
            tokio::time::sleep(Duration::from_millis(1200)).await;
        }
        assert!(
            fitter.0.try_wait().unwrap().is_none(),
            "the fitter is still running"
        );
        let st = client.status("errfull").await.unwrap();
        assert!(st.log.errors > 0, "the log failed: {:?}", st.log);
        client.close().await;
    });
    let exit = fitter.wait_within_after_term(T);
    // 0, or 1 when the last log file could not be finished; not a
    // signal (abort) nor a panic (101).
    assert!(
        matches!(exit.status.code(), Some(0 | 1)),
        "ended by itself, without a panic: {:?}",
        exit.status
    );
    let empty = zero_byte_logs(&logs);
    assert!(empty.is_empty(), "zero-byte logs left: {empty:?}");
}
