//! Overload with real parts on loopback: a subscriber that stops reading
//! for 10 s while curves arrive at 500/s must not make the fitter lose a
//! segment before it is logged; every curve is answered (a final fit or
//! `shed`), and the status counts what was shed. The stalled subscriber
//! is a real process (`afmfit view`, which subscribes to every fit),
//! stopped with SIGSTOP for 10 s and resumed with SIGCONT: its socket
//! stops being read, as a hung client's would. And a flood at 5× the
//! fitting capacity while another process burns a core: every accepted
//! segment logged, every curve answered, the fitter's memory bounded.

use super::util::{
    afmfit, cbor_publisher, collect_finals, connected, free_port, runtime, Proc, Serve, Wait,
};
use afmfit::mcap_log::read_messages;
use afmfit::wire::{SegmentMsg, Stage};
use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

#[test]
fn a_stalled_subscriber_costs_no_segment_and_no_answer() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let rate = 500.0; // curves per second
    let seconds = 12.0;
    let n = (rate * seconds) as usize;
    let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 9);
    let per_curve = curve.segments.len();
    let (finals, status, logs) = rt.block_on(async {
        // The fitter in its own process, as deployed (a full intake holds
        // its zenoh receive thread: in this process that would also hold
        // the test's own sessions, which share zenoh's runtime).
        let fitter = Serve::on(port).id("ov").log_dir(dir.path()).spawn();
        // The stalled subscriber: another process that subscribes to the
        // fits, then stops reading (SIGSTOP) at the first curve for 10 s.
        let viewer = Proc(
            afmfit()
                .args(["view", "--connect", &format!("tcp/127.0.0.1:{port}")])
                .args(["--http", &format!("127.0.0.1:{}", free_port())])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap(),
        );
        tokio::time::sleep(Duration::from_secs(3)).await; // connected, subscribed
        let signal = |sig: &str| viewer.signal(sig);
        // The instrument and a normal reader.
        let client = connected(port, Duration::from_secs(20)).await;
        let fits = client.fits("lab").await.unwrap();
        let p = cbor_publisher(&client, "lab", Duration::from_secs(20)).await;
        // The normal reader reads as fits come (a reader that stops is the
        // stalled subscriber's case: after 5 s zenoh closes its link).
        let models = 2;
        let reader = tokio::spawn(async move {
            let wait = Wait::quiet(Duration::from_secs(60)).at_most(Duration::from_secs(180));
            collect_finals(&fits, n * models, wait).await.finals
        });
        let t0 = Instant::now();
        let mut seq = 0;
        let mut stopped_at = None;
        for i in 0..n {
            if i == 1 {
                signal("-STOP");
                stopped_at = Some(Instant::now());
            }
            if stopped_at.is_some_and(|t| t.elapsed() >= Duration::from_secs(10)) {
                signal("-CONT");
                stopped_at = None;
            }
            // Paced: curve i leaves at i / rate seconds.
            let due = Duration::from_secs_f64(i as f64 / rate);
            if let Some(wait) = due.checked_sub(t0.elapsed()) {
                tokio::time::sleep(wait).await;
            }
            for m in SegmentMsg::from_curve(&curve, "lab", &format!("c{i}"), seq) {
                seq = m.seq + 1;
                p.send(&m).await.unwrap();
            }
        }
        if stopped_at.is_some() {
            signal("-CONT");
        }
        // Every curve answered: one final per model, fitted or shed.
        let finals = reader.await.unwrap();
        let status = client.status("ov").await.unwrap();
        client.close().await;
        drop(viewer); // killed
                      // SIGTERM finishes the log.
        assert!(fitter.term().status.success(), "the fitter stops cleanly");
        let logs: Vec<std::path::PathBuf> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        (finals, status, logs)
    });
    let c = &status.counters;
    let total = (n * per_curve) as u64;
    assert_eq!(c.segments_received, total, "every segment received");
    assert_eq!(c.segments_dropped, 0);
    assert_eq!(c.segments_rejected, 0);
    assert_eq!(c.publish_dropped, 0, "nothing dropped on the way out");
    let answered: HashSet<(&str, &str)> = finals
        .iter()
        .map(|f| (f.curve_id.as_str(), f.result.model.as_str()))
        .collect();
    assert_eq!(answered.len(), n * 2, "every curve answered once per model");
    let shed = finals.iter().filter(|f| f.result.status == "shed").count() as u64;
    assert_eq!(
        shed,
        c.curves_shed * 2,
        "shed answers = curves_shed × models"
    );
    // Every segment is in the log, byte for byte in count.
    let mut logged = 0u64;
    for f in &logs {
        let (messages, _, stopped) = read_messages(f).unwrap();
        assert_eq!(stopped, None);
        logged += messages
            .iter()
            .filter(|m| m.topic == "/afm/lab/segments")
            .count() as u64;
    }
    assert_eq!(logged, total, "every segment received is in the log");
    eprintln!(
        "overload: {n} curves, {} shed, intake waited {} times",
        c.curves_shed, c.intake_backpressure
    );
}

/// A child process killed (SIGKILL) and reaped when the test ends, passed
/// or not.
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A flood at about 5× the fitting capacity while another process burns a
/// core: `afmfit serve` in its own process with its log on, the test's own
/// publisher (congestion control `Block`, as instruments publish) offering
/// 10,000 curves/s for 10 s (the benchmarks' curves, 2 × 1,000 samples,
/// ~32 KB per CBOR segment), 5× the ≈2,000 curves/s the fitter answers
/// on the 2-core box (BENCHMARKS.md §5, §9), and `sh -c 'while :; do :;
/// done'` on one of the cores meanwhile. Every segment whose put returned
/// Ok is in the MCAP log, once and in order; every curve is answered, by a
/// final fit or `shed`, and the fitter did shed (so it was overloaded);
/// the fitter's peak RSS stays under 1.5 GiB (its queues' bounds, with
/// this test's segments, come to about 0.7 GB; printed with the
/// measurement).
#[test]
fn a_flood_at_five_times_capacity_with_a_core_burned_loses_no_accepted_segment() {
    use afmfit::daemon::config::Queues;
    use afmfit::mcap_log::{for_each_item, LoggedItem};
    use afmfit::wire::WireEncoding;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    const CAPACITY: f64 = 2_000.0; // curves per second, BENCHMARKS.md
    const RSS_BOUND_KB: u64 = 1536 * 1024; // 1.5 GiB
    let rate = 5.0 * CAPACITY;
    let flood = Duration::from_secs(10);
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    // The benchmarks' curves (`afmfit-replay synth:8:1000`): eight seeded
    // synthetic KVM curves of a ~1,000-sample approach and retract.
    let curves: Vec<afmfit::curve::Curve> = (1..=8)
        .map(|seed| {
            use afmfit::synth::{synthesize, SynthParams};
            let mut p = SynthParams::varied(seed);
            let n0 = synthesize(&p, seed).segments[0].len().max(1);
            p.sampling_rate *= 1000.0 / n0 as f64;
            synthesize(&p, seed)
        })
        .collect();
    let model_keys: Vec<&str> = afmfit::daemon::ServeConfig::default()
        .pipeline
        .fits
        .iter()
        .map(|f| f.model.key())
        .collect();
    let models = model_keys.len();
    let fitter = Killed(
        std::process::Command::new(env!("CARGO_BIN_EXE_afmfit"))
            .args([
                "serve",
                "--listen",
                &format!("tcp/127.0.0.1:{port}"),
                "--id",
                "fl",
            ])
            .arg("--log-dir")
            .arg(dir.path())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    );
    let pid = fitter.0.id();
    let burner = Killed(
        std::process::Command::new("sh")
            .args(["-c", "while :; do :; done"])
            .spawn()
            .unwrap(),
    );
    let rt = runtime();
    let (accepted, failed_puts, complete, finals, status, offered_s) = rt.block_on(async {
        let client = connected(port, Duration::from_secs(20)).await;
        let fits = client.fits("flood").await.unwrap();
        let p = cbor_publisher(&client, "flood", Duration::from_secs(20)).await;
        // Final answers, (curve, model) → status, until `want` (set once
        // the flood is over) are in or nothing comes for 60 s.
        let want = Arc::new(AtomicUsize::new(usize::MAX));
        let reader = tokio::spawn({
            let want = Arc::clone(&want);
            async move {
                let mut finals: HashMap<(String, String), String> = HashMap::new();
                while finals.len() < want.load(Ordering::Relaxed) {
                    match fits.next(Duration::from_secs(60)).await {
                        Some(f) if f.stage == Stage::Final => {
                            finals.insert((f.curve_id, f.result.model), f.result.status);
                        }
                        Some(_) => {}
                        None => break,
                    }
                }
                finals
            }
        });
        let t0 = Instant::now();
        let (mut accepted, mut failed_puts, mut complete) = (Vec::new(), 0u64, Vec::new());
        let mut seq = 0;
        let mut i = 0usize;
        while t0.elapsed() < flood {
            // Paced at `rate`: curve i leaves at i / rate seconds, or as
            // soon as the fitter takes it (Block) when behind.
            let due = Duration::from_secs_f64(i as f64 / rate);
            if let Some(wait) = due.checked_sub(t0.elapsed()) {
                tokio::time::sleep(wait).await;
            }
            let id = format!("c{i}");
            let mut all_in = true;
            for m in SegmentMsg::from_curve(&curves[i % curves.len()], "flood", &id, seq) {
                seq = m.seq + 1;
                match p.send(&m).await {
                    Ok(()) => accepted.push(m.seq),
                    Err(_) => {
                        failed_puts += 1;
                        all_in = false;
                    }
                }
            }
            if all_in {
                complete.push(id);
            }
            i += 1;
        }
        let offered_s = t0.elapsed().as_secs_f64();
        want.store(complete.len() * models, Ordering::Relaxed);
        let finals = reader.await.unwrap();
        let status = client.status("fl").await.unwrap();
        client.close().await;
        (accepted, failed_puts, complete, finals, status, offered_s)
    });
    drop(burner);
    let rss_kb = std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .unwrap();
    // SIGTERM finishes the log.
    let mut fitter = fitter;
    let st = std::process::Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    assert!(
        fitter.0.wait().unwrap().success(),
        "the fitter stops cleanly"
    );

    // Every accepted segment is in the log, once each, in order.
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let mut logged = Vec::with_capacity(accepted.len());
    let mut log_bytes = 0;
    for f in &files {
        log_bytes += std::fs::metadata(f).unwrap().len();
        let stopped = for_each_item(f, |item| {
            if let LoggedItem::Message(m) = item {
                if m.topic == "/afm/flood/segments" {
                    logged.push(SegmentMsg::decode(&m.data, WireEncoding::Cbor).unwrap().seq);
                }
            }
        })
        .unwrap();
        assert_eq!(stopped, None, "{f:?} finished");
    }
    let c = &status.counters;
    let n = complete.len();
    let shed = finals.values().filter(|s| *s == "shed").count() / models;
    let fitted = finals.values().filter(|s| *s != "shed").count() / models;
    let seg_bytes = curves
        .iter()
        .flat_map(|c| SegmentMsg::from_curve(c, "flood", "c0", 0))
        .map(|m| m.encode(WireEncoding::Cbor).len())
        .max()
        .unwrap_or(0);
    let q = Queues::default();
    let bounds_mb =
        ((q.intake.bound + q.log.bound + 2 * q.fit.bound) * seg_bytes + q.publish.bound) >> 20;
    eprintln!(
        "flood: offered {n} curves in {offered_s:.1} s ({:.0} curves/s, {} segments accepted, \
         {failed_puts} puts failed) with a core burned; {fitted} curves fitted ({:.0}/s), \
         {shed} shed; intake waited {} times; log {} files, {} MB; fitter peak RSS \
         {} MB (bound {} MB; queue bounds with {seg_bytes}-byte segments ≈ {bounds_mb} MB)",
        n as f64 / offered_s,
        accepted.len(),
        fitted as f64 / offered_s,
        c.intake_backpressure,
        files.len(),
        log_bytes >> 20,
        rss_kb >> 10,
        RSS_BOUND_KB >> 10,
    );
    assert_eq!(
        c.segments_received,
        accepted.len() as u64,
        "every accepted segment received"
    );
    assert_eq!(c.segments_dropped, 0);
    assert_eq!(c.segments_rejected, 0);
    assert_eq!(status.log.messages_dropped, 0, "{:?}", status.log);
    assert_eq!(status.log.errors, 0, "{:?}", status.log);
    assert_eq!(
        logged.len(),
        accepted.len(),
        "every accepted segment is in the log"
    );
    assert!(
        logged == accepted,
        "logged once each, in the order accepted"
    );
    let unanswered: Vec<&String> = complete
        .iter()
        .filter(|id| {
            model_keys
                .iter()
                .any(|m| !finals.contains_key(&(id.to_string(), m.to_string())))
        })
        .collect();
    assert!(
        unanswered.is_empty(),
        "{} of {n} curves without a final answer per model, e.g. {:?}; publish_dropped {}",
        unanswered.len(),
        &unanswered[..unanswered.len().min(5)],
        c.publish_dropped
    );
    assert_eq!(shed as u64, c.curves_shed, "shed answers = curves_shed");
    assert!(
        c.curves_shed > 0,
        "the fitter kept up with {:.0} curves/s: not a flood",
        n as f64 / offered_s
    );
    assert!(
        rss_kb < RSS_BOUND_KB,
        "fitter peak RSS {} MB, bound {} MB",
        rss_kb >> 10,
        RSS_BOUND_KB >> 10
    );
}
