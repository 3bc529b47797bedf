//! The streaming fitter end to end over real zenoh sessions on loopback:
//! the daemon in this process or as `afmfit serve`, curves published as
//! segments, fits received, the MCAP log read back.

use super::util::{
    cbor_publisher, collect_finals, connected, fitter_config, free_port, runtime, Fits, Serve, Wait,
};
use afmfit::curve::Curve;
use afmfit::daemon::client::Client;
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::formats::{read_path, ReadOptions};
use afmfit::mcap_log::{read_messages, summarize};
use afmfit::pipeline::run_curve;
use afmfit::wire::{EventMsg, FitMsg, SegmentMsg, Stage, WireEncoding};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);

/// The shipped real curves (one of them a stepped ramp script: approach,
/// hold, approach, hold, retract, hold, retract; one with a hold) and
/// example curves, plus synthetic ones.
fn curves() -> Vec<Curve> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut out = Vec::new();
    for p in [
        "tests/data/fmt-jpk-fd_spot3-0192.jpk-force",
        "tests/data/nanoscopepy_Script.spm",
        "tests/data/nanoscopepy_ForceHold.spm",
        "examples/data/synth_001.csv",
        "examples/data/synth_002.csv",
        "examples/data/synth_003.csv",
        "examples/data/synth_004.csv",
    ] {
        out.extend(read_path(&root.join(p), &ReadOptions::default()).unwrap());
    }
    for seed in 10..16 {
        let mut c = afmfit::synth::synthesize(&afmfit::synth::SynthParams::varied(seed), seed);
        c.source = format!("synth:{seed}");
        out.push(c);
    }
    out
}

/// Every field but the wall time of the fit.
fn same_result(a: &afmfit::fit::FitRow, b: &afmfit::fit::FitRow) -> bool {
    let (mut a, mut b) = (a.clone(), b.clone());
    a.fit_time_s = 0.0;
    b.fit_time_s = 0.0;
    // Bitwise: f64 equality plus the same NaN-free serialisation.
    serde_json::to_string(&a).unwrap() == serde_json::to_string(&b).unwrap()
}

/// Real and synthetic curves, JSON and CBOR: every final fit equals the
/// batch pipeline's to the last bit; the log holds every segment byte for
/// byte, every fit as published, schemas and the run metadata.
#[test]
fn daemon_fits_equal_batch_and_log_is_byte_exact() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = fitter_config(port, dir.path(), "t1");
    let opts = cfg.pipeline.clone();
    let models = opts.fits.len();
    let curves = curves();
    let rt = runtime();
    let (sent, finals, all, report) = rt.block_on(async {
        let daemon = Daemon::start(cfg).await.unwrap();
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let mut sent: Vec<(String, Vec<u8>)> = Vec::new();
        let mut seq = 0;
        for (inst, enc) in [
            ("json-inst", WireEncoding::Json),
            ("cbor-inst", WireEncoding::Cbor),
        ] {
            let p = client.segment_publisher(inst, enc).await.unwrap();
            p.wait_matching(T).await.unwrap();
            for c in &curves {
                let id = format!("{}#{}", c.source, c.index);
                for m in SegmentMsg::from_curve(c, inst, &id, seq) {
                    seq += 1;
                    let bytes = m.encode(enc);
                    p.send_raw(bytes.clone(), enc.mime()).await.unwrap();
                    sent.push((p.key().to_string(), bytes));
                }
            }
        }
        let Fits { finals, all } =
            collect_finals(&fits, 2 * curves.len() * models, Wait::quiet(T)).await;
        client.close().await;
        let report = daemon.stop().await.unwrap();
        (sent, finals, all, report)
    });
    assert_eq!(
        finals.len(),
        2 * curves.len() * models,
        "every curve and model got a final fit"
    );
    // Equal to the batch pipeline.
    let batch: HashMap<(String, String), Vec<afmfit::fit::FitRow>> = curves
        .iter()
        .map(|c| {
            let rows = run_curve(c, &opts).iter().map(Into::into).collect();
            ((c.source.clone(), c.index.to_string()), rows)
        })
        .collect();
    for f in &finals {
        let key = (f.source.clone().unwrap(), f.curve_index.to_string());
        let want = batch[&key]
            .iter()
            .find(|r| r.model == f.result.model)
            .unwrap();
        assert!(
            same_result(&f.result, want),
            "{} {}: {:?} vs {:?}",
            f.curve_id,
            f.result.model,
            f.result,
            want
        );
    }
    assert!(finals.iter().filter(|f| f.result.is_ok()).count() >= finals.len() - 2);
    // Every segment of every curve was taken (none refused as an orphan
    // after a retract that is not the last segment), and each curve got at
    // most one approach-stage fit per model.
    assert!(
        curves.iter().any(|c| c.segments.len() > 4),
        "a stepped ramp is among the curves"
    );
    assert_eq!(report.status.counters.segments_rejected, 0);
    assert_eq!(report.status.counters.segments_received, sent.len() as u64);
    let mut previews: HashMap<(&str, &str, &str), usize> = HashMap::new();
    for f in all.iter().filter(|f| f.stage == Stage::Approach) {
        *previews
            .entry((&f.instrument, &f.curve_id, &f.result.model))
            .or_default() += 1;
    }
    assert!(previews.values().all(|&n| n == 1), "{previews:?}");
    // And equal to the `afmfit fit` command on the shipped files, field by
    // field as JSON (every f64 exact), the fit's wall time aside.
    let files: Vec<String> = curves
        .iter()
        .map(|c| c.source.clone())
        .filter(|s| !s.starts_with("synth:"))
        .collect();
    let table = dir.path().join("batch.jsonl");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_afmfit"))
        .args(["fit", "-q", "-m", "kvm", "-m", "hertz_para", "-o"])
        .arg(&table)
        .args(&files)
        .status()
        .unwrap();
    assert!(status.success());
    let mut compared = 0;
    for line in std::fs::read_to_string(&table).unwrap().lines() {
        let row: serde_json::Value = serde_json::from_str(line).unwrap();
        for f in finals.iter().filter(|f| {
            f.source.as_deref() == row["source"].as_str()
                && Some(f.curve_index) == row["curve"].as_u64()
                && f.result.model == row["model"].as_str().unwrap()
        }) {
            let serde_json::Value::Object(fields) = serde_json::to_value(&f.result).unwrap() else {
                panic!()
            };
            for (k, v) in fields.iter().filter(|(k, _)| *k != "fit_time_s") {
                let want = row.get(k).unwrap_or(&serde_json::Value::Null);
                assert_eq!(v, want, "{} {} {k}", f.curve_id, f.result.model);
            }
            compared += 1;
        }
    }
    assert_eq!(
        compared,
        2 * files.len() * models,
        "JSON and CBOR copy of each"
    );
    // Per instrument, results leave in arrival order.
    // Per instrument: finals leave in arrival order, previews too, and a
    // curve's preview never after its final.
    for inst in ["json-inst", "cbor-inst"] {
        for stage in [Stage::Approach, Stage::Final] {
            let seqs: Vec<u64> = all
                .iter()
                .filter(|f| f.instrument == inst && f.stage == stage)
                .map(|f| f.seq)
                .collect();
            assert!(
                seqs.windows(2).all(|w| w[0] <= w[1]),
                "{inst} {stage:?}: {seqs:?}"
            );
        }
        for (i, f) in all
            .iter()
            .enumerate()
            .filter(|(_, f)| f.stage == Stage::Approach)
        {
            assert!(
                !all[..i].iter().any(|g| g.stage == Stage::Final
                    && g.curve_id == f.curve_id
                    && g.instrument == f.instrument),
                "{inst}: preview of {} after its final",
                f.curve_id
            );
        }
    }
    // The log.
    assert_eq!(report.log_files.len(), 1);
    let path = &report.log_files[0];
    let summary = summarize(path).unwrap();
    assert!(summary.finished);
    assert!(summary
        .metadata
        .iter()
        .any(|(n, e)| n == "afmfit" && e.contains_key("config")));
    let (messages, _, stopped) = read_messages(path).unwrap();
    assert_eq!(stopped, None);
    let logged: Vec<(String, Vec<u8>)> = messages
        .iter()
        .filter(|m| m.topic.ends_with("/segments"))
        .map(|m| (m.topic.trim_start_matches('/').to_string(), m.data.clone()))
        .collect();
    assert_eq!(logged, sent, "every segment logged byte for byte, in order");
    for m in messages.iter().filter(|m| m.topic.ends_with("/segments")) {
        let json = m.topic.contains("json-inst");
        assert_eq!(m.message_encoding, if json { "json" } else { "cbor" });
        assert_eq!(m.schema_name.as_deref(), json.then_some("afmfit.Segment"));
    }
    let logged_fits: Vec<FitMsg> = messages
        .iter()
        .filter(|m| m.topic.contains("/fits/"))
        .map(|m| {
            assert_eq!(m.schema_name.as_deref(), Some("afmfit.Fit"));
            serde_json::from_slice(&m.data).unwrap()
        })
        .collect();
    assert_eq!(
        logged_fits, all,
        "every fit published is logged as published"
    );
    let curves_logged = messages
        .iter()
        .filter(|m| m.topic.contains("/fitted/"))
        .count();
    assert!(curves_logged >= finals.iter().filter(|f| f.result.is_ok()).count());
    // Schemas validate what was logged.
    let fit_schema = afmfit::wire::schema::by_name("afmfit.Fit").unwrap();
    let v = jsonschema::validator_for(&serde_json::from_str(&fit_schema.json).unwrap()).unwrap();
    for m in messages.iter().filter(|m| m.topic.contains("/fits/")) {
        assert!(v.is_valid(&serde_json::from_slice(&m.data).unwrap()));
    }
}

/// The events `queryables_config_changes_and_bad_input` causes, one each.
const WANTED_EVENTS: [&str; 7] = [
    "config_changed",
    "config_rejected",
    "malformed",
    "unknown_encoding",
    "schema_version",
    "orphan_segment",
    "key_mismatch",
];

/// Status and config queryables, the liveliness token, run-time changes of
/// the pipeline (logged, announced), refused changes with a reason, and
/// bad input answered with events while good curves go on.
#[test]
fn queryables_config_changes_and_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 3);
    let (events, report, finals) = rt.block_on(async {
        let daemon = Daemon::start(ServeConfig {
            allow_config_changes: true,
            ..fitter_config(port, dir.path(), "t2")
        })
        .await
        .unwrap();
        let client = Client::connect(&[format!("tcp/127.0.0.1:{port}")], "afm")
            .await
            .unwrap();
        assert_eq!(
            client.wait_for_fitter(T).await.unwrap(),
            vec!["t2".to_string()]
        );
        let fits = client.fits("*").await.unwrap();
        let events = client.events("*").await.unwrap();
        // Change the pipeline at run time: only the Ding model from now on.
        let cfg = client
            .configure("t2", r#"{"fits": [{"model": "ding"}]}"#)
            .await
            .unwrap();
        assert_eq!(cfg["fits"][0]["model"], "ding");
        let e = client
            .configure("t2", r#"{"fits": [{"model": "banana"}]}"#)
            .await
            .unwrap_err();
        assert!(e.contains("banana"), "{e}");
        let p = client
            .segment_publisher("lab", WireEncoding::Json)
            .await
            .unwrap();
        p.wait_matching(T).await.unwrap();
        // Bad input first.
        p.send_raw(b"{not json".to_vec(), "application/json")
            .await
            .unwrap();
        p.send_raw(b"plain words".to_vec(), "text/plain")
            .await
            .unwrap();
        let mut wrong = SegmentMsg::from_curve(&curve, "lab", "v", 0).remove(0);
        wrong.schema_version = 9;
        p.send(&wrong).await.unwrap();
        let mut orphan = SegmentMsg::from_curve(&curve, "lab", "orphan", 1).remove(1);
        orphan.seq = 1;
        p.send(&orphan).await.unwrap();
        let other = SegmentMsg::from_curve(&curve, "elsewhere", "k", 2).remove(0);
        p.send(&other).await.unwrap();
        // Then a good curve, seq continuing.
        for m in SegmentMsg::from_curve(&curve, "lab", "good", 3) {
            p.send(&m).await.unwrap();
        }
        let finals = collect_finals(&fits, 1, Wait::quiet(T)).await.finals;
        let status = client.status("t2").await.unwrap();
        assert_eq!(status.counters.segments_received, 7);
        assert_eq!(status.counters.segments_rejected, 5);
        assert_eq!(status.counters.curves_completed, 1);
        assert!(!status.last_errors.is_empty());
        // The configuration is on the config queryable, not in the status
        // (which the viewer role reads).
        assert_eq!(
            client.configure("t2", "").await.unwrap()["fits"][0]["model"],
            "ding"
        );
        // Until the seven events of the test are in (whatever else comes:
        // the fitter's `started`, where it is published after this
        // subscriber was declared, as on a busy box).
        let mut got: Vec<EventMsg> = Vec::new();
        let t0 = Instant::now();
        while !WANTED_EVENTS
            .iter()
            .all(|w| got.iter().any(|e| e.code == *w))
            && t0.elapsed() < T
        {
            if let Some(e) = events.next(Duration::from_secs(2)).await {
                got.push(e);
            }
        }
        client.close().await;
        (got, daemon.stop().await.unwrap(), finals)
    });
    assert_eq!(finals.len(), 1);
    assert_eq!(finals[0].result.model, "ding");
    assert_eq!(finals[0].result.status, "ok");
    let codes: Vec<&str> = events.iter().map(|e| e.code.as_str()).collect();
    for want in WANTED_EVENTS {
        assert!(codes.contains(&want), "{want} not in {codes:?}");
    }
    let orphan = events.iter().find(|e| e.code == "orphan_segment").unwrap();
    assert_eq!(orphan.curve_id.as_deref(), Some("orphan"));
    assert!(orphan.message.contains("lab/orphan"), "{}", orphan.message);
    // Nothing received is lost from the log: all seven segments, bad ones
    // included, and the config change as a metadata record and an event.
    let (messages, metadata, _) = read_messages(&report.log_files[0]).unwrap();
    let segs: Vec<_> = messages
        .iter()
        .filter(|m| m.topic == "/afm/lab/segments")
        .collect();
    assert_eq!(segs.len(), 7);
    assert_eq!(segs[0].data, b"{not json");
    assert_eq!(segs[1].message_encoding, "text/plain");
    assert!(metadata.iter().any(|(n, _)| n == "afmfit_config_change"));
    let logged_events: Vec<EventMsg> = messages
        .iter()
        .filter(|m| m.topic.ends_with("/events"))
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert!(logged_events.iter().any(|e| e.code == "config_changed"));
}

/// `afmfit serve` as its own process, killed with SIGKILL while curves
/// arrive: at restart the unfinished log is recovered into a readable
/// file that holds everything up to the last second before the kill; a
/// SIGTERM then stops the second run with a finished file.
#[test]
fn kill_9_then_restart_recovers_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let serve = Serve::on(port).id("k9").log_dir(dir.path());
    let mut first = serve.spawn();
    let rt = runtime();
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 4);
    let (sent_before_last_second, sent_total) = rt.block_on(async {
        let client = connected(port, T).await;
        let p = cbor_publisher(&client, "k", T).await;
        let t0 = Instant::now();
        let mut stamps = Vec::new();
        let mut seq = 0;
        let mut i = 0;
        while t0.elapsed() < Duration::from_millis(3000) {
            for m in SegmentMsg::from_curve(&curve, "k", &format!("c{i}"), seq) {
                seq += 1;
                p.send(&m).await.unwrap();
                stamps.push(Instant::now());
            }
            i += 1;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // A moment for the last ones to arrive, then the kill.
        tokio::time::sleep(Duration::from_millis(100)).await;
        let kill_at = Instant::now();
        first.kill();
        client.close().await;
        let before = stamps
            .iter()
            // The log flushes every second; 0.4 s of slack for a busy
            // machine (CI runs the other tests beside this one).
            .filter(|t| kill_at.duration_since(**t) > Duration::from_millis(1400))
            .count();
        (before, stamps.len())
    });
    let unfinished: Vec<PathBuf> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(unfinished.len(), 1, "{unfinished:?}");
    assert!(!afmfit::mcap_log::reader::is_finished(&unfinished[0]).unwrap());
    // Restart: recovery runs first.
    let second = serve.spawn();
    let t0 = Instant::now();
    let recovered = loop {
        let found: Vec<PathBuf> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().ends_with(".recovered.mcap"))
            .collect();
        if let Some(p) = found.first() {
            break p.clone();
        }
        assert!(t0.elapsed() < T, "no recovered file");
        std::thread::sleep(Duration::from_millis(50));
    };
    let s = summarize(&recovered).unwrap();
    assert!(s.finished);
    let segs = s
        .channels
        .iter()
        .find(|c| c.topic == "/afm/k/segments")
        .map_or(0, |c| c.count) as usize;
    assert!(
        segs >= sent_before_last_second && segs <= sent_total,
        "recovered {segs} segments; {sent_before_last_second} were sent more than 1.4 s before the kill, {sent_total} in all"
    );
    // A clean stop of the second run finishes its file.
    let file = second.term().log_file();
    assert!(summarize(&file).unwrap().finished, "{}", file.display());
}

/// Bad samples (empty, one point, NaN, no contact, absurd metadata) and an
/// oversized message: each is logged raw, answered with an event naming
/// the curve and the reason, counted; the fitter goes on and fits the good
/// curve that follows. Then the log directory disappears: fitting and
/// publishing go on, the status reports the log error, and logging
/// resumes in a new file once the directory is back.
#[test]
fn bad_samples_and_a_vanishing_log_directory() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let port = free_port();
    let cfg = ServeConfig {
        max_message_bytes: 200_000,
        ..fitter_config(port, &logs, "t3")
    };
    let good = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 8);
    let rt = runtime();
    rt.block_on(async {
        let daemon = Daemon::start(cfg).await.unwrap();
        let client = connected(port, T).await;
        let events = client.events("*").await.unwrap();
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "lab", T).await;
        let mut seq = 0;
        let mut send = |m: SegmentMsg| {
            let mut m = m;
            m.seq = seq;
            seq += 1;
            m
        };
        let approach = |id: &str| SegmentMsg::from_curve(&good, "lab", id, 0).remove(0);
        let mut cases = Vec::new();
        // Every sample column of a segment message.
        let columns = |m: &mut SegmentMsg, f: &dyn Fn(&mut Vec<f64>)| {
            [
                &mut m.time_s,
                &mut m.height_measured_m,
                &mut m.force_N,
                &mut m.tip_position_m,
                &mut m.deflection_m,
            ]
            .into_iter()
            .flatten()
            .for_each(f)
        };
        let mut m = approach("empty");
        columns(&mut m, &|c| c.clear());
        m.last = Some(true);
        cases.push((m, "empty"));
        let mut m = approach("one-point");
        columns(&mut m, &|c| c.truncate(1));
        m.last = Some(true);
        cases.push((m, "too_few_points"));
        let mut m = approach("nan");
        if let Some(f) = m.force_N.as_mut() {
            f.iter_mut().for_each(|x| *x = f64::NAN);
        }
        m.deflection_m = None;
        m.last = Some(true);
        cases.push((m, "nan"));
        let mut m = approach("flat");
        if let Some(f) = m.force_N.as_mut() {
            f.iter_mut().for_each(|x| *x = 1e-12);
        }
        m.deflection_m = None;
        m.last = Some(true);
        cases.push((m, "no_contact"));
        let mut m = approach("absurd");
        m.speed_m_per_s = Some(3e3);
        m.last = Some(true);
        cases.push((m, "absurd_metadata"));
        for (m, _) in &cases {
            p.send(&send(m.clone())).await.unwrap();
        }
        // Oversized: 30,000 samples per column is ~1 MB of CBOR.
        let mut big = approach("big");
        big.force_N = Some(vec![0.0; 30_000]);
        big.height_measured_m = Some(vec![0.0; 30_000]);
        big.time_s = None;
        big.tip_position_m = None;
        big.deflection_m = None;
        p.send(&send(big)).await.unwrap();
        for m in SegmentMsg::from_curve(&good, "lab", "good", 0) {
            p.send(&send(m)).await.unwrap();
        }
        let mut got: Vec<EventMsg> = Vec::new();
        let t0 = Instant::now();
        while got.iter().filter(|e| e.code == "fit_failed").count() < cases.len()
            && t0.elapsed() < T
        {
            if let Some(e) = events.next(Duration::from_secs(1)).await {
                got.push(e);
            }
        }
        for (m, want) in &cases {
            let e = got
                .iter()
                .find(|e| e.curve_id.as_deref() == Some(m.curve_id.as_str()))
                .unwrap_or_else(|| panic!("no event for {}: {got:?}", m.curve_id));
            assert_eq!(e.code, "fit_failed");
            assert!(
                e.message.contains(&format!("lab/{}", m.curve_id)),
                "{}",
                e.message
            );
            assert!(e.message.contains(want), "{want}: {}", e.message);
        }
        // Waited for up to T in all: on a busy box it may come seconds
        // after the others.
        while !got.iter().any(|e| e.code == "too_large") && t0.elapsed() < T {
            if let Some(e) = events.next(Duration::from_secs(1)).await {
                got.push(e);
            }
        }
        let codes: Vec<&str> = got.iter().map(|e| e.code.as_str()).collect();
        let big = got
            .iter()
            .find(|e| e.code == "too_large")
            .unwrap_or_else(|| panic!("no too_large event: {codes:?}"));
        assert!(big.message.contains("max_message_bytes"), "{}", big.message);
        let finals = collect_finals(&fits, 2 * (cases.len() + 1), Wait::quiet(T))
            .await
            .finals;
        let ok: Vec<_> = finals.iter().filter(|f| f.curve_id == "good").collect();
        assert_eq!(ok.len(), 2);
        assert!(ok.iter().all(|f| f.result.is_ok()), "{ok:?}");
        let st = client.status("t3").await.unwrap();
        assert_eq!(st.counters.segments_received, cases.len() as u64 + 3);
        assert_eq!(st.counters.segments_rejected, 1);
        assert_eq!(st.counters.fits_failed, 2 * cases.len() as u64);

        // The log directory vanishes.
        let first_file = daemon.log_file().unwrap();
        std::fs::remove_dir_all(&logs).unwrap();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        for m in SegmentMsg::from_curve(&good, "lab", "while-gone", seq) {
            seq += 1;
            p.send(&m).await.unwrap();
        }
        let finals = collect_finals(&fits, 2, Wait::quiet(T)).await.finals;
        assert_eq!(
            finals.len(),
            2,
            "fitting and publishing go on without a log"
        );
        let st = client.status("t3").await.unwrap();
        assert!(st.log.errors > 0, "{:?}", st.log);
        assert!(st.log.last_error.is_some());
        // It comes back.
        std::fs::create_dir_all(&logs).unwrap();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        for m in SegmentMsg::from_curve(&good, "lab", "after", seq) {
            p.send(&m).await.unwrap();
        }
        let finals = collect_finals(&fits, 2, Wait::quiet(T)).await.finals;
        assert_eq!(finals.len(), 2);
        client.close().await;
        let report = daemon.stop().await.unwrap();
        let last = report.log_files.last().unwrap();
        assert_ne!(last, &first_file);
        let (messages, _, _) = read_messages(last).unwrap();
        let segs: Vec<SegmentMsg> = messages
            .iter()
            .filter(|m| m.topic == "/afm/lab/segments")
            .map(|m| SegmentMsg::decode(&m.data, WireEncoding::Cbor).unwrap())
            .collect();
        assert!(
            segs.iter().any(|s| s.curve_id == "after"),
            "logging resumed"
        );
    });
}

/// The log's chunk compression is a choice: a fitter logging with each of
/// `none`, `lz4` and `zstd` writes files whose chunks say so, and both the
/// crate's reader and Python's `mcap` (where the interop venv can be made)
/// read every segment back byte for byte.
#[test]
fn log_compression_none_lz4_zstd_is_read_back_here_and_in_python() {
    use afmfit::mcap_log::LogCompression;
    let dir = tempfile::tempdir().unwrap();
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 3);
    let topic = "/afm/lc/segments";
    let python = super::util::python_venv("log_compression (Python reader)");
    let rt = runtime();
    for compression in LogCompression::ALL {
        let name = compression.name();
        let port = free_port();
        let cfg = ServeConfig {
            log_compression: compression,
            ..fitter_config(port, &dir.path().join(name), &format!("lc-{name}"))
        };
        let models = cfg.pipeline.fits.len();
        let (sent, files) = rt.block_on(async {
            let daemon = Daemon::start(cfg).await.unwrap();
            let client = connected(port, T).await;
            let fits = client.fits("lc").await.unwrap();
            let p = cbor_publisher(&client, "lc", T).await;
            let mut sent = Vec::new();
            let mut seq = 0;
            for i in 0..3 {
                for m in SegmentMsg::from_curve(&curve, "lc", &format!("c{i}"), seq) {
                    seq = m.seq + 1;
                    let bytes = m.encode(WireEncoding::Cbor);
                    p.send_raw(bytes.clone(), WireEncoding::Cbor.mime())
                        .await
                        .unwrap();
                    sent.push(bytes);
                }
            }
            let finals = collect_finals(&fits, 3 * models, Wait::quiet(T))
                .await
                .finals;
            assert_eq!(finals.len(), 3 * models, "{name}: every curve fitted");
            assert!(finals.iter().all(|f| f.result.is_ok()), "{name}");
            client.close().await;
            (sent, daemon.stop().await.unwrap().log_files)
        });
        assert_eq!(files.len(), 1, "{name}: {files:?}");
        let file = &files[0];
        // The chunks are compressed as asked (the MCAP summary's chunk
        // indexes name it; "" is none).
        let bytes = std::fs::read(file).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(!summary.chunk_indexes.is_empty(), "{name}: chunked");
        let want = if compression == LogCompression::None {
            ""
        } else {
            name
        };
        for c in &summary.chunk_indexes {
            assert_eq!(c.compression, want, "{name}: chunk compression");
        }
        // The crate's reader: every segment, byte for byte, and the fits.
        let (messages, metadata, stopped) = read_messages(file).unwrap();
        assert_eq!(stopped, None, "{name}");
        let logged: Vec<&[u8]> = messages
            .iter()
            .filter(|m| m.topic == topic)
            .map(|m| &m.data[..])
            .collect();
        assert_eq!(logged.len(), sent.len(), "{name}: every segment logged");
        assert!(
            logged.iter().zip(&sent).all(|(l, s)| *l == &s[..]),
            "{name}: segments byte for byte"
        );
        let logged_fits = messages
            .iter()
            .filter(|m| m.topic.starts_with("/afm/lc/fits/"))
            .count();
        assert!(logged_fits >= 3 * models, "{name}: {logged_fits} fits");
        assert!(metadata.iter().any(|(n, _)| n == "afmfit"), "{name}");
        // Python's reader, where the venv is there.
        if let Some(venv) = &python {
            let out_path = dir.path().join(format!("{name}.py.bin"));
            let out = std::process::Command::new(venv.join("bin/python"))
                .arg("-c")
                .arg(PY_SEGMENTS)
                .arg(file)
                .arg(topic)
                .arg(&out_path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{name}: Python mcap: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let said = String::from_utf8_lossy(&out.stdout);
            assert_eq!(
                said.trim(),
                format!("{want} {}", sent.len()).trim(),
                "{name}: Python sees the chunk compression and every segment"
            );
            assert_eq!(
                std::fs::read(&out_path).unwrap(),
                sent.concat(),
                "{name}: Python reads the segments byte for byte"
            );
        }
    }
}

/// Python: prints the chunk compressions and the number of messages on
/// `argv[2]` in `argv[1]`, and writes their payloads, concatenated, to
/// `argv[3]`.
const PY_SEGMENTS: &str = r#"
import sys
from mcap.reader import make_reader
path, topic, out = sys.argv[1], sys.argv[2], sys.argv[3]
with open(path, "rb") as f:
    r = make_reader(f)
    comps = sorted({c.compression for c in r.get_summary().chunk_indexes})
    data = [m.data for _, _, m in r.iter_messages(topics=[topic], log_time_order=False)]
with open(out, "wb") as o:
    o.write(b"".join(data))
print(",".join(comps), len(data))
"#;
