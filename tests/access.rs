//! TLS and access control: the fitter started with the shipped
//! `examples/zenoh/tls-acl.json5`, certificates made at test time (one CA;
//! the fitter; peers with the common names `instrument-a`, `viewer`,
//! `intruder`), and real zenoh sessions over TLS on loopback. Only the
//! instrument's segments and configuration changes get through; the viewer
//! gets fits but cannot change anything; an intruder with a valid
//! certificate but no role, and a peer without a certificate, change
//! nothing: the counters, the configuration and the MCAP log show it.

use super::util::{collect_finals, free_port, runtime, Wait};
use afmfit::daemon::client::{Client, FitStream};
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::mcap_log::read_messages;
use afmfit::wire::{EventMsg, FitMsg, SegmentMsg, WireEncoding};
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Bound on every wait for something that must happen.
const T: Duration = Duration::from_secs(20);
/// How long a refused peer is given to see or reach the fitter.
const REFUSED: Duration = Duration::from_millis(1500);
const FITTER: &str = "acl";
/// A valid change (one model instead of two) that refused peers try.
const DENIED_PATCH: &str = r#"{"fits": [{"model": "sneddon_spher"}]}"#;

/// A CA, the fitter's certificate (SAN 127.0.0.1 and localhost) and one
/// client certificate per common name, as PEM files `NAME.pem` and
/// `NAME-key.pem` in `dir`.
pub(crate) fn make_certificates(dir: &Path, clients: &[&str]) {
    let ca_key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.distinguished_name = DistinguishedName::new();
    p.distinguished_name
        .push(DnType::CommonName, "afmfit test lab CA");
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    let ca = p.self_signed(&ca_key).unwrap();
    std::fs::write(dir.join("ca.pem"), ca.pem()).unwrap();
    let leaf = |name: &str, sans: Vec<String>, usage: Vec<ExtendedKeyUsagePurpose>| {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(sans).unwrap();
        p.distinguished_name = DistinguishedName::new();
        p.distinguished_name.push(DnType::CommonName, name);
        p.extended_key_usages = usage;
        let cert = p.signed_by(&key, &ca, &ca_key).unwrap();
        std::fs::write(dir.join(format!("{name}.pem")), cert.pem()).unwrap();
        std::fs::write(dir.join(format!("{name}-key.pem")), key.serialize_pem()).unwrap();
    };
    leaf(
        "fitter",
        vec!["127.0.0.1".into(), "localhost".into()],
        vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ],
    );
    for name in clients {
        leaf(name, Vec::new(), vec![ExtendedKeyUsagePurpose::ClientAuth]);
    }
}

/// A JSON5 string literal of a path.
pub(crate) fn json_path(dir: &Path, file: &str) -> String {
    serde_json::to_string(&dir.join(file).display().to_string()).unwrap()
}

/// The fitter with the shipped example configuration; only the endpoint
/// and the certificate paths are changed.
pub(crate) fn fitter_config(certs: &Path, port: u16, logs: &Path) -> ServeConfig {
    let example = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/zenoh/tls-acl.json5");
    let tls = "transport/link/tls";
    ServeConfig {
        fitter_id: FITTER.into(),
        listen: vec![format!("tls/127.0.0.1:{port}")],
        zenoh_config: Some(example),
        zenoh_set: [
            ("root_ca_certificate", "ca.pem"),
            ("listen_certificate", "fitter.pem"),
            ("listen_private_key", "fitter-key.pem"),
            ("connect_certificate", "fitter.pem"),
            ("connect_private_key", "fitter-key.pem"),
        ]
        .into_iter()
        .map(|(k, f)| (format!("{tls}/{k}"), json_path(certs, f)))
        .collect(),
        log_dir: logs.to_path_buf(),
        workers: 1,
        // Changes are allowed; the ACL decides who may send one.
        allow_config_changes: true,
        ..ServeConfig::default()
    }
}

/// A peer that connects to the fitter over TLS, with the client
/// certificate `cn` (mutual TLS) or none.
pub(crate) fn peer_config(certs: &Path, port: u16, cn: Option<&str>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    let mut settings = vec![
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", "[]".into()),
        ("connect/endpoints", format!("[\"tls/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".into()),
        (
            "transport/link/tls/root_ca_certificate",
            json_path(certs, "ca.pem"),
        ),
    ];
    if let Some(cn) = cn {
        settings.extend([
            ("transport/link/tls/enable_mtls", "true".to_string()),
            (
                "transport/link/tls/connect_certificate",
                json_path(certs, &format!("{cn}.pem")),
            ),
            (
                "transport/link/tls/connect_private_key",
                json_path(certs, &format!("{cn}-key.pem")),
            ),
        ]);
    }
    for (k, v) in settings {
        c.insert_json5(k, &v)
            .unwrap_or_else(|e| panic!("{k} = {v}: {e}"));
    }
    c
}

/// Number of peers the session has a transport with, once it has `want`
/// (or after `timeout`).
async fn peers(c: &Client, want: usize, timeout: Duration) -> usize {
    let t0 = Instant::now();
    loop {
        let n = c.session().info().peers_zid().await.count();
        if n == want || t0.elapsed() > timeout {
            return n;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Publishes a curve's segments on `instrument`'s key; returns the bytes
/// sent.
async fn send_curve(
    c: &Client,
    instrument: &str,
    curve: &afmfit::curve::Curve,
    id: &str,
    seq: u64,
    must_match: bool,
) -> Vec<Vec<u8>> {
    let p = c
        .segment_publisher(instrument, WireEncoding::Json)
        .await
        .unwrap();
    let matched = p.wait_matching(if must_match { T } else { REFUSED }).await;
    assert_eq!(
        matched.is_ok(),
        must_match,
        "publisher of {instrument}: fitter subscription seen = {}",
        matched.is_ok()
    );
    let mut sent = Vec::new();
    for m in SegmentMsg::from_curve(curve, instrument, id, seq) {
        let bytes = m.encode(WireEncoding::Json);
        p.send_raw(bytes.clone(), WireEncoding::Json.mime())
            .await
            .unwrap();
        sent.push(bytes);
    }
    sent
}

/// The final fits of `want` curve-model pairs (none more than [`T`]
/// after the one before); fails with what came when fewer came.
async fn finals(fits: &FitStream, want: usize) -> Vec<FitMsg> {
    let out = collect_finals(fits, want, Wait::quiet(T)).await.finals;
    assert!(
        out.len() == want,
        "only {} of {want} final fits after {T:?}: {out:?}",
        out.len()
    );
    out
}

/// Tries both ways of changing the configuration: the GET with a patch
/// must get no answer at all (not even a refusal by the fitter), the put
/// on `config/set` is checked by its (absent) effect later.
async fn try_config_changes(c: &Client, who: &str, patch: &str) {
    let r = c.configure(FITTER, patch).await;
    assert_eq!(
        r,
        Err(format!("no reply on afm/fitter/{FITTER}/config")),
        "{who}: config change"
    );
    c.session()
        .put(format!("afm/fitter/{FITTER}/config/set"), patch)
        .await
        .unwrap();
}

#[test]
fn only_allowed_peers_publish_segments_or_change_the_config() {
    let certs = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    make_certificates(certs.path(), &["instrument-a", "viewer", "intruder"]);
    let port = free_port();
    let cfg = fitter_config(certs.path(), port, logs.path());
    let models = cfg.pipeline.fits.len();
    let curve_a = afmfit::synth::synthesize(&afmfit::synth::SynthParams::default(), 1);
    let mut curve_b = afmfit::synth::synthesize(&afmfit::synth::SynthParams::varied(2), 2);
    // A new spring constant: the instrument's second curve changes its
    // calibration, and the event must say who sent it.
    curve_b.meta.spring_constant = curve_a.meta.spring_constant.map(|k| 10.0 * k);
    let per_curve = curve_a.segments.len();
    assert_eq!(per_curve, curve_b.segments.len());
    let rt = runtime();
    let (accepted, report, inst_zid) = rt.block_on(async {
        let daemon = Daemon::start(cfg).await.unwrap();
        let open = |cn: Option<&str>| Client::open(peer_config(certs.path(), port, cn), "afm");

        // The viewer finds the fitter and subscribes to fits and events.
        let viewer = open(Some("viewer")).await.unwrap();
        assert_eq!(viewer.wait_for_fitter(T).await.unwrap(), vec![FITTER]);
        let fits = viewer.fits("*").await.unwrap();
        let events = viewer.events("*").await.unwrap();
        assert!(viewer.status(FITTER).await.is_ok(), "viewer reads status");

        // (a) The instrument's segments are taken and fitted.
        let inst = open(Some("instrument-a")).await.unwrap();
        assert_eq!(inst.wait_for_fitter(T).await.unwrap(), vec![FITTER]);
        let initial = inst.configure(FITTER, "").await.unwrap();
        let mut accepted = send_curve(&inst, "instrument-a", &curve_a, "a", 0, true).await;
        let got = finals(&fits, models).await;
        assert!(got.iter().all(|f| f.curve_id == "a"), "{got:?}");
        let st = inst.status(FITTER).await.unwrap();
        assert_eq!(st.counters.segments_received, per_curve as u64);
        assert_eq!(st.counters.curves_completed, 1);

        // (a2) The instrument's certificate may not publish on another
        // instrument's key: the subscription is announced, the puts are
        // refused by the ACL (counted nowhere, logged nowhere; checked by
        // the counters and the log below).
        send_curve(&inst, "instrument-b", &curve_b, "x0", 0, true).await;

        // (b) An intruder: its certificate is from the lab's CA, so the TLS
        // link comes up, but its CN has no role: it does not see the
        // fitter, no subscription is announced to it, and its segments
        // (also on the instrument's own key) and config changes go nowhere.
        let intruder = open(Some("intruder")).await.unwrap();
        assert_eq!(peers(&intruder, 1, T).await, 1, "intruder's TLS link");
        assert!(intruder.wait_for_fitter(REFUSED).await.is_err());
        for (key, id, seq) in [("intruder", "x1", 0), ("instrument-a", "x2", 100)] {
            send_curve(&intruder, key, &curve_b, id, seq, false).await;
        }
        try_config_changes(&intruder, "intruder", DENIED_PATCH).await;

        // A peer without a client certificate does not even get a link.
        let anonymous = open(None).await.unwrap();
        assert_eq!(
            peers(&anonymous, 1, REFUSED).await,
            0,
            "no link without a certificate"
        );
        send_curve(&anonymous, "instrument-a", &curve_b, "x3", 200, false).await;
        try_config_changes(&anonymous, "anonymous", DENIED_PATCH).await;

        // (c) The viewer can neither publish segments nor change (or read)
        // the configuration.
        send_curve(&viewer, "viewer", &curve_b, "x4", 0, false).await;
        try_config_changes(&viewer, "viewer", DENIED_PATCH).await;
        assert_eq!(
            viewer.configure(FITTER, "").await,
            Err(format!("no reply on afm/fitter/{FITTER}/config")),
            "viewer reads config"
        );

        // The instrument's next curve, fitted after all of the above: it
        // is the only new one, and the configuration is as it was.
        accepted
            .extend(send_curve(&inst, "instrument-a", &curve_b, "b", per_curve as u64, true).await);
        let got = finals(&fits, models).await;
        assert!(got.iter().all(|f| f.curve_id == "b"), "{got:?}");
        let st = inst.status(FITTER).await.unwrap();
        assert_eq!(st.counters.segments_received, 2 * per_curve as u64);
        assert_eq!(st.counters.segments_rejected, 0);
        assert_eq!(st.counters.curves_completed, 2);
        assert_eq!(
            inst.configure(FITTER, "").await.unwrap(),
            initial,
            "configuration unchanged"
        );
        // The status the viewer reads carries no configuration.
        let replies = viewer
            .session()
            .get(format!("afm/fitter/{FITTER}/status"))
            .await
            .unwrap();
        let reply = replies.recv_async().await.unwrap();
        let bytes = reply.result().unwrap().payload().to_bytes().into_owned();
        let status: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        assert!(status.get("config").is_none(), "{status}");
        let text = String::from_utf8_lossy(&bytes);
        assert!(
            !text.contains("lambda_bounds") && !text.contains("poisson"),
            "{text}"
        );

        // The instrument may change the configuration.
        let now = inst
            .configure(FITTER, r#"{"fits": [{"model": "ding"}]}"#)
            .await
            .unwrap();
        assert_eq!(now["fits"][0]["model"], "ding");
        let t0 = Instant::now();
        let changed = loop {
            match events.next(T.saturating_sub(t0.elapsed())).await {
                Some(e) if e.code == "config_changed" => break e,
                Some(_) => continue,
                None => panic!("no config_changed event within {T:?}"),
            }
        };
        assert!(changed.message.contains("ding"), "{}", changed.message);
        // The event the viewer sees names the patch, not the pipeline.
        assert!(
            !changed.message.contains("lambda_bounds") && !changed.message.contains("poisson"),
            "{}",
            changed.message
        );
        let inst_zid = inst.session().zid().to_string();
        for c in [inst, viewer, intruder, anonymous] {
            c.close().await;
        }
        (accepted, daemon.stop().await.unwrap(), inst_zid)
    });
    let s = &report.status.counters;
    assert_eq!(s.segments_received, 2 * per_curve as u64);
    assert_eq!(s.curves_completed, 2);

    // The log holds the instrument's segments, byte for byte, and nothing
    // else came in; the one configuration change is the instrument's.
    assert!(!report.log_files.is_empty());
    let (mut segments, mut changes, mut events) = (Vec::new(), Vec::new(), Vec::new());
    for f in &report.log_files {
        let (messages, metadata, stopped) = read_messages(f).unwrap();
        assert_eq!(stopped, None, "{} read to the end", f.display());
        for m in messages {
            if m.topic.ends_with("/segments") {
                segments.push((m.topic, m.data));
            } else if m.topic.ends_with("/events") {
                events.push(serde_json::from_slice::<EventMsg>(&m.data).unwrap());
            }
        }
        changes.extend(
            metadata
                .into_iter()
                .filter(|(n, _)| n == "afmfit_config_change"),
        );
    }
    let topics: std::collections::BTreeSet<&str> =
        segments.iter().map(|(t, _)| t.as_str()).collect();
    assert_eq!(
        topics,
        ["/afm/instrument-a/segments"].into(),
        "segment topics"
    );
    let logged: Vec<Vec<u8>> = segments.into_iter().map(|(_, d)| d).collect();
    assert_eq!(logged, accepted, "exactly the instrument's segments");
    assert_eq!(changes.len(), 1, "one config change: {changes:?}");
    assert!(changes[0].1["patch"].contains("ding"), "{changes:?}");
    let codes: Vec<&str> = events.iter().map(|e| e.code.as_str()).collect();
    assert_eq!(
        codes.iter().filter(|c| c.starts_with("config_")).count(),
        1,
        "{codes:?}"
    );
    // The calibration change is recorded in the log with who sent it: the
    // zenoh id the instrument's session states, and the one certificate the
    // ACL lets publish on that key.
    let calibration: Vec<&EventMsg> = events
        .iter()
        .filter(|e| e.code == "calibration_changed")
        .collect();
    assert_eq!(calibration.len(), 1, "{codes:?}");
    let m = &calibration[0].message;
    assert!(m.contains(&format!("zenoh peer {inst_zid}")), "{m}");
    assert!(
        m.contains("lets only certificate CN instrument-a publish"),
        "{m}"
    );
}
