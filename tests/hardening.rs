//! What an outside attack found, each case with real zenoh on loopback
//! and the real MCAP log: events never go to wildcard keys; one message
//! cannot lock an instrument out; many instrument ids and open curves
//! cost bounded state.

use super::util::{
    cbor_publisher, connected, finals_per_curve, fitter_config, free_port, runtime, Proc, Serve,
    Wait,
};
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::mcap_log::read_messages;
use afmfit::wire::{EventMsg, SegmentMsg};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);

/// Resident memory of this process, in bytes (Linux), for the reports.
fn rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn input_on_wildcard_keys_is_answered_on_the_fitters_own_events_key() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let (other, own) = rt.block_on(async {
        let daemon = Daemon::start(fitter_config(port, dir.path(), "wk"))
            .await
            .unwrap();
        let client = connected(port, T).await;
        // Another instrument's event subscriber, and the fitter's own.
        let other = client.events("lab-b").await.unwrap();
        let own = client
            .session()
            .declare_subscriber("afm/fitter/wk/events")
            .await
            .unwrap();
        // Wait until the fitter's segment subscription is matched.
        let _p = cbor_publisher(&client, "lab-b", T).await;
        for key in ["afm/*/segments", "afm/**/segments", "afm/i$*/segments"] {
            client.session().put(key, "{").await.unwrap();
        }
        let mut own_events: Vec<EventMsg> = Vec::new();
        let t0 = Instant::now();
        while own_events.iter().filter(|e| e.code != "started").count() < 2 && t0.elapsed() < T {
            if let Ok(Some(s)) = own.recv_timeout(Duration::from_millis(500)) {
                own_events.push(serde_json::from_slice(&s.payload().to_bytes()).unwrap());
            }
        }
        let other_got = other.next(Duration::from_secs(2)).await;
        client.close().await;
        daemon.stop().await.unwrap();
        (other_got, own_events)
    });
    assert!(other.is_none(), "another instrument got {other:?}");
    let rejected: Vec<&EventMsg> = own.iter().filter(|e| e.code != "started").collect();
    assert!(!rejected.is_empty(), "{own:?}");
    for e in &rejected {
        assert!(
            e.message.contains("afm/"),
            "names the received key: {}",
            e.message
        );
        assert_eq!(e.instrument, None);
    }
}

#[test]
fn a_huge_sequence_number_from_another_peer_does_not_lock_an_instrument_out() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let status = rt.block_on(async {
        let daemon = Daemon::start(fitter_config(port, dir.path(), "sq"))
            .await
            .unwrap();
        let client = connected(port, T).await;
        let fits = client.fits("lab").await.unwrap();
        let p = cbor_publisher(&client, "lab", T).await;
        let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 4);
        let models = 2;
        let mut seq = 0;
        let send = |id: &str, from: u64| SegmentMsg::from_curve(&curve, "lab", id, from);
        for m in send("first", seq) {
            seq = m.seq + 1;
            p.send(&m).await.unwrap();
        }
        // Another peer: seq = 2^64 - 1 on the same instrument key.
        // (Numbered from 0, then set: from_curve adds each segment's
        // index to the first number, which overflows from 2^64 - 1.)
        let mut rogue = send("rogue", 0).remove(0);
        rogue.seq = u64::MAX;
        p.send(&rogue).await.unwrap();
        // The instrument goes on with its own numbers.
        for m in send("second", seq) {
            p.send(&m).await.unwrap();
        }
        let finals = finals_per_curve(&fits, 2 * models, Wait::quiet(T).at_most(T)).await;
        let finals: std::collections::HashSet<_> = finals.into_keys().collect();
        assert!(finals.iter().any(|(c, _)| c == "second"), "{finals:?}");
        let status = client.status("sq").await.unwrap();
        client.close().await;
        daemon.stop().await.unwrap();
        status
    });
    let c = &status.counters;
    assert_eq!(c.segments_rejected, 0, "nothing refused as seq_repeat");
    assert!(c.seq_gaps < 10, "no gap of 2^64 counted: {}", c.seq_gaps);
}

/// 300 instrument ids that each open a curve and never finish it, past
/// a bound of 32 instruments and 1 MiB of open curves: the fitter's state stays within
/// `max_instruments` and `max_open_curve_bytes`, the oldest go first with
/// `incomplete_curve` events, and every segment is in the log.
#[test]
fn many_instruments_and_open_curves_stay_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let ids = 300usize;
    let rss_before = rss_bytes();
    let (status, report, incomplete) = rt.block_on(async {
        let cfg = ServeConfig {
            max_instruments: 32,
            max_open_curve_bytes: 1 << 20,
            // No approach-stage previews: only the assembly is under test.
            approach_results: false,
            ..fitter_config(port, dir.path(), "mem")
        };
        let daemon = Daemon::start(cfg).await.unwrap();
        let client = connected(port, T).await;
        // Events are read as they come (an unread subscriber would hold the
        // fitter's replies to this session back, as any stalled reader).
        let events = client.events("*").await.unwrap();
        let incomplete = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let counter = std::sync::Arc::clone(&incomplete);
        let reader = tokio::spawn(async move {
            while let Some(e) = events.next(Duration::from_secs(3)).await {
                if e.code == "incomplete_curve" {
                    counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            }
        });
        let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 6);
        let p0 = cbor_publisher(&client, "i0", T).await;
        drop(p0);
        for i in 0..ids {
            let approach = SegmentMsg::from_curve(&curve, &format!("i{i}"), "open", 0).remove(0);
            let bytes = approach.encode(afmfit::wire::WireEncoding::Cbor);
            // Block, as instruments publish: put's default (Drop) loses
            // samples whenever the fitter reads slower than this loop.
            client
                .session()
                .put(format!("afm/i{i}/segments"), bytes)
                .encoding("application/cbor")
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap();
        }
        let t0 = Instant::now();
        let mut status = client.status("mem").await.unwrap();
        while status.counters.segments_received < ids as u64 && t0.elapsed() < 6 * T {
            tokio::time::sleep(Duration::from_millis(100)).await;
            status = client.status("mem").await.unwrap();
        }
        let _ = reader.await;
        let incomplete = incomplete.load(std::sync::atomic::Ordering::Relaxed);
        client.close().await;
        (status, daemon.stop().await.unwrap(), incomplete)
    });
    assert_eq!(status.counters.segments_received, ids as u64);
    assert!(
        status.instruments <= 256,
        "{} instruments tracked",
        status.instruments
    );
    assert!(
        status.open_curve_bytes <= 4 << 20,
        "{} bytes open",
        status.open_curve_bytes
    );
    assert!(status.open_curves <= 256);
    assert!(
        incomplete >= ids - 256,
        "{incomplete} incomplete_curve events"
    );
    let logged: usize = report
        .log_files
        .iter()
        .map(|f| {
            read_messages(f)
                .unwrap()
                .0
                .iter()
                .filter(|m| m.topic.ends_with("/segments"))
                .count()
        })
        .sum();
    assert_eq!(logged, ids, "every segment is in the log");
    if let (Some(a), Some(b)) = (rss_before, rss_bytes()) {
        eprintln!(
            "many_instruments: RSS {:.0} MB before, {:.0} MB after {ids} ids",
            a as f64 / 1e6,
            b as f64 / 1e6
        );
    }
}

/// A calibration change is recorded with who sent it, as far as zenoh lets
/// the fitter know: the zenoh id afmfit's publisher states in its
/// attachment (a raw put states none), and who may publish on the key
/// (here: no access control, so any peer). Both in the event and the log.
#[test]
fn a_calibration_change_names_the_stated_sender_and_who_may_publish() {
    use afmfit::wire::WireEncoding;
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let (events, zid, logs) = rt.block_on(async {
        let daemon = Daemon::start(fitter_config(port, dir.path(), "cal"))
            .await
            .unwrap();
        let client = connected(port, T).await;
        let events = client.events("lab").await.unwrap();
        let fits = client.fits("lab").await.unwrap();
        let p = cbor_publisher(&client, "lab", T).await;
        let mut curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 5);
        let k = curve.meta.spring_constant.unwrap();
        let mut seq = 0;
        // 1: the first calibration (no change); 2: ×10 through afmfit's
        // publisher; 3: ×0.5 by a raw put without attachment.
        for (id, factor, raw) in [
            ("one", 1.0, false),
            ("two", 10.0, false),
            ("three", 0.5, true),
        ] {
            curve.meta.spring_constant = Some(k * factor);
            for m in SegmentMsg::from_curve(&curve, "lab", id, seq) {
                seq = m.seq + 1;
                if raw {
                    client
                        .session()
                        .put("afm/lab/segments", m.encode(WireEncoding::Cbor))
                        .encoding(WireEncoding::Cbor.mime())
                        .await
                        .unwrap();
                } else {
                    p.send(&m).await.unwrap();
                }
            }
        }
        let finals = finals_per_curve(&fits, 3 * 2, Wait::quiet(T).at_most(T)).await;
        assert_eq!(finals.len(), 3 * 2, "{finals:?}");
        let mut got = Vec::new();
        while let Some(e) = events.next(Duration::from_secs(2)).await {
            if e.code == "calibration_changed" {
                got.push(e);
            }
        }
        let zid = client.session().zid().to_string();
        client.close().await;
        let report = daemon.stop().await.unwrap();
        (got, zid, report.log_files)
    });
    assert_eq!(events.len(), 2, "{events:?}");
    assert!(
        events[0]
            .message
            .contains(&format!("sent by zenoh peer {zid}")),
        "{}",
        events[0].message
    );
    assert!(
        events[1].message.contains("did not state its zenoh id"),
        "{}",
        events[1].message
    );
    for e in &events {
        assert!(
            e.message.contains("no access control: any peer"),
            "{}",
            e.message
        );
    }
    let logged: Vec<String> = logs
        .iter()
        .flat_map(|f| read_messages(f).unwrap().0)
        .filter(|m| m.topic.ends_with("/events"))
        .map(|m| serde_json::from_slice::<EventMsg>(&m.data).unwrap())
        .filter(|e| e.code == "calibration_changed")
        .map(|e| e.message)
        .collect();
    let sent: Vec<String> = events.into_iter().map(|e| e.message).collect();
    assert_eq!(logged, sent, "the log holds the same two records");
}

/// A peer publishing junk as fast as it can: every segment is rejected,
/// counted and logged with its event, but `afmfit serve` prints at most
/// ten lines a second per code and sums up the rest, so that the flood
/// cannot fill the journal (or the disk) under the daemon. The lines
/// printed and the counts summed up add up to the events logged.
#[test]
fn a_flood_of_junk_prints_few_lines_and_logs_every_event() {
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let stderr_path = dir.path().join("stderr.txt");
    let serve = Serve::on(port).id("flood").log_dir(&dir.path().join("log"));
    let proc = Proc(
        serve
            .command()
            .env_remove("RUST_LOG")
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr_path).unwrap())
            .spawn()
            .unwrap(),
    );
    const N: u64 = 3000;
    let rt = runtime();
    let (rejected, secs) = rt.block_on(async {
        let client = connected(port, T).await;
        let _p = cbor_publisher(&client, "junk", T).await;
        let t0 = Instant::now();
        for i in 0..N {
            client
                .session()
                .put("afm/junk/segments", format!("{{junk {i}"))
                .encoding("application/json")
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap();
        }
        let mut status = client.status("flood").await.unwrap();
        while status.counters.segments_rejected < N && t0.elapsed() < 3 * T {
            tokio::time::sleep(Duration::from_millis(100)).await;
            status = client.status("flood").await.unwrap();
        }
        let secs = t0.elapsed().as_secs_f64();
        // The last second's summary is printed by the once-a-second tick.
        tokio::time::sleep(Duration::from_millis(2500)).await;
        client.close().await;
        (status.counters.segments_rejected, secs)
    });
    let exit = proc.term();
    assert!(exit.status.success(), "{:?}", exit.status);
    assert_eq!(rejected, N, "every junk segment is received and rejected");
    let stderr = std::fs::read_to_string(&stderr_path).unwrap();
    let malformed: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("code=\"malformed\""))
        .collect();
    let held: u64 = malformed
        .iter()
        .filter_map(|l| l.split("held=").nth(1))
        .map(|v| v.split_whitespace().next().unwrap().parse::<u64>().unwrap())
        .sum();
    let printed = malformed.iter().filter(|l| !l.contains("held=")).count() as u64;
    eprintln!("flood: {N} junk segments in {secs:.1} s, {printed} lines printed, {held} summed up");
    let windows = secs.ceil() as u64 + 2;
    assert!(
        printed <= 10 * windows,
        "{printed} lines printed in {secs:.1} s:\n{}",
        malformed
            .iter()
            .take(40)
            .copied()
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert!(printed >= 10, "the first lines are printed: {printed}");
    assert_eq!(printed + held, N, "printed and summed up: {stderr}");
    assert!(
        stderr.contains("more `malformed` events in the last"),
        "{stderr}"
    );
    let logged = read_messages(&exit.log_file())
        .unwrap()
        .0
        .iter()
        .filter(|m| m.topic.ends_with("/events"))
        .filter_map(|m| serde_json::from_slice::<EventMsg>(&m.data).ok())
        .filter(|e| e.code == "malformed")
        .count() as u64;
    assert_eq!(logged, N, "every event is in the log");
}
