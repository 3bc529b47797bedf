//! Overload with real parts on loopback: a subscriber that stops reading
//! for 10 s while curves arrive at 500/s must not make the fitter lose a
//! segment before it is logged; every curve is answered (a final fit or
//! `shed`), and the status counts what was shed. The stalled subscriber
//! is a real process (`afmfit view`, which subscribes to every fit),
//! stopped with SIGSTOP for 10 s and resumed with SIGCONT: its socket
//! stops being read, as a hung client's would.

use super::util::{
    afmfit, cbor_publisher, collect_finals, connected, free_port, runtime, Proc, Serve, Wait,
};
use afmfit::mcap_log::read_messages;
use afmfit::wire::SegmentMsg;
use std::collections::HashSet;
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
