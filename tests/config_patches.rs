//! Runtime configuration over real zenoh on loopback: patches are checked
//! as strictly as the command line (refused with the setting's name),
//! a non-object patch is an error, a patch that changes nothing is not
//! announced or logged, a flood of `config/set` puts stays bounded; and
//! `approach_fits_coalesced` counts each curve once.

use super::util::{
    cbor_publisher, collect_finals_by, connected, fitter_config, free_port, runtime, Wait,
};
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::mcap_log::read_messages;
use afmfit::wire::{EventMsg, SegmentMsg, Stage};
use std::collections::HashSet;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);

fn config(port: u16, dir: &std::path::Path, id: &str) -> ServeConfig {
    ServeConfig {
        allow_config_changes: true,
        ..fitter_config(port, dir, id)
    }
}

#[test]
fn invalid_patches_are_refused_with_the_setting_and_no_op_patches_are_silent() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let (events, report) = rt.block_on(async {
        let daemon = Daemon::start(config(port, dir.path(), "cp")).await.unwrap();
        let client = connected(port, T).await;
        let events = client.events("*").await.unwrap();
        let before = client.configure("cp", "").await.unwrap();
        for (patch, want) in [
            (r#"{"preprocess": {"poisson": 1.5}}"#, "preprocess.poisson"),
            (
                r#"{"preprocess": {"tip_radius": 0}}"#,
                "preprocess.tip_radius = 0 m",
            ),
            (
                r#"{"preprocess": {"tip_radius": -1e-6}}"#,
                "preprocess.tip_radius = -1 µm",
            ),
            ("[]", "JSON object"),
            ("\"fits\"", "JSON object"),
        ] {
            let e = client.configure("cp", patch).await.unwrap_err();
            assert!(e.contains(want), "{patch}: {e}");
            assert!(
                !e.contains("--"),
                "{patch}: a flag named to a zenoh client: {e}"
            );
        }
        // Nothing changed; `{}` answers the pipeline in force, silently.
        assert_eq!(client.configure("cp", "").await.unwrap(), before);
        assert_eq!(client.configure("cp", "{}").await.unwrap(), before);
        // A real change is announced once.
        let changed = client
            .configure("cp", r#"{"preprocess": {"poisson": 0.45}}"#)
            .await
            .unwrap();
        assert_eq!(changed["preprocess"]["poisson"], 0.45);
        // A flood of config/set puts (the fitter applies them on one task
        // from a bounded queue): it keeps answering, and the last valid
        // patch that was applied is in force.
        let key = "afm/fitter/cp/config/set";
        let big = format!(
            r#"{{"preprocess": {{"poisson": 0.4}}, "fits": [{}]}}"#,
            vec![r#"{"model": "hertz_para"}"#; 400].join(",")
        );
        assert!(big.len() > 8_000);
        for _ in 0..200 {
            client.session().put(key, big.clone()).await.unwrap();
        }
        let t0 = Instant::now();
        loop {
            let now = client.configure("cp", "").await.unwrap();
            if now["preprocess"]["poisson"] == 0.4 {
                break;
            }
            assert!(t0.elapsed() < T, "the flood's patch never applied: {now}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let status = client.status("cp").await.unwrap();
        assert_eq!(status.fitter, "cp");
        let mut got: Vec<EventMsg> = Vec::new();
        while let Some(e) = events.next(Duration::from_secs(2)).await {
            got.push(e);
        }
        client.close().await;
        (got, daemon.stop().await.unwrap())
    });
    let changed: Vec<&EventMsg> = events
        .iter()
        .filter(|e| e.code == "config_changed")
        .collect();
    let rejected = events
        .iter()
        .filter(|e| e.code == "config_rejected")
        .count();
    assert!(rejected >= 5, "{rejected} rejections announced");
    // One change from the queryable (poisson 0.45), then at least one from
    // the flood (identical patches after the first change nothing).
    assert!(
        (2..=200).contains(&changed.len()),
        "{} config_changed events",
        changed.len()
    );
    assert!(
        changed[0].message.contains("0.45"),
        "{}",
        changed[0].message
    );
    // Events carry the patch, never the whole pipeline.
    for e in &changed {
        assert!(!e.message.contains("contact_point_method"), "{}", e.message);
    }
    let (_, metadata, _) = read_messages(&report.log_files[0]).unwrap();
    let logged = metadata
        .iter()
        .filter(|(n, _)| n == "afmfit_config_change")
        .count();
    assert_eq!(logged, changed.len(), "one log record per real change");
}

/// Curves streamed as fast as possible, each with its approach first:
/// every curve's approach-stage fit is either published or coalesced,
/// and counted once (it was counted twice when a superseded approach job
/// was skipped after its final had been published).
#[test]
fn coalesced_approach_fits_are_counted_once_per_curve() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    let n = 200usize;
    let (published, status) = rt.block_on(async {
        let daemon = Daemon::start(config(port, dir.path(), "co")).await.unwrap();
        let client = connected(port, T).await;
        let fits = client.fits("*").await.unwrap();
        let p = cbor_publisher(&client, "fast", T).await;
        let curve = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 5);
        let mut seq = 0;
        for i in 0..n {
            for m in SegmentMsg::from_curve(&curve, "fast", &format!("c{i}"), seq) {
                seq = m.seq + 1;
                p.send(&m).await.unwrap();
            }
        }
        // Until every curve has a final (of one model or more).
        let wait = Wait::quiet(T).at_most(Duration::from_secs(60));
        let (finals, all) = collect_finals_by(&fits, n, wait, |f| f.curve_id.clone()).await;
        let mut approach: HashSet<String> = all
            .iter()
            .filter(|f| f.stage == Stage::Approach)
            .map(|f| f.curve_id.clone())
            .collect();
        assert_eq!(finals.len(), n, "every curve answered");
        // Late approach messages, if any, arrive before the status is read.
        while let Some(f) = fits.next(Duration::from_millis(500)).await {
            if f.stage == Stage::Approach {
                approach.insert(f.curve_id.clone());
            }
        }
        let status = client.status("co").await.unwrap();
        client.close().await;
        daemon.stop().await.unwrap();
        (approach.len(), status)
    });
    let coalesced = status.counters.approach_fits_coalesced as usize;
    assert!(coalesced <= n, "{coalesced} coalesced of {n} curves");
    assert_eq!(
        published + coalesced,
        n,
        "approach fits published ({published}) + coalesced ({coalesced}) = curves"
    );
}

/// On a fitter started without `allow_config_changes` (the default),
/// a patch is refused with a reply saying how to allow it, and a
/// `config/set` put changes nothing.
#[test]
fn config_changes_are_off_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    rt.block_on(async {
        let cfg = ServeConfig {
            allow_config_changes: false,
            ..config(port, dir.path(), "ro")
        };
        let daemon = Daemon::start(cfg).await.unwrap();
        let client = connected(port, T).await;
        let before = client.configure("ro", "").await.unwrap();
        let e = client
            .configure("ro", r#"{"preprocess": {"poisson": 0.45}}"#)
            .await
            .unwrap_err();
        assert!(e.contains("--allow-config-changes"), "{e}");
        client
            .session()
            .put(
                "afm/fitter/ro/config/set",
                r#"{"preprocess": {"poisson": 0.4}}"#,
            )
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert_eq!(client.configure("ro", "").await.unwrap(), before);
        client.close().await;
        daemon.stop().await.unwrap();
    });
}
