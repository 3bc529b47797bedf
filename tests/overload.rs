//! Overload with real parts on loopback: a subscriber that stops reading
//! for 10 s while curves arrive at 500/s must not make the fitter lose a
//! segment before it is logged; every curve is answered (a final fit or
//! `shed`), and the status counts what was shed.

use super::util::{cbor_publisher, connected, fitter_config, free_port, runtime};
use afmfit::daemon::Daemon;
use afmfit::mcap_log::read_messages;
use afmfit::wire::{FitMsg, SegmentMsg, Stage};
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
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
    let (finals, status, report, stalled_got) = rt.block_on(async {
        let daemon = Daemon::start(fitter_config(port, dir.path(), "ov"))
            .await
            .unwrap();
        // The stalled subscriber: its callback blocks its session's
        // receive thread for 10 s at the first fit, then reads on.
        let stalled = connected(port, Duration::from_secs(20)).await;
        let stalled_once = Arc::new(AtomicBool::new(false));
        let stalled_got = Arc::new(AtomicU64::new(0));
        let (once, got) = (Arc::clone(&stalled_once), Arc::clone(&stalled_got));
        let _slow = stalled
            .session()
            .declare_subscriber("afm/*/fits/**")
            .callback(move |_| {
                if !once.swap(true, Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_secs(10));
                }
                got.fetch_add(1, Ordering::Relaxed);
            })
            .await
            .unwrap();
        // The instrument and a normal reader.
        let client = connected(port, Duration::from_secs(20)).await;
        let fits = client.fits("lab").await.unwrap();
        let p = cbor_publisher(&client, "lab", Duration::from_secs(20)).await;
        let t0 = Instant::now();
        let mut seq = 0;
        for i in 0..n {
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
        // Every curve answered: one final per model, fitted or shed.
        let models = 2;
        let mut finals: Vec<FitMsg> = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(120);
        while finals.len() < n * models && Instant::now() < deadline {
            match fits.next(Duration::from_secs(30)).await {
                Some(f) if f.stage == Stage::Final => finals.push(f),
                Some(_) => {}
                None => break,
            }
        }
        let status = client.status("ov").await.unwrap();
        stalled.close().await;
        client.close().await;
        let report = daemon.stop().await.unwrap();
        (finals, status, report, stalled_got.load(Ordering::Relaxed))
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
    assert!(stalled_got > 0, "the stalled subscriber read on afterwards");
    // Every segment is in the log, byte for byte in count.
    let mut logged = 0u64;
    for f in &report.log_files {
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
